"""Energy-conserving sampling and weighting (ECSW) of a term's elements.

Farhat, Avery, Chapman & Cortial (2014), Farhat, Chapman & Avery (2015): for training
states x_i and the projected element residuals g_{e,i} = V_e^T r_e(x_i) (r numbers each),
stack G = [g_{e,i}] (rows: state i and reduced row; columns: element e) and b = G 1 (the
exact projected residual).  Non-negative weights xi >= 0 with

    || G xi - b || <= tol || b ||

and few non-zeros give the reduced residual sum_e xi_e V_e^T r_e(x) ~ V^T r(x) on the
training states.  The fit is the Lawson-Hanson active-set NNLS stopped as soon as the
tolerance is met (the sparsity of xi is the online speed).  It works on the normal
equations (G^T G, G^T b, b^T b), accumulated block by block of rows, so G is never stored.
Its least-squares sub-problems are solved with the Cholesky factor of the passive columns'
Gram matrix (a tiny ridge keeps it defined when columns are almost dependent), grown by one
row when a column enters and reduced by Givens rotations when one leaves, so no step
refactorises or moves more than O(n + k^2) numbers for k passive columns of n; the pricing
vector G^T (b - G xi) = G^T b - (G^T G) xi costs n k an iteration.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numba import njit


@njit(cache=True)
def _cholesky_delete(L, k, s):
    """In place: the lower Cholesky factor L[:k, :k] of A becomes, in L[:k-1, :k-1], the factor
    of A without row and column s (rows below s move up; Givens rotations of column pairs
    (j, j+1), j >= s, remove the superdiagonal this leaves).  O(k^2)."""
    for i in range(s, k - 1):
        for c in range(i + 2):
            L[i, c] = L[i + 1, c]
    for j in range(s, k - 1):
        a, b = L[j, j], L[j, j + 1]
        r = np.hypot(a, b)
        c, sn = a / r, b / r
        for i in range(j, k - 1):
            x, y = L[i, j], L[i, j + 1]
            L[i, j] = c * x + sn * y
            L[i, j + 1] = -sn * x + c * y
    for i in range(k):
        L[i, k - 1] = 0.0
        L[k - 1, i] = 0.0


class NormalEquations:
    """The normal equations of a least-squares system min ||G xi - b|| given by blocks of rows:
    A = G^T G (n, n), c = G^T b (n,), bb = b^T b.  ECSW's systems have far more rows (states x
    reduced rows: 129 032 at 508 modes of 254 snapshots) than columns (7440 cells), so the
    normal equations hold ~17x fewer numbers than G (443 MB against 7.7 GB there) and
    :func:`nnls_gram` reads n k numbers an iteration instead of m n."""

    def __init__(self, n: int):
        self.A = np.zeros((n, n), order="F")  # the lower triangle is accumulated (BLAS syrk)
        self.c = np.zeros(n)
        self.bb = 0.0
        self.rows = 0

    def add_rows(self, G_rows: np.ndarray, b_rows: np.ndarray) -> None:
        """Add rows (k, n) of G and their k entries of b."""
        G_rows = np.asarray(G_rows, float)
        self.A = sla.blas.dsyrk(1.0, G_rows, beta=1.0, c=self.A, trans=1, lower=1, overwrite_c=1)
        self.c += G_rows.T @ b_rows
        self.bb += float(b_rows @ b_rows)
        self.rows += G_rows.shape[0]

    def gram(self) -> np.ndarray:
        """A with both triangles."""
        A = np.tril(self.A)
        return A + np.tril(A, -1).T


def nnls_tolerance(G: np.ndarray, b: np.ndarray, tol: float, **options):
    """:func:`nnls_gram` of the system (G, b) given by its matrix: the same options and result."""
    eq = NormalEquations(np.shape(G)[1])
    eq.add_rows(G, np.asarray(b, float))
    return nnls_gram(eq.gram(), eq.c, eq.bb, tol, **options)


def nnls_gram(A: np.ndarray, c: np.ndarray, bb: float, tol: float, max_active: int | None = None, progress=None,
              checkpoints=None, fixed=None):
    """Sparse xi >= 0 with ||G xi - b|| <= tol ||b|| (Lawson-Hanson, early stop), from the
    normal equations A = G^T G, c = G^T b, bb = b^T b (:class:`NormalEquations`).

    The residual's norm is the quadratic form ||G xi - b||^2 = bb - 2 xi.c + xi.A xi and the
    pricing vector G^T (b - G xi) = c - A xi, so G itself is never needed; rounding in the
    quadratic form is ~1e-16 bb, far below tol^2 bb for the tolerances of a fit (>= 1e-6).
    Returns (xi, relative residual reached).  ``max_active`` bounds the number of non-zeros
    (the fit stops there even above tol; default the number of columns).  ``checkpoints``: a
    dict whose keys are looser tolerances; the first iterate below each is stored there (for
    studies of the tolerance).  ``fixed``: columns whose weight is 1, not fitted (the others
    fit b - G_fixed 1; the tolerance stays relative to ||b||)."""
    A = np.asarray(A, float)
    n = A.shape[0]
    nb = np.sqrt(max(float(bb), 0.0))
    xi = np.zeros(n)
    if nb == 0.0:
        return xi, 0.0
    fixed = np.zeros(0, int) if fixed is None else np.asarray(fixed, int)
    xi[fixed] = 1.0
    c0 = np.asarray(c, float)
    Af1 = A[:, fixed].sum(axis=1)  # G^T G_fixed 1
    c = c0 - Af1  # G^T b' for b' = b - G_fixed 1, whose square norm is bb_free
    bb_free = float(bb) - 2.0 * float(c0[fixed].sum()) + float(Af1[fixed].sum())
    max_active = n if max_active is None else min(int(max_active), n)
    cap = max_active + 1
    # passive columns in factor order: idx (columns of A), z (weights), slot (their column of AP;
    # AP's first k columns are always the k passive ones, in the order they were stored)
    AP = np.empty((n, cap))
    Lf = np.zeros((cap, cap))  # lower Cholesky factor of the passive Gram matrix (+ ridge)
    ridge = 1e-12
    idx: list[int] = []
    slot: list[int] = []
    z = np.zeros(0)
    w = c.copy()  # G^T (b' - G_P z): the pricing vector
    rel = float(np.sqrt(max(bb_free, 0.0)) / nb)
    it = 0

    def add_factor(k, a, akk):
        """Append row k of the factor: L l = a, d = sqrt(a_kk - l.l)."""
        if k == 0:
            Lf[0, 0] = np.sqrt(akk * (1.0 + ridge))
            return True
        lvec = sla.solve_triangular(Lf[:k, :k], a, lower=True, check_finite=False)
        d2 = akk * (1.0 + ridge) - lvec @ lvec
        if not d2 > 1e-14 * akk:
            return False  # (numerically) dependent on the passive columns
        Lf[k, :k] = lvec
        Lf[k, k] = np.sqrt(d2)
        return True

    def solve():
        k = len(idx)
        y = sla.solve_triangular(Lf[:k, :k], c[idx], lower=True, check_finite=False)
        return sla.solve_triangular(Lf[:k, :k], y, lower=True, trans="T", check_finite=False)

    def remove(pos):
        """Drop passive position pos: the factor loses its row and column, AP's last passive
        column moves into the freed slot."""
        k = len(idx)
        _cholesky_delete(Lf, k, pos)
        freed, last = slot[pos], k - 1
        if freed != last:
            AP[:, freed] = AP[:, last]
            slot[slot.index(last)] = freed
        del idx[pos], slot[pos]

    excluded = np.zeros(n, bool)
    excluded[fixed] = True

    while rel > tol and len(idx) < max_active:
        price = w.copy()
        if idx:
            price[idx] = -np.inf
        price[excluded] = -np.inf
        j = int(np.argmax(price))
        if not np.isfinite(price[j]) or price[j] <= 0.0:
            break
        k = len(idx)
        a = AP[j, :k][slot] if k else np.zeros(0)  # A[idx, j], A symmetric
        if not add_factor(k, a, A[j, j]):
            excluded[j] = True
            continue
        AP[:, k] = A[:, j]
        idx.append(j)
        slot.append(k)
        xk = np.append(z, 0.0)  # current weights on the passive set
        while True:
            zn = solve()
            if np.all(zn > 0.0):
                z = zn
                break
            neg = np.flatnonzero(zn <= 0.0)
            ratios = xk[neg] / (xk[neg] - zn[neg])
            alpha = ratios.min()
            xk = xk + alpha * (zn - xk)
            keep = xk > 1e-14 * max(xk.max(), 1e-300)
            keep[neg[np.argmin(ratios)]] = False  # the column that reached zero first leaves
            for pos in np.flatnonzero(~keep)[::-1]:
                remove(int(pos))
            xk = xk[keep]
            if not idx:
                z = np.zeros(0)
                break
        xi[:] = 0.0
        xi[fixed] = 1.0
        xi[idx] = z
        zs = np.empty(len(idx))
        zs[slot] = z
        u = AP[:, : len(idx)] @ zs  # G^T G_P z
        w = c - u
        res2 = bb_free - 2.0 * float(z @ c[idx]) + float(z @ u[idx])
        rel = float(np.sqrt(max(res2, 0.0)) / nb)
        if checkpoints is not None:
            for t in checkpoints:
                if checkpoints[t] is None and rel <= t:
                    checkpoints[t] = xi.copy()
        it += 1
        if progress is not None:
            progress(it, len(idx), rel)
    return xi, rel
