"""Benchmark of the GP surrogate: speed (in-process and from the shell) and accuracy against
plain baselines on the same test set, in one process.

    python bench/surrogate.py [--train TRAIN.nc ...] [--test datasets/bearing_test.nc] [--speed-only]

(default training data: the shipped coarse model's, ``bearing_train.nc``, ``bearing_train_ext.nc``,
``bearing_train_ext2.nc`` and ``bearing_train_ext3.nc``)

Speed table: one single-point query (of the model fitted here and of the shipped coarse model
loaded from its file, alternating in 4 rounds of 50, the median of the rounds' medians; of the
shipped multi-fidelity model that `query` answers from, the median of 200), a 100 x 100 map (median of 5), a fit on
the first 128 samples (issue 13's size) and on all of them (default settings), and
`porosurrogate query` from the shell, with the default model and with the shipped coarse model
(median of 5 wall times, with the time of `import numpy` in a fresh interpreter as the
same-machine baseline).  Accuracy table: median / max relative error and 95 % coverage per QoI for

- ours: the shipped settings (per-QoI Matérn-5/2 ARD + white noise, log/logit outputs, per QoI
  the feature set of largest marginal likelihood);
- ours with one feature set for every QoI: the mobility group (log10 kappa/Omega, w, log10 Omega),
  (log10 kappa, w, log10 Omega), the drainage group (log10 kappa/(Omega w^2), w, log10 Omega);
- ours with one kernel shared by all QoIs (multi-output, mobility features) instead of one GP per QoI;
- plain: scikit-learn's GaussianProcessRegressor() with its default kernel on raw SI inputs and outputs;
- plain-iso: a fitted isotropic RBF + white noise, normalize_y, on unit-cube (log10 kappa, w, log10 Omega), raw outputs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from porosurrogate.snapshots.store import open_dataset  # noqa: E402
from porosurrogate.surrogate import COARSE_MODEL, REGRESSED, Surrogate  # noqa: E402
from porosurrogate.surrogate import transforms as tf  # noqa: E402
from porosurrogate.surrogate.gp import merge  # noqa: E402
from porosurrogate.surrogate.maps import design_map  # noqa: E402
from porosurrogate.validate import converged, predictions_at, qoi_errors  # noqa: E402

# the shipped coarse model's training data (datasets/README.md, "The shipped surrogates")
SHIPPED_COARSE = [os.path.join(ROOT, "datasets", f)
                  for f in ("bearing_train.nc", "bearing_train_ext.nc", "bearing_train_ext2.nc",
                            "bearing_train_ext3.nc")]

KEY = ["fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure",
       "fluid_load_fraction_bs", "fluid_load_fraction_ls", "peak_von_mises", "min_gap",
       "fluid_solid_ratio_bs", "fluid_solid_ratio_ls"]


class PlainGP:
    """A baseline: one scikit-learn GPR per QoI on given features, raw outputs, mean ± 1.96 std."""

    kind = "plain"

    def __init__(self, make, features):
        self.make, self.features_fn = make, features
        self.qoi_names = list(REGRESSED) + ["fluid_solid_ratio_bs", "fluid_solid_ratio_ls"]

    def fit(self, ds):
        ok = converged(ds)
        X = self.features_fn(*(ds[p].values[ok] for p in ("kappa", "width", "speed")))
        self.models = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for q in self.qoi_names:
                self.models[q] = self.make().fit(X, ds[q].values[ok])
        return self

    def predict(self, k, w, s):
        X = self.features_fn(np.atleast_1d(k), np.atleast_1d(w), np.atleast_1d(s))
        out = {}
        for q, m in self.models.items():
            mu, sd = m.predict(X, return_std=True)
            out[q] = {"mean": mu, "lower95": mu - tf.Z95 * sd, "upper95": mu + tf.Z95 * sd}
        return out


class SharedKernelGP:
    """Ours with one shared kernel for all QoIs (scikit-learn's multi-output GPR on the stacked,
    standardised latent outputs): the alternative to one GP per QoI."""

    kind = "shared"

    def __init__(self, reference: Surrogate):
        self.ref = reference
        self.qoi_names = reference.qoi_names

    def fit(self, ds):
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        ok = converged(ds)
        Z = np.column_stack([tf.forward(self.ref.transforms_[q], ds[q].values[ok]) for q in REGRESSED])
        kernel = (ConstantKernel(1.0, (1e-3, 1e3)) * Matern(np.full(3, 0.5), (1e-2, 1e2), nu=2.5)
                  + WhiteKernel(1e-4, (1e-10, 1e-1)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.gpr = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=5,
                                                random_state=0).fit(self.ref.train_features("mobility"), Z)
        return self

    def predict(self, k, w, s):
        X = tf.features(k, w, s, self.ref.bounds_, "mobility")
        mu, sd = self.gpr.predict(X, return_std=True)
        out = {q: tf.predictive(self.ref.transforms_[q], mu[:, j], sd[:, j]) for j, q in enumerate(REGRESSED)}
        for q, f in (("fluid_solid_ratio_bs", "fluid_load_fraction_bs"),
                     ("fluid_solid_ratio_ls", "fluid_load_fraction_ls")):
            j = list(REGRESSED).index(f)
            out[q] = Surrogate._ratio(mu[:, j], sd[:, j], self.ref.transforms_[f])
        return out


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def shell_time(argv, repeat=5):
    return median_time(lambda: subprocess.run(argv, check=True, capture_output=True), repeat)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", nargs="+", default=SHIPPED_COARSE)
    ap.add_argument("--test", default=os.path.join(ROOT, "datasets", "bearing_test.nc"))
    ap.add_argument("--speed-only", action="store_true", help="the speed table alone (no accuracy table)")
    args = ap.parse_args()
    train, test = merge([open_dataset(p) for p in args.train]), open_dataset(args.test)

    # ------------------------------------------------------------------ speed
    t0 = time.perf_counter()
    model = Surrogate().fit(train)
    fit_time = time.perf_counter() - t0
    fit_128 = median_time(lambda: Surrogate().fit(train.isel(sample=slice(0, 128))), 1)  # issue 13's size
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        shipped_coarse = Surrogate.load(COARSE_MODEL)
        shipped_mf = Surrogate.load(os.path.join(ROOT, "porosurrogate", "data", "bearing_gp_mf.nc"))
        # fitted and loaded models alternately, in rounds, so that a change of machine load hits both
        rounds = [(median_time(lambda: model.predict(1e-15, 3.5e-3, 1.0), 50),
                   median_time(lambda: shipped_coarse.predict(1e-15, 3.5e-3, 1.0), 50)) for _ in range(4)]
        q1, q_file = np.median(rounds, axis=0)
        q_mf = median_time(lambda: shipped_mf.predict(1e-15, 3.5e-3, 1.0), 200)
    map_t = median_time(lambda: design_map(model, "kappa", "width", "fluid_load_fraction_bs", resolution=100), 5)
    exe = os.path.join(os.path.dirname(sys.executable), "porosurrogate")
    numpy_t = shell_time([sys.executable, "-c", "import numpy"])
    query_t = shell_time([exe, "query", "--kappa", "1e-15", "--width", "3.5e-3", "--speed", "1", "--quiet"])
    query_coarse_t = shell_time([exe, "query", "--model", COARSE_MODEL, "--kappa", "1e-15", "--width", "3.5e-3",
                                 "--speed", "1", "--quiet"])
    print(f"speed ({model.n_train} training samples; same process / same machine)")
    print(f"| {'measure':<48} | {'median':>10} | {'target':>8} |")
    print(f"|{'-' * 50}|{'-' * 12}|{'-' * 10}|")
    for name, t, target in (("one query, in process (all 12 QoIs)", q1, 2e-3),
                            ("the same, shipped coarse model loaded from file", q_file, 2e-3),
                            ("the same, shipped multi-fidelity model", q_mf, 2e-3),
                            ("100 x 100 map, in process (QoI, contour, flags)", map_t, 1.0),
                            ("fit on the first 128 samples (auto, 5 restarts)", fit_128, 60.0),
                            (f"fit on all {model.n_train} (auto, 5 restarts)", fit_time, float("nan")),
                            ("`porosurrogate query` from the shell", query_t, 1.5),
                            ("the same with --model bearing_gp.nc", query_coarse_t, 1.5),
                            ("`python -c 'import numpy'` (baseline)", numpy_t, float("nan"))):
        shown = f"{target:>7.3g}s" if np.isfinite(target) else f"{'-':>8}"
        print(f"| {name:<48} | {t:>9.4g}s | {shown} |")
    print(f"shell query / numpy import = {query_t / numpy_t:.2f}")
    if args.speed_only:
        return

    # ------------------------------------------------------------------ accuracy
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    b = model.bounds_
    raw = lambda k, w, s: np.column_stack([k, w, s])  # noqa: E731
    unit = lambda k, w, s: tf.features(k, w, s, b, "log")  # noqa: E731
    iso = lambda: GaussianProcessRegressor(ConstantKernel() * RBF(0.5) + WhiteKernel(1e-4), normalize_y=True,  # noqa
                                           n_restarts_optimizer=5, random_state=0)
    variants = {
        "ours (auto: per-QoI features)": model,
        "ours (mobility only)": Surrogate(features="mobility").fit(train),
        "ours (log kappa)": Surrogate(features="log").fit(train),
        "ours (drainage)": Surrogate(features="drainage").fit(train),
        "ours, one shared kernel": SharedKernelGP(model).fit(train),
        "plain (sklearn defaults, raw)": PlainGP(GaussianProcessRegressor, raw).fit(train),
        "plain-iso (RBF, unit cube)": PlainGP(iso, unit).fit(train),
    }
    idx = converged(test)
    print(f"\naccuracy on {idx.size} converged test samples (median / max relative error, coverage95)")
    header = "| QoI | " + " | ".join(variants) + " |"
    print(header)
    print("|" + "---|" * (len(variants) + 1))
    results = {}
    for name, m in variants.items():
        pred = predictions_at(m, test, idx)
        results[name], _ = qoi_errors(pred, test, idx, KEY)
    for q in KEY:
        cells = []
        for name in variants:
            e = results[name][q]
            if "fraction" in q:
                cells.append(f"{e['median_abs_error']:.3f} / {e['max_abs_error']:.3f} abs, {e['coverage95']:.2f}")
            else:
                cells.append(f"{e['median_rel_error']:.2%} / {e['max_rel_error']:.2%}, {e['coverage95']:.2f}")
        print(f"| {q} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
