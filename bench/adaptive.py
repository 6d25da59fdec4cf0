"""Adaptive sampling against more Sobol' points, both arms from the same 32 coarse samples.

    python bench/adaptive.py [--train datasets/bearing_train.nc [datasets/bearing_train_ext.nc]] [--test datasets/bearing_test.nc]
                             [--n 32] [--batch 8] [--criterion eigf|width|ivr] [--workers 2]
                             [--run-dir /tmp/adaptive.run]

- base: a surrogate (shipped settings) on the first 32 samples of the training set (the
  first 32 points of its scrambled Sobol' sequence; ``--offset K``: samples K to K + 31, another
  block of the sequence, for replicates of the comparison);
- sobol: + the next 32 Sobol' points (training samples 32–63, solved by the same FOM
  revision as this code: the script checks the dataset's ``fom_source_sha256``);
- adaptive: + 32 points chosen by ``porosurrogate generate --adaptive`` (``snapshots.adaptive``)
  for ``fluid_load_fraction_bs`` by ``--criterion``, solved now, each from the nearest converged state of the
  base samples or of the points solved before it.

Prints per arm the test-set error of every key QoI (``porosurrogate validate``'s path) and
the number of converged samples; writes the adaptive samples to ``RUN_DIR/adaptive.nc``
(``--resume`` reuses its solved batches).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from porosurrogate.snapshots import store  # noqa: E402
from porosurrogate.snapshots.adaptive import run_adaptive  # noqa: E402
from porosurrogate.snapshots.models import make_model  # noqa: E402
from porosurrogate.surrogate import Surrogate  # noqa: E402
from porosurrogate.surrogate.acquisition import CRITERIA  # noqa: E402
from porosurrogate.surrogate.gp import merge  # noqa: E402
from porosurrogate.validate import validate  # noqa: E402

KEY = ["fluid_load_fraction_bs", "fluid_load_fraction_ls", "fluid_load_bs", "solid_load_bs", "fluid_load_ls",
       "total_load", "peak_pressure", "min_gap"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", nargs="+", default=[os.path.join(ROOT, "datasets", "bearing_train.nc")],
                    help="the training set's Sobol' sequence, in order (the first file with fields, for the base "
                         "and the adaptive arm's seeds; e.g. datasets/bearing_train.nc datasets/bearing_train_ext.nc)")
    ap.add_argument("--test", default=os.path.join(ROOT, "datasets", "bearing_test.nc"))
    ap.add_argument("--base", type=int, default=32, help="training samples of the base arm (default 32)")
    ap.add_argument("--offset", type=int, default=0, help="first training sample of the base arm (default 0)")
    ap.add_argument("--n", type=int, default=32, help="points each arm adds (default 32)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--qoi", default="fluid_load_fraction_bs")
    ap.add_argument("--criterion", choices=CRITERIA, default="eigf")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sample-timeout", type=float, default=600.0)
    ap.add_argument("--run-dir", default="/tmp/adaptive.run")
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)

    parts, test = [store.open_dataset(p) for p in args.train], store.open_dataset(args.test)
    if any(str(d.attrs["fom_source_sha256"]) != store.fom_source_fingerprint() for d in parts):
        raise SystemExit("the training set was computed by another FOM revision than this code: the Sobol' "
                         "arm would not be the same FOM as the adaptive arm")
    train = merge(parts)
    if args.offset + args.base > parts[0].sizes["sample"]:
        raise SystemExit(f"the base (samples {args.offset}-{args.offset + args.base - 1}) must lie in the first "
                         f"--train file ({parts[0].sizes['sample']} samples), whose fields seed the adaptive arm")
    base = parts[0].isel(sample=slice(args.offset, args.offset + args.base))
    sobol = train.isel(sample=slice(args.offset, args.offset + args.base + args.n))
    if sobol.sizes["sample"] < args.base + args.n:
        raise SystemExit(f"the training set has {train.sizes['sample']} samples: --offset {args.offset} leaves too few "
                         f"for a base of {args.base} and {args.n} more")
    t0 = time.perf_counter()
    base_model = Surrogate().fit(base)
    fit_time = time.perf_counter() - t0
    model = make_model("bearing", mesh=str(train.attrs["mesh_level"]))
    t0 = time.perf_counter()
    more, adaptive_model, log = run_adaptive(base_model, model, args.n, os.path.join(args.run_dir, "adaptive.nc"),
                                             qoi=args.qoi, batch=args.batch, seed_datasets=[base],
                                             run_dir=args.run_dir, resume=args.resume, workers=args.workers,
                                             sample_timeout=args.sample_timeout, criterion=args.criterion)
    adaptive_time = time.perf_counter() - t0
    arms = {"base": base_model, "sobol": Surrogate().fit(sobol), "adaptive": adaptive_model}
    n_ok = {"base": int((base["status"] == 0).sum()), "sobol": int((sobol["status"] == 0).sum()),
            "adaptive": int((base["status"] == 0).sum() + (more["status"] == 0).sum())}
    results = {name: validate(m, test)[0] for name, m in arms.items()}

    print(f"# bench/adaptive.py: base = training samples {args.offset}-{args.offset + args.base - 1}, each arm adds {args.n}; "
          f"test set {os.path.basename(args.test)} ({results['base']['n_test']} converged)")
    print(f"# adaptive: {args.qoi}, criterion {args.criterion}, batches of {args.batch}, {args.workers} workers, {adaptive_time:.0f} s "
          f"(solves + refits); base fit {fit_time:.1f} s")
    print("# converged training samples: " + ", ".join(f"{k} {v}" for k, v in n_ok.items()))
    print()
    print(f"| QoI | {' | '.join(f'{a} median / max' for a in arms)} |")
    print("|---|" + "---|" * len(arms))
    for q in KEY:
        cells = []
        for a in arms:
            r = results[a]["qoi"][q]
            if q.startswith("fluid_load_fraction"):
                cells.append(f"{r['median_abs_error']:.4f} / {r['max_abs_error']:.4f}")
            else:
                cells.append(f"{100 * r['median_rel_error']:.2f} / {100 * r['max_rel_error']:.2f} %")
        print(f"| {q} | {' | '.join(cells)} |")
    print()
    print("# fractions: absolute error; others: relative error")
    print("# adaptive points (batch, kappa m^2, width mm, speed rad/s, score, status):")
    for b in log:
        for p in b["points"]:
            print(f"#   {b['batch']}  {p['kappa']:.3e}  {1e3 * p['width']:.3f}  {p['speed']:.3f}  "
                  f"{p['score']:.4f}  {'ok' if p['status'] == 0 else 'failed'}")
    flf = {a: results[a]["qoi"][args.qoi]["max_abs_error"] for a in arms}
    verdict = "lower" if flf["adaptive"] < flf["sobol"] else "NOT lower"
    print(f"# max |error| of {args.qoi}: base {flf['base']:.4f}, sobol {flf['sobol']:.4f}, adaptive "
          f"{flf['adaptive']:.4f}: adaptive is {verdict} than sobol")
    return 0


if __name__ == "__main__":
    sys.exit(main())
