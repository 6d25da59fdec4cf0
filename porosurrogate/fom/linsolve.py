"""Sparse direct solvers: MKL PARDISO (pypardiso), MUMPS (optional), SuperLU fallback.

``make_solver(name)`` returns an object with ``factorize(A)`` and ``solve(b)``.
``name="auto"`` picks PARDISO when pypardiso imports, else MUMPS, else SuperLU
with the MMD_AT_PLUS_A fill-reducing ordering (scipy's default COLAMD is
unusable at bearing sizes, DESIGN.md section 5).  PARDISO's symbolic analysis
is done once per sparsity pattern and reused for every numeric factorisation until
``forget_analysis()`` (the bearing calls it at every cold start).
"""

from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..params import ParameterError

SOLVERS = ("auto", "pardiso", "mumps", "superlu")


def available_solvers() -> list[str]:
    out = []
    try:
        import pypardiso  # noqa: F401

        out.append("pardiso")
    except Exception:  # pragma: no cover - depends on the platform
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
    """MKL PARDISO, real nonsymmetric (mtype 11); analysis once per pattern."""

    name = "pardiso"

    def __init__(self):
        os.environ.setdefault("KMP_BLOCKTIME", "0")
        import pypardiso

        self._ps = pypardiso.PyPardisoSolver(mtype=11)
        self._pattern = None
        self._A = None

    def factorize(self, A: sp.csr_matrix):
        A = A.tocsr()
        A.sort_indices()
        key = (A.shape, A.nnz, hash(A.indptr.tobytes()), hash(A.indices.tobytes()))
        rhs = np.zeros((A.shape[0], 1))
        if key != self._pattern:
            self._ps.set_phase(11)
            self._ps._call_pardiso(A, rhs)
            self._pattern = key
        self._ps.set_phase(22)
        self._ps._call_pardiso(A, rhs)
        self._A = A

    def forget_analysis(self):
        """Redo the symbolic analysis at the next factorisation (it also fixes the scaling and
        matching from that matrix's values)."""
        self._pattern = None

    def solve(self, b: np.ndarray) -> np.ndarray:
        self._ps.set_phase(33)
        x = self._ps._call_pardiso(self._A, np.asfortranarray(b.reshape(-1, 1)))
        return x.ravel()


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


def make_solver(name: str = "auto"):
    """Return a direct-solver object by name (see module docstring)."""
    if name not in SOLVERS:
        raise ParameterError(f"solver = {name!r} is unknown: allowed {', '.join(SOLVERS)}")
    avail = available_solvers()
    if name == "auto":
        name = avail[0]
    if name not in avail:
        raise ParameterError(f"solver = {name!r} is not installed here: available {', '.join(avail)}")
    return {"pardiso": PardisoSolver, "mumps": MumpsSolver, "superlu": SuperLUSolver}[name]()
