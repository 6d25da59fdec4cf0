"""The element kernels: exact tangent, Hessians, element subsets with weights."""

import numpy as np
import pytest

from porosurrogate.fom import kernels
from porosurrogate.fom.linsolve import available_solvers, make_solver
from porosurrogate.fom.mesh import cube_mesh
from porosurrogate.fom.problem import BiotCellTerm, Problem
from porosurrogate.fom.space import MixedSpace


@pytest.fixture(scope="module")
def space():
    return MixedSpace(cube_mesh((2, 3, 2.0)))


def _term(space, advect, rng):
    t = BiotCellTerm(space, mu=1.0, lam=0.3, alpha=0.9, mobility=0.7)
    t.prm[kernels.C_P], t.prm[kernels.C_J] = 0.4, 1.8
    t.p_ref = 0.1 * rng.standard_normal(space.n_p)
    if advect:
        t.vel = rng.standard_normal(t.vel.shape)
        t.tau = np.abs(rng.standard_normal(t.tau.shape))
        t.prm[kernels.S_ADV], t.prm[kernels.A_ADV] = 0.2, 0.9
    return t


@pytest.mark.parametrize("advect", [False, True])
def test_tangent_matches_finite_differences(space, advect):
    rng = np.random.default_rng(1)
    prob = Problem(space, [_term(space, advect, rng)], fixed=np.array([], int))
    x = np.concatenate([0.01 * rng.standard_normal(space.n_u), 0.3 * rng.standard_normal(space.n_p)])
    _, A = prob.evaluate(x)
    d = rng.standard_normal(space.n)
    eps = 1e-6
    fd = (prob.residual(x + eps * d) - prob.residual(x - eps * d)) / (2 * eps)
    assert np.linalg.norm(A @ d - fd) <= 1e-6 * np.linalg.norm(fd)


def test_p2_hessians_are_exact_for_quadratics(space):
    X = space.nodes2_coordinates()
    f = 3 * X[:, 0] ** 2 - 2 * X[:, 1] * X[:, 2] + X[:, 0]
    H = np.einsum("ea,eajk->ejk", f[space.basis_u.element_dofs.T], space.hess2)
    expected = np.array([[6.0, 0, 0], [0, 0, -2.0], [0, -2.0, 0]])
    assert np.abs(H - expected).max() < 1e-9


def test_subset_with_weights_is_the_full_assembly_restricted(space):
    rng = np.random.default_rng(2)
    term = _term(space, True, rng)
    prob = Problem(space, [term], fixed=np.arange(12))
    x = np.concatenate([0.01 * rng.standard_normal(space.n_u), rng.standard_normal(space.n_p)])
    r_full, A_full = prob.evaluate(x)
    E = space.n_elements
    r_all, A_all = prob.evaluate(x, sample={"cells": (np.arange(E), np.ones(E))})
    assert np.allclose(r_all, r_full) and abs(A_all - A_full).max() < 1e-12
    half = np.arange(0, E, 2)
    r_half, A_half = prob.evaluate(x, sample={"cells": (half, 2.5 * np.ones(half.size))})
    rest = np.arange(1, E, 2)
    r_rest, A_rest = prob.evaluate(x, sample={"cells": (rest, np.ones(rest.size))})
    assert np.allclose(r_half / 2.5 + r_rest, r_full)
    assert abs(A_half / 2.5 + A_rest - A_full).max() < 1e-12


@pytest.mark.parametrize("name", ["pardiso", "mumps"])
def test_direct_solvers_agree_with_superlu(space, name):
    if name not in available_solvers():
        pytest.skip(f"{name} is not installed")
    rng = np.random.default_rng(3)
    prob = Problem(space, [_term(space, True, rng)], fixed=np.arange(30))
    x = np.concatenate([0.01 * rng.standard_normal(space.n_u), rng.standard_normal(space.n_p)])
    r, A = prob.evaluate(x)
    b = r[prob.free]
    sols = []
    for solver in (name, "superlu"):
        s = make_solver(solver)
        s.factorize(A)
        s.factorize(A * 2.0)  # numeric refactorisation on the same pattern
        sols.append(s.solve(b) * 2.0)
    assert np.linalg.norm(sols[0] - sols[1]) <= 1e-8 * np.linalg.norm(sols[1])
    assert np.linalg.norm(A @ sols[0] - b) <= 1e-8 * np.linalg.norm(b)


@pytest.mark.parametrize("advect", [False, True])
def test_compiled_kernels_equal_their_python_source(space, advect, monkeypatch):
    """numba's compiled kernels (parallel, cached) give what their Python source gives on a few
    elements, residual and tangent; this also runs the source lines under the coverage tracer."""
    rng = np.random.default_rng(5)
    t = _term(space, advect, rng)
    x = np.concatenate([0.02 * rng.standard_normal(space.n_u), 0.3 * rng.standard_normal(space.n_p)])
    sel = np.array([0, 3, 7])
    w = np.array([1.0, 0.5, 2.0])
    R, K = t.local(x, elements=sel, weights=w)
    Rv, _ = t.local(x, elements=sel, weights=w, want_matrix=False)
    J = t.jacobian_determinant(x, elements=sel)
    monkeypatch.setattr(kernels, "biot_cell_kernel", kernels.biot_cell_kernel.py_func)
    monkeypatch.setattr(kernels, "cell_jacobian_determinant", kernels.cell_jacobian_determinant.py_func)
    R2, K2 = t.local(x, elements=sel, weights=w)
    Rv2, _ = t.local(x, elements=sel, weights=w, want_matrix=False)
    np.testing.assert_allclose(R2, R, rtol=1e-11, atol=1e-13 * np.abs(R).max())
    np.testing.assert_allclose(K2, K, rtol=1e-11, atol=1e-13 * np.abs(K).max())
    np.testing.assert_allclose(Rv2, Rv, rtol=1e-11, atol=1e-13 * np.abs(R).max())
    np.testing.assert_allclose(t.jacobian_determinant(x, elements=sel), J, rtol=1e-14)
    assert np.abs(R).max() > 0 and np.abs(K).max() > 0
