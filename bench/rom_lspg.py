"""Experiment: least-squares Petrov-Galerkin (LSPG) against Galerkin, without hyper-reduction,
on the full model's assembled residual: Gauss-Newton min ||r_free(V q)||_2 from the same start.

    python bench/rom_lspg.py --rom ROM.nc --test TEST.nc [--points 0,5,10] [--rows euclid|jacobi]

``--rows jacobi``: minimise ||D r_free(V q)|| with D = |diag K(V q0)|^(-1/2) at the start (the
displacement rows, nodal forces, and the pressure rows, fluxes, put on the scale of their own
stiffness instead of the Euclidean sum of both).

(Not in the package: it needs the full model per point; it measures whether the Galerkin
error above the projection floor is a property of the Galerkin test space.)
"""

from __future__ import annotations

import argparse

import numpy as np

from porosurrogate.rom import load_rom
from porosurrogate.rom.basis import states_from_dataset
from porosurrogate.snapshots.store import open_dataset

NAMES = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure")


def lspg(fm, V, q0, iters=30, tol=1e-10, rows="euclid"):
    free = fm.problem.free
    Vf = V[free]
    q = q0.copy()
    r, K = fm.problem.evaluate(V @ q)
    D = np.ones(free.size) if rows == "euclid" else 1.0 / np.sqrt(np.abs(K.diagonal()))
    f = np.linalg.norm(D * r[free])
    for _ in range(iters):
        JV = D[:, None] * (K @ Vf)
        dq = np.linalg.lstsq(JV, -D * r[free], rcond=None)[0]
        step = 1.0
        for _ in range(12):
            rn, Kn = fm.problem.evaluate(V @ (q + step * dq))
            fn = np.linalg.norm(D * rn[free])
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
    ap.add_argument("--rows", choices=("euclid", "jacobi"), default="euclid")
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
        except Exception:
            qg = None
        q0 = rom.arrays["train_q"][rom.nearest(k, w, om)]
        ql, fl = lspg(fm, rom.V, q0 if qg is None else qg, rows=a.rows)
        out = [f"{i} k={k:.2e} w={w * 1e3:.2f} om={om:.2f} floor_p={floor_p:.4f}"]
        for lab, q in (("galerkin", qg), ("lspg", ql)):
            if q is None:
                out.append(f"{lab} failed")
                continue
            xs = rom.V @ q
            ep = np.linalg.norm(xs[nu:] - x[nu:]) / np.linalg.norm(x[nu:])
            qq = compute_qoi(fm, xs)
            e = max(abs(qq[n] - float(te[n].values[i])) / abs(float(te[n].values[i])) for n in NAMES)
            rr = np.linalg.norm(fm.problem.residual(xs)[fm.problem.free])
            out.append(f"{lab}: p {ep:.4f} maxQoI {e:.4f} |r| {rr:.2e}")
        print("  ".join(out), flush=True)


if __name__ == "__main__":
    main()
