"""Benchmark: the ECSW fit (the sparse NNLS of rom/ecsw.py) on a real system, against an earlier
revision of the same function run in the same process.

    python bench/ecsw_fit.py [--dataset datasets/bearing_train.nc] [--cluster 0] \
        [--tol 1e-2,3e-3,1e-3] [--baseline-rev c815b3b] [--repeat 1]

The system is the one ``train-rom --clusters 8`` fits for one member: the element contributions
of the cells at the K = 48 training states nearest to k-means centre ``--cluster`` (seed 0) and
their perturbed states, K + K modes (8928 rows by 7440 cells on the coarse mesh).  The
baseline is ``porosurrogate/rom/ecsw.py`` as it was at git revision ``--baseline-rev``, loaded
from the repository's history (the default is the last revision that fitted on G itself, before
the normal equations; the current code's time includes forming them from G).  Both
run with the process's BLAS threads; the table gives the cells, the residual reached and the
median time of each, and their ratio (time of the baseline / time of the current code).  A
1500 x 1500 matmul is timed first as a probe of the host's speed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import types

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class _System(Exception):
    pass


def member_system(dataset: str, cluster: int):
    """(G, b) of the ECSW fit of cluster ``cluster``'s member model (8 clusters of 48): the row
    blocks that training adds to its normal equations, stacked."""
    import porosurrogate.rom.train as train
    from porosurrogate.rom.clustered import cluster_layout
    from porosurrogate.rom.model import scaled_parameters
    from porosurrogate.snapshots.store import open_dataset

    ds = open_dataset(dataset)
    ok, *_ = train._training_samples(ds, False)
    k, w, om = (np.asarray(ds[v].values, float)[ok] for v in ("kappa", "width", "speed"))
    raw = scaled_parameters(k, w, om, (np.zeros(3), np.ones(3)))
    z = scaled_parameters(k, w, om, (raw.min(axis=0), raw.max(axis=0)))
    _, near = cluster_layout(z, 8, 48, 0)
    rows, rhs = [], []

    class Recorded(train.NormalEquations):
        def add_rows(self, G_rows, b_rows):
            rows.append(np.array(G_rows))
            rhs.append(np.array(b_rows))

    def stop(*args, **kw):
        raise _System

    saved = train.NormalEquations, train.nnls_gram
    train.NormalEquations, train.nnls_gram = Recorded, stop
    try:
        train.train_rom(ds, indices=np.sort(ok[near[cluster]]), progress=False, tol=None, size=(48, 48))
    except _System:
        pass
    finally:
        train.NormalEquations, train.nnls_gram = saved
    return np.vstack(rows), np.concatenate(rhs)


def baseline_function(rev: str):
    """``nnls_tolerance`` of porosurrogate/rom/ecsw.py at git revision ``rev``."""
    src = subprocess.run(["git", "-C", ROOT, "show", f"{rev}:porosurrogate/rom/ecsw.py"], check=True,
                         capture_output=True, text=True).stdout
    mod = types.ModuleType("ecsw_baseline")
    src = src.replace("@njit(cache=True)", "@njit")  # numba caches compiled code only for a file on disk
    exec(compile(src, f"ecsw.py@{rev}", "exec"), mod.__dict__)
    return mod.nnls_tolerance


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default=os.path.join(ROOT, "datasets", "bearing_train.nc"))
    ap.add_argument("--cluster", type=int, default=0)
    ap.add_argument("--tol", default="1e-2,3e-3,1e-3")
    ap.add_argument("--baseline-rev", default="c815b3b")
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args(argv)
    from porosurrogate.rom.ecsw import nnls_tolerance

    x = np.random.default_rng(0).random((1500, 1500))
    t = time.perf_counter()
    x @ x
    print(f"host probe: 1500^2 matmul {time.perf_counter() - t:.3f} s")
    t = time.perf_counter()
    G, b = member_system(a.dataset, a.cluster)
    print(f"system of cluster {a.cluster}: {G.shape[0]} rows x {G.shape[1]} cells ({time.perf_counter() - t:.0f} s)")
    fits = {"current": nnls_tolerance, f"baseline {a.baseline_rev}": baseline_function(a.baseline_rev)}
    print(f"| tol | code | cells | residual | time (median of {a.repeat}) | baseline / current |")
    print("|---|---|---|---|---|---|")
    for tol in (float(v) for v in a.tol.split(",")):
        times = {}
        for name, fit in fits.items():
            runs = []
            for _ in range(a.repeat):
                t = time.perf_counter()
                xi, rel = fit(G, b, tol)
                runs.append(time.perf_counter() - t)
            times[name] = float(np.median(runs))
            ratio = times[f"baseline {a.baseline_rev}"] / times["current"] if len(times) == 2 else float("nan")
            print(f"| {tol:g} | {name} | {np.count_nonzero(xi)} | {rel:.3e} | {times[name]:.1f} s | "
                  f"{'' if len(times) == 1 else f'{ratio:.2f}'} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
