"""``porosurrogate sweep``: bearing permeability sweep, one continuation chain per width (Figs. 5, 7)."""

from __future__ import annotations

import math

import numpy as np

from ..params import ParameterError, _check
from .bearing import add_geometry_arguments, material_and_geometry
from .common import add_common_output, report, write_json

NAME = "sweep"
HELP = "bearing loads against permeability for one or more widths (paper Figs. 5 and 7)"


def add_arguments(p):
    p.add_argument("--kappa-min", type=float, default=1e-16, help="smallest permeability [m^2] (default 1e-16)")
    p.add_argument("--kappa-max", type=float, default=1e-13, help="largest permeability [m^2] (default 1e-13)")
    p.add_argument("--n", type=int, default=7, help="number of log-spaced permeabilities (default 7)")
    add_geometry_arguments(p, sweep=True)
    add_common_output(p, plot="loads against kappa (paper Fig. 5) and fluid/solid ratio against kappa per width (Fig. 7d)")


def parse_widths(text: str) -> list[float]:
    out = []
    for item in str(text).split(","):
        try:
            out.append(float(item))
        except ValueError:
            raise ParameterError(f"--width {item!r} is not a number") from None
    return out


def run(args) -> int:
    """Chains descend in kappa, each solve seeded by the last converged one.  A point that does
    not converge is recorded per chain ("failures") and the chain goes on from the last
    converged state (below a limit point the next point may be reachable in one jump,
    docs/theory.md); the converged points are written and plotted, and any failure is
    reported as a solver failure (exit status 1)."""
    from ..fom.bearing import solve_bearing
    from ..fom.newton import ConvergenceError

    for name in ("kappa_min", "kappa_max"):
        v = getattr(args, name)
        if not math.isfinite(v) or v <= 0:
            raise ParameterError(f"{name.replace('_', '-')} = {v} is out of range: allowed (0, inf) m^2")
    if args.kappa_max < args.kappa_min:
        raise ParameterError(f"kappa-max = {args.kappa_max:g} must be >= kappa-min = {args.kappa_min:g}")
    if args.n < 1 or (args.n == 1 and args.kappa_max != args.kappa_min):
        _check("n", args.n, 2 if args.kappa_max != args.kappa_min else 1, None, low_open=False)
    widths = parse_widths(args.width)
    kappas = np.logspace(math.log10(args.kappa_max), math.log10(args.kappa_min), args.n)  # descending chain
    setups = [material_and_geometry(float(kappas[0]), args, w) for w in widths]  # validate all first
    chains = []
    from tqdm.auto import tqdm

    with tqdm(total=len(widths) * len(kappas), desc="sweep", disable=args.quiet, leave=False) as bar:
        for (mat0, geo), w in zip(setups, widths, strict=True):
            prev, rows, failures = None, [], []
            for k in kappas:
                try:
                    sol = solve_bearing(mat0.replace(kappa=float(k)), geo, mesh=args.mesh, initial=prev,
                                        solver=args.solver, progress=False,
                                        model=None if prev is None else prev.model)
                except ConvergenceError as exc:
                    failures.append({"kappa": float(k), "error": str(exc)})
                else:
                    rows.append({"kappa": float(k), "qoi": sol.qoi, "solver": sol.stats})
                    prev = sol
                bar.update()
            chains.append({"width": w, "points": rows, "failures": failures,
                           "mesh": {"level": args.mesh} if prev is None else prev.mesh_info})
    result = {"kappa": [float(k) for k in kappas], "widths": widths, "speed": args.speed,
              "interference": args.interference, "mesh": args.mesh, "chains": chains,
              "params": setups[0][0].to_dict()}
    if args.json:
        write_json(args.json, result)
    if args.plot and any(ch["points"] for ch in chains):
        from ..fom.bearing_plots import plot_sweep

        plot_sweep(result, args.plot)
    lines = [f"sweep mesh={args.mesh}: kappa {args.kappa_max:.3g} .. {args.kappa_min:.3g} m^2, {len(kappas)} points"]
    for ch in chains:
        lines.append(f"  width {ch['width'] * 1e3:.3g} mm:  kappa  FLF_BS  FLF_LS  ratio_BS  ratio_LS  balance  iters")
        for r in ch["points"]:
            q = r["qoi"]
            lines.append(f"    {r['kappa']:.2e}  {q['fluid_load_fraction_bs']:.3f}  {q['fluid_load_fraction_ls']:.3f}  "
                         f"{q['fluid_solid_ratio_bs']:.3f}  {q['fluid_solid_ratio_ls']:.3f}  "
                         f"{q['force_balance_residual']:.1e}  {r['solver']['newton_iterations']}")
        for f in ch["failures"]:
            lines.append(f"    {f['kappa']:.2e}  did not converge")
    report(args, "\n".join(lines))
    failed = [(ch["width"], f) for ch in chains for f in ch["failures"]]
    if failed:
        w, f = failed[0]
        raise ConvergenceError(f"sweep: {len(failed)} of {len(chains) * len(kappas)} points did not converge (the "
                               f"converged points were written); first: width {w * 1e3:.3g} mm at kappa = "
                               f"{f['kappa']:.3g}: {f['error']}", [])
    return 0
