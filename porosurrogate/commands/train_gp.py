"""``porosurrogate train-gp``: fit the Gaussian-process surrogate on a snapshot dataset."""

from __future__ import annotations

import time

from ..params import ParameterError
from .common import report, write_json

NAME = "train-gp"
HELP = "fit the Gaussian-process surrogate of the bearing QoIs on a snapshot dataset and save it (netCDF)"


def add_arguments(p):
    p.add_argument("--dataset", required=True, metavar="TRAIN.nc", help="campaign dataset (porosurrogate generate)")
    p.add_argument("--out", required=True, metavar="MODEL.nc", help="model file to write (netCDF)")
    p.add_argument("--features", default="mobility", choices=["mobility", "log"],
                   help="inputs: mobility = (log10 kappa/Omega, w, log10 Omega), log = (log10 kappa, w, "
                        "log10 Omega), each scaled to [0, 1] by the design bounds (default mobility)")
    p.add_argument("--restarts", type=int, default=5, help="optimiser restarts per QoI (default 5)")
    p.add_argument("--seed", type=int, default=0, help="random state of the restarts (default 0)")
    p.add_argument("--json", metavar="PATH", help="write a summary as JSON; '-' for standard output")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def run(args) -> int:
    from ..snapshots.store import open_dataset
    from ..surrogate import Surrogate

    if not args.out.endswith(".nc"):
        raise ParameterError(f"--out {args.out!r} must end in .nc (the model is a netCDF file)")
    if args.restarts < 0:
        raise ParameterError(f"--restarts {args.restarts} is out of range: allowed >= 0")
    ds = open_dataset(args.dataset)
    t0 = time.perf_counter()
    model = Surrogate(features=args.features, restarts=args.restarts, seed=args.seed,
                      verbose=not args.quiet).fit(ds)
    fit_time = time.perf_counter() - t0
    model.save(args.out)
    summary = {
        "model": model.kind, "out": args.out, "dataset": args.dataset, "mesh_level": model.mesh_level_,
        "n_train": int(len(model.X_)), "n_failed": int(model.failed_inputs_["kappa"].size),
        "features": model.features, "fit_time": fit_time, "transforms": model.transforms_,
        "length_scale": {q: p.length_scale.tolist() for q, p in model.posteriors_.items()},
        "noise": {q: p.noise for q, p in model.posteriors_.items()},
        "log_marginal_likelihood": model.log_marginal_likelihood_,
    }
    if args.json:
        write_json(args.json, summary)
    report(args, f"{args.out}: GP surrogate of {len(model.qoi_names)} QoIs on {summary['n_train']} converged "
                 f"samples ({summary['n_failed']} failed) of {args.dataset}, {model.mesh_level_} mesh, "
                 f"features {model.features}, fitted in {fit_time:.1f} s")
    return 0
