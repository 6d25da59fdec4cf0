"""Newton's method (fom.newton): plain and modified (chord steps on the last factorisation)."""

from itertools import pairwise

import numpy as np
import pytest
import scipy.sparse as sp

from porosurrogate.fom.linsolve import available_solvers, make_solver
from porosurrogate.fom.newton import ConvergenceError, newton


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
    assert all(b < a for a, b in pairwise(st_mod.history))  # every kept step lowered the residual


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


# ---- failures (and the accepted round-off floor) on real small problems -----------------------
class ScalarProblem:
    """One free unknown: r(x) = f(x), tangent f'(x) (both from the formulas, evaluated as numpy does)."""

    def __init__(self, f, df):
        self.f, self.df, self.free = f, df, np.array([0])

    def evaluate(self, x, want_matrix=True):
        with np.errstate(all="ignore"):
            r = np.array([self.f(x[0])], float)
            A = sp.csr_matrix(np.array([[self.df(x[0])]], float)) if want_matrix else None
        return r, A


def test_max_iterations_is_a_convergence_error_with_the_history():
    prob = CubicProblem(c=20.0)
    with pytest.raises(ConvergenceError, match="cubic: Newton did not converge in 2 iterations") as err:
        newton(prob, np.zeros(60), make_solver("superlu"), rtol=1e-12, max_iter=2, label="cubic")
    h = err.value.history
    assert len(h) == 3 and h[2] < h[1] < h[0]  # it was converging, just not in 2 iterations
    _, st = newton(prob, np.zeros(60), make_solver("superlu"), rtol=1e-12)
    assert st.iterations > 2


def test_non_finite_residual_at_the_initial_guess():
    prob = ScalarProblem(lambda x: np.log(x) - 1.0, lambda x: 1.0 / x)  # log of a negative number: nan
    with pytest.raises(ConvergenceError, match="log: residual is not finite at the initial guess"):
        newton(prob, np.array([-1.0]), make_solver("superlu"), label="log")
    x, _ = newton(prob, np.array([1.0]), make_solver("superlu"), rtol=1e-12, atol=0)
    assert x[0] == pytest.approx(np.e, rel=1e-12)  # the same problem from a good start


@pytest.mark.skipif("pardiso" not in available_solvers(), reason="MKL PARDISO is not installed")
def test_non_finite_linear_solve():
    """|x| - 1 written as sqrt(x^2) - 1: at the kink x = 0 the residual is finite, the tangent
    x / sqrt(x^2) is 0/0 = nan, and so is PARDISO's correction.  (SuperLU refuses the nan pivot
    with RuntimeError("Factor is exactly singular") instead, which newton does not translate.)"""
    prob = ScalarProblem(lambda x: np.sqrt(x * x) - 1.0, lambda x: x / np.sqrt(x * x))
    with pytest.raises(ConvergenceError, match="kink: linear solve produced non-finite values"):
        newton(prob, np.array([0.0]), make_solver("pardiso"), label="kink")
    x, _ = newton(prob, np.array([0.3]), make_solver("pardiso"), rtol=1e-12, atol=0)
    assert x[0] == pytest.approx(1.0, rel=1e-12)


def test_line_search_failure_where_no_root_exists():
    """x^2 + 1 has no real root: the damped iteration creeps to the merit's minimum at x = 0,
    where no step along the Newton direction lowers |r| and the line search gives up."""
    prob = ScalarProblem(lambda x: x * x + 1.0, lambda x: 2.0 * x)
    with pytest.raises(ConvergenceError, match=r"no root: line search failed after 8 halvings \(residual 1.0"):
        newton(prob, np.array([3.0]), make_solver("superlu"), label="no root")


def test_round_off_floor_is_accepted_below_the_stagnation_level():
    """x^2 + 1e-8: the merit cannot go below 1e-8; that floor is under stagnation * r_ref (1e-6 of
    the initial 1) and is accepted, a floor above it is a line-search failure."""
    prob = ScalarProblem(lambda x: x * x + 1e-8, lambda x: 2.0 * x)
    x, st = newton(prob, np.array([1.0]), make_solver("superlu"), rtol=1e-12, atol=0, stagnation=1e-6)
    r = prob.evaluate(x, want_matrix=False)[0][0]
    assert 1e-8 <= r < 1e-6 * (1.0 + 1e-8) and abs(x[0]) < 1e-3
    assert st.history[-1] == pytest.approx(r) and st.history[-1] > 1e-12  # stopped above the tolerance
    with pytest.raises(ConvergenceError, match="line search failed"):
        newton(prob, np.array([1.0]), make_solver("superlu"), rtol=1e-12, atol=0, stagnation=1e-9)
