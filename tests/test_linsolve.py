"""PARDISO's binding and its mixed-precision solve (single-precision factors, double-precision answers)."""

import numpy as np
import pytest
import scipy.sparse as sp

from porosurrogate.fom.linsolve import PardisoSolver, available_solvers, make_solver
from porosurrogate.params import ParameterError

pytestmark = pytest.mark.skipif("pardiso" not in available_solvers(), reason="MKL PARDISO is not installed")


def _convection_diffusion(n: int, peclet: float) -> sp.csr_matrix:
    """A nonsymmetric 2D five-point operator on an n x n grid (Dirichlet), Peclet number ``peclet``."""
    main = sp.diags([-1.0 - 0.5 * peclet, 2.0, -1.0 + 0.5 * peclet], [-1, 0, 1], shape=(n, n))
    eye = sp.identity(n)
    return (sp.kron(eye, main) + sp.kron(main, eye)).tocsr()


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


def test_unknown_precision_is_a_parameter_error():
    with pytest.raises(ParameterError, match="precision = 'half' is unknown: allowed double, mixed"):
        make_solver("pardiso", "half")
