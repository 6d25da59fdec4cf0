"""``porosurrogate dataset``: inspect a snapshot dataset, export one sample for ParaView, or merge
campaigns into one dataset."""

from __future__ import annotations

import os

from .common import report, write_json

NAME = "dataset"
HELP = ("summarise a snapshot dataset (info), export one sample's fields as VTU (export), or merge campaigns of "
        "one model, mesh and FOM revision into one dataset (merge)")


def add_arguments(p):
    sub = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    sub.required = True
    info = sub.add_parser("info", help="samples, failures, parameter ranges, mesh level, schema version")
    info.add_argument("file", metavar="FILE", help="a dataset written by porosurrogate generate")
    info.add_argument("--json", metavar="PATH", help="write the summary as JSON (SI); '-' for standard output")
    info.add_argument("--quiet", action="store_true", help="no summary on the terminal")
    exp = sub.add_parser("export", help="write one sample's displacement and pressure as a VTU file")
    exp.add_argument("file", metavar="FILE")
    exp.add_argument("--sample", type=int, required=True, metavar="I", help="sample index (0-based)")
    exp.add_argument("--vtu", required=True, metavar="PATH", help="output .vtu file")
    exp.add_argument("--quiet", action="store_true")
    exp.set_defaults(json=None)
    mer = sub.add_parser("merge", help="concatenate campaign datasets (samples renumbered in the order given)")
    mer.add_argument("files", nargs="+", metavar="FILE", help="datasets written by porosurrogate generate")
    mer.add_argument("--out", required=True, metavar="PATH", help="the merged dataset (.nc)")
    mer.add_argument("--no-fields", action="store_true", help="leave the fields (u, p) out (every input then "
                     "may lack them)")
    mer.add_argument("--json", metavar="PATH", help="write the merged dataset's summary as JSON; '-' for standard "
                     "output")
    mer.add_argument("--quiet", action="store_true")


def _text(s: dict) -> str:
    r = s["ranges"]
    lines = [
        f"{s['file']}: schema {s['schema']} version {s['schema_version']} (porosurrogate {s['package_version']}, "
        f"created {s['created']})",
        f"  model {s['model']}, mesh level {s['mesh_level']}, fields {'yes' if s['fields'] else 'no'}",
        f"  samples {s['samples']}: {s['ok']} ok, {s['failed']} failed, {s['not_run']} not run",
        f"  kappa {r['kappa'][0]:.3g} .. {r['kappa'][1]:.3g} m^2, width {r['width'][0]:.4g} .. {r['width'][1]:.4g} m, "
        f"speed {r['speed'][0]:.3g} .. {r['speed'][1]:.3g} rad/s",
        f"  QoIs: {', '.join(s['qois'])}",
    ]
    if s.get("mesh"):
        m = s["mesh"]
        lines.append(f"  reference mesh: {m['nodes']} P2 nodes, {m['vertices']} vertices, {m['cells']} tetrahedra")
    lines += [f"  failed sample {f['sample']}: {f['message']}" for f in s["failures"]]
    return "\n".join(lines)


def run(args) -> int:
    from ..params import ParameterError
    from ..snapshots import store

    if args.action == "merge":
        if os.path.abspath(args.out) in {os.path.abspath(f) for f in args.files}:
            raise ParameterError(f"--out {args.out!r} is one of the inputs: write the merged dataset elsewhere")
        ds = store.concat([store.open_dataset(f) for f in args.files], args.files, fields=not args.no_fields)
        store.write_dataset(ds, args.out)
        s = store.summary(ds, args.out)
        if args.json:
            write_json(args.json, s)
        report(args, _text(s))
        return 0
    ds = store.open_dataset(args.file)
    if args.action == "info":
        s = store.summary(ds, args.file)
        if args.json:
            write_json(args.json, s)
        report(args, _text(s))
        return 0
    if not args.vtu.endswith(".vtu"):
        raise ParameterError(f"--vtu {args.vtu!r} must end in .vtu")
    store.export_vtu(ds, args.sample, args.vtu, source=args.file)
    report(args, f"{args.vtu}: sample {args.sample} of {args.file}")
    return 0
