"""Benchmark of reduced Newton's start: iterations and time from other starting coordinates.

    python bench/rom_starts.py ROM.nc [TEST.nc]

For every converged test point (default ``datasets/bearing_test.nc``), reduced Newton (default
settings, one numba / BLAS thread) runs from: the model's own start (``start_coordinates``: the
nearest training sample's coordinates or the inverse-distance blend, whichever has the smaller
reduced residual), the nearest sample's alone, RBF interpolants of the training coordinates
over the scaled parameters (thin-plate spline, cubic, linear; degree-1 polynomial), and the
piecewise-linear Delaunay interpolant (where the point lies in the training samples' hull).
Prints a table per start: points, median Newton time, median iterations, failures and the
median norm of the starting residual.
"""

from __future__ import annotations

import sys
import time

import numpy as np

STARTS = ("current", "nearest", "rbf_thin_plate_spline", "rbf_cubic", "rbf_linear", "delaunay")


def starting_points(rom, op, k, w, om, interpolants, delaunay) -> dict:
    """{start name: q0} at one parameter point (``delaunay`` only inside the training hull)."""
    from porosurrogate.rom.model import scaled_parameters

    z = scaled_parameters([k], [w], [om], rom.bounds)
    starts = {"current": rom.start_coordinates(op, k, w, om)[1],
              "nearest": rom.arrays["train_q"][rom.nearest(k, w, om)]}
    starts.update({name: f(z)[0] for name, f in interpolants.items()})
    q = delaunay(z)[0]
    if np.all(np.isfinite(q)):
        starts["delaunay"] = q
    return starts


def main(argv=None) -> int:
    import numba
    from scipy.interpolate import LinearNDInterpolator, RBFInterpolator
    from threadpoolctl import threadpool_limits

    from porosurrogate.fom.newton import ConvergenceError
    from porosurrogate.rom import load_rom
    from porosurrogate.rom.solve import reduced_newton
    from porosurrogate.snapshots.store import open_dataset

    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__.splitlines()[2].strip(), file=sys.stderr)
        return 2
    rom = load_rom(argv[0])
    ds = open_dataset(argv[1] if len(argv) > 1 else "datasets/bearing_test.nc")
    Z, Q = rom.train_scaled, rom.arrays["train_q"]
    interpolants = {f"rbf_{kern}": RBFInterpolator(Z, Q, kernel=kern, degree=1)
                    for kern in ("thin_plate_spline", "cubic", "linear")}
    delaunay = LinearNDInterpolator(Z, Q)
    rows = {name: [] for name in STARTS}  # per start: (seconds or nan, iterations or -1, ||r(q0)||)
    numba.set_num_threads(1)
    with threadpool_limits(limits=1, user_api="blas"):
        for i in np.flatnonzero(ds["status"].values == 0):
            k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
            _, op = rom.operator(k, w, om)
            for name, q0 in starting_points(rom, op, k, w, om, interpolants, delaunay).items():
                r0 = op.evaluate(q0, want_matrix=False)[0]
                t0 = time.perf_counter()
                try:
                    _, info = reduced_newton(op, q0, atol=rom.meta["atol"], r0=r0)
                    rows[name].append((time.perf_counter() - t0, info["iterations"], np.linalg.norm(r0)))
                except ConvergenceError:
                    rows[name].append((np.nan, -1, np.linalg.norm(r0)))
            print(f"\r  test point {i}", end="", file=sys.stderr)
    print(file=sys.stderr)
    print("| start | points | median Newton time [s] | median iterations | failures | median ||r(q0)|| |")
    print("|---|---|---|---|---|---|")
    for name, v in rows.items():
        if not v:
            continue
        v = np.array(v)
        ok = v[:, 1] >= 0
        print(f"| {name} | {len(v)} | {np.nanmedian(v[:, 0]):.3f} | {np.median(v[ok, 1]):g} | {int((~ok).sum())} | "
              f"{np.median(v[:, 2]):.2e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
