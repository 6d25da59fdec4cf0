"""``porosurrogate query``: the surrogate's answer at one or more design points, in milliseconds.

Imports numpy and netCDF4 only (the finite-element stack, scikit-learn, xarray, numba and
dask stay unloaded), so a query answers from a fresh shell in about a second."""

from __future__ import annotations

import sys

from ..params import ParameterError
from .common import report, write_json

NAME = "query"
HELP = "answer from the Gaussian-process surrogate: loads, load fractions, peak pressure with 95 % intervals"


def add_model_option(p, what: str = "surrogate file (train-gp)"):
    p.add_argument("--model", metavar="MODEL.nc",
                   help=f"{what}; default: the shipped multi-fidelity surrogate, calibrated to the default mesh")


def add_arguments(p):
    add_model_option(p)
    p.add_argument("--kappa", type=float, help="intrinsic permeability [m^2]")
    p.add_argument("--width", type=float, help="full bearing width [m]")
    p.add_argument("--speed", type=float, help="rotation speed Omega [rad/s]")
    p.add_argument("--points", metavar="CSV", help="CSV with header kappa,width,speed (SI) for a batch")
    p.add_argument("--qoi", action="append", metavar="NAME", help="report only this QoI (repeatable)")
    p.add_argument("--json", metavar="PATH", help="write the answer as JSON (SI units); '-' for standard output")
    p.add_argument("--quiet", action="store_true", help="no table (warnings still go to standard error)")


def load_default(path):
    """The surrogate at ``path``, or the shipped one."""
    from ..surrogate import DEFAULT_MODEL
    from ..surrogate.io import load_surrogate

    return load_surrogate(path or DEFAULT_MODEL), (path or DEFAULT_MODEL)


def check_point(kappa, width, speed):
    """One-line errors for a design point given on the command line."""
    from ..snapshots.design import check_value

    for name, v in (("kappa", kappa), ("width", width), ("speed", speed)):
        if v is None:
            raise ParameterError(f"--{name} is required (or give --points CSV)")
        check_value(name, v)


def _table(model, path, points) -> str:
    low = (f" and {model.low_.n_train} of the {model.low_mesh_level_} mesh" if model.kind == "gp-mf" else "")
    lines = [f"{path}: {model.kind} surrogate, answers calibrated to the {model.mesh_level_} mesh "
             f"({model.n_train} training samples at that level{low})"]
    for pt in points:
        lines.append(f"kappa = {pt['kappa']:.4g} m^2, width = {pt['width']:.4g} m, speed = {pt['speed']:.4g} rad/s"
                     + ("   [EXTRAPOLATION]" if pt["extrapolation"] else ""))
        lines.append(f"  {'QoI':<24} {'mean':>11}   {'95 % interval':<25} units")
        for q, v in pt["qoi"].items():
            lo = "-inf" if v["lower95"] is None else f"{v['lower95']:.4g}"
            hi = "inf" if v["upper95"] is None else f"{v['upper95']:.4g}"
            lines.append(f"  {q:<24} {v['mean']:>11.4g}   [{lo}, {hi}]".ljust(64) + f" {v['units']}")
    return "\n".join(lines)


def _finite_or_none(x: float):
    import math

    return float(x) if math.isfinite(x) else None


def run(args) -> int:
    import numpy as np

    if args.points:
        if any(v is not None for v in (args.kappa, args.width, args.speed)):
            raise ParameterError("give either --points CSV or --kappa/--width/--speed, not both")
        from ..snapshots.design import from_csv

        d = from_csv(args.points)
        k, w, s = (np.asarray(getattr(d, n), float) for n in ("kappa", "width", "speed"))
    else:
        check_point(args.kappa, args.width, args.speed)
        k, w, s = (np.array([v]) for v in (args.kappa, args.width, args.speed))
    model, path = load_default(args.model)
    qois = args.qoi or model.qoi_names
    for q in qois:
        if q not in model.qoi_names:
            raise ParameterError(f"unknown QoI {q!r}: expected one of {', '.join(model.qoi_names)}")
    pred = model.predict(k, w, s, qois, warn=False)  # the extrapolation reasons are reported below
    reasons = model.extrapolation_reasons(k, w, s)
    points = []
    for i in range(k.size):
        if reasons[i]:
            print(f"porosurrogate query: warning: kappa = {k[i]:.4g} m^2, width = {w[i]:.4g} m, speed = "
                  f"{s[i]:.4g} rad/s is {reasons[i]}: the answer is an extrapolation", file=sys.stderr)
        points.append({
            "kappa": float(k[i]), "width": float(w[i]), "speed": float(s[i]), "extrapolation": bool(reasons[i]),
            "qoi": {q: {b: _finite_or_none(pred[q][b][i]) for b in ("mean", "median", "lower95", "upper95")}
                    | {"units": model.units_[q]} for q in qois},
        })
    info = {"path": str(path), "kind": model.kind, "mesh_level": model.mesh_level_,
            "calibrated_to": f"{model.mesh_level_} mesh", "n_train": model.n_train,
            "fom_source_sha256": model.fom_source_sha256_}
    if model.kind == "gp-mf":
        info.update(low_mesh_level=model.low_mesh_level_, n_train_low=model.low_.n_train)
    out = {"model": info,
           "points": points}
    if args.json:
        write_json(args.json, out)
    report(args, _table(model, path, points))
    return 0
