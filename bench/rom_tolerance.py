"""Benchmark of the reduced Newton tolerance: online time against the reduced model's accuracy.

    python bench/rom_tolerance.py --rom ROM.nc [--test datasets/bearing_test.nc] [--atol 1e-9,1e-7,1e-6,1e-5]

For every converged test point, ``ReducedModel.solve`` (the whole online path: start, Newton,
QoIs, indicator) runs once per absolute tolerance ``atol`` of the reduced residual ||r^||, in
a rotating order, in this process.  The model's stored ``atol`` is the baseline of the ratios.
Prints a table: median online time and its ratio to the baseline's (over the points where
both converge), median Newton iterations, failures, the median / max relative p-field error
against the test set's full-order fields, the median / max relative error of the total load
and the peak pressure against the full model, and the largest relative change of the p field
from the baseline's solution (the solver's own error, beside the reduction error).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rom", required=True)
    ap.add_argument("--test", default="datasets/bearing_test.nc")
    ap.add_argument("--atol", default="1e-9,1e-7,1e-6,1e-5")
    a = ap.parse_args(argv)

    from porosurrogate.fom.newton import ConvergenceError
    from porosurrogate.rom import load_rom
    from porosurrogate.rom.validation import field_errors
    from porosurrogate.snapshots.store import open_dataset

    rom = load_rom(a.rom)
    ds = open_dataset(a.test)
    base = float(rom.meta["atol"])
    values = [float(v) for v in a.atol.split(",")]
    if base not in values:
        values.insert(0, base)
    idx = np.flatnonzero(ds["status"].values == 0)
    sols = {v: [] for v in values}
    for n, i in enumerate(idx):
        k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
        for v in values[n % len(values):] + values[:n % len(values)]:
            rom.meta["atol"] = v
            try:
                sols[v].append(rom.solve(k, w, om))
            except ConvergenceError as exc:
                sols[v].append(rom.failed_solution(k, w, om, exc))
        print(f"\r  {n + 1}/{idx.size}", end="", file=sys.stderr)
    print(file=sys.stderr)
    rom.meta["atol"] = base
    for v in values:  # the solutions were appended in point order for every v
        assert len(sols[v]) == idx.size

    def rel(sol, name, i):
        ref = float(ds[name].values[i])
        return abs(sol.qoi[name] - ref) / abs(ref)

    print(f"reduced solves on {idx.size} converged test points of {a.test}, model {a.rom} "
          f"(basis {rom.r_u} + {rom.r_p}, {rom.sampled_elements['cells']} cells); baseline atol {base:g}")
    print("| atol | median online [s] | ratio to baseline | Newton iterations | failures | p field median / max "
          "| total load median / max | peak p median / max | max p change from baseline |")
    print("|---|---|---|---|---|---|---|---|---|")
    for v in values:
        both = [j for j in range(idx.size) if sols[v][j].failed is None and sols[base][j].failed is None]
        ok = [j for j in range(idx.size) if sols[v][j].failed is None]
        t = np.median([sols[v][j].online_time for j in both])
        tb = np.median([sols[base][j].online_time for j in both])
        ep = field_errors(rom, ds, idx[ok], [sols[v][j] for j in ok])["p"]
        tl = [rel(sols[v][j], "total_load", idx[j]) for j in ok]
        pk = [rel(sols[v][j], "peak_pressure", idx[j]) for j in ok]
        dp = max(np.linalg.norm(sols[v][j].fields()["p"] - sols[base][j].fields()["p"])
                 / np.linalg.norm(sols[base][j].fields()["p"]) for j in both)
        its = np.median([sols[v][j].newton["iterations"] for j in ok])
        print(f"| {v:g}{' (baseline)' if v == base else ''} | {t:.3f} | {t / tb:.2f} | {its:g} | "
              f"{idx.size - len(ok)} | {100 * np.median(ep):.2f} / {100 * ep.max():.1f} % | "
              f"{100 * np.median(tl):.2f} / {100 * max(tl):.1f} % | {100 * np.median(pk):.2f} / {100 * max(pk):.1f} % | "
              f"{dp:.1e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
