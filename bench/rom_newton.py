"""Benchmark of reduced Newton's lagged cells tangent (``rom.solve.reduced_newton``, ``refresh``),
of split Newton (``rom.solve.split_newton``, the reduced model's first solver) and of the error
indicator's step with the solve's lagged cells tangent.

    python bench/rom_newton.py --rom ROM.nc --test datasets/bearing_test.nc [--refresh 0,0.5,0.8,0.9]

For every converged test point, from the start the reduced model uses (``start_coordinates``),
reduced Newton runs once per ``refresh`` value, in a rotating order, in this process, on one
numba / BLAS thread as ``ReducedModel.solve`` does.  ``refresh`` = 0 is plain Newton (every
term's tangent at every iterate), the baseline of the ratios.  Prints a table: median Newton
time and its ratio to the baseline's (over the points where both converge), median counts of
full tangents / surface-only tangents / residuals, failures, and the largest difference of the
root from the baseline's.  Every lagged run projects the lagged cells tangent in single
precision (the default); the row "DEFAULT, double" is the default ``refresh`` with it in double;
the row "split" is split Newton (its "full tangents" are cells tangents, its "surface tangents"
the inner iterations'; "residuals", the length of the residual history in every row, counts its outer steps).
Then, at the default ``refresh``'s roots, the hierarchical indicator
with its own cells tangent (baseline) and with the leading-half block of the solve's lagged one:
median times, their ratio, and the largest relative change of the indicator's value.
"""

from __future__ import annotations

import argparse
import sys
import time

import inspect

import numpy as np

from porosurrogate.rom.solve import reduced_newton, split_newton

DEFAULT_REFRESH = inspect.signature(reduced_newton).parameters["refresh"].default


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rom", required=True)
    ap.add_argument("--test", default="datasets/bearing_test.nc")
    ap.add_argument("--refresh", default="0,0.5,0.8,0.9")
    a = ap.parse_args(argv)
    import numba
    from threadpoolctl import threadpool_limits

    from porosurrogate.fom.newton import ConvergenceError
    from porosurrogate.rom import load_rom
    from porosurrogate.snapshots.store import open_dataset

    rom = load_rom(a.rom)
    ds = open_dataset(a.test)
    values = [float(v) for v in a.refresh.split(",")]
    if DEFAULT_REFRESH not in values:
        values.append(DEFAULT_REFRESH)
    if values[0] != 0.0:
        values.insert(0, 0.0)
    values.append("double")  # the default refresh, lagged tangent in double precision
    values.append("split")
    idx = np.flatnonzero(ds["status"].values == 0)
    res = {v: [] for v in values}  # per point: (seconds, tangents, surface tangents, residuals, q) or None
    ind = []  # per converged point of the default refresh: (own seconds, lagged seconds, own, lagged)
    numba.set_num_threads(1)
    with threadpool_limits(limits=1, user_api="blas"):
        for n, i in enumerate(idx):
            k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
            order = values[n % len(values):] + values[:n % len(values)]
            for v in order:
                _, op = rom.operator(k, w, om)
                _, q0, _ = rom.start_coordinates(op, k, w, om)
                t0 = time.perf_counter()
                try:
                    if v == "split":
                        q, info = split_newton(op, q0, atol=rom.meta["atol"])
                    else:
                        q, info = reduced_newton(op, q0, atol=rom.meta["atol"],
                                                 refresh=DEFAULT_REFRESH if v == "double" else v,
                                                 lagged_single=v != "double")
                    res[v].append((time.perf_counter() - t0, info["tangents"], info["surface_tangents"],
                                   len(info["history"]), q))
                    if v == DEFAULT_REFRESH:
                        sb = op.sampled
                        t0 = time.perf_counter()
                        own = rom.hierarchical_indicator(sb, q)
                        t1 = time.perf_counter()
                        lag = rom.hierarchical_indicator(sb, q, info["lagged_tangent"])
                        ind.append((t1 - t0, time.perf_counter() - t1, own, lag))
                except ConvergenceError:
                    res[v].append(None)
            print(f"\r  {n + 1}/{idx.size}", end="", file=sys.stderr)
    print(file=sys.stderr)
    base = res[0.0]
    print(f"reduced Newton on {idx.size} converged test points of {a.test}, model {a.rom} "
          f"(basis {rom.r_u} + {rom.r_p}, {rom.sampled_elements['cells']} cells)")
    print("| refresh | median time [s] | ratio to plain Newton | full tangents | surface tangents | residuals "
          "| failures | max root difference |")
    print("|---|---|---|---|---|---|---|---|")
    for v in values:
        both = [j for j in range(idx.size) if res[v][j] is not None and base[j] is not None]
        ok = [r for r in res[v] if r is not None]
        t = np.median([res[v][j][0] for j in both])
        tb = np.median([base[j][0] for j in both])
        dq = max(np.linalg.norm(res[v][j][4] - base[j][4]) / np.linalg.norm(base[j][4]) for j in both)
        med = [np.median([r[c] for r in ok]) for c in (1, 2, 3)]
        name = (v if v == "split" else f"{DEFAULT_REFRESH:g}, double" if v == "double"
                else f"{v:g}{' (plain)' if v == 0 else ''}")
        print(f"| {name} | {t:.3f} | {t / tb:.2f} | {med[0]:g} | {med[1]:g} | "
              f"{med[2]:g} | {idx.size - len(ok)} | {dq:.1e} |")
    own_t, lag_t = np.median([i[0] for i in ind]), np.median([i[1] for i in ind])
    change = max(abs(i[3] - i[2]) / i[2] for i in ind)
    print(f"\nindicator at {len(ind)} roots: own cells tangent {1e3 * own_t:.1f} ms, lagged {1e3 * lag_t:.1f} ms "
          f"(ratio {lag_t / own_t:.2f}); largest relative change of the value {change:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
