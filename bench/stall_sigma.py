"""Smallest singular value of the coarse tangent along a descent in kappa at one width and speed.

    python bench/stall_sigma.py KAPPA1,KAPPA2,...  [--width 7.92e-3] [--speed 0.705]

Solves the coarse bearing at each kappa of the list in turn (the first cold, each next from
the previous solution) and prints the BS fluid load fraction, the free residual and sigma_min
of the tangent at each converged state (``bench/failures.tangent_check``), until a solve fails.
A limit point (fold) shows as sigma_min falling by decades toward the kappa where the solves
stop; a flat sigma_min with a failing small step points at the solver path instead.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from failures import tangent_check, fom_model
from porosurrogate.fom.bearing import solve_bearing
from porosurrogate.fom.newton import ConvergenceError
from porosurrogate.params import BearingGeometry, preset
ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("kappas")
ap.add_argument("--width", type=float, default=7.92e-3)
ap.add_argument("--speed", type=float, default=0.705)
a = ap.parse_args()
w, om = a.width, a.speed
geo = BearingGeometry(width=w, speed=om, interference=1e-4)
sol = None
for k in [float(v) for v in a.kappas.split(",")]:
    t = time.perf_counter()
    try:
        sol = solve_bearing(preset("bearing", kappa=k), geo, mesh="coarse", initial=sol)
    except ConvergenceError as e:
        print(f"kappa {k:.3e}: failed after {time.perf_counter()-t:.0f} s: {str(e)[:200]}", flush=True)
        break
    fom = fom_model({"kappa": k, "width": w, "speed": om, "interference": 1e-4}, "coarse")
    chk = tangent_check(fom, sol.x, k)
    print(f"kappa {k:.3e}: ok in {time.perf_counter()-t:.0f} s, FLF_BS {sol.qoi['fluid_load_fraction_bs']:.4f}, residual {chk['residual']:.1e}, sigma_min {chk['sigma_min']:.3e}", flush=True)
