"""How the reduced model's test error falls with the number of training snapshots, beside the
POD projection floor, and how many snapshots issue 14's field target would take at that rate.

    python bench/rom_learning_curve.py [--train datasets/bearing_train.nc] [--test datasets/bearing_test.nc]
                                       [--sizes 32,64,128] [--every-snapshot]

Each row trains a reduced model with the default settings of ``train_rom`` (since session 40
128 + 128 modes capped at the snapshots, ECSW 1e-3, film cells exact; the results file's first run
has them, the older runs the defaults of session 17: 60 + 62 modes, ECSW 1e-2; ``--every-snapshot``:
n + n modes at every n, past the default cap) on the converged samples among the leading n points of the Sobol'
training design (each power-of-two prefix of a scrambled Sobol' sequence is a balanced design),
solves every converged test point, and prints the relative l2 error of the pressure field
(median / max over the answered points), the POD floor of the same basis (the test fields'
projection error), the main QoIs' errors and the failures.  The median p error is then fitted by
a power law e = a·n^b over the rows, with the snapshot count at which it reaches 1 %.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from learning_curve import power_law  # noqa: E402
from rom import fields_of, qoi_errors, solve_all  # noqa: E402

from porosurrogate.rom import train_rom  # noqa: E402
from porosurrogate.rom.basis import projection_error, states_from_dataset  # noqa: E402
from porosurrogate.snapshots.store import open_dataset  # noqa: E402
from porosurrogate.validate import converged  # noqa: E402

P_MEDIAN_TARGET = 0.01  # issue 14: relative l2 error of the pressure field, median <= 1 %
QOIS = ("total_load", "peak_pressure", "fluid_load_bs", "fluid_load_ls")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", default=os.path.join(ROOT, "datasets", "bearing_train.nc"))
    ap.add_argument("--test", default=os.path.join(ROOT, "datasets", "bearing_test.nc"))
    ap.add_argument("--sizes", default="32,64,128")
    ap.add_argument("--every-snapshot", action="store_true",
                    help="every training snapshot in the basis at every size (the defaults cap it at 128 + 128)")
    args = ap.parse_args(argv)

    train, test = open_dataset(args.train), open_dataset(args.test)
    te = converged(test)
    ok = converged(train)
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        idx = ok[ok < n]
        t0 = time.perf_counter()
        rom = train_rom(train, indices=idx, progress=False, size=(idx.size, idx.size) if args.every_snapshot else None)
        offline = time.perf_counter() - t0
        X = states_from_dataset(test, te, rom.length, rom.stress)
        floor = projection_error(rom.V[rom.n_u:, rom.r_u:], X[rom.n_u:])
        sols = solve_all(rom, test, te, f"first {n}")
        answered = np.array([s is not None for s in sols])
        p = fields_of(sols, rom, test, te)["p"]
        q = qoi_errors(sols, test, te)
        rows.append({"n": n, "snapshots": idx.size, "basis": (rom.r_u, rom.r_p), "cells": rom.sampled_elements["cells"],
                     "offline": offline, "floor": (np.median(floor), floor.max()),
                     "p": (np.nanmedian(p), np.nanmax(p)), "failures": int((~answered).sum()),
                     "qoi": {k: (np.nanmedian(q[k]), np.nanmax(q[k])) for k in QOIS}})

    print(f"# test set {os.path.basename(args.test)}: {te.size} converged samples; median / max over the answered points")
    print("| training | snapshots | basis u + p | cells | offline [s] | p floor | p | failures | "
          + " | ".join(QOIS) + " |")
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(QOIS))
    for r in rows:
        cells = [f"{100 * a:.2f} / {100 * b:.1f} %" for a, b in (r["qoi"][k] for k in QOIS)]
        print(f"| Sobol' first {r['n']} | {r['snapshots']} | {r['basis'][0]} + {r['basis'][1]} | {r['cells']} | "
              f"{r['offline']:.0f} | {100 * r['floor'][0]:.2f} / {100 * r['floor'][1]:.1f} % | "
              f"{100 * r['p'][0]:.2f} / {100 * r['p'][1]:.1f} % | {r['failures']} | " + " | ".join(cells) + " |")
    ns = np.array([r["snapshots"] for r in rows], float)
    for label, j in (("p (Galerkin)", "p"), ("p floor", "floor")):
        es = np.array([r[j][0] for r in rows])
        b, need = power_law(ns, es, P_MEDIAN_TARGET)
        verdict = "met" if es[-1] <= P_MEDIAN_TARGET else ("does not fall" if need is None else f"~{need:.0f} snapshots")
        print(f"{label}: median error ~ n^{b:.2f}; 1 % median: {verdict}")


if __name__ == "__main__":
    main()
