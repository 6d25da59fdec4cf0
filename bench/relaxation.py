"""Benchmark and convergence study of the relaxation tests.

    python bench/relaxation.py            # timing table (median of --repeat runs) + convergence study
    python bench/relaxation.py --quick    # timing only, one repeat

Timing: the full cartilage displacement-relaxation (10 % at 0.25 um/s, hold to
7000 s) at the default resolution, with the default solver and, as the
in-process baseline, SuperLU (MMD ordering).  Convergence: observed orders of
the final settlement and bottom pressure under time-step and mesh refinement.
"""

from __future__ import annotations

import argparse
import statistics
import sys

import numpy as np

from porosurrogate.fom.linsolve import available_solvers
from porosurrogate.fom.relaxation import RelaxationConfig, run_relaxation
from porosurrogate.params import preset


def timing(repeat: int):
    mat = preset("cartilage")
    rows = []
    for solver in dict.fromkeys([available_solvers()[0], "superlu"]):
        runs = [run_relaxation(RelaxationConfig(mat, test="displacement", t_end=7000.0, solver=solver),
                               progress=False) for _ in range(repeat)]
        med = statistics.median(r.wall_time for r in runs)
        r = runs[0]
        rows.append((solver, r.dofs, len(r.history["time"]) - 1, r.stats.iterations, r.stats.factorizations,
                     statistics.median(x.stats.assembly_seconds for x in runs),
                     statistics.median(x.stats.solve_seconds for x in runs), med))
    print("Full cartilage displacement-relaxation to 7000 s, default mesh (median of %d)" % repeat)
    print(f"{'solver':>8} {'DOFs':>6} {'steps':>6} {'Newton':>7} {'factor.':>8} {'assembly s':>11} "
          f"{'solve s':>8} {'total s':>8} {'vs superlu':>11}")
    base = rows[-1][-1]
    for row in rows:
        print(f"{row[0]:>8} {row[1]:>6d} {row[2]:>6d} {row[3]:>7d} {row[4]:>8d} {row[5]:>11.2f} {row[6]:>8.2f} "
              f"{row[7]:>8.2f} {row[7] / base:>11.2f}")


def convergence():
    mat = preset("cartilage")
    t_end = 600.0  # 0.2 consolidation times

    def final(**kw):
        h = run_relaxation(RelaxationConfig(mat, test="load", load=10.0, t_end=t_end, **kw), progress=False).history
        return np.array([h["top_displacement"][-1], h["bottom_pressure"][-1]])

    print("\nTime-step refinement (mesh 'default'; reference: 640 steps)")
    print(f"{'scheme':>7} {'steps':>6} {'err settlement':>15} {'err pressure':>13} {'order w':>8} {'order p':>8}")
    for scheme in ("euler", "bdf2"):
        ref = final(steps=640, scheme=scheme)
        errs = [np.abs(final(steps=n, scheme=scheme) - ref) for n in (10, 20, 40, 80)]
        for i, n in enumerate((10, 20, 40, 80)):
            o = np.log2(errs[i - 1] / errs[i]) if i else [np.nan, np.nan]
            print(f"{scheme:>7} {n:>6d} {errs[i][0]:>15.3e} {errs[i][1]:>13.3e} {o[0]:>8.2f} {o[1]:>8.2f}")
    print("\nMesh refinement (uniform n_z, 40 BDF2 steps; reference n_z = 64)")
    print(f"{'n_z':>4} {'err settlement':>15} {'err pressure':>13} {'order w':>8} {'order p':>8}")
    ref = final(steps=40, mesh=(1, 64, 1.0))
    errs = [np.abs(final(steps=40, mesh=(1, n, 1.0)) - ref) for n in (4, 8, 16, 32)]
    for i, n in enumerate((4, 8, 16, 32)):
        o = np.log2(errs[i - 1] / errs[i]) if i else [np.nan, np.nan]
        print(f"{n:>4d} {errs[i][0]:>15.3e} {errs[i][1]:>13.3e} {o[0]:>8.2f} {o[1]:>8.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    run_relaxation(RelaxationConfig(preset("cartilage"), mesh="coarse", steps=4, t_end=500.0), progress=False)  # JIT
    timing(1 if args.quick else args.repeat)
    if not args.quick:
        convergence()
    return 0


if __name__ == "__main__":
    sys.exit(main())
