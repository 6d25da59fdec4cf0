"""``porosurrogate relax``: one confined-compression relaxation test (paper Fig. 3)."""

from __future__ import annotations


from ..params import PRESETS, ParameterError, parse_overrides, preset
from .common import add_common_output, add_param_option, add_solver_option, report, write_json

NAME = "relax"
HELP = "displacement- or load-relaxation of a confined poroelastic cube (paper Fig. 3)"


def add_relaxation_arguments(p, sweep: bool = False):
    p.add_argument("--test", choices=["displacement", "load"], default="load" if sweep else "displacement",
                   help="displacement-relaxation (ramp then hold) or load-relaxation (step traction)")
    p.add_argument("--preset", default="cartilage", help=f"material preset ({', '.join(PRESETS)})")
    if not sweep:
        p.add_argument("--kappa", type=float, help="intrinsic permeability [m^2] (default: the preset's)")
    p.add_argument("--load", type=float, default=10e3, help="step traction of the load test [Pa] (default 10e3)")
    p.add_argument("--strain", type=float, default=0.1, help="compression of the displacement test (default 0.1)")
    p.add_argument("--rate", type=float, default=0.25e-6, help="piston speed of the ramp [m/s] (default 0.25e-6)")
    if not sweep:
        p.add_argument("--t-end", type=float, default=7000.0, help="end time [s] (default 7000)")
    p.add_argument("--steps", type=int, default=120, help="number of time steps (default 120)")
    p.add_argument("--scheme", choices=["bdf2", "euler"], default="bdf2",
                   help="time integration: variable-step BDF2 (default) or backward Euler")
    p.add_argument("--mesh", choices=["coarse", "default", "fine"], default="default", help="mesh level")
    add_param_option(p)
    add_solver_option(p)
    add_common_output(p, plot="settlement and bottom pressure against time per kappa (paper Fig. 4)" if sweep
                      else "pressure, solid stress and settlement against time (paper Fig. 3)")


def material_from_args(args, **extra):
    overrides = parse_overrides(args.param)
    overrides.update({k: v for k, v in extra.items() if v is not None})
    if args.preset not in PRESETS:
        raise ParameterError(f"preset = {args.preset!r} is unknown: allowed {', '.join(PRESETS)}")
    return preset(args.preset, **overrides)


def add_arguments(p):
    add_relaxation_arguments(p)


def run(args) -> int:
    from ..fom.relaxation import RelaxationConfig, run_relaxation

    mat = material_from_args(args, kappa=args.kappa)
    cfg = RelaxationConfig(mat, test=args.test, load=args.load, strain=args.strain, rate=args.rate,
                           t_end=args.t_end, steps=args.steps, mesh=args.mesh, solver=args.solver,
                           scheme=args.scheme)
    res = run_relaxation(cfg, progress=not args.quiet)
    if args.json:
        write_json(args.json, res.to_json())
    if args.plot:
        from ..plots import plot_relaxation

        plot_relaxation(res, args.plot)
    h = res.history
    report(args, (
        f"{cfg.test}-relaxation: {res.dofs} DOFs, {len(h['time']) - 1} steps, {res.stats.iterations} Newton "
        f"iterations, {res.wall_time:.2f} s ({res.solver})\n"
        f"  final: settlement {h['top_displacement'][-1] * 1e6:.4g} um, bottom pressure "
        f"{h['bottom_pressure'][-1] / 1e3:.4g} kPa (peak {h['bottom_pressure'].max() / 1e3:.4g} kPa), "
        f"solid stress top/bottom {h['top_solid_stress'][-1] / 1e3:.4g}/{h['bottom_solid_stress'][-1] / 1e3:.4g} kPa"
    ))
    return 0
