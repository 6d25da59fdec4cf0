"""Sparse direct solvers: MKL PARDISO (``mkl_pardiso``), MUMPS (optional), SuperLU fallback.

``make_solver(name, precision)`` returns an object with ``factorize(A)`` and ``solve(b)``.
``name="auto"`` picks PARDISO when the MKL runtime loads, else MUMPS, else SuperLU
with the MMD_AT_PLUS_A fill-reducing ordering (scipy's default COLAMD is
unusable at bearing sizes, DESIGN.md section 5).  PARDISO's symbolic analysis
is done once per sparsity pattern and reused for every numeric factorisation until
``forget_analysis()`` (the bearing calls it at every cold start).  ``precision="mixed"``
factorises in single precision and refines every solve to double-precision accuracy
(PARDISO only; the other solvers always work in double precision).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..params import ParameterError

SOLVERS = ("auto", "pardiso", "mumps", "superlu")
PRECISIONS = ("double", "mixed")


def available_solvers() -> list[str]:
    out = []
    try:
        from .mkl_pardiso import load_library

        load_library()
        out.append("pardiso")
    except OSError:  # pragma: no cover - depends on the platform
        pass
    try:
        import mumps  # noqa: F401

        out.append("mumps")
    except Exception:
        pass
    out.append("superlu")
    return out


class SuperLUSolver:
    name = "superlu"

    def factorize(self, A: sp.csr_matrix):
        self._lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(b)

    def forget_analysis(self):
        """Nothing to forget: every factorisation is analysed afresh."""


class PardisoSolver:
    """MKL PARDISO (``mkl_pardiso``), real nonsymmetric; the symbolic analysis once per pattern.

    ``precision="mixed"``: the factorisation in single precision (1.6x faster, half the memory),
    every solve refined in double precision, x <- x + A^-1 (b - A x) with the single-precision
    factors, until the relative residual ||b - A x|| / ||b|| is below ``MIXED_TARGET``
    (two or three steps at the bearing's `default` level, 0.05 s each).  If a step does not
    reduce it ``MIXED_MIN_GAIN``-fold or ``MIXED_STEPS`` steps do not reach the target, that
    matrix is factorised in double precision (a second PARDISO instance, analysed once) and
    used until the next factorisation; ``promotions`` counts these.  A solve therefore
    returns double-precision accuracy whatever the precision of the factors."""

    name = "pardiso"
    MIXED_TARGET = 1e-11
    MIXED_STEPS = 6
    MIXED_MIN_GAIN = 4.0

    def __init__(self, precision: str = "double"):
        from .mkl_pardiso import PardisoHandle

        if precision not in PRECISIONS:
            raise ParameterError(f"precision = {precision!r} is unknown: allowed {', '.join(PRECISIONS)}")
        self.precision = precision
        self._handles = {"main": PardisoHandle(single=precision == "mixed"), "double": None}
        self._analysed = {"main": None, "double": None}  # pattern key each handle was analysed for
        self._pattern = None
        self._A = None
        self._active = "main"
        self.promotions = 0

    def _factorize_with(self, which: str):
        from .mkl_pardiso import PardisoHandle

        if self._handles[which] is None:
            self._handles[which] = PardisoHandle(single=False)
        if self._analysed[which] != self._pattern:
            self._handles[which].analyse(self._A)
            self._analysed[which] = self._pattern
        self._handles[which].factorize(self._A)
        self._active = which

    def factorize(self, A: sp.csr_matrix):
        A = A.tocsr()
        if not A.has_sorted_indices:
            A.sort_indices()
        self._pattern = (A.shape, A.nnz, hash(A.indptr.tobytes()), hash(A.indices.tobytes()))
        self._A = A
        self._factorize_with("main")

    def forget_analysis(self):
        """Redo the symbolic analysis at the next factorisation (it also fixes the scaling and
        matching from that matrix's values)."""
        self._analysed = {"main": None, "double": None}

    def solve(self, b: np.ndarray) -> np.ndarray:
        handle = self._handles[self._active]
        x = handle.solve(b)
        if not handle.single:
            return x
        nb = np.linalg.norm(b)
        r = b - self._A @ x
        res = np.linalg.norm(r)
        for _ in range(self.MIXED_STEPS):
            if res <= self.MIXED_TARGET * nb:
                return x
            x2 = x + handle.solve(r)
            r2 = b - self._A @ x2
            res2 = np.linalg.norm(r2)
            if not res2 * self.MIXED_MIN_GAIN <= res:
                break
            x, r, res = x2, r2, res2
        if res <= self.MIXED_TARGET * nb:
            return x
        self.promotions += 1
        self._factorize_with("double")
        return self._handles["double"].solve(b)


class MumpsSolver:
    """MUMPS through python-mumps, built against Debian's sequential libmumps-seq-dev;
    METIS ordering when the build has it, analysis reused while the pattern is unchanged."""

    name = "mumps"

    def __init__(self):
        import mumps

        self._ctx = mumps.Context()
        self._ordering = "metis" if "metis" in mumps.possible_orderings() else "auto"
        self._pattern = None

    def factorize(self, A):
        A = A.tocsr()
        A.sort_indices()
        key = (A.shape, A.nnz, hash(A.indptr.tobytes()), hash(A.indices.tobytes()))
        self._ctx.factor(A.tocoo(), ordering=self._ordering, reuse_analysis=key == self._pattern)
        self._pattern = key

    def forget_analysis(self):
        """Redo the analysis at the next factorisation."""
        self._pattern = None

    def solve(self, b):
        return np.asarray(self._ctx.solve(np.ascontiguousarray(b))).ravel()


def make_solver(name: str = "auto", precision: str = "double"):
    """Return a direct-solver object by name (see module docstring)."""
    if precision not in PRECISIONS:
        raise ParameterError(f"precision = {precision!r} is unknown: allowed {', '.join(PRECISIONS)}")
    if name not in SOLVERS:
        raise ParameterError(f"solver = {name!r} is unknown: allowed {', '.join(SOLVERS)}")
    avail = available_solvers()
    if name == "auto":
        name = avail[0]
    if name not in avail:
        raise ParameterError(f"solver = {name!r} is not installed here: available {', '.join(avail)}")
    if name == "pardiso":
        return PardisoSolver(precision)
    return {"mumps": MumpsSolver, "superlu": SuperLUSolver}[name]()
