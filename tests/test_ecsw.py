"""The ECSW fit's sparse NNLS (rom/ecsw.py) against scipy's NNLS, its normal equations and its factor
downdate."""

import numpy as np
import pytest
from scipy.optimize import nnls

from porosurrogate.rom.ecsw import NormalEquations, _cholesky_delete, nnls_gram, nnls_tolerance


@pytest.mark.parametrize("s", [0, 3, 6])
def test_cholesky_delete_gives_the_factor_without_row_and_column(s):
    rng = np.random.default_rng(s)
    B = rng.standard_normal((12, 7))
    A = B.T @ B
    L = np.zeros((9, 9))  # larger storage, as in the fit
    L[:7, :7] = np.linalg.cholesky(A)
    _cholesky_delete(L, 7, s)
    keep = np.delete(np.arange(7), s)
    np.testing.assert_allclose(L[:6, :6], np.linalg.cholesky(A[np.ix_(keep, keep)]), atol=1e-12)
    assert not L[6].any() and not L[:, 6].any()


def test_tight_fit_is_scipys_nnls_solution_through_column_removals():
    """b outside the cone of G's columns: the active-set path must drop columns on the way
    (checked through the progress callback) and end at the NNLS minimiser."""
    rng = np.random.default_rng(0)
    G = rng.standard_normal((60, 6)) @ rng.standard_normal((6, 25)) + 0.3 * rng.standard_normal((60, 25))
    b = G @ rng.standard_normal(25) + 0.1 * rng.standard_normal(60)  # correlated columns, b off the cone
    sizes = []
    xi, rel = nnls_tolerance(G, b, 1e-12, progress=lambda it, k, r: sizes.append(k))
    ref, rnorm = nnls(G, b)
    assert len(sizes) > sizes[-1], "the test problem must exercise removals (one column enters per iteration)"
    assert np.all(xi >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(G @ xi - b), rnorm, rtol=1e-9)
    np.testing.assert_allclose(xi, ref, atol=1e-8 * np.abs(ref).max())
    assert rel == pytest.approx(rnorm / np.linalg.norm(b), rel=1e-9)


def test_loose_fit_stops_at_its_tolerance_with_few_columns():
    """ECSW's use: b = G 1 (weights one reproduce it); a 5 % fit needs a few of the columns."""
    rng = np.random.default_rng(2)
    G = np.abs(rng.standard_normal((80, 300))) + 0.1 * rng.standard_normal((80, 300))
    b = G.sum(axis=1)
    ckpt = {0.2: None}
    xi, rel = nnls_tolerance(G, b, 0.05, checkpoints=ckpt)
    assert rel <= 0.05 and np.all(xi >= 0.0)
    assert np.linalg.norm(G @ xi - b) / np.linalg.norm(b) == pytest.approx(rel, rel=1e-10)
    assert 0 < np.count_nonzero(xi) < 80
    loose = ckpt[0.2]
    assert np.linalg.norm(G @ loose - b) / np.linalg.norm(b) <= 0.2
    assert np.count_nonzero(loose) < np.count_nonzero(xi)


def test_fixed_columns_keep_weight_one_and_the_tolerance_stays_relative_to_b():
    rng = np.random.default_rng(3)
    G = np.abs(rng.standard_normal((80, 300)))
    b = G.sum(axis=1)
    fixed = np.arange(0, 300, 10)
    xi, rel = nnls_tolerance(G, b, 0.02, fixed=fixed)
    assert np.all(xi[fixed] == 1.0) and np.all(xi >= 0.0)
    assert np.linalg.norm(G @ xi - b) / np.linalg.norm(b) == pytest.approx(rel, rel=1e-10)
    assert rel <= 0.02
    # the fitted columns are chosen among the others only: dropping the fixed ones' share from b
    # leaves the fit of the rest
    free = np.setdiff1d(np.arange(300), fixed)
    rest, rel_rest = nnls_tolerance(G[:, free], b - G[:, fixed].sum(axis=1), 0.02 * np.linalg.norm(b)
                                    / np.linalg.norm(b - G[:, fixed].sum(axis=1)))
    np.testing.assert_allclose(xi[free], rest, atol=1e-12)


def test_normal_equations_added_by_row_blocks_are_those_of_the_stacked_system():
    """Training adds the system a state and block at a time: the sums must be G^T G, G^T b, b^T b
    of the stacked rows, and the fit on them the fit on G."""
    rng = np.random.default_rng(4)
    G = np.abs(rng.standard_normal((90, 300)))
    b = G.sum(axis=1)
    eq = NormalEquations(300)
    for rows in np.split(np.arange(90), [7, 50]):
        eq.add_rows(G[rows], b[rows])
    assert eq.rows == 90
    np.testing.assert_allclose(eq.gram(), G.T @ G, rtol=1e-13)
    np.testing.assert_allclose(eq.c, G.T @ b, rtol=1e-13)
    assert eq.bb == pytest.approx(b @ b, rel=1e-13)
    xi, rel = nnls_gram(eq.gram(), eq.c, eq.bb, 0.01)
    assert 0 < np.count_nonzero(xi) < 90 and rel <= 0.01
    assert np.linalg.norm(G @ xi - b) / np.linalg.norm(b) == pytest.approx(rel, rel=1e-10)
    np.testing.assert_allclose(xi, nnls_tolerance(G, b, 0.01)[0], atol=1e-12)
