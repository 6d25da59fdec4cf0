"""Sparse direct solvers: PARDISO's binding and its mixed-precision solve (single-precision factors,
double-precision answers), RefinedSolver's iterative refinement, the solver choice and its errors."""

import numpy as np
import pytest
import scipy.sparse as sp

from porosurrogate.fom.linsolve import PardisoSolver, RefinedSolver, available_solvers, make_solver, refine
from porosurrogate.params import ParameterError

needs_pardiso = pytest.mark.skipif("pardiso" not in available_solvers(), reason="MKL PARDISO is not installed")


def _convection_diffusion(n: int, peclet: float) -> sp.csr_matrix:
    """A nonsymmetric 2D five-point operator on an n x n grid (Dirichlet), Peclet number ``peclet``."""
    main = sp.diags([-1.0 - 0.5 * peclet, 2.0, -1.0 + 0.5 * peclet], [-1, 0, 1], shape=(n, n))
    eye = sp.identity(n)
    return (sp.kron(eye, main) + sp.kron(main, eye)).tocsr()


@needs_pardiso
def test_mixed_precision_solves_to_double_accuracy():
    A = _convection_diffusion(60, 0.7)
    b = np.random.default_rng(0).standard_normal(A.shape[0])
    ref = make_solver("superlu")
    ref.factorize(A)
    x_ref = ref.solve(b)
    s = make_solver("pardiso", "mixed")
    s.factorize(A)
    single = s._main.solve(b)  # the single-precision factors alone
    assert np.linalg.norm(A @ single - b) > 1e-9 * np.linalg.norm(b)
    x = s.solve(b)
    assert np.linalg.norm(A @ x - b) <= PardisoSolver.MIXED_TARGET * np.linalg.norm(b)
    assert np.linalg.norm(x - x_ref) <= 1e-9 * np.linalg.norm(x_ref)
    assert s.promotions == 0
    s.factorize(2.0 * A)  # numeric refactorisation on the analysed pattern
    assert np.linalg.norm(2.0 * s.solve(b) - x_ref) <= 1e-9 * np.linalg.norm(x_ref)


@needs_pardiso
def test_mixed_precision_falls_back_to_double_when_refinement_stalls():
    # a Laplacian shifted to within 1e-8 of singular: single-precision factors (eps 6e-8) carry
    # errors of order one, so the refinement cannot converge and the matrix is factorised in double
    L = _convection_diffusion(30, 0.0)
    lam = np.linalg.eigvalsh(L.toarray())
    A = (L - (lam[0] - 1e-8 * lam[-1]) * sp.identity(L.shape[0])).tocsr()
    b = np.random.default_rng(1).standard_normal(A.shape[0])
    s = make_solver("pardiso", "mixed")
    s.factorize(A)
    x = s.solve(b)
    assert s.promotions == 1
    d = make_solver("pardiso", "double")
    d.factorize(A)
    x_double = d.solve(b)
    assert np.linalg.norm(x - x_double) <= 1e-12 * np.linalg.norm(x_double)
    s.factorize(A)  # a new factorisation starts in single precision again
    s.solve(b)
    assert s.promotions == 2


@needs_pardiso
def test_unknown_precision_is_a_parameter_error():
    with pytest.raises(ParameterError, match="precision = 'half' is unknown: allowed double, mixed"):
        make_solver("pardiso", "half")


def _residual(A, x, b):
    return np.linalg.norm(A @ x - b) / np.linalg.norm(b)


class _PerturbedSolver:
    """Exact LU factors of A + E (E = 1e-5 of A's diagonal): a solve is accurate to about 1e-5,
    as a factorisation with perturbed pivots is."""

    name = "perturbed"

    def __init__(self, rel=1e-5):
        self.rel, self.inner, self.forgotten = rel, make_solver("superlu"), 0

    def factorize(self, A):
        self.inner.factorize((A + self.rel * sp.diags(A.diagonal())).tocsr())

    def solve(self, b):
        return self.inner.solve(b)

    def forget_analysis(self):
        self.forgotten += 1


def test_refined_solver_restores_the_accuracy_of_a_perturbed_factorisation():
    A = _convection_diffusion(40, 0.7)
    b = np.random.default_rng(2).standard_normal(A.shape[0])
    plain = _PerturbedSolver()
    plain.factorize(A)
    assert _residual(A, plain.solve(b), b) > 1e-6  # what the wrapped solver gives alone
    r = RefinedSolver(_PerturbedSolver(), steps=3, target=1e-10)
    assert r.name == "perturbed"
    r.factorize(A)
    x = r.solve(b)
    assert _residual(A, x, b) <= 1e-10
    exact = make_solver("superlu")
    exact.factorize(A)
    np.testing.assert_allclose(x, exact.solve(b), rtol=0, atol=1e-9 * np.abs(x).max())
    r.forget_analysis()
    assert r.solver.forgotten == 1
    # steps=1: exactly one refinement step, x0 + S(b - A x0), computed here by hand
    one = RefinedSolver(_PerturbedSolver(1e-2), steps=1, target=1e-14)
    one.factorize(A)
    s = _PerturbedSolver(1e-2)
    s.factorize(A)
    x0 = s.solve(b)
    x1 = x0 + s.solve(b - A @ x0)
    np.testing.assert_allclose(one.solve(b), x1, rtol=1e-13, atol=0)
    assert 1e-10 < _residual(A, x1, b) < 0.5 * _residual(A, x0, b)


def test_refinement_stops_when_a_step_does_not_halve_the_residual():
    """A wrapped solver whose answers are useless (zero): refinement stops at once and keeps the
    first answer instead of looping or diverging."""
    A = _convection_diffusion(10, 0.0)
    b = np.ones(A.shape[0])
    x0 = 0.5 * np.ones(A.shape[0])
    calls = []

    def useless(r):
        calls.append(1)
        return np.zeros_like(r)

    x, converged = refine(useless, A, b, x0, 1e-10, 5, 2.0)
    assert not converged and len(calls) == 1 and np.array_equal(x, x0)
    x, converged = refine(useless, A, b, np.linalg.solve(A.toarray(), b), 1e-10, 5, 2.0)
    assert converged and not calls[1:]  # already at the target: no step


def test_superlu_solves_a_nonsymmetric_system():
    A = _convection_diffusion(20, 1.3)
    b = np.random.default_rng(4).standard_normal(A.shape[0])
    s = make_solver("superlu")
    s.factorize(A)
    s.forget_analysis()
    np.testing.assert_allclose(s.solve(b), np.linalg.solve(A.toarray(), b), rtol=1e-10, atol=1e-12)


def test_unknown_and_uninstalled_solvers_are_parameter_errors(monkeypatch):
    from porosurrogate.fom import linsolve

    with pytest.raises(ParameterError, match="solver = 'umfpack' is unknown: allowed auto, pardiso, mumps, superlu"):
        make_solver("umfpack")
    monkeypatch.setattr(linsolve, "available_solvers", lambda: ["superlu"])
    for name in ("pardiso", "mumps"):
        with pytest.raises(ParameterError, match=f"solver = '{name}' is not installed here: available superlu"):
            make_solver(name)


def test_auto_prefers_pardiso_then_mumps_then_superlu(monkeypatch):
    """available_solvers() in the documented order of preference, each present only if it loads;
    "auto" takes the first."""
    import sys
    import types

    from porosurrogate.fom import linsolve, mkl_pardiso

    def no_mkl():
        raise OSError("libmkl_rt.so: cannot open shared object file")

    monkeypatch.setattr(mkl_pardiso, "load_library", no_mkl)
    monkeypatch.setitem(sys.modules, "mumps", None)  # import mumps raises ImportError
    assert linsolve.available_solvers() == ["superlu"]
    assert make_solver("auto").name == "superlu"
    monkeypatch.setitem(sys.modules, "mumps", types.ModuleType("mumps"))
    assert linsolve.available_solvers() == ["mumps", "superlu"]
    monkeypatch.setattr(mkl_pardiso, "load_library", lambda: None)
    assert linsolve.available_solvers() == ["pardiso", "mumps", "superlu"]
    monkeypatch.undo()
    real = linsolve.available_solvers()
    assert real[-1] == "superlu" and make_solver("auto").name == real[0]
