"""Campaign throughput: samples per hour with 1 and 2 local worker processes.

    python bench/campaign.py            # confined-compression FOM, mesh "default", 24 samples (pool start-up amortised)
    python bench/campaign.py --model bearing --n 8 --bounds kappa=1e-14:1e-12

The default model has the same cost for every sample, so the ratio measures the
runner, not the load balance of a design; the bearing's cost varies a lot between
samples (cold start-up, low kappa), so its ratio also depends on the chains.
Both runs use the process-pool executor (one BLAS thread per worker) on the same
design, from process start-up to the last sample written, so pool start-up is
counted against both.  The load average before each run is printed: on a shared
machine other jobs take cores away and the ratio says so.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time


def main(argv=None) -> int:
    from porosurrogate.snapshots import campaign, store
    from porosurrogate.snapshots.design import sobol
    from porosurrogate.snapshots.models import MODELS, make_model

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", choices=list(MODELS), default="confined-compression",
                   help="full-order model (default confined-compression)")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI", help="design bounds (SI)")
    p.add_argument("--mesh", default=None, help="mesh level (default: coarse for the bearing, default for the cube)")
    p.add_argument("--n", type=int, default=None, help="samples (default 8 bearing, 24 cube)")
    p.add_argument("--steps", type=int, default=6, help="time steps of the confined-compression model")
    p.add_argument("--chain-length", type=int, default=None, help="default: n/4 (four equal chains)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    args = p.parse_args(argv)

    from porosurrogate.snapshots.design import parse_bounds

    name = args.model
    if name == "bearing":
        model = make_model(name, mesh=args.mesh or "coarse")
        n = args.n or 8
    else:
        model = make_model(name, mesh=args.mesh or "default", steps=args.steps)
        n = args.n or 24
    chain_length = args.chain_length or max(1, n // 4)
    design = sobol(n, bounds=parse_bounds(args.bounds), seed=args.seed)
    rows = []
    work = tempfile.mkdtemp(prefix="bench-campaign-")
    try:
        for workers in (1, 2):
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            rep = campaign.run_campaign(design, model, os.path.join(work, f"w{workers}"), executor="pool",
                                        workers=workers, fields=True, chain_length=chain_length, progress=False)
            wall = time.perf_counter() - t0
            run = os.path.join(work, f"w{workers}")
            solve = sum(store.read_sample(p)["wall_time"] for p in store.finished_samples(run).values())
            rows.append({"workers": workers, "samples": n, "ok": rep.ok, "wall_time_s": wall,
                         "samples_per_hour": 3600.0 * n / wall, "load_average_before": load,
                         "mean_solve_s": solve / n, "runner_efficiency": solve / (workers * wall)})
    finally:
        shutil.rmtree(work, ignore_errors=True)
    ratio = rows[1]["samples_per_hour"] / rows[0]["samples_per_hour"]
    print(f"model {model.name}, mesh {model.mesh}, {n} samples, chains of <= {chain_length}, "
          f"{os.cpu_count()} cores")
    print(f"{'workers':>7} {'ok':>4} {'wall [s]':>9} {'samples/h':>10} {'solve [s]':>10} {'busy':>6} {'load avg':>9}")
    for r in rows:
        print(f"{r['workers']:>7} {r['ok']:>4} {r['wall_time_s']:>9.1f} {r['samples_per_hour']:>10.0f} "
              f"{r['mean_solve_s']:>10.2f} {r['runner_efficiency']:>6.2f} {r['load_average_before']:>9.2f}")
    print("solve: mean wall time of one solve inside a worker; busy: sum of solve times / (workers x wall),\n"
          "the fraction of the campaign the workers spent solving (runner overhead = 1 - busy).  Solve times\n"
          "that grow with the number of workers mean the cores are shared with other jobs.")
    print(f"speed-up 2 workers / 1 worker: {ratio:.2f}x (goal >= 1.7x on 2 idle cores)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"model": model.name, "mesh": model.mesh, "rows": rows, "ratio": ratio}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
