"""``porosurrogate validate``: a surrogate or reduced model against full-order snapshots.

One implementation for every model kind (``porosurrogate.validate``); the model file says
which kind it is."""

from __future__ import annotations

import sys

from .common import report, write_json
from .query import add_model_option

NAME = "validate"
HELP = "errors and 95 % coverage of a surrogate or reduced model on a test dataset, with a parity plot"


def add_arguments(p):
    add_model_option(p, "surrogate (train-gp) or reduced model (train-rom) file")
    p.add_argument("--dataset", required=True, metavar="TEST.nc", help="campaign dataset with the FOM answers")
    p.add_argument("--plot", metavar="PATH", help="write a parity plot (PNG): FOM against model, 95 %% bars")
    p.add_argument("--fom", action="store_true",
                   help="reduced models: also re-solve the full model at every test point (cold and seeded)")
    p.add_argument("--json", metavar="PATH", help="write the report as JSON (SI units); '-' for standard output")
    p.add_argument("--quiet", action="store_true", help="no table")


def _table(rep: dict) -> str:
    t = rep.get("online_time", rep["query_time"])
    lines = [f"{rep['model']} model on {rep['n_test']} converged samples of {rep['dataset']} "
             f"({rep['mesh_level']} mesh); {t * 1e3:.3g} ms per point",
             f"  {'QoI':<24} {'median rel':>10} {'max rel':>9} {'max abs':>10} {'coverage95':>10}  units"]
    for q, e in rep["qoi"].items():
        if not e["n_answered"]:
            lines.append(f"  {q:<24} no answer at any test point")
            continue
        cov = f"{e['coverage95']:.2f}" if "coverage95" in e else "-"
        missing = "" if e["n_answered"] == rep["n_test"] else f"  ({rep['n_test'] - e['n_answered']} not answered)"
        lines.append(f"  {q:<24} {e['median_rel_error']:>10.2%} {e['max_rel_error']:>9.2%} "
                     f"{e['max_abs_error']:>10.3g} {cov:>10}  {e['units']}{missing}")
    for key in ("speedup", "speedup_cold", "speedup_seeded"):
        if key in rep:
            lines.append(f"  {key}: {rep[key]:.3g}")
    return "\n".join(lines)


def run(args) -> int:
    from ..snapshots.store import open_dataset
    from ..surrogate import DEFAULT_MODEL
    from ..validate import converged, load_model, validate

    path = args.model or DEFAULT_MODEL
    model = load_model(path)
    ds = open_dataset(args.dataset)
    rep, pred = validate(model, ds, dataset_path=args.dataset, fom=args.fom)
    rep = {"model": rep.pop("model"), "model_file": str(path), **rep}
    if rep["model_mesh_level"] != rep["mesh_level"]:
        print(f"porosurrogate validate: warning: the model answers for the {rep['model_mesh_level']} mesh, the "
              f"test set is of the {rep['mesh_level']} mesh: the errors include the difference of the two "
              f"discretisations", file=sys.stderr)
    if args.plot:
        from ..plots import plot_parity

        plot_parity(ds, converged(ds), pred, rep, args.plot)
    if args.json:
        write_json(args.json, rep)
    report(args, _table(rep))
    return 0
