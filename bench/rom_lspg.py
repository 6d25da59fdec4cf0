"""Experiment: least-squares Petrov-Galerkin (LSPG) against Galerkin, without hyper-reduction,
on the full model's assembled residual: Gauss-Newton min ||r_free(V q)||_2 from the same start.
Prints per test point the relative L2 error of p, the largest relative error of the six main
QoIs and each of them, and the full residual's norm, for the Galerkin solution and LSPG's.

    python bench/rom_lspg.py --rom ROM.nc --test TEST.nc [--points 0,5,10] [--rows euclid|jacobi|energy]

``--rows jacobi``: minimise ||D r_free(V q)|| with D = |diag K(V q0)|^(-1/2) at the start (the
displacement rows, nodal forces, and the pressure rows, fluxes, put on the scale of their own
stiffness instead of the Euclidean sum of both).
``--rows energy``: minimise the dual norm r^T M^-1 r, M = blockdiag(sym K_uu, sym K_pp) of the
tangent at the start with the u-p coupling blocks dropped (each block's sign taken so that its
diagonal is positive): the residual measured in the norm dual to the elastic and the
Darcy/film energy of each field, the minimum-residual test space of convection-diffusion
problems (Gauss-Newton on the normal equations).  ``--rows energy-nocontact``: the same with
M from the tangent of the cells and the film alone (the penalty's stiffness left out of M, so
that the contact band's rows are not weighted down by its inverse).

(Not in the package: it needs the full model per point; it measures whether the Galerkin
error above the projection floor is a property of the Galerkin test space.)
"""

from __future__ import annotations

import argparse

import numpy as np

from porosurrogate.fom.newton import ConvergenceError
from porosurrogate.rom import load_rom
from porosurrogate.rom.basis import states_from_dataset
from porosurrogate.snapshots.store import open_dataset

NAMES = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure")


def energy_inverse(K, is_u):
    """b -> M^-1 b for M = blockdiag(±sym K_uu, ±sym K_pp), factorised by the full model's direct solver."""
    import scipy.sparse as sp

    from porosurrogate.fom.linsolve import make_solver

    C = sp.coo_matrix(K)
    same = is_u[C.row] == is_u[C.col]
    B = sp.csr_matrix((C.data[same], (C.row[same], C.col[same])), shape=K.shape)
    B = 0.5 * (B + B.T)
    d = B.diagonal()
    sign = np.where(is_u, np.sign(np.median(d[is_u])), np.sign(np.median(d[~is_u])))
    solver = make_solver()
    solver.factorize(sp.csr_matrix(sp.diags(sign) @ B))
    return solver.solve


def row_norm(rows, fm, x, K, is_u):
    """(norm, step) for ``--rows``: the norm of the free residual that LSPG minimises, and the
    Gauss-Newton step dq(JV, r) that minimises it to first order (JV = K V on the free rows)."""
    if rows in ("euclid", "jacobi"):
        D = np.ones(K.shape[0]) if rows == "euclid" else 1.0 / np.sqrt(np.abs(K.diagonal()))
        return (lambda r: np.linalg.norm(D * r),
                lambda JV, r: np.linalg.lstsq(D[:, None] * JV, -D * r, rcond=None)[0])
    if rows == "energy-nocontact":  # M from the cells' and the film's tangent: the contact rows not de-weighted
        K = fm.problem.evaluate(x, sample={t.name: (None, None) for t in fm.problem.terms if t.name != "contact"})[1]
    solve = energy_inverse(K, is_u)

    def step(JV, r):
        W = solve(JV)
        return np.linalg.lstsq(JV.T @ W, -W.T @ r, rcond=None)[0]

    return lambda r: float(np.sqrt(max(r @ solve(r), 0.0))), step


def lspg(fm, V, q0, n_u, iters=30, tol=1e-10, rows="euclid"):
    free = fm.problem.free
    Vf = V[free]
    q = q0.copy()
    x0 = V @ q
    r, K = fm.problem.evaluate(x0)
    norm, gauss_newton = row_norm(rows, fm, x0, K, free < n_u)
    f = norm(r[free])
    for _ in range(iters):
        dq = gauss_newton(K @ Vf, r[free])
        step = 1.0
        for _ in range(12):
            rn, Kn = fm.problem.evaluate(V @ (q + step * dq))
            fn = norm(rn[free])
            if fn < f:
                break
            step *= 0.5
        else:
            break
        q, r, K, f_old, f = q + step * dq, rn, Kn, f, fn
        if abs(f_old - f) <= tol * f_old or np.linalg.norm(step * dq) < 1e-10 * (1 + np.linalg.norm(q)):
            break
    return q, f


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rom", required=True)
    ap.add_argument("--test", required=True)
    ap.add_argument("--points", default="0,5,10,15,20,25")
    ap.add_argument("--rows", choices=("euclid", "jacobi", "energy", "energy-nocontact"), default="euclid")
    a = ap.parse_args()
    rom = load_rom(a.rom)
    te = open_dataset(a.test)
    from porosurrogate.fom.qoi import compute_qoi
    from porosurrogate.rom.basis import projection_error

    for i in [int(s) for s in a.points.split(",")]:
        k, w, om = (float(te[c].values[i]) for c in ("kappa", "width", "speed"))
        fm = rom.full_model(w, om, k)
        x = states_from_dataset(te, [i], rom.length, rom.stress)[:, 0]
        nu = rom.n_u
        floor_p = projection_error(rom.V[nu:, rom.r_u:], x[nu:, None])[0]
        try:
            g = rom.solve(k, w, om)
            qg = g.q
        except ConvergenceError:
            qg = None
        q0 = rom.arrays["train_q"][rom.nearest(k, w, om)]
        ql, _ = lspg(fm, rom.V, q0 if qg is None else qg, nu, rows=a.rows)
        out = [f"{i} k={k:.2e} w={w * 1e3:.2f} om={om:.2f} floor_p={floor_p:.4f}"]
        for lab, q in (("galerkin", qg), ("lspg", ql)):
            if q is None:
                out.append(f"{lab} failed")
                continue
            xs = rom.V @ q
            ep = np.linalg.norm(xs[nu:] - x[nu:]) / np.linalg.norm(x[nu:])
            qq = compute_qoi(fm, xs)
            rel = {n: abs(qq[n] - float(te[n].values[i])) / abs(float(te[n].values[i])) for n in NAMES}
            rr = np.linalg.norm(fm.problem.residual(xs)[fm.problem.free])
            out.append(f"{lab}: p {ep:.4f} maxQoI {max(rel.values()):.4f} |r| {rr:.2e} ("
                       + ", ".join(f"{n} {v:.4f}" for n, v in rel.items()) + ")")
        print("  ".join(out), flush=True)


if __name__ == "__main__":
    main()
