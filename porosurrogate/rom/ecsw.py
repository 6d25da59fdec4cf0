"""Energy-conserving sampling and weighting (ECSW) of a term's elements.

Farhat, Avery, Chapman & Cortial (2014), Farhat, Chapman & Avery (2015): for training
states x_i and the projected element residuals g_{e,i} = V_e^T r_e(x_i) (r numbers each),
stack G = [g_{e,i}] (rows: state i and reduced row; columns: element e) and b = G 1 (the
exact projected residual).  Non-negative weights xi >= 0 with

    || G xi - b || <= tol || b ||

and few non-zeros give the reduced residual sum_e xi_e V_e^T r_e(x) ~ V^T r(x) on the
training states.  The fit is the Lawson-Hanson active-set NNLS stopped as soon as the
tolerance is met (the sparsity of xi is the online speed).  Its least-squares
sub-problems are solved with the Cholesky factor of the passive columns' Gram matrix (a tiny
ridge keeps it defined when columns are almost dependent), grown by one row when a column
enters and reduced by Givens rotations when one leaves, so no step refactorises or moves
more than O(m + k^2) numbers for k passive columns; the pricing product G^T res, which only
picks the entering column, runs in single precision (it reads G once per iteration).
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


def nnls_tolerance(G: np.ndarray, b: np.ndarray, tol: float, max_active: int | None = None, progress=None,
                   checkpoints=None, fixed=None):
    """Sparse xi >= 0 with ||G xi - b|| <= tol ||b|| (Lawson-Hanson, early stop).

    Returns (xi, relative residual reached).  ``max_active`` bounds the number of non-zeros
    (the fit stops there even above tol).  ``checkpoints``: a dict whose keys are looser
    tolerances; the first iterate below each is stored there (for studies of the tolerance).
    ``fixed``: columns whose weight is 1, not fitted (the others fit b - G_fixed 1; the
    tolerance stays relative to ||b||)."""
    G = np.asarray(G, float)
    b = np.asarray(b, float)
    m, n = G.shape
    nb = np.linalg.norm(b)
    xi = np.zeros(n)
    if nb == 0.0:
        return xi, 0.0
    fixed = np.zeros(0, int) if fixed is None else np.asarray(fixed, int)
    xi[fixed] = 1.0
    b = b - G[:, fixed].sum(axis=1)
    max_active = min(n, m + 1 if max_active is None else int(max_active), n)
    cap = max_active + 1
    G32 = G.astype(np.float32)
    Gtb = G.T @ b
    # passive columns in factor order: idx (columns of G), z (weights), slot (their column of GP;
    # GP's first k columns are always the k passive ones, in the order they were stored)
    GP = np.empty((m, cap))
    Lf = np.zeros((cap, cap))  # lower Cholesky factor of the passive Gram matrix (+ ridge)
    ridge = 1e-12
    idx: list[int] = []
    slot: list[int] = []
    z = np.zeros(0)
    res = b.copy()
    rel = float(np.linalg.norm(res) / nb)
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
        y = sla.solve_triangular(Lf[:k, :k], Gtb[idx], lower=True, check_finite=False)
        return sla.solve_triangular(Lf[:k, :k], y, lower=True, trans="T", check_finite=False)

    def remove(pos):
        """Drop passive position pos: the factor loses its row and column, GP's last passive
        column moves into the freed slot."""
        k = len(idx)
        _cholesky_delete(Lf, k, pos)
        freed, last = slot[pos], k - 1
        if freed != last:
            GP[:, freed] = GP[:, last]
            slot[slot.index(last)] = freed
        del idx[pos], slot[pos]

    def residual(zf):
        zs = np.empty(len(idx))
        zs[slot] = zf
        return b - GP[:, : len(idx)] @ zs

    excluded = np.zeros(n, bool)
    excluded[fixed] = True

    while rel > tol and len(idx) < max_active:
        w = G32.T @ res.astype(np.float32)
        if idx:
            w[idx] = -np.inf
        w[excluded] = -np.inf
        j = int(np.argmax(w))
        if not np.isfinite(w[j]) or G[:, j] @ res <= 0.0:
            break
        k = len(idx)
        g = G[:, j]
        a = (GP[:, :k].T @ g)[slot] if k else np.zeros(0)
        if not add_factor(k, a, g @ g):
            excluded[j] = True
            continue
        GP[:, k] = g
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
        res = residual(z)
        rel = float(np.linalg.norm(res) / nb)
        if checkpoints is not None:
            for c in checkpoints:
                if checkpoints[c] is None and rel <= c:
                    checkpoints[c] = xi.copy()
        it += 1
        if progress is not None:
            progress(it, len(idx), rel)
    return xi, rel
