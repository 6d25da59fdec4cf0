"""Does the steady branch turn back in kappa?  Pseudo-arclength continuation in log10 kappa.

    python bench/fold_arclength.py --dataset datasets/bearing_train.nc --sample 52 --seed 124 \\
        --kappa-start 6e-16 --steps 16

At the width and speed of ``--sample`` (and its interference), Newton first moves the state of
``--seed`` (a converged sample of the dataset, states from its fields u, p) to the seed's kappa,
then steps log10 kappa down by 0.2 decade to ``--kappa-start``; from there pseudo-arclength
continuation in (x, s = log10 kappa) follows the branch downward: secant predictor of
arclength h in the metric |dx|^2 + ds^2 (x nondimensional, u/L and p/G), corrector Newton on
the bordered system [[K, dF/ds], [t_x^T, t_s]] (dF/ds by central differences, the bordered
matrix factorised by double-precision PARDISO), h grown 1.5x after a corrector of <= 4
iterations, halved after a failed one.  Each converged point prints kappa, ds/dh (the kappa
component of the unit tangent: it changes sign where the branch turns back, a limit point),
sigma_min of the tangent K (inverse iteration, ``bench/failures.sigma_min``) and max |p|/G.

A prototype using FOM internals (``BearingModel.problem``); nothing here is part of the package.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from failures import fom_model, point_of, sigma_min  # noqa: E402


def residual(m, x, s):
    m.set_kappa(10.0 ** s)
    return m.problem.residual(x)[m.problem.free]


def arclength(m, x, s, steps: int, h: float, eps: float = 1e-6):
    """Pseudo-arclength continuation from the converged (x, s), downward in s; prints each point."""
    from porosurrogate.fom.linsolve import make_solver

    free = m.problem.free
    m.set_kappa(10.0 ** s)
    _, K = m.problem.evaluate(x)
    fs = (residual(m, x, s + eps) - residual(m, x, s - eps)) / (2 * eps)
    S = make_solver("auto", "double")
    S.factorize(K)
    v = np.zeros_like(x)
    v[free] = S.solve(-fs)  # dx/ds along the branch
    t_x, t_s = -v, -1.0  # downward in kappa
    n = math.sqrt(t_x @ t_x + t_s ** 2)
    t_x, t_s = t_x / n, t_s / n
    out = []
    k = 0
    while k < steps:
        xn, sn = x + h * t_x, s + h * t_s
        ok = False
        for it in range(25):
            m.set_kappa(10.0 ** sn)
            r, K = m.problem.evaluate(xn)
            rf = r[free]
            g = t_x @ (xn - x) + t_s * (sn - s) - h
            if math.hypot(np.linalg.norm(rf), g) < 1e-8:
                ok = True
                break
            fs = (residual(m, xn, sn + eps) - residual(m, xn, sn - eps)) / (2 * eps)
            A = sp.bmat([[K, sp.csr_matrix(fs[:, None])],
                         [sp.csr_matrix(t_x[free][None, :]), sp.csr_matrix([[t_s]])]]).tocsr()
            A.sort_indices()
            S = make_solver("auto", "double")
            S.factorize(A)
            d = S.solve(-np.concatenate([rf, [g]]))
            xn = xn.copy()
            xn[free] += d[:-1]
            sn += d[-1]
        if not ok:
            h *= 0.5
            print(f"  corrector failed: h -> {h:.3g}", flush=True)
            if h < 1e-4:
                break
            continue
        tx, ts = xn - x, sn - s
        n = math.sqrt(tx @ tx + ts ** 2)
        t_x, t_s = tx / n, ts / n
        x, s = xn, sn
        m.set_kappa(10.0 ** s)
        _, K = m.problem.evaluate(x)
        sig = sigma_min(K)
        pmax = float(np.abs(x[m.space.n_u:]).max())
        out.append((10.0 ** s, t_s, sig, pmax))
        print(f"  point {k}: kappa={10.0 ** s:.4e} ds/dh={t_s:+.3e} sigma_min={sig:.3e} corrector its={it} "
              f"max|p|/G={pmax:.4f}", flush=True)
        if it <= 4:
            h = min(1.5 * h, 0.5)
        k += 1
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="datasets/bearing_train.nc")
    p.add_argument("--sample", type=int, required=True, help="its width, speed and interference are kept")
    p.add_argument("--seed", type=int, required=True, help="converged sample whose state starts the branch")
    p.add_argument("--kappa-start", type=float, required=True, help="kappa where arclength starts [m^2]")
    p.add_argument("--steps", type=int, default=16, help="arclength points (default 16)")
    p.add_argument("--h", type=float, default=0.05, help="first arclength step (default 0.05)")
    args = p.parse_args(argv)

    from porosurrogate.fom.newton import NewtonStats
    from porosurrogate.params import preset
    from porosurrogate.rom.basis import states_from_dataset
    from porosurrogate.snapshots.store import open_dataset

    ds = open_dataset(args.dataset)
    mesh = str(ds.attrs["mesh_level"])
    target, seed = point_of(ds, args.sample), point_of(ds, args.seed)
    q = dict(target, kappa=seed["kappa"])
    m = fom_model(q, mesh)
    x = states_from_dataset(ds, [args.seed], 1e-3, preset("bearing").shear_modulus)[:, 0]
    x[m.fixed] = 0.0
    sol = m.linear_solver("auto")
    t0 = time.perf_counter()
    lk, lk_end = math.log10(seed["kappa"]), math.log10(args.kappa_start)
    print(f"# {args.dataset} ({mesh}): width {target['width'] * 1e3:.3f} mm, speed {target['speed']:.3f} rad/s "
          f"(sample {args.sample}), from sample {args.seed}", flush=True)
    while True:
        m.set_kappa(10.0 ** lk)
        st = NewtonStats()
        x = m.newton(x, sol, f"kappa {10 ** lk:.3e}", st)
        print(f"  Newton at kappa={10 ** lk:.4e}: {st.iterations} its", flush=True)
        if lk <= lk_end + 1e-12:
            break
        lk = max(lk - 0.2, lk_end)
    arclength(m, x, lk, args.steps, args.h)
    print(f"# {time.perf_counter() - t0:.0f} s, load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
