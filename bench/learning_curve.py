"""How the surrogate's test error falls with the number of training samples, and how many
samples issue 13's targets would take at that rate.

    python bench/learning_curve.py [--train datasets/bearing_train.nc ...] [--test datasets/bearing_test.nc]
                                   [--sizes 16,32,64,128,256,384,512,768] [--extra datasets/bearing_adaptive.nc ...]

The training sets are the leading n points of the Sobol' training design (each prefix of a
scrambled Sobol' sequence whose length is a power of two is itself a balanced design; several
``--train`` files are one design in the order given, a sequence continued by a later campaign), the
failed ones among them dropped (default: the shipped coarse model's datasets,
``bench/surrogate.py``'s ``SHIPPED_COARSE``); ``--extra`` adds the given datasets to the largest
prefix as one more row (default: the two adaptive coarse sets; ``--extra`` alone: no such row).
Every row is fitted with the shipped settings (``Surrogate()``: per-QoI features, 5 restarts) in
this process and scored on the converged
test samples.  For each QoI the median relative error (fractions: absolute) of the Sobol'
rows is fitted by a power law e = a·n^b over the rows with n ≥ 32, and the sample count at
which that law reaches the median target is printed (``—``: the error does not fall, b ≥ 0).
The maximum over 32 test points is set by one or two points (a location switch, a steep
corner) and is not extrapolated: read it from the rows.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from surrogate import SHIPPED_COARSE  # noqa: E402

from porosurrogate.snapshots.store import open_dataset  # noqa: E402
from porosurrogate.surrogate import Surrogate  # noqa: E402
from porosurrogate.surrogate.gp import merge  # noqa: E402
from porosurrogate.validate import converged, predictions_at, qoi_errors  # noqa: E402

# issue 13's targets: (median, max) relative error, or absolute for the fractions
TARGETS = {"fluid_load_bs": (0.01, 0.05), "solid_load_bs": (0.01, 0.05), "fluid_load_ls": (0.01, 0.05),
           "solid_load_ls": (0.01, 0.05), "total_load": (0.01, 0.05), "peak_pressure": (0.01, 0.05),
           "fluid_load_fraction_bs": (None, 0.02), "fluid_load_fraction_ls": (None, 0.02)}
FRACTIONS = ("fluid_load_fraction_bs", "fluid_load_fraction_ls")


def errors(model, test, idx):
    summary, _ = qoi_errors(predictions_at(model, test, idx), test, idx, list(TARGETS))
    out = {}
    for q, e in summary.items():
        kind = "abs" if q in FRACTIONS else "rel"
        out[q] = (e[f"median_{kind}_error"], e[f"max_{kind}_error"])
    return out


def power_law(ns, es, target):
    """(b, n): the exponent of e = a·n^b fitted to (ns, es), and the n at which it reaches
    ``target`` (None if it does not fall, b ≥ 0)."""
    b, log_a = np.polyfit(np.log(ns), np.log(es), 1)
    return b, (None if b >= 0 else float(np.exp((np.log(target) - log_a) / b)))


def fitted_row(name, data, test, idx):
    """(name, converged training samples, fit time [s], errors) of ``Surrogate()`` fitted on ``data``."""
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = Surrogate().fit(data)
    return name, len(converged(data)), time.perf_counter() - t0, errors(model, test, idx)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", nargs="+", default=SHIPPED_COARSE)
    ap.add_argument("--test", default=os.path.join(ROOT, "datasets", "bearing_test.nc"))
    ap.add_argument("--sizes", default="16,32,64,128,256,384,512,768")
    ap.add_argument("--extra", nargs="*", default=[os.path.join(ROOT, "datasets", f)
                                                    for f in ("bearing_adaptive.nc", "bearing_adaptive_2.nc")])
    args = ap.parse_args(argv)

    train, test = merge([open_dataset(p) for p in args.train]), open_dataset(args.test)
    idx = converged(test)
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = [fitted_row(f"Sobol' first {n}", train.isel(sample=slice(0, n)), test, idx) for n in sizes]
    if args.extra:
        data = merge([train.isel(sample=slice(0, sizes[-1])), *(open_dataset(p) for p in args.extra)])
        rows.append(fitted_row(f"+ {len(args.extra)} extra set(s)", data, test, idx))

    print(f"# test set {os.path.basename(args.test)}: {len(idx)} converged samples; "
          "median / max error (relative; fractions absolute)")
    print("| training | converged | fit [s] | " + " | ".join(TARGETS) + " |")
    print("|---|---|---|" + "---|" * len(TARGETS))
    for name, n_ok, t, e in rows:
        cells = []
        for q in TARGETS:
            med, mx = e[q]
            cells.append(f"{med:.3f} / {mx:.3f}" if q in FRACTIONS else f"{100 * med:.2f} / {100 * mx:.1f} %")
        print(f"| {name} | {n_ok} | {t:.1f} | " + " | ".join(cells) + " |")

    fit_rows = [(n_ok, e) for (name, n_ok, _, e) in rows if name.startswith("Sobol'") and n_ok >= 30]
    ns = np.array([n for n, _ in fit_rows], float)
    print("\n# power law e = a n^b of the median error over the Sobol' rows with n >= 32: the exponent b, "
          "and the converged-sample count at which it reaches issue 13's median target")
    print("| QoI | b | n for the median target |")
    print("|---|---|---|")
    for q, (t_med, _) in TARGETS.items():
        es = np.array([e[q][0] for _, e in fit_rows])
        b, n = power_law(ns, es, t_med or 1.0)
        if t_med is None:
            need = "(no median target)"
        elif es[-1] <= t_med:
            need = "met"
        else:
            need = "—" if n is None else f"{n:.0f}"
        print(f"| {q} | {b:.2f} | {need} |")

if __name__ == "__main__":
    main()
