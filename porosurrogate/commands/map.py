"""``porosurrogate map``: a 2D slice of the design space through the surrogate, as a figure."""

from __future__ import annotations

from ..params import ParameterError
from .common import report, write_json
from .query import add_model_option, load_default

NAME = "map"
HELP = "design-space map: the surrogate's QoI over two parameters, peak pressure contours, uncertainty hatched"


def add_arguments(p):
    add_model_option(p)
    p.add_argument("--x", default="kappa", choices=["kappa", "width", "speed"], help="horizontal axis (default kappa)")
    p.add_argument("--y", default="width", choices=["kappa", "width", "speed"], help="vertical axis (default width)")
    for name, unit in (("kappa", "m^2"), ("width", "m"), ("speed", "rad/s")):
        p.add_argument(f"--{name}", type=float, help=f"value of {name} [{unit}] when it is not an axis "
                                                     "(default: the middle of the design range)")
    p.add_argument("--qoi", default="fluid_load_fraction_bs", help="mapped QoI (default fluid_load_fraction_bs)")
    p.add_argument("--resolution", type=int, default=100, help="grid points per axis (default 100)")
    p.add_argument("--uncertain", type=float, metavar="W",
                   help="hatch where the 95 %% interval is wider than W: absolute for fractions (default 0.1), "
                        "relative to the mean otherwise (default 0.2)")
    p.add_argument("--out", required=True, metavar="MAP.png", help="figure to write (PNG)")
    p.add_argument("--nc", metavar="MAP.nc", help="also write the gridded mean/lower/upper as netCDF (xarray)")
    p.add_argument("--json", metavar="PATH", help="write a summary as JSON; '-' for standard output")
    p.add_argument("--quiet", action="store_true", help="no summary")


def run(args) -> int:
    import numpy as np

    from ..surrogate.maps import design_map, to_xarray

    if not args.out.endswith(".png"):
        raise ParameterError(f"--out {args.out!r} must end in .png")
    if args.nc and not args.nc.endswith(".nc"):
        raise ParameterError(f"--nc {args.nc!r} must end in .nc")
    if args.x == args.y:
        raise ParameterError(f"--x and --y are both {args.x!r}: choose two different parameters")
    third = next(p for p in ("kappa", "width", "speed") if p not in (args.x, args.y))
    for name in ("kappa", "width", "speed"):
        if name != third and getattr(args, name) is not None:
            raise ParameterError(f"--{name} is an axis of the map; give a value only for the third parameter "
                                 f"--{third}")
    model, path = load_default(args.model)
    m = design_map(model, args.x, args.y, args.qoi, fixed=getattr(args, third), resolution=args.resolution,
                   threshold=args.uncertain)
    from ..plots import plot_design_map

    plot_design_map(model, m, args.out)
    if args.nc:
        from .common import atomic_write

        ds = to_xarray(m)
        atomic_write(args.nc, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4"))
    summary = {"model": str(path), "out": args.out, "nc": args.nc, "x": args.x, "y": args.y, third: m["third_value"],
               "qoi": args.qoi, "resolution": args.resolution, "threshold": m["threshold"],
               "threshold_kind": m["threshold_kind"], "range": [float(np.min(m["mean"])), float(np.max(m["mean"]))],
               "uncertain_fraction": float(m["uncertain"].mean()),
               "extrapolation_fraction": float(m["extrapolation"].mean())}
    if args.json:
        write_json(args.json, summary)
    report(args, f"{args.out}: {args.qoi} over {args.x} x {args.y} at {third} = {m['third_value']:.4g} "
                 f"({args.resolution}^2 points); {summary['uncertain_fraction']:.0%} of the map hatched as uncertain, "
                 f"{summary['extrapolation_fraction']:.0%} an extrapolation")
    return 0
