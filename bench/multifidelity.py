"""Multi-fidelity surrogate against either level alone, on the default-level test set, in one process.

    python bench/multifidelity.py [--coarse datasets/bearing_train.nc ...]
                                  [--default datasets/bearing_default_train.nc]
                                  [--test datasets/bearing_default_test.nc]

- mf: co-kriging, coarse training set + default training set (``train-gp --high-fidelity``);
- default-only: a single-fidelity GP (shipped settings) on the default training set alone;
- coarse-only: a single-fidelity GP on the coarse training set (its error on the default
  test set is the coarse discretisation error plus its own regression error).

Prints per QoI the median / max relative error (fractions: absolute) and the coverage of
the 95 % intervals (``porosurrogate validate``'s path), the ratio mf / default-only of the
median errors (issue 15 asks ≤ 0.5 on the four loads, total load and peak pressure), and
the fit times.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from porosurrogate.snapshots.store import open_dataset  # noqa: E402
from porosurrogate.surrogate import MultiFidelitySurrogate, Surrogate  # noqa: E402
from porosurrogate.surrogate.gp import merge  # noqa: E402
from porosurrogate.validate import validate  # noqa: E402

KEY = ["fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure"]
OTHER = ["fluid_load_fraction_bs", "fluid_load_fraction_ls", "peak_von_mises", "min_gap"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--coarse", nargs="+", default=[os.path.join(ROOT, "datasets", "bearing_train.nc")],
                    help="coarse training sets (default: the shipped multi-fidelity model's, bearing_train.nc)")
    ap.add_argument("--default", default=os.path.join(ROOT, "datasets", "bearing_default_train.nc"))
    ap.add_argument("--test", default=os.path.join(ROOT, "datasets", "bearing_default_test.nc"))
    args = ap.parse_args(argv)
    coarse = merge([open_dataset(p) for p in args.coarse])
    default, test = (open_dataset(p) for p in (args.default, args.test))
    models, fit = {}, {}
    for name, make in (("mf", lambda: MultiFidelitySurrogate().fit(coarse, default)),
                       ("default-only", lambda: Surrogate().fit(default)),
                       ("coarse-only", lambda: Surrogate().fit(coarse))):
        t0 = time.perf_counter()
        models[name] = make()
        fit[name] = time.perf_counter() - t0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reps = {name: validate(m, test)[0] for name, m in models.items()}
    n_test = reps["mf"]["n_test"]
    print(f"# bench/multifidelity.py: test {os.path.basename(args.test)} ({n_test} converged, "
          f"{test.attrs.get('mesh_level')} mesh); training: coarse {int((coarse.status == 0).sum())}, "
          f"default {int((default.status == 0).sum())} converged samples")
    print("# fit time: " + ", ".join(f"{k} {v:.1f} s" for k, v in fit.items()))
    print()
    print("| QoI | " + " | ".join(f"{n} median / max | {n} cov95" for n in models) + " | mf / default-only median |")
    print("|---|" + "---|---|" * len(models) + "---|")
    for q in KEY + OTHER:
        cells = []
        for n in models:
            e = reps[n]["qoi"][q]
            if q.startswith("fluid_load_fraction"):
                cells.append(f"{e['median_abs_error']:.4f} / {e['max_abs_error']:.4f}")
            else:
                cells.append(f"{100 * e['median_rel_error']:.2f} / {100 * e['max_rel_error']:.2f} %")
            cells.append(f"{e['coverage95']:.2f}")
        key = "median_abs_error" if q.startswith("fluid_load_fraction") else "median_rel_error"
        ratio = reps["mf"]["qoi"][q][key] / reps["default-only"]["qoi"][q][key]
        print(f"| {q} | " + " | ".join(cells) + f" | {ratio:.2f} |")
    print()
    print("# relative errors except the fractions (absolute); mf's rho per QoI: "
          + ", ".join(f"{q} {r:.3f}" for q, r in models["mf"].rho_.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
