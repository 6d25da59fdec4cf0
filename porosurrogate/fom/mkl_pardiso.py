"""A thin ctypes binding of MKL PARDISO for real nonsymmetric CSR matrices (mtype 11).

One ``PardisoHandle`` holds one PARDISO instance: ``factorize(A, pattern)`` (phase 22,
numeric, after phase 11 -- fill-reducing ordering, symbolic factorisation -- whenever
``pattern``, the caller's key of A's sparsity pattern, differs from ``analysed``),
``solve(b)`` (phase 33) and ``release()`` (phase -1, also on garbage collection).  Indices are passed zero-based (iparm[34] = 1), straight from scipy's CSR
arrays.  The control parameters are set explicitly (iparm[0] = 1; with iparm[0] = 0 MKL
overwrites every entry with its defaults, so other settings are ignored):

    iparm[1]  = 2   METIS nested-dissection ordering
    iparm[7]  = 0   up to two refinement steps, only after perturbed pivots
    iparm[9]  = 13  pivot perturbation 1e-13
    iparm[10] = 0   no scaling and iparm[12] = 0 no weighted matching (MKL's defaults for mtype 11
                    are 1 and 1; measured on bearing matrices at `default`, kappa = 1e-15 / 1e-17,
                    single precision: 1.30 s against 1.56 s, 118 M against 125 M factor entries, and
                    a relative solve residual of 2e-5 / 4e-4 against 3e-4 / 3e-2: the pressure block
                    has a nonzero diagonal, so the matching only adds fill and pivoting error)
    iparm[27]       0 double / 1 single precision (fixed at the analysis)

In single precision the matrix values and vectors are float32: the factorisation is about
1.6x faster and takes half the memory (measured at the bearing's `default` level, 91 k
equations: 1.3 s against 2.1 s), and a solve is accurate to ~1e-6..1e-2 relative, to be
refined in double precision by the caller (``linsolve.PardisoSolver``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os
import sys

import numpy as np

_LIB = None


def load_library():
    """The MKL runtime (mkl_rt), found on the loader path or in this environment's lib
    directory (the ``mkl`` wheel installs it there).  Raises OSError if absent."""
    global _LIB
    if _LIB is not None:
        return _LIB
    os.environ.setdefault("KMP_BLOCKTIME", "0")  # OpenMP workers sleep at once: no spinning between calls
    names = [n for n in (ctypes.util.find_library("mkl_rt"),) if n]
    for prefix in dict.fromkeys([sys.prefix, sys.base_prefix]):
        names += sorted(glob.glob(os.path.join(prefix, "lib*", "libmkl_rt.so*")), key=len)
        names += sorted(glob.glob(os.path.join(prefix, "Library", "bin", "mkl_rt*.dll")), key=len)
    for name in names:
        try:
            lib = ctypes.CDLL(name)
            lib.pardiso  # noqa: B018 - the symbol must exist
        except (OSError, AttributeError):
            continue
        _int_p = ctypes.POINTER(ctypes.c_int32)
        lib.pardiso.argtypes = [ctypes.c_void_p, _int_p, _int_p, _int_p, _int_p, _int_p, ctypes.c_void_p, _int_p,
                                _int_p, _int_p, _int_p, _int_p, _int_p, ctypes.c_void_p, ctypes.c_void_p, _int_p]
        lib.pardiso.restype = None
        _LIB = lib
        return lib
    raise OSError("MKL runtime library mkl_rt not found (pip install mkl)")


class PardisoError(RuntimeError):
    """PARDISO returned a nonzero error code."""


_ERRORS = {-1: "input inconsistent", -2: "not enough memory", -3: "reordering problem",
           -4: "zero pivot, numerical factorisation or iterative refinement problem",
           -5: "unclassified internal error", -6: "reordering failed", -7: "diagonal matrix is singular",
           -8: "32-bit integer overflow", -9: "not enough memory for out-of-core", -10: "problems opening OOC files",
           -11: "read/write problems with the OOC data file"}


class PardisoHandle:
    """One PARDISO instance for real nonsymmetric matrices; ``single``: single precision."""

    def __init__(self, single: bool = False):
        self._lib = load_library()
        self.single = bool(single)
        self.dtype = np.float32 if single else np.float64
        self._pt = np.zeros(64, np.int64)  # internal solver memory pointer (opaque)
        self.iparm = np.zeros(64, np.int32)
        for k, v in {0: 1, 1: 2, 7: 0, 9: 13, 10: 0, 12: 0, 27: int(single), 34: 1}.items():
            self.iparm[k] = v
        self._A = None
        self.analysed = None  # the pattern key of the last analysis (None: analyse at the next factorisation)
        self._active = False

    def _call(self, phase: int, b=None):
        A = self._A
        n = A.shape[0]
        nrhs = 1 if b is None or b.ndim == 1 else b.shape[1]
        b = np.zeros((n, nrhs), self.dtype, order="F") if b is None else np.asfortranarray(b, self.dtype)
        x = np.zeros_like(b)
        err = ctypes.c_int32(0)
        i32 = lambda v: ctypes.byref(ctypes.c_int32(v))  # noqa: E731
        ip = ctypes.POINTER(ctypes.c_int32)
        self._lib.pardiso(self._pt.ctypes.data, i32(1), i32(1), i32(11), i32(phase), i32(n),
                          self._values.ctypes.data, A.indptr.ctypes.data_as(ip), A.indices.ctypes.data_as(ip),
                          None, i32(nrhs), self.iparm.ctypes.data_as(ip), i32(0), b.ctypes.data, x.ctypes.data,
                          ctypes.byref(err))
        if err.value != 0:
            raise PardisoError(f"PARDISO phase {phase} failed: error {err.value} "
                               f"({_ERRORS.get(err.value, 'unknown')})")
        return x

    def _set_matrix(self, A):
        if A.indptr.dtype != np.int32 or A.indices.dtype != np.int32:
            A = A.copy()
            A.indptr, A.indices = A.indptr.astype(np.int32), A.indices.astype(np.int32)
        self._A = A
        self._values = np.ascontiguousarray(A.data, self.dtype)

    def factorize(self, A, pattern):
        """Numeric factorisation (phase 22) of the CSR matrix A (sorted indices), after the symbolic
        analysis (phase 11) if ``pattern`` is not the one last analysed."""
        if pattern != self.analysed:
            self.release()
            self._set_matrix(A)
            self._call(11)
            self._active = True
            self.analysed = pattern
        self._set_matrix(A)
        self._call(22)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Phase 33 with the last factorisation: A^-1 b (float64 out)."""
        x = self._call(33, np.asarray(b).reshape(self._A.shape[0], -1))
        return np.asarray(x, np.float64).reshape(np.shape(b))

    def release(self):
        """Phase -1: free PARDISO's internal memory."""
        if self._active:
            self._call(-1)
            self._active = False
            self.analysed = None

    def __del__(self):
        try:
            self.release()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass
