"""``porosurrogate train-gp``: fit the Gaussian-process surrogate on a snapshot dataset."""

from __future__ import annotations

import time

from ..params import ParameterError
from .common import report, write_json

NAME = "train-gp"
HELP = "fit the Gaussian-process surrogate of the bearing QoIs on a snapshot dataset and save it (netCDF)"


def add_arguments(p):
    p.add_argument("--dataset", required=True, nargs="+", metavar="TRAIN.nc",
                   help="campaign dataset(s) of one mesh level (porosurrogate generate); several are merged")
    p.add_argument("--high-fidelity", nargs="+", metavar="HIGH.nc",
                   help="dataset(s) of a finer mesh level: fit the multi-fidelity (co-kriging) model, whose "
                        "answers are calibrated to that level")
    p.add_argument("--out", required=True, metavar="MODEL.nc", help="model file to write (netCDF)")
    p.add_argument("--features", default="auto", choices=["auto", "mobility", "log", "drainage"],
                   help="inputs: mobility = (log10 kappa/Omega, w, log10 Omega), log = (log10 kappa, w, "
                        "log10 Omega), drainage = (log10 kappa/(Omega w^2), w, log10 Omega), each scaled to "
                        "[0, 1] by the design bounds; auto (default) = per QoI the set of largest log "
                        "marginal likelihood")
    p.add_argument("--restarts", type=int, default=5, help="optimiser restarts per QoI (default 5)")
    p.add_argument("--seed", type=int, default=0, help="random state of the restarts (default 0)")
    p.add_argument("--json", metavar="PATH", help="write a summary as JSON; '-' for standard output")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def run(args) -> int:
    from ..snapshots.store import open_dataset
    from ..surrogate import MultiFidelitySurrogate, Surrogate
    from ..surrogate.gp import merge

    if not args.out.endswith(".nc"):
        raise ParameterError(f"--out {args.out!r} must end in .nc (the model is a netCDF file)")
    if args.restarts < 0:
        raise ParameterError(f"--restarts {args.restarts} is out of range: allowed >= 0")
    ds = merge([open_dataset(p) for p in args.dataset])
    settings = dict(features=args.features, restarts=args.restarts, seed=args.seed, verbose=not args.quiet)
    t0 = time.perf_counter()
    if args.high_fidelity:
        high = merge([open_dataset(p) for p in args.high_fidelity])
        model = MultiFidelitySurrogate(**settings).fit(ds, high)
    else:
        model = Surrogate(**settings).fit(ds)
    fit_time = time.perf_counter() - t0
    model.save(args.out)
    summary = {
        "model": model.kind, "out": args.out, "dataset": args.dataset, "high_fidelity": args.high_fidelity,
        "mesh_level": model.mesh_level_,
        "n_train": model.n_train, "n_failed": int(model.failed_inputs_["kappa"].size),
        "features": model.features_, "fit_time": fit_time, "transforms": model.transforms_,
        "length_scale": {q: p.length_scale.tolist() for q, p in model.posteriors_.items()},
        "noise": {q: p.noise for q, p in model.posteriors_.items()},
        "variance_scale": model.variance_scale_,
        "log_marginal_likelihood": model.log_marginal_likelihood_,
        "feature_log_marginal_likelihood": getattr(model, "feature_log_marginal_likelihood_", None),
        "peak_pressure_gate": None if model.peak_gate_ is None else {
            "n_backing": int(model.peak_gate_.on_backing.sum()), "n_contact": int((~model.peak_gate_.on_backing).sum()),
            "features": model.peak_gate_.features, "log_marginal_likelihood": model.peak_gate_.log_marginal_likelihood,
            "variance_scale": model.peak_gate_.variance_scale},
    }
    if args.high_fidelity:
        summary["rho"] = model.rho_
        summary["low_mesh_level"] = model.low_mesh_level_
    if args.json:
        write_json(args.json, summary)
    level = (f"{model.low_mesh_level_} + {model.mesh_level_} mesh (calibrated to {model.mesh_level_})"
             if args.high_fidelity else f"{model.mesh_level_} mesh")
    report(args, f"{args.out}: {model.kind} surrogate of {len(model.qoi_names)} QoIs on {summary['n_train']} "
                 f"converged samples ({summary['n_failed']} failed), {level}, features {model.features}, "
                 f"fitted in {fit_time:.1f} s")
    return 0
