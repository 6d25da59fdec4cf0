"""Benchmark of reduced Newton's start: iterations and time from other starting coordinates.

    python bench/rom_starts.py ROM.nc [TEST.nc]

For every converged test point (default ``datasets/bearing_test.nc``), reduced Newton (default
settings, one numba / BLAS thread) runs from: the model's own start (``start_coordinates``: the
nearest training sample's coordinates or the inverse-distance blend, whichever has the smaller
reduced residual), the nearest sample's alone, RBF interpolants of the training coordinates
over the scaled parameters (thin-plate spline, cubic, linear; degree-1 polynomial), and the
piecewise-linear Delaunay interpolant (where the point lies in the training samples' hull).
Prints per point and then per start: median time, median iterations, failures and the median
norm of the starting residual.
"""
import sys
import time

import numba
import numpy as np
from threadpoolctl import threadpool_limits
from scipy.interpolate import RBFInterpolator, LinearNDInterpolator
from porosurrogate.rom import load_rom
from porosurrogate.rom.model import scaled_parameters
from porosurrogate.rom.solve import reduced_newton
from porosurrogate.fom.newton import ConvergenceError
from porosurrogate.snapshots.store import open_dataset
rom = load_rom(sys.argv[1])
ds = open_dataset(sys.argv[2] if len(sys.argv) > 2 else 'datasets/bearing_test.nc')
Z = rom.train_scaled; Q = rom.arrays["train_q"]
interp = {}
for kern in ("thin_plate_spline", "cubic", "linear"):
    interp["rbf_"+kern] = RBFInterpolator(Z, Q, kernel=kern, degree=1)
lin = LinearNDInterpolator(Z, Q)
idx = np.flatnonzero(ds["status"].values == 0)
rows = {}
numba.set_num_threads(1)
with threadpool_limits(limits=1, user_api="blas"):
  for i in idx:
    k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
    z = scaled_parameters([k],[w],[om], rom.bounds)
    _, op = rom.operator(k, w, om)
    starts = {"current": rom.start_coordinates(op, k, w, om)[1],
              "nearest": Q[rom.nearest(k,w,om)]}
    for n, f in interp.items(): starts[n] = f(z)[0]
    ql = lin(z)[0]
    if np.all(np.isfinite(ql)): starts["delaunay"] = ql
    for n, q0 in starts.items():
        r0 = op.evaluate(q0, want_matrix=False)[0]
        t = time.perf_counter()
        try:
            q, info = reduced_newton(op, q0, atol=rom.meta["atol"], r0=r0)
            rows.setdefault(n, []).append((time.perf_counter()-t, info["iterations"], np.linalg.norm(r0)))
        except ConvergenceError:
            rows.setdefault(n, []).append((np.nan, -1, np.linalg.norm(r0)))
    print(i, {n: (round(v[-1][0],3), v[-1][1], f"{v[-1][2]:.1e}") for n, v in rows.items()}, flush=True)
for n, v in rows.items():
    v = np.array(v)
    print(n, "n", len(v), "median t", np.nanmedian(v[:,0]), "median its", np.median(v[v[:,1]>=0,1]), "fail", (v[:,1]<0).sum(), "median r0", np.median(v[:,2]))
