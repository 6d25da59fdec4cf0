"""``porosurrogate bearing``: one steady rotating-bearing solve (paper Figs. 6 and 8)."""

from __future__ import annotations


import math

from ..params import BearingGeometry, ParameterError, _check, parse_overrides, preset
from .common import add_common_output, add_param_option, add_solver_option, report, write_json

NAME = "bearing"
HELP = "steady rotating poroelastic bearing in lubricated contact (Reynolds film + penalty contact)"


def add_geometry_arguments(p, sweep: bool = False):
    if sweep:
        p.add_argument("--width", default="3.5e-3",
                       help="full bearing width(s) [m], comma separated (default 3.5e-3)")
    else:
        p.add_argument("--width", type=float, default=3.5e-3, help="full bearing width [m] (default 3.5e-3)")
    p.add_argument("--speed", type=float, default=1.0, help="rotation speed Omega [rad/s] (default 1)")
    p.add_argument("--interference", type=float, default=0.1e-3, help="interference delta [m] (default 1e-4)")
    p.add_argument("--mesh", default="coarse", help="mesh level: coarse, default or fine (default coarse)")
    add_param_option(p)
    add_solver_option(p)


def add_arguments(p):
    p.add_argument("--kappa", type=float, required=True, help="intrinsic permeability [m^2]")
    add_geometry_arguments(p)
    p.add_argument("--vtu", metavar="PATH", help="write the fields (u, p, J, von Mises, gap, film pressure) as VTU")
    add_common_output(p, plot="centre-plane p and von Mises stress near the contact, backing-surface p and solid stress")


def material_and_geometry(kappa, args, width):
    """Validated material (preset "bearing" with --param overrides) and geometry."""
    from ..params import check_mesh_level

    if kappa is None or not (isinstance(kappa, float) and math.isfinite(kappa)) or kappa <= 0:
        raise ParameterError(f"kappa = {kappa} is out of range: allowed (0, inf) m^2")
    check_mesh_level(args.mesh)
    _check("speed", args.speed, 0.0, None, unit="rad/s")
    _check("interference", args.interference, 0.0, None, unit="m")
    overrides = parse_overrides(args.param)
    overrides["kappa"] = kappa
    mat = preset("bearing", **overrides)
    geo = BearingGeometry(width=width, speed=args.speed, interference=args.interference)
    return mat, geo


def run(args) -> int:
    from ..fom.bearing import solve_bearing

    mat, geo = material_and_geometry(args.kappa, args, args.width)
    sol = solve_bearing(mat, geo, mesh=args.mesh, solver=args.solver, progress=not args.quiet)
    if args.json:
        write_json(args.json, sol.to_json())
    if args.vtu:
        from ..fom.bearing_plots import write_vtu

        write_vtu(sol, args.vtu)
    if args.plot:
        from ..fom.bearing_plots import plot_solution

        plot_solution(sol, args.plot)
    q, st = sol.qoi, sol.stats
    report(args, (
        f"bearing kappa={mat.kappa:.3g} m^2 width={geo.width * 1e3:.3g} mm speed={geo.speed:g} rad/s "
        f"mesh={args.mesh} ({sol.mesh_info['dofs']} DOFs)\n"
        f"  loads [N]: BS fluid {q['fluid_load_bs']:.4g} solid {q['solid_load_bs']:.4g}; "
        f"LS fluid {q['fluid_load_ls']:.4g} solid {q['solid_load_ls']:.4g}\n"
        f"  fluid load fraction BS {q['fluid_load_fraction_bs']:.3f} LS {q['fluid_load_fraction_ls']:.3f}; "
        f"peak p {q['peak_pressure']:.4g} Pa, min p {q['min_pressure']:.4g} Pa, min gap {q['min_gap']:.3g} m\n"
        f"  force balance residual {q['force_balance_residual']:.2e}; {st['newton_iterations']} Newton iterations, "
        f"{st['continuation_steps']} continuation steps, {st['wall_time']:.1f} s"
    ))
    return 0
