"""Benchmark of the bearing full-order model, one table row per mesh level.

For every level (each in its own subprocess, so peak memory is per level):
  * a solve from the start of the continuation (kappa = 1e-13 out of contact, wall-in,
    log kappa down) to the target kappa (default 1e-15, w = 3.5 mm, Omega = 1 rad/s); on
    levels finer than coarse this is the nested solve (the continuation on coarse, then
    Newton on the level from the interpolated coarse solution), and with ``--plain`` also the
    whole continuation on the level itself (start_level = None, the baseline, same process);
  * one continuation step from that solution to a neighbour (kappa * 10^-0.1), the cost a
    campaign pays per sample: the median of ``--repeat`` runs, and the same with each default
    option of the solver turned back in turn (the baselines, same process): double-precision
    factorisations (``BearingOptions.precision = "double"``, against the default mixed
    precision) and plain Newton (``reuse = None``, against modified Newton's chord steps).
Printed: DOFs, Newton iterations (of which on the coarse start level), factorisations,
assembly s, linear-solve s, total s, seconds per Newton iteration of the level itself and
the assembly share of it, peak RSS; then the load QoIs per level and, with three or more
levels, a Richardson extrapolation of each load QoI in h = DOFs^(-1/3) (observed order from
the three finest levels) and the relative distance of each level to the extrapolated value.

    python bench/bearing.py [--levels coarse default fine] [--kappa 1e-15] [--width 3.5e-3] [--plain]
                            [--repeat 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

# the neighbour step with the default options, and with one option at a time set back (baselines)
NEIGHBOUR_VARIANTS = {"default": {}, "double precision": {"precision": "double"}, "plain Newton": {"reuse": None}}
LOADS = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure")


def run_level(level: str, kappa: float, width: float, plain: bool, repeat: int) -> dict:
    from dataclasses import replace

    from porosurrogate.fom.bearing import BearingOptions, solve_bearing
    from porosurrogate.params import BearingGeometry, preset

    g = BearingGeometry(width=width)
    out = {"level": level}
    if plain and level != "coarse":
        t0 = time.perf_counter()
        s = solve_bearing(preset("bearing", kappa=kappa), g, level, options=replace(BearingOptions(), start_level=None))
        out["plain"] = dict(s.stats, wall_time=time.perf_counter() - t0)
        out["plain_qoi"] = s.qoi
    t0 = time.perf_counter()
    s = solve_bearing(preset("bearing", kappa=kappa), g, level)
    t_full = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB -> GB on Linux
    nb = {}
    for name, change in NEIGHBOUR_VARIANTS.items():
        opts = replace(BearingOptions(), **change)
        runs = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            n = solve_bearing(preset("bearing", kappa=kappa * 10 ** -0.1), g, level, initial=s, options=opts)
            runs.append(dict(n.stats, wall_time=time.perf_counter() - t0))
        nb[name] = sorted(runs, key=lambda r: r["wall_time"])[len(runs) // 2]  # the median run
        nb[name]["wall_times"] = [r["wall_time"] for r in runs]
    return dict(out, dofs=s.mesh_info["dofs"], full=dict(s.stats, wall_time=t_full),
                neighbour=nb.pop("default"), neighbour_baselines=nb, peak_rss_gb=peak, qoi=s.qoi)


def _row(level, dofs, kind, f, nb, peak):
    """One table row: totals, and per Newton iteration of the level itself (without its start level)."""
    st = f.get("start_level", {})
    it = f["newton_iterations"] - st.get("newton_iterations", 0)
    asm = f["assembly_seconds"] - st.get("assembly_seconds", 0.0)
    per = (asm + f["solve_seconds"] - st.get("solve_seconds", 0.0)) / max(it, 1)
    iters = f"{st['newton_iterations']}+{it}" if st else f"{it}"
    tail = (f"{nb['newton_iterations']:5d} {nb['factorizations']:5d} {nb['wall_time']:7.1f}" if nb
            else f"{'':5s} {'':5s} {'':7s}")
    return (f"{level:8s} {dofs:7d} | {kind:6s} {iters:>7s} {f['factorizations']:5d} {f['continuation_steps']:5d} "
            f"{f['assembly_seconds']:7.1f} {f['solve_seconds']:7.1f} {f['wall_time']:8.1f} {per:6.2f} "
            f"{asm / max(it, 1) / max(per, 1e-12):6.2f} | {'':9s} {tail} | {peak:7.2f}")


def richardson(h, q):
    """q(h) = q0 + C h^p through the three finest points (h descending): (q0, p)."""
    (h1, q1), (h2, q2), (h3, q3) = sorted(zip(h, q, strict=True), reverse=True)[-3:]
    d12, d23 = q1 - q2, q2 - q3
    if d12 == 0 or d23 == 0 or d12 * d23 < 0:
        return q3, float("nan")

    def f(p):  # (q1 - q2)/(q2 - q3) = (h1^p - h2^p)/(h2^p - h3^p)
        return (h1**p - h2**p) / (h2**p - h3**p) - d12 / d23

    lo, hi = 0.05, 8.0
    if f(lo) * f(hi) > 0:
        return q3, float("nan")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    p = 0.5 * (lo + hi)
    C = d23 / (h2**p - h3**p)
    return q3 - C * h3**p, p


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", nargs="+", default=["coarse", "default"])
    ap.add_argument("--kappa", type=float, default=1e-15)
    ap.add_argument("--width", type=float, default=3.5e-3)
    ap.add_argument("--plain", action="store_true",
                    help="also time the whole continuation on each level finer than coarse (the baseline)")
    ap.add_argument("--repeat", type=int, default=3, help="neighbour-step runs per precision (median printed)")
    ap.add_argument("--json", help="also write the raw results as JSON")
    ap.add_argument("--_child", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a._child:
        print(json.dumps(run_level(a._child, a.kappa, a.width, a.plain, a.repeat)))
        return 0
    rows = []
    for lev in a.levels:
        out = subprocess.run([sys.executable, __file__, "--_child", lev, "--kappa", str(a.kappa), "--width",
                              str(a.width), "--repeat", str(a.repeat)] + (["--plain"] if a.plain else []),
                             capture_output=True, text=True,
                             env=dict(os.environ))
        if out.returncode != 0:
            print(f"{lev}: failed\n{out.stderr[-2000:]}")
            continue
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"bearing benchmark: kappa = {a.kappa:g} m^2, w = {a.width * 1e3:g} mm, Omega = 1 rad/s")
    hdr = (f"{'level':8s} {'DOFs':>7s} | {'solve':6s} {'iters':>7s} {'facts':>5s} {'steps':>5s} {'asm s':>7s} "
           f"{'lin s':>7s} {'total s':>8s} {'s/iter':>6s} {'asm/it':>6s} | {'neighbour':9s} {'iters':>5s} {'facts':>5s} "
           f"{'total s':>7s} | {'peak GB':>7s}")
    print(hdr)
    for r in rows:
        if "plain" in r:
            print(_row(r["level"], r["dofs"], "plain", r["plain"], None, r["peak_rss_gb"]))
        kind = "nested" if "start_level" in r["full"] else "start"
        print(_row(r["level"], r["dofs"], kind, r["full"], r["neighbour"], r["peak_rss_gb"]))
    print("(iters a+b: a on the coarse start level, b on the level; s/iter and asm/it: the level's own iterations;"
          f" neighbour: median of {a.repeat})")
    for r in rows:
        m = r["neighbour"]
        for name, d in r["neighbour_baselines"].items():
            print(f"{r['level']}: neighbour step, default {m['wall_time']:.1f} s ({m['newton_iterations']} it, "
                  f"{m['factorizations']} fact, linear {m['solve_seconds']:.1f} s) / {name} {d['wall_time']:.1f} s "
                  f"({d['newton_iterations']} it, {d['factorizations']} fact, linear {d['solve_seconds']:.1f} s) = "
                  f"{m['wall_time'] / d['wall_time']:.2f}")
    for r in rows:
        if "plain" in r:
            d = max(abs(r["qoi"][k] - r["plain_qoi"][k]) / abs(r["plain_qoi"][k]) for k in LOADS)
            print(f"{r['level']}: nested / plain wall time {r['full']['wall_time'] / r['plain']['wall_time']:.2f}, "
                  f"largest relative QoI difference {d:.1e}")
    print()
    print(f"{'QoI':24s} " + " ".join(f"{r['level']:>12s}" for r in rows))
    for k in LOADS + ("force_balance_residual",):
        print(f"{k:24s} " + " ".join(f"{r['qoi'][k]:12.5g}" for r in rows))
    if len(rows) >= 3:
        print("\nRichardson extrapolation in h = DOFs^(-1/3) (three finest levels):")
        h = [r["dofs"] ** (-1.0 / 3.0) for r in rows]
        for k in LOADS:
            q = [r["qoi"][k] for r in rows]
            q0, p = richardson(h, q)
            rel = " ".join(f"{abs(v - q0) / abs(q0):10.2%}" for v in q)
            print(f"{k:24s} extrapolated {q0:12.5g}  order {p:5.2f}  distance per level {rel}")
    if a.json:
        with open(a.json + ".tmp", "w") as fh:
            json.dump(rows, fh, indent=1)
        os.replace(a.json + ".tmp", a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
