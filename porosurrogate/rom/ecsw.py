"""Energy-conserving sampling and weighting (ECSW) of a term's elements.

Farhat, Avery, Chapman & Cortial (2014), Farhat, Chapman & Avery (2015): for training
states x_i and the projected element residuals g_{e,i} = V_e^T r_e(x_i) (r numbers each),
stack G = [g_{e,i}] (rows: state i and reduced row; columns: element e) and b = G 1 (the
exact projected residual).  Non-negative weights xi >= 0 with

    || G xi - b || <= tol || b ||

and few non-zeros give the reduced residual sum_e xi_e V_e^T r_e(x) ~ V^T r(x) on the
training states.  The fit is the Lawson-Hanson active-set NNLS stopped as soon as the
tolerance is met (the sparsity of xi is the online speed).  Its least-squares
sub-problems are solved on the Gram matrix of the active columns, grown by one column per
outer iteration (a tiny ridge keeps the Cholesky factorisation defined when columns are
almost dependent).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def nnls_tolerance(G: np.ndarray, b: np.ndarray, tol: float, max_active: int | None = None, progress=None,
                   checkpoints=None):
    """Sparse xi >= 0 with ||G xi - b|| <= tol ||b|| (Lawson-Hanson, early stop).

    Returns (xi, relative residual reached).  ``max_active`` bounds the number of non-zeros
    (the fit stops there even above tol).  ``checkpoints``: a dict whose keys are looser
    tolerances; the first iterate below each is stored there (for studies of the tolerance)."""
    G = np.asarray(G, float)
    b = np.asarray(b, float)
    m, n = G.shape
    nb = np.linalg.norm(b)
    xi = np.zeros(n)
    if nb == 0.0:
        return xi, 0.0
    max_active = min(n, m + 1 if max_active is None else int(max_active), n)
    cap = max_active + 1
    GP = np.empty((m, cap))
    A = np.empty((cap, cap))
    Gtb = G.T @ b
    idx: list[int] = []
    z = np.zeros(0)
    res = b.copy()
    rel = 1.0
    it = 0

    Lf = np.zeros((cap, cap))  # lower Cholesky factor of the passive set's Gram matrix (+ ridge)
    ridge = 1e-12

    def refactor():
        k = len(idx)
        Ak = A[:k, :k].copy()
        Ak.flat[:: k + 1] *= 1.0 + ridge
        Lf[:k, :k] = np.linalg.cholesky(Ak)

    def add_factor(k):
        """Append row k of the factor: L l = a, d = sqrt(a_kk - l.l)."""
        if k == 0:
            Lf[0, 0] = np.sqrt(A[0, 0] * (1.0 + ridge))
            return True
        lvec = sla.solve_triangular(Lf[:k, :k], A[k, :k], lower=True, check_finite=False)
        d2 = A[k, k] * (1.0 + ridge) - lvec @ lvec
        if not d2 > 1e-14 * A[k, k]:
            return False  # (numerically) dependent on the passive columns
        Lf[k, :k] = lvec
        Lf[k, k] = np.sqrt(d2)
        return True

    def solve():
        k = len(idx)
        y = sla.solve_triangular(Lf[:k, :k], Gtb[idx], lower=True, check_finite=False)
        return sla.solve_triangular(Lf[:k, :k], y, lower=True, trans="T", check_finite=False)

    excluded = np.zeros(n, bool)

    while rel > tol and len(idx) < max_active:
        w = G.T @ res
        if idx:
            w[idx] = -np.inf
        w[excluded] = -np.inf
        j = int(np.argmax(w))
        if not np.isfinite(w[j]) or w[j] <= 0.0:
            break
        k = len(idx)
        g = G[:, j]
        A[k, :k] = A[:k, k] = GP[:, :k].T @ g
        A[k, k] = g @ g
        GP[:, k] = g
        idx.append(j)
        if not add_factor(k):
            idx.pop()
            excluded[j] = True
            continue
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
            sel = np.flatnonzero(keep)
            kk = sel.size
            GP[:, :kk] = GP[:, sel]
            A[:kk, :kk] = A[np.ix_(sel, sel)]
            idx = [idx[s] for s in sel]
            xk = xk[sel]
            if idx:
                refactor()
            if not idx:
                z = np.zeros(0)
                break
        xi[:] = 0.0
        xi[idx] = z
        res = b - GP[:, : len(idx)] @ z
        rel = float(np.linalg.norm(res) / nb)
        if checkpoints is not None:
            for c in checkpoints:
                if checkpoints[c] is None and rel <= c:
                    checkpoints[c] = xi.copy()
        it += 1
        if progress is not None:
            progress(it, len(idx), rel)
    return xi, rel
