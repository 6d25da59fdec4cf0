"""``porosurrogate rom``: one reduced-model solve of the bearing (docs/rom.md)."""

from __future__ import annotations

from .common import report, write_json

NAME = "rom"
HELP = "solve the bearing with a trained reduced model (QoIs, fields, error indicator)"


def add_arguments(p):
    p.add_argument("--model", required=True, metavar="ROM.nc", help="reduced model file (porosurrogate train-rom)")
    p.add_argument("--kappa", type=float, required=True, help="intrinsic permeability [m^2]")
    p.add_argument("--width", type=float, required=True, help="full bearing width [m]")
    p.add_argument("--speed", type=float, required=True, help="rotation speed Omega [rad/s]")
    p.add_argument("--vtu", metavar="PATH", help="write the reconstructed fields as the full model's VTU")
    p.add_argument("--check", action="store_true",
                   help="also the full model's residual norm at the reconstructed state (builds the full model)")
    p.add_argument("--json", metavar="PATH", help="write the result as JSON (SI units); '-' for standard output")
    p.add_argument("--quiet", action="store_true", help="no summary")


def run(args) -> int:
    from ..rom.io import load_rom

    rom = load_rom(args.model)
    sol = rom.solve(args.kappa, args.width, args.speed, check=args.check)
    answering = sol.model  # this model, or the member of a clustered model that answered
    out = {**sol.qoi, "online_time": sol.online_time, "reduced_dimension": answering.reduced_dimension,
           "sampled_elements": answering.sampled_elements, "error_indicator": sol.error_indicator,
           "indicators": sol.indicators,
           "online_time_split": sol.timing, "newton_iterations": sol.newton["iterations"],
           "newton_history": sol.newton["history"], "start_sample": sol.start_sample, "params": sol.params}
    if sol.cluster is not None:
        out["cluster"] = sol.cluster
    if sol.full_residual is not None:
        out["full_residual"] = sol.full_residual
    if args.json:
        write_json(args.json, {"qoi": dict(sol.qoi), **out})
    if args.vtu:
        from types import SimpleNamespace

        from ..fom.bearing_plots import write_vtu

        p = sol.params
        fm = answering.full_model(p["width"], p["speed"], p["kappa"])
        x = sol.state()
        f = sol.fields()
        write_vtu(SimpleNamespace(model=fm, x=x, fields=lambda: f), args.vtu)
    q = sol.qoi
    report(args, (
        f"reduced bearing kappa={args.kappa:.3g} m^2 width={args.width * 1e3:.3g} mm speed={args.speed:g} rad/s "
        f"({answering.reduced_dimension} modes, {answering.sampled_elements['cells']} sampled cells)\n"
        f"  loads [N]: BS fluid {q['fluid_load_bs']:.4g} solid {q['solid_load_bs']:.4g}; "
        f"LS fluid {q['fluid_load_ls']:.4g} solid {q['solid_load_ls']:.4g}\n"
        f"  fluid load fraction BS {q['fluid_load_fraction_bs']:.3f} LS {q['fluid_load_fraction_ls']:.3f}; "
        f"peak p {q['peak_pressure']:.4g} Pa, min gap {q['min_gap']:.3g} m\n"
        f"  online {sol.online_time * 1e3:.1f} ms, {sol.newton['iterations']} reduced Newton iterations, "
        f"error indicator {sol.error_indicator:.2e} (estimated relative p error)"
        + (f", full residual {sol.full_residual:.2e}" if sol.full_residual is not None else "")))
    return 0
