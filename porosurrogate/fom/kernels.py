"""Numba element kernels of the finite-strain Biot equations (total Lagrangian).

All quantities are nondimensional (see ``scaling.Scales``).  For one element
and test functions v (P2 vector) and q (P1) the kernel integrates

Momentum (per reference volume):
    R_u = int P : grad v dV,   P = mu (F - F^-T) + lam (J - 1) J F^-T - alpha p J F^-T
        = mu F + g F^-T,       g = -mu + lam (J^2 - J) - alpha p J

Fluid mass balance, multiplied by the row scale ``fs`` (a time, e.g. dt):
    R_p = fs int [ c_p (p - p_ref) + c_J (J - J_ref)              (backward Euler)
                   + s_adv v.grad p + a_adv v.grad J               (steady rotation)
                 ] q  +  (k J C^-1 grad p) . grad q
                 + tau (v . grad q) (s_adv v.grad p + a_adv v.grad J)   (SUPG)  dV

with mu = alpha G, lam = (1 - alpha) K (paper Eq. 3-5), k = kappa/eta,
c_p = S/dt, c_J = alpha/dt (transient) and s_adv = S, a_adv = alpha (steady
frame moving with velocity v).  grad J = J F^-T : grad F uses the P2 Hessians.

The element tangent is the exact derivative of these residuals (checked
against finite differences in the tests).  ``weights`` scales each element's
contribution (1 for the full model; hyper-reduction weights for the ROM).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# parameter vector layout (floats)
MU, LAM, ALPHA, C_P, C_J, S_ADV, A_ADV, K_MOB, FS = range(9)
N_PARAMS = 9


@njit(cache=True, inline="always")
def _inv3(F, Finv):
    a, b, c = F[0, 0], F[0, 1], F[0, 2]
    d, e, f = F[1, 0], F[1, 1], F[1, 2]
    g, h, i = F[2, 0], F[2, 1], F[2, 2]
    A = e * i - f * h
    B = -(d * i - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    Finv[0, 0] = A / det
    Finv[1, 0] = B / det
    Finv[2, 0] = C / det
    Finv[0, 1] = -(b * i - c * h) / det
    Finv[1, 1] = (a * i - c * g) / det
    Finv[2, 1] = -(a * h - b * g) / det
    Finv[0, 2] = (b * f - c * e) / det
    Finv[1, 2] = -(a * f - c * d) / det
    Finv[2, 2] = (a * e - b * d) / det
    return det


@njit(cache=True, parallel=True)
def biot_cell_kernel(dN2, hess2, N1, dN1, dx, ue, pe, p_ref, J_ref, vel, tau, weights, prm, want_matrix):
    """Element residuals (E, 34) and tangents (E, 34, 34) of the Biot equations.

    dN2 (E,Q,10,3), hess2 (E,10,3,3), N1 (E,Q,4), dN1 (E,Q,4,3), dx (E,Q),
    ue (E,10,3) nodal displacements, pe/p_ref (E,4) pressures, J_ref (E,Q),
    vel (E,Q,3) material velocity, tau (E,) SUPG parameter, weights (E,),
    prm (N_PARAMS,) coefficients.
    """
    E, Q = dx.shape
    R = np.zeros((E, 34))
    K = np.zeros((E, 34, 34)) if want_matrix else np.zeros((1, 34, 34))
    mu, lam, alpha = prm[MU], prm[LAM], prm[ALPHA]
    c_p, c_J, s_adv, a_adv, kmob, fs = prm[C_P], prm[C_J], prm[S_ADV], prm[A_ADV], prm[K_MOB], prm[FS]
    advect = s_adv != 0.0 or a_adv != 0.0
    for e in prange(E):  # elements are independent: parallel over the cores numba is given
        we = weights[e]
        if we == 0.0:
            continue
        F = np.empty((3, 3))
        Finv = np.empty((3, 3))
        Cinv = np.empty((3, 3))
        b = np.empty((10, 3))
        Minv = np.empty((3, 3))  # dF/dv (directional derivative of F along v)
        Hv = np.empty((10, 3))  # hess2[a] @ v
        gp = np.empty(3)
        z = np.empty(3)
        Cg = np.empty(3)
        Dg = np.empty(3)
        dJv = np.zeros(30)  # derivative of v.grad J wrt local u dofs
        dq = np.empty((30, 3))  # derivative of Darcy flux wrt local u dofs
        trFM = 0.0
        for q in range(Q):
            w = we * dx[e, q]
            # deformation gradient
            for i in range(3):
                for j in range(3):
                    F[i, j] = 1.0 if i == j else 0.0
            for a in range(10):
                for i in range(3):
                    for j in range(3):
                        F[i, j] += ue[e, a, i] * dN2[e, q, a, j]
            J = _inv3(F, Finv)
            p = 0.0
            pr = 0.0
            for c in range(4):
                p += pe[e, c] * N1[e, q, c]
                pr += p_ref[e, c] * N1[e, q, c]
            g = -mu + lam * (J * J - J) - alpha * p * J
            h = J * (lam * (2.0 * J - 1.0) - alpha * p)
            # b_a = F^-T grad N_a
            for a in range(10):
                for i in range(3):
                    s = 0.0
                    for j in range(3):
                        s += Finv[j, i] * dN2[e, q, a, j]
                    b[a, i] = s
            # momentum residual: P : grad v = mu F grad N_a + g b_a
            for a in range(10):
                for i in range(3):
                    s = 0.0
                    for j in range(3):
                        s += F[i, j] * dN2[e, q, a, j]
                    R[e, 3 * a + i] += w * (mu * s + g * b[a, i])
            # fluid quantities
            for i in range(3):
                s = 0.0
                for c in range(4):
                    s += pe[e, c] * dN1[e, q, c, i]
                gp[i] = s
            for i in range(3):
                s = 0.0
                for j in range(3):
                    s += Finv[j, i] * gp[j]
                z[i] = s  # spatial gradient of p
            for i in range(3):
                for j in range(3):
                    s = 0.0
                    for m in range(3):
                        s += Finv[i, m] * Finv[j, m]
                    Cinv[i, j] = s
            for i in range(3):
                s = 0.0
                for j in range(3):
                    s += Cinv[i, j] * gp[j]
                Cg[i] = s
                Dg[i] = kmob * J * s  # minus the reference Darcy flux, -Q = k J C^-1 grad p
            vgp = 0.0
            vgJ = 0.0
            tv = 0.0
            if advect:
                for i in range(3):
                    vgp += vel[e, q, i] * gp[i]
                # M = dF along v ; v.grad J = J tr(F^-1 M)
                for a in range(10):
                    for j in range(3):
                        s = 0.0
                        for m in range(3):
                            s += hess2[e, a, j, m] * vel[e, q, m]
                        Hv[a, j] = s
                for i in range(3):
                    for j in range(3):
                        s = 0.0
                        for a in range(10):
                            s += ue[e, a, i] * Hv[a, j]
                        Minv[i, j] = s
                trFM = 0.0
                for i in range(3):
                    for j in range(3):
                        trFM += Finv[j, i] * Minv[i, j]
                vgJ = J * trFM
                tv = tau[e]
            strong = s_adv * vgp + a_adv * vgJ
            mass = c_p * (p - pr) + c_J * (J - J_ref[e, q]) + strong
            for c in range(4):
                vq = 0.0
                if advect:
                    for i in range(3):
                        vq += vel[e, q, i] * dN1[e, q, c, i]
                s = 0.0
                for i in range(3):
                    s += Dg[i] * dN1[e, q, c, i]
                R[e, 30 + c] += fs * w * (mass * N1[e, q, c] + s + tv * vq * strong)
            if not want_matrix:
                continue
            # ---- tangent: momentum / displacement
            for a in range(10):
                for bb in range(10):
                    gg = 0.0
                    for j in range(3):
                        gg += dN2[e, q, a, j] * dN2[e, q, bb, j]
                    for i in range(3):
                        for k in range(3):
                            val = h * b[a, i] * b[bb, k] - g * b[a, k] * b[bb, i]
                            if i == k:
                                val += mu * gg
                            K[e, 3 * a + i, 3 * bb + k] += w * val
            # momentum / pressure: dP/dp = -alpha J F^-T
            for a in range(10):
                for i in range(3):
                    for c in range(4):
                        K[e, 3 * a + i, 30 + c] += -w * alpha * J * b[a, i] * N1[e, q, c]
            # ---- fluid / displacement
            # d(J C^-1 grad p)/du_bk = J [b_k C^-1 gp - f_k (b.z) - (F^-1 b) z_k],  f_k = F^-1[:, k]
            for bb in range(10):
                bz = 0.0
                for i in range(3):
                    bz += b[bb, i] * z[i]
                for k in range(3):
                    for i in range(3):
                        fb = 0.0
                        for j in range(3):
                            fb += Finv[i, j] * b[bb, j]
                        dq[3 * bb + k, i] = kmob * J * (b[bb, k] * Cg[i] - Finv[i, k] * bz - fb * z[k])
            if advect:
                # d(v.grad J)/du_bk = J [b_k tr(F^-1 M) - b^T M f_k + f_k . (H_b v)]
                for bb in range(10):
                    for k in range(3):
                        bMf = 0.0
                        fHv = 0.0
                        for i in range(3):
                            for j in range(3):
                                bMf += b[bb, i] * Minv[i, j] * Finv[j, k]
                            fHv += Finv[i, k] * Hv[bb, i]
                        dJv[3 * bb + k] = J * (b[bb, k] * trFM - bMf + fHv)
            for c in range(4):
                vq = 0.0
                if advect:
                    for i in range(3):
                        vq += vel[e, q, i] * dN1[e, q, c, i]
                for bb in range(10):
                    for k in range(3):
                        col = 3 * bb + k
                        dm = c_J * J * b[bb, k]
                        dstrong = 0.0
                        if advect:
                            dstrong = a_adv * dJv[col]
                        s = 0.0
                        for i in range(3):
                            s += dq[col, i] * dN1[e, q, c, i]
                        K[e, 30 + c, col] += fs * w * ((dm + dstrong) * N1[e, q, c] + s + tv * vq * dstrong)
            # ---- fluid / pressure
            for c in range(4):
                vq = 0.0
                if advect:
                    for i in range(3):
                        vq += vel[e, q, i] * dN1[e, q, c, i]
                for d in range(4):
                    vd = 0.0
                    if advect:
                        for i in range(3):
                            vd += vel[e, q, i] * dN1[e, q, d, i]
                    s = 0.0
                    for i in range(3):
                        for j in range(3):
                            s += dN1[e, q, c, i] * Cinv[i, j] * dN1[e, q, d, j]
                    val = (c_p * N1[e, q, d] + s_adv * vd) * N1[e, q, c] + kmob * J * s + tv * vq * s_adv * vd
                    K[e, 30 + c, 30 + d] += fs * w * val
    return R, K


@njit(cache=True)
def cell_jacobian_determinant(dN2, ue):
    """J = det(I + grad u) at quadrature points, (E, Q)."""
    E, Q = dN2.shape[0], dN2.shape[1]
    out = np.empty((E, Q))
    F = np.empty((3, 3))
    for e in range(E):
        for q in range(Q):
            for i in range(3):
                for j in range(3):
                    s = 1.0 if i == j else 0.0
                    for a in range(10):
                        s += ue[e, a, i] * dN2[e, q, a, j]
                    F[i, j] = s
            out[e, q] = (
                F[0, 0] * (F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1])
                - F[0, 1] * (F[1, 0] * F[2, 2] - F[1, 2] * F[2, 0])
                + F[0, 2] * (F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0])
            )
    return out
