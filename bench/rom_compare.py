"""Online time of several reduced models in one process, on the same test points.

    python bench/rom_compare.py --rom romC.nc romD.nc [--test datasets/bearing_test.nc]

Each test point is solved by every model, in an order rotated from point to point; the table
gives each model's median online time (QoIs and indicator included) over the points that every
model solves, its ratio to the first model's, the median of the per-point ratios, and the
failures.  For choosing the ECSW tolerance (docs/rom.md, section 3).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rom", nargs="+", required=True)
    ap.add_argument("--test", default="datasets/bearing_test.nc")
    a = ap.parse_args(argv)
    from porosurrogate.fom.newton import ConvergenceError
    from porosurrogate.rom import load_rom
    from porosurrogate.snapshots.store import open_dataset

    models = [load_rom(p) for p in a.rom]
    ds = open_dataset(a.test)
    idx = np.flatnonzero(ds["status"].values == 0)
    times = np.full((idx.size, len(models)), np.nan)
    for n, i in enumerate(idx):
        k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
        for j in np.roll(np.arange(len(models)), n):
            try:
                times[n, j] = models[j].solve(k, w, om).online_time
            except ConvergenceError:
                pass
        print(f"\r  {n + 1}/{idx.size}", end="", file=sys.stderr)
    print(file=sys.stderr)
    both = np.all(np.isfinite(times), axis=1)
    print(f"online time on the {int(both.sum())} of {idx.size} test points of {a.test} that every model solves")
    print("| model | cells | median online [s] | ratio to the first | median per-point ratio | failures |")
    print("|---|---|---|---|---|---|")
    for j, (path, m) in enumerate(zip(a.rom, models, strict=True)):
        t = times[both, j]
        print(f"| {path} | {m.sampled_elements['cells']} | {np.median(t):.3f} | "
              f"{np.median(t) / np.median(times[both, 0]):.2f} | {np.median(t / times[both, 0]):.2f} | "
              f"{int(np.sum(~np.isfinite(times[:, j])))} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
