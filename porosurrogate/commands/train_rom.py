"""``porosurrogate train-rom``: POD-Galerkin reduced model with ECSW hyper-reduction (docs/rom.md)."""

from __future__ import annotations

import argparse
import math

from ..params import ParameterError
from .common import add_common_output, report, write_json

NAME = "train-rom"
HELP = "train the POD-Galerkin reduced model (ECSW hyper-reduction) on a snapshot dataset with fields"


def add_arguments(p):
    p.add_argument("--dataset", required=True, nargs="+", metavar="TRAIN.nc",
                   help="snapshot dataset(s) with fields (u, p) of one mesh and FOM revision; several are "
                        "concatenated (porosurrogate dataset merge)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--tol", type=float, default=None,
                   help="POD truncation: energy left out of each block (instead of --size)")
    g.add_argument("--size", default=None,
                   help="POD truncation: modes per block, N or NU,NP (default 128,128, capped at the snapshots)")
    p.add_argument("--band-weight", type=float, default=None,
                   help="weight of the contact band's displacement in the POD inner product (default 30; 1 = plain)")
    p.add_argument("--no-hyper", action="store_true", help="no hyper-reduction: every cell with weight 1 (slow)")
    p.add_argument("--ecsw-tol", type=float, default=None,
                   help="ECSW fit tolerance (default 1e-3, the same with --clusters)")
    p.add_argument("--ecsw-output-weight", type=float, default=None, metavar="BETA",
                   help="weight of the four loads' rows in the ECSW fit, their linearised relative errors at "
                        "the training states (default 1; 0 = fit the residual only)")
    p.add_argument("--ecsw-output-midpoints", action=argparse.BooleanOptionalAction, default=None,
                   help="the loads' rows also at the midpoint of each training sample and its nearest "
                        "neighbour (default: on)")
    p.add_argument("--exact-film-cells", action=argparse.BooleanOptionalAction, default=None,
                   help="the cells under the film zone keep weight 1, ECSW fits the others "
                        "(default: on)")
    p.add_argument("--clusters", type=int, default=None, metavar="C",
                   help="a model of local bases: C models, each on the samples nearest one k-means cluster "
                        "(instead of one global basis; docs/rom.md section 8)")
    p.add_argument("--cluster-size", type=int, default=None, metavar="K",
                   help="with --clusters: training samples (and modes per block) of each local model (default 48)")
    p.add_argument("--workers", type=int, default=1, help="with --clusters: local models trained in parallel")
    p.add_argument("--out", required=True, metavar="ROM.nc", help="reduced model file to write (netCDF)")
    add_common_output(p, plot="normalised singular values of the u and p snapshots, truncation marked")


def run(args) -> int:
    from ..rom.model import DEFAULT_BAND_WEIGHT, DEFAULT_ECSW_TOL, DEFAULT_OUTPUT_WEIGHT
    from ..rom.train import train_rom

    tol = args.tol
    if tol is not None and not (math.isfinite(tol) and 0.0 < tol < 1.0):
        raise ParameterError(f"--tol = {tol} is out of range: allowed (0, 1)")
    size = None
    if args.size is not None:
        try:
            parts = [int(v) for v in str(args.size).split(",")]
        except ValueError:
            raise ParameterError(f"--size = {args.size!r} must be N or NU,NP (integers)") from None
        if len(parts) not in (1, 2) or min(parts) < 1:
            raise ParameterError(f"--size = {args.size!r} is out of range: N or NU,NP, each >= 1")
        size = parts[0] if len(parts) == 1 else tuple(parts)
    bw = DEFAULT_BAND_WEIGHT if args.band_weight is None else args.band_weight
    if not (math.isfinite(bw) and bw > 0):
        raise ParameterError(f"--band-weight = {bw} is out of range: allowed (0, inf)")
    etol = DEFAULT_ECSW_TOL if args.ecsw_tol is None else args.ecsw_tol
    if not (math.isfinite(etol) and 0.0 < etol < 1.0):
        raise ParameterError(f"--ecsw-tol = {etol} is out of range: allowed (0, 1)")
    ow = DEFAULT_OUTPUT_WEIGHT if args.ecsw_output_weight is None else args.ecsw_output_weight
    if not (math.isfinite(ow) and ow >= 0.0):
        raise ParameterError(f"--ecsw-output-weight = {ow} is out of range: allowed [0, inf)")
    if not args.out.endswith(".nc"):
        raise ParameterError(f"--out {args.out!r} must name a netCDF file (.nc)")
    if args.clusters is None:
        for flag in ("cluster_size", "workers"):
            if getattr(args, flag) not in (None, 1):
                raise ParameterError(f"--{flag.replace('_', '-')} is only used with --clusters")
        rom = train_rom(args.dataset, tol=tol, size=size, hyper=not args.no_hyper, progress=not args.quiet,
                        ecsw_tol=etol, band_weight=bw, exact_film_cells=args.exact_film_cells is not False,
                        output_weight=ow, output_midpoints=args.ecsw_output_midpoints is not False)
    else:
        return _run_clustered(args, bw, ow)
    rom.save(args.out)
    if args.plot:
        from ..rom.plots import plot_singular_values

        plot_singular_values(rom, args.plot)
    m = rom.meta
    out = {"model": "rom", "out": args.out, "reduced_dimension": rom.reduced_dimension,
           "basis": {"u": rom.r_u, "p": rom.r_p}, "sampled_elements": rom.sampled_elements,
           "ecsw": m["ecsw"], "tol": m["tol"], "size": m["size"], "hyper": m["hyper"], "n_train": m["n_train"],
           "mesh_level": m["mesh_level"], "offline_seconds": m["offline_seconds"],
           "singular_values": {"u": rom.arrays["sv_u"].tolist(), "p": rom.arrays["sv_p"].tolist()}}
    if args.json:
        write_json(args.json, out)
    se = rom.sampled_elements
    report(args, (
        f"reduced model {args.out}: {m['n_train']} training samples, basis u {rom.r_u} + p {rom.r_p} modes\n"
        f"  sampled: {se['cells']} of {se['cells_total']} cells (ECSW residual {m['ecsw']['residual']:.2e}), "
        f"{se['film_facets']} film and {se['contact_facets']} contact facets; offline {m['offline_seconds']:.1f} s"))
    return 0


def _run_clustered(args, band_weight, output_weight) -> int:
    from ..rom.clustered import DEFAULT_CLUSTER_ECSW_TOL, DEFAULT_CLUSTER_SIZE, train_clustered_rom

    if args.tol is not None or args.size is not None:
        raise ParameterError("--tol and --size are not used with --clusters (each local model keeps all "
                             "--cluster-size snapshots per block)")
    K = DEFAULT_CLUSTER_SIZE if args.cluster_size is None else args.cluster_size
    etol = DEFAULT_CLUSTER_ECSW_TOL if args.ecsw_tol is None else args.ecsw_tol
    rom = train_clustered_rom(args.dataset, clusters=args.clusters, cluster_size=K, hyper=not args.no_hyper,
                              ecsw_tol=etol, workers=args.workers, progress=not args.quiet, band_weight=band_weight,
                              exact_film_cells=args.exact_film_cells is not False, output_weight=output_weight,
                              output_midpoints=args.ecsw_output_midpoints is not False)
    rom.save(args.out)
    if args.plot:
        from ..rom.plots import plot_singular_values

        plot_singular_values(rom, args.plot)
    m = rom.meta
    se = rom.sampled_elements
    out = {"model": "rom", "out": args.out, "layout": "clusters", "n_clusters": m["n_clusters"],
           "cluster_size": m["cluster_size"], "reduced_dimension": rom.reduced_dimension,
           "basis": {"u": rom.r_u, "p": rom.r_p}, "sampled_elements": se,
           "ecsw": [mm.meta["ecsw"] for mm in rom.members], "hyper": m["hyper"], "n_train": m["n_train"],
           "mesh_level": m["mesh_level"], "offline_seconds": m["offline_seconds"], "members": m["members"]}
    if args.json:
        write_json(args.json, out)
    report(args, (
        f"reduced model {args.out}: {m['n_clusters']} local models of {m['cluster_size']} of the {m['n_train']} "
        f"training samples each, basis u {rom.r_u} + p {rom.r_p} modes\n"
        f"  sampled cells per model: {', '.join(str(c) for c in se['cells_per_cluster'])} of {se['cells_total']}; "
        f"offline {m['offline_seconds']:.1f} s"))
    return 0
