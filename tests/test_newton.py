"""Newton's method (fom.newton): plain and modified (chord steps on the last factorisation)."""

import numpy as np
import scipy.sparse as sp

from porosurrogate.fom.linsolve import make_solver
from porosurrogate.fom.newton import newton


class CubicProblem:
    """r(x) = K x + c x^3 - b on the interior nodes of a 1D Laplacian (both ends fixed at 0)."""

    def __init__(self, n: int = 60, c: float = 5.0):
        main = 2.0 * np.ones(n)
        self.K = sp.diags([-np.ones(n - 1), main, -np.ones(n - 1)], [-1, 0, 1], format="csr") * (n / 4.0)
        self.c = c
        self.b = np.linspace(1.0, 3.0, n) * np.sin(np.linspace(0.0, np.pi, n)) * 4.0
        self.free = np.arange(1, n - 1)
        self.evaluations = 0

    def evaluate(self, x, want_matrix=True):
        self.evaluations += 1
        r = self.K @ x + self.c * x**3 - self.b
        if not want_matrix:
            return r, None
        A = self.K + sp.diags(3.0 * self.c * x**2)
        f = self.free
        return r, A[f][:, f].tocsr()


def test_modified_newton_converges_to_the_same_root_with_fewer_factorisations():
    prob = CubicProblem()
    x0 = np.zeros(60)
    x_plain, st_plain = newton(prob, x0, make_solver("superlu"), rtol=1e-12)
    x_mod, st_mod = newton(prob, x0, make_solver("superlu"), rtol=1e-12, reuse=0.6)
    r = prob.evaluate(x_mod, want_matrix=False)[0][prob.free]
    assert np.linalg.norm(r) <= 1e-12 * st_mod.history[0]
    assert np.allclose(x_mod, x_plain, rtol=0, atol=1e-10 * np.abs(x_plain).max())
    assert st_mod.factorizations < st_plain.factorizations
    assert st_mod.iterations > st_mod.factorizations  # some steps were chord steps
    assert all(b < a for a, b in zip(st_mod.history, st_mod.history[1:]))  # every kept step lowered the residual


class StaleSolver:
    """A direct solver whose back-substitutions after the first one per factorisation point
    uphill (-A^-1 b): every chord step then raises the residual."""

    def __init__(self):
        self.solver, self.name, self.solves, self.uphill = make_solver("superlu"), "stale", 0, 0

    def factorize(self, A):
        self.solver.factorize(A)
        self.solves = 0

    def solve(self, b):
        self.solves += 1
        x = self.solver.solve(b)
        if self.solves == 1:
            return x
        self.uphill += 1
        return -x


def test_chord_steps_that_raise_the_residual_are_rejected():
    """Every chord step tried is uphill: none is kept (as many factorisations as iterations),
    Newton steps are taken instead and the root is the plain Newton root."""
    prob = CubicProblem(c=20.0)
    x0 = np.zeros(60)
    x_plain, st_plain = newton(prob, x0, make_solver("superlu"), rtol=1e-12)
    stale = StaleSolver()
    x, st = newton(prob, x0, stale, rtol=1e-12, reuse=0.99)
    assert stale.uphill > 0  # chord steps were tried
    assert np.allclose(x, x_plain, rtol=0, atol=1e-10 * np.abs(x_plain).max())
    assert st.iterations == st.factorizations == st_plain.iterations
