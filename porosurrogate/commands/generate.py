"""``porosurrogate generate``: run a snapshot campaign and write its netCDF dataset."""

from __future__ import annotations

import argparse
import os
import sys

from ..params import MESH_LEVELS, ParameterError, parse_overrides
from .common import add_common_output, add_param_option, add_solver_option, report, write_json

NAME = "generate"
HELP = "run a snapshot campaign of full-order solves over (kappa, width, speed) and write a netCDF dataset"


def add_arguments(p):
    from ..snapshots.design import KINDS
    from ..snapshots.models import MODELS
    from ..surrogate.acquisition import CRITERIA

    p.add_argument("--design", choices=KINDS,
                   help="sobol / lhs (scipy.stats.qmc, seedable), grid (full tensor grid), file (--points CSV); "
                        "required unless --adaptive")
    p.add_argument("--n", metavar="N",
                   help="number of samples (sobol, lhs); points per axis for grid (N or NKxNWxNS)")
    p.add_argument("--points", metavar="CSV", help="CSV with header kappa,width,speed (SI) for --design file")
    p.add_argument("--seed", type=int, default=0, help="random seed of sobol/lhs (default 0)")
    p.add_argument("--skip", type=int, default=0, metavar="K",
                   help="sobol only: start at point K of the sequence, so that --n N --skip K continues a "
                        "campaign of K points with the same --seed (default 0)")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                   help="override a design range in SI units, e.g. kappa=1e-16:1e-13, width=2e-3:7e-3, "
                        "speed=0.1:10 (defaults: kappa 1e-17:1e-12 m^2, width 1.5e-3:8e-3 m, speed 0.1:10 rad/s)")
    p.add_argument("--interference", type=float, default=0.1e-3, help="wall interference [m] (default 1e-4)")
    p.add_argument("--model", default="bearing", metavar="{" + ",".join(MODELS) + "} | MODEL.nc",
                   help="full-order model: the rotating bearing (default) or the cheap confined-compression "
                        "load-relaxation model (kappa, width -> specimen height, speed -> observation time); "
                        "with --adaptive: the surrogate file (train-gp) whose data to extend")
    p.add_argument("--adaptive", action="store_true",
                   help="adaptive sampling: --n bearing solves where --model's --qoi is least certain, in "
                        "batches of --batch (docs/surrogate.md); writes only the new samples")
    p.add_argument("--qoi", nargs="+", default=["fluid_load_fraction_bs"], metavar="NAME",
                   help="with --adaptive: the QoI(s) whose uncertainty chooses the points (default "
                        "fluid_load_fraction_bs; several: each QoI's score normalised and summed)")
    p.add_argument("--criterion", choices=CRITERIA, default="eigf",
                   help="with --adaptive: width = largest 95 %% interval width, ivr = largest reduction of the "
                        "integrated variance over the design box, eigf = largest expected departure from the nearest "
                        "observation (default eigf; docs/surrogate.md)")
    p.add_argument("--batch", type=int, default=8,
                   help="with --adaptive: points proposed and solved at once, then the model is refitted "
                        "(default 8)")
    p.add_argument("--seed-from", nargs="+", default=[], metavar="TRAIN.nc",
                   help="with --adaptive: datasets with fields (the model's training data) whose nearest "
                        "converged state starts each new solve (default: cold start-ups)")
    p.add_argument("--mesh", choices=MESH_LEVELS, default="coarse", help="mesh level (default coarse)")
    p.add_argument("--fields", action=argparse.BooleanOptionalAction, default=True,
                   help="store the displacement and pressure fields with the reference mesh (default yes)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, default=1,
                       help="local worker processes, one BLAS thread each (default 1: in this process)")
    group.add_argument("--dask-workers", type=int, metavar="N", help="start a local dask.distributed cluster of N workers")
    group.add_argument("--scheduler", metavar="ADDR",
                       help="dask.distributed scheduler address (tcp://HOST:PORT); the run folder must be on a "
                            "file system the workers share")
    p.add_argument("--chain-length", type=int, default=6,
                   help="longest continuation chain (one task per chain; default 6)")
    p.add_argument("--run-dir", metavar="DIR", help="folder of per-sample records (default: OUT without .nc + '.run')")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --run-dir, skipping finished samples")
    p.add_argument("--retry-failed", action="store_true",
                   help="with --resume: solve the samples recorded as failed again")
    p.add_argument("--cold-retry", action=argparse.BooleanOptionalAction, default=True,
                   help="retry a failed seeded solve from a cold start-up (default yes)")
    p.add_argument("--sample-timeout", type=float, metavar="SECONDS",
                   help="time budget of one sample (seeded attempt and path retry, which end by half of it "
                        "when a cold retry follows, + cold retry); a solve over it is recorded as failed "
                        "(default: unlimited)")
    p.add_argument("--out", required=True, metavar="FILE.nc", help="the dataset to write (netCDF4)")
    add_param_option(p)
    add_solver_option(p)
    add_common_output(p)


def _design(args):
    from ..snapshots import design as dz

    bounds = dz.parse_bounds(args.bounds)
    if args.skip and args.design != "sobol":
        raise ParameterError(f"--skip {args.skip} is only used with --design sobol")
    if args.design == "file":
        if args.n is not None:
            raise ParameterError("--n is not used with --design file (the points come from --points)")
        return dz.from_csv(args.points, bounds) if args.points else dz.make_design("file")
    if args.n is None:
        raise ParameterError(f"--design {args.design} needs --n")
    if args.design == "grid":
        return dz.grid(dz.parse_grid_n(args.n), bounds)
    try:
        n = int(args.n)
    except ValueError:
        raise ParameterError(f"--n {args.n!r} is not an integer") from None
    return dz.make_design(args.design, n, bounds, args.seed, skip=args.skip)


def _check_options(args) -> None:
    from ..snapshots.models import MODELS

    for flag in ("workers", "dask_workers", "chain_length", "batch"):
        v = getattr(args, flag)
        if v is not None and v < 1:
            raise ParameterError(f"--{flag.replace('_', '-')} {v} is out of range: allowed integers >= 1")
    if args.adaptive:
        if args.design is not None:
            raise ParameterError("--design is not used with --adaptive (the model chooses the points)")
        for flag in ("points", "skip", "dask_workers", "scheduler", "param"):
            if getattr(args, flag):
                raise ParameterError(f"--{flag.replace('_', '-')} is not used with --adaptive")
        if not args.model.endswith(".nc"):
            raise ParameterError(f"--model {args.model!r}: with --adaptive give the surrogate file (MODEL.nc)")
    else:
        if args.design is None:
            raise ParameterError("--design is required (or --adaptive)")
        if args.model not in MODELS:
            raise ParameterError(f"--model {args.model!r} is unknown: allowed {', '.join(MODELS)} "
                                 f"(a model file only with --adaptive)")
        if args.seed_from:
            raise ParameterError("--seed-from is only used with --adaptive")


def _run_adaptive(args, run_dir: str) -> int:
    from ..snapshots.adaptive import run_adaptive
    from ..snapshots.models import make_model
    from ..snapshots.store import open_dataset, summary
    from ..validate import load_model

    try:
        n = int(args.n)
    except (TypeError, ValueError):
        raise ParameterError(f"--adaptive needs --n N, an integer (got {args.n!r})") from None
    surrogate = load_model(args.model, kinds=("gp", "gp-mf"))
    model = make_model("bearing", mesh=args.mesh, solver=args.solver)
    seeds = [open_dataset(p) for p in args.seed_from]
    ds, _, log = run_adaptive(surrogate, model, n, args.out, qoi=args.qoi, batch=args.batch, seed_datasets=seeds,
                              criterion=args.criterion,
                              run_dir=run_dir, resume=args.resume, workers=args.workers,
                              sample_timeout=args.sample_timeout, fields=args.fields, progress=not args.quiet,
                              interference=float(args.interference), refit_last=False)
    info = summary(ds, args.out)
    if args.json:
        write_json(args.json, {"adaptive": {"model": args.model, "qoi": args.qoi, "criterion": args.criterion,
                                            "batch": args.batch,
                                            "batches": log}, "dataset": info})
    report(args, f"{args.out}: {info['ok']} of {info['samples']} adaptive samples ok, {info['failed']} failed; "
                 f"run folder {run_dir}")
    for f in info["failures"]:
        report(args, f"  sample {f['sample']}: {f['message']}")
    return 0


def run(args) -> int:
    from ..snapshots import campaign, store
    from ..snapshots.models import make_model

    if not args.out.endswith(".nc"):
        raise ParameterError(f"--out {args.out!r} must end in .nc (netCDF4)")
    _check_options(args)
    run_dir = args.run_dir or (os.path.splitext(args.out)[0] + ".run")
    if args.adaptive:
        return _run_adaptive(args, run_dir)
    design = _design(args)
    design.interference = float(args.interference)
    if not design.interference > 0:
        raise ParameterError(f"--interference {args.interference:g} is out of range: allowed (0, inf) m")
    material = parse_overrides(args.param)
    if "kappa" in material:
        raise ParameterError("--param kappa is not allowed here: kappa is a design parameter (use --bounds)")
    model = make_model(args.model, mesh=args.mesh, solver=args.solver, material=material)
    if args.scheduler:
        opts = dict(executor="dask", scheduler=args.scheduler)
    elif args.dask_workers:
        opts = dict(executor="dask", workers=args.dask_workers)
    else:
        opts = dict(executor="pool" if args.workers > 1 else "serial", workers=args.workers)
    try:
        rep = campaign.run_campaign(design, model, run_dir, fields=args.fields, resume=args.resume,
                                    chain_length=args.chain_length, progress=not args.quiet,
                                    retry_failed=args.retry_failed, cold_retry=args.cold_retry,
                                    sample_timeout=args.sample_timeout, **opts)
    except campaign.CampaignError as exc:
        print(f"porosurrogate generate: error: {exc}", file=sys.stderr)
        return 1
    ds = store.combine(run_dir, args.out)
    info = store.summary(ds, args.out)
    if args.json:
        write_json(args.json, {"campaign": rep.to_dict(), "dataset": info})
    report(args, f"{args.out}: {info['ok']} of {info['samples']} samples ok, {info['failed']} failed "
                 f"({rep.solved_now} solved now, {rep.wall_time:.1f} s, {rep.executor} x {rep.workers}); "
                 f"run folder {run_dir}")
    for f in info["failures"]:
        report(args, f"  sample {f['sample']}: {f['message']}")
    return 0
