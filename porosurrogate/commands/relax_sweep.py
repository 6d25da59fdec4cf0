"""``porosurrogate relax-sweep``: relaxation time against permeability (paper Fig. 4)."""

from __future__ import annotations

import numpy as np

from ..params import _check
from .common import report, write_json
from .relax import add_relaxation_arguments, material_from_args

NAME = "relax-sweep"
HELP = "relaxation tests over a log-spaced permeability range; time to 90 % relaxation vs kappa (paper Fig. 4)"


def add_arguments(p):
    p.add_argument("--kappa-min", type=float, default=1e-19, help="smallest permeability [m^2] (default 1e-19)")
    p.add_argument("--kappa-max", type=float, default=1e-13, help="largest permeability [m^2] (default 1e-13)")
    p.add_argument("--n", type=int, default=7, help="number of permeabilities (default 7)")
    p.add_argument("--t-end-factor", type=float, default=3.0,
                   help="end time in units of the consolidation time H^2/c of each kappa (default 3)")
    add_relaxation_arguments(p, sweep=True)


def run(args) -> int:
    from ..fom.relaxation import relaxation_sweep

    lo = _check("kappa-min", args.kappa_min, 0.0, None, unit="m^2")
    hi = _check("kappa-max", args.kappa_max, lo, None, unit="m^2 (and > kappa-min)")
    if args.n < 2:
        from ..params import ParameterError

        raise ParameterError(f"n = {args.n} is out of range: allowed integers >= 2")
    kappas = np.logspace(np.log10(lo), np.log10(hi), args.n)
    mat = material_from_args(args)
    sweep = relaxation_sweep(mat, kappas, test=args.test, load=args.load, strain=args.strain, rate=args.rate,
                             steps=args.steps, mesh=args.mesh, solver=args.solver, scheme=args.scheme,
                             t_end_factor=args.t_end_factor, progress=not args.quiet)
    if args.json:
        write_json(args.json, sweep.to_json())
    if args.plot:
        from ..plots import plot_relaxation_sweep

        plot_relaxation_sweep(sweep, args.plot)
    lines = [f"{'kappa [m^2]':>12} {'t90 [s]':>12} {'t90*kappa/eta':>14}"]
    for k, t in zip(sweep.kappas, sweep.t90, strict=True):
        lines.append(f"{k:12.3e} {t:12.4g} {t * k / mat.viscosity:14.5g}")
    spread = np.ptp(sweep.t90 * sweep.kappas) / np.mean(sweep.t90 * sweep.kappas)
    lines.append(f"spread of t90*kappa: {100 * spread:.3g} %")
    report(args, "\n".join(lines))
    return 0
