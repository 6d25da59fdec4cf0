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


def check_precision(precision: str):
    """Raise ParameterError unless ``precision`` is one of PRECISIONS."""
    if precision not in PRECISIONS:
        raise ParameterError(f"precision = {precision!r} is unknown: allowed {', '.join(PRECISIONS)}")


def _sorted_csr(A):
    """A as CSR with sorted indices, and a key of its sparsity pattern (reuse of the analysis)."""
    A = A.tocsr()
    if not A.has_sorted_indices:
        A.sort_indices()
    return A, (A.shape, A.nnz, hash(A.indptr.tobytes()), hash(A.indices.tobytes()))


def refine(solve, A, b: np.ndarray, x: np.ndarray, target: float, steps: int, min_gain: float):
    """Iterative refinement x <- x + solve(b - A x), at most ``steps`` times, while the relative
    residual ||b - A x|| / ||b|| is above ``target`` and each step reduces it ``min_gain``-fold.
    Returns (x, whether the target is reached)."""
    nb = np.linalg.norm(b)
    r = b - A @ x
    res = np.linalg.norm(r)
    for _ in range(steps):
        if not np.isfinite(res) or res <= target * nb:
            break
        x2 = x + solve(r)
        r2 = b - A @ x2
        res2 = np.linalg.norm(r2)
        if not res2 * min_gain < res:
            break
        x, r, res = x2, r2, res2
    return x, bool(np.isfinite(res) and res <= target * nb)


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
    every solve refined in double precision (``refine`` with the single-precision factors) until
    the relative residual ||b - A x|| / ||b|| is below ``MIXED_TARGET`` (two or three steps at the
    bearing's `default` level, 0.05 s each).  If a step does not reduce it ``MIXED_MIN_GAIN``-fold
    or ``MIXED_STEPS`` steps do not reach the target, that matrix is factorised in double
    precision (a second PARDISO instance, analysed once) and used until the next factorisation;
    ``promotions`` counts these.  A solve therefore returns double-precision accuracy whatever
    the precision of the factors."""

    name = "pardiso"
    MIXED_TARGET = 1e-11
    MIXED_STEPS = 6
    MIXED_MIN_GAIN = 4.0

    def __init__(self, precision: str = "double"):
        from .mkl_pardiso import PardisoHandle

        check_precision(precision)
        self.precision = precision
        self._main = PardisoHandle(single=precision == "mixed")
        self._double = None  # the fallback of mixed precision, made at the first promotion
        self._active = self._main
        self._A = self._pattern = None
        self.promotions = 0

    def factorize(self, A: sp.csr_matrix):
        self._A, self._pattern = _sorted_csr(A)
        self._main.factorize(self._A, self._pattern)
        self._active = self._main

    def forget_analysis(self):
        """Redo the symbolic analysis at the next factorisation (it also fixes the scaling and
        matching from that matrix's values)."""
        for handle in (self._main, self._double):
            if handle is not None:
                handle.analysed = None

    def solve(self, b: np.ndarray) -> np.ndarray:
        x = self._active.solve(b)
        if not self._active.single:
            return x
        x, converged = refine(self._active.solve, self._A, b, x, self.MIXED_TARGET, self.MIXED_STEPS,
                              self.MIXED_MIN_GAIN)
        if converged:
            return x
        from .mkl_pardiso import PardisoHandle

        self.promotions += 1
        if self._double is None:
            self._double = PardisoHandle(single=False)
        self._double.factorize(self._A, self._pattern)
        self._active = self._double
        return self._double.solve(b)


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
        A, key = _sorted_csr(A)
        self._ctx.factor(A.tocoo(), ordering=self._ordering, reuse_analysis=key == self._pattern)
        self._pattern = key

    def forget_analysis(self):
        """Redo the analysis at the next factorisation."""
        self._pattern = None

    def solve(self, b):
        return np.asarray(self._ctx.solve(np.ascontiguousarray(b))).ravel()


def make_solver(name: str = "auto", precision: str = "double"):
    """Return a direct-solver object by name (see module docstring)."""
    check_precision(precision)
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


class RefinedSolver:
    """A direct solver with iterative refinement (``refine``): up to ``steps`` steps while the
    relative linear residual is above ``target`` (1e-10: far below what Newton's quadratic
    convergence to its tolerance needs) and each step at least halves it.  With pypardiso's
    settings (session 5) the undrained saddle-point systems at kappa <= 3e-16 lost digits in the
    perturbed-pivot factorisation and plain Newton stalled near 1e-4 (measured); two refinement
    steps restored the descent direction.  (A target of 1e-13 cost 7 extra solves, 1 s, in a
    `default` neighbour step at kappa = 1e-15 for no change in the Newton history.)"""

    def __init__(self, solver, steps: int = 3, target: float = 1e-10):
        self.solver, self.steps, self.target, self.name = solver, steps, target, solver.name
        self._A = None

    def factorize(self, A):
        self._A = A
        self.solver.factorize(A)

    def forget_analysis(self):
        """The next factorisation redoes the wrapped solver's symbolic analysis."""
        self.solver.forget_analysis()

    def solve(self, b):
        return refine(self.solver.solve, self._A, b, self.solver.solve(b), self.target, self.steps, 2.0)[0]
