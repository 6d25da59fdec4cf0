"""Benchmark of modified Newton (``BearingOptions.reuse``) on bearing neighbour steps.

For each starting point (kappa0, width) a cold solve on the level, then the neighbour step
kappa0 -> kappa0 * 10^-0.1 from it (the cost a campaign pays per sample) once per ``reuse``
value, all in one process (the pattern and the PARDISO analysis shared, as in a campaign
worker).  Printed per step: wall time [s], Newton iterations (chord steps included) and
factorisations; per reuse value the sum over the starting points, against plain Newton
(reuse = off) in the same process.

    python bench/newton_reuse.py [--level default] [--reuse off 0.5 0.6 0.7]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

CASES = ((1e-15, 3.5e-3), (1e-14, 3.5e-3), (1e-16, 3.5e-3), (1e-15, 7e-3), (1e-15, 1.75e-3))


def main(argv=None):
    from porosurrogate.fom.bearing import BearingModel, solve_bearing
    from porosurrogate.params import BearingGeometry, preset

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", default="default")
    ap.add_argument("--reuse", nargs="+", default=["off", "0.5", "0.6", "0.7"])
    a = ap.parse_args(argv)
    variants = [None if v == "off" else float(v) for v in a.reuse]
    rows = {v: [] for v in variants}
    for kappa0, width in CASES:
        g = BearingGeometry(width=width)
        model = BearingModel(preset("bearing", kappa=kappa0), g, a.level)
        start = solve_bearing(preset("bearing", kappa=kappa0), g, a.level, model=model)
        base = model.options
        for v in variants:
            model.options = replace(base, reuse=v)
            t0 = time.perf_counter()
            n = solve_bearing(preset("bearing", kappa=kappa0 * 10 ** -0.1), g, a.level, initial=start, model=model)
            rows[v].append((time.perf_counter() - t0, n.stats["newton_iterations"], n.stats["factorizations"]))
        model.options = base
    print(f"neighbour steps kappa0 -> kappa0 * 10^-0.1 on {a.level}: wall s (iterations / factorisations)")
    print(f"{'reuse':>6s} " + " ".join(f"{f'{k:g}, {w * 1e3:g} mm':>18s}" for k, w in CASES) + f" {'sum s':>7s} {'ratio':>6s}")
    ref = sum(r[0] for r in rows[variants[0]])
    for v in variants:
        cells = " ".join(f"{f'{t:.1f} ({i}/{f})':>18s}" for t, i, f in rows[v])
        total = sum(r[0] for r in rows[v])
        print(f"{'off' if v is None else f'{v:g}':>6s} {cells} {total:7.1f} {total / ref:6.2f}")
    print(f"(ratio: against reuse = {'off' if variants[0] is None else variants[0]}, the first row)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
