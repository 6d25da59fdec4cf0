"""Gaussian-process surrogate of the bearing's quantities of interest.

One scikit-learn ``GaussianProcessRegressor`` per QoI (kernel ``c · Matérn-5/2(ℓ₁, ℓ₂, ℓ₃)
+ σ²_n``, ``normalize_y``, restarts of the marginal-likelihood fit) on unit-cube features
of (κ, w, Ω) (``transforms.features``; by default, per QoI, the feature set of largest log
marginal likelihood), in a latent output z = T(y) (``transforms``).  The peak pressure, where
the training data record its location, is one of two branches picked by the surface it sits on
(``peakgate``: three GPs of the same kind).
Fitting uses scikit-learn; prediction uses the stored posterior (``posterior.Posterior``)
and numpy alone, so a query does not import scikit-learn, xarray or the finite-element code.

Fluid/solid ratios are not regressed on their own: F_f/F_s has a pole where the solid
load changes sign (the backing surface's can), so r = f/(1 − f) is derived from the
fluid load fraction f, and its median and bounds are those of f mapped through r, a
monotone map on each side of f = 1 (an interval of f containing 1 maps to (−∞, ∞)).

API in scikit-learn's shape: ``Surrogate(...).fit(dataset) -> self``,
``predict(kappa, width, speed) -> {qoi: {"mean", "median", "lower95", "upper95"}}``,
``extrapolation(kappa, width, speed)``, ``save(path)``, ``Surrogate.load(path)``.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..params import ParameterError
from . import transforms as tf
from .peakgate import PeakGate, on_backing_surface
from .posterior import JITTER, Posterior, PosteriorStack, squared_distances

# QoI -> preferred latent transform (falls back to identity where the training values forbid it)
REGRESSED = {
    "fluid_load_bs": "log", "solid_load_bs": "log", "fluid_load_ls": "log", "solid_load_ls": "log",
    "total_load": "log", "fluid_load_fraction_bs": "logit", "fluid_load_fraction_ls": "logit",
    "peak_pressure": "log", "peak_von_mises": "log", "min_gap": "log",
}
# a load below FLOOR x the sample's total load, or a fraction within FLOOR of 0 or 1, is regressed
# as that bound: no contact (the penalty law's exponential tail gives a solid LS load of 1e-104 N
# at one default-level sample, fraction 1 to double precision), where log/logit would be ±inf
FLOOR = 1e-5
LOADS = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls")
# derived QoI -> the fluid load fraction it is computed from
DERIVED = {"fluid_solid_ratio_bs": "fluid_load_fraction_bs", "fluid_solid_ratio_ls": "fluid_load_fraction_ls"}
PARAMETERS = ("kappa", "width", "speed")
PARAMETER_UNITS = {"kappa": "m2", "width": "m", "speed": "rad/s"}
PEAK_LOCATION = "peak_pressure_r"  # the peak's radial position, which says on which surface it sits (``peakgate``)
POINT_BLOCK = 256  # points per batched posterior evaluation: bounds the (QoI, point, sample) kernel arrays
# (a 100 x 100 map of the 761-sample coarse model, alternating in one process, session 33: 0.99-1.13 s in
# blocks of 256 against 1.35-1.52 s in blocks of 2048; 64, 128 and 512 no better)


def fit_gp(X: np.ndarray, z: np.ndarray, restarts: int, seed: int):
    """A fitted ``GaussianProcessRegressor`` of latent outputs z on features X (``make_kernel``,
    normalize_y, jitter ``JITTER``, ``restarts`` restarts from random states of ``seed``)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from threadpoolctl import threadpool_limits

    gpr = GaussianProcessRegressor(make_kernel(), alpha=JITTER, normalize_y=True,
                                   n_restarts_optimizer=int(restarts), random_state=seed)
    # one BLAS thread: the matrices are ~100 x 100, and threads only contend (7x slower on a busy core)
    with warnings.catch_warnings(), threadpool_limits(1):
        warnings.simplefilter("ignore")  # bound-hitting ConvergenceWarnings: the bounds are deliberate
        return gpr.fit(X, z)


def choose_and_fit(X: dict, z: np.ndarray, restarts: int, seed: int):
    """(best, fits): one QoI's GP on each feature set of ``X`` {name: (n, 3) features} from the
    initial hyperparameters, the set of the largest log marginal likelihood, refitted with the
    restarts; ``fits`` {name: fitted regressor}, ``fits[best]`` the one kept."""
    fits = {f: fit_gp(X[f], z, 0, seed) for f in X}
    best = max(X, key=lambda f: fits[f].log_marginal_likelihood_value_)
    if restarts:
        fits[best] = fit_gp(X[best], z, restarts, seed)
    return best, fits


def fitted_posterior(gpr, X: np.ndarray) -> tuple[Posterior, float]:
    """(the ``Posterior`` of a fitted regressor with its amplitude multiplied by λ = max(1, λ_LOO),
    λ): widened where the leave-one-out residuals say the maximum-likelihood intervals are too
    narrow, never narrowed (``posterior`` module docstring; docs/surrogate.md).  The factor is
    always recomputed by ``Posterior.factored`` (also at λ = 1), so that a loaded model file,
    which stores the hyperparameters and weights but not the factor, predicts bit for bit alike."""
    post = Posterior.from_sklearn(gpr, X)
    lam = max(1.0, post.loo_variance_scale())
    return post.scaled(lam), lam


def make_kernel():
    """c · Matérn-5/2(ℓ₁, ℓ₂, ℓ₃) + σ²_n with the bounds of docs/surrogate.md (initial ℓ = 0.5)."""
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    return (ConstantKernel(1.0, (1e-3, 1e3))
            * Matern(length_scale=np.full(3, 0.5), length_scale_bounds=(1e-2, 1e2), nu=2.5)
            + WhiteKernel(1e-4, (1e-10, 1e-1)))


def merge(datasets: list):
    """Several campaign datasets of one mesh level and FOM revision as one training set: the
    parameters, status and QoIs concatenated over ``sample``, the design bounds their union."""
    import xarray as xr

    if len(datasets) == 1:
        return datasets[0]
    first = datasets[0].attrs
    for key in ("mesh_level", "fom_source_sha256"):
        values = {str(d.attrs.get(key)) for d in datasets}
        if len(values) > 1:
            raise ParameterError(f"training datasets differ in {key} ({', '.join(sorted(values))}): one model "
                                 "learns one mesh level of one FOM revision (use --high-fidelity for a second level)")
    keep = ["status", *(q for q in (*REGRESSED, *DERIVED, PEAK_LOCATION) if all(q in d.variables for d in datasets))]
    parts = [d.reset_coords()[keep + list(PARAMETERS)].drop_vars("sample", errors="ignore") for d in datasets]
    merged = xr.concat(parts, dim="sample").set_coords(list(PARAMETERS))
    merged.attrs = dict(first)
    for p in PARAMETERS:
        bounds = np.array([np.ravel(d.attrs[f"bounds_{p}"]) for d in datasets])
        merged.attrs[f"bounds_{p}"] = np.array([bounds[:, 0].min(), bounds[:, 1].max()])
    return merged


def regressed_values(dataset, qoi: str, ok: np.ndarray) -> np.ndarray:
    """The values of ``qoi`` at the samples ``ok`` that the GP learns: positive loads raised to at
    least ``FLOOR`` x total load, fractions clipped to [FLOOR, 1 − FLOOR] where they lie in [0, 1]."""
    y = np.asarray(dataset[qoi].values, float)[ok]
    if not np.all(np.isfinite(y)):
        raise ParameterError(f"dataset QoI {qoi} has non-finite values at converged samples")
    if qoi in LOADS:
        low = FLOOR * np.abs(np.asarray(dataset["total_load"].values, float)[ok])
        y = np.where((y > 0) & (y < low), low, y)
    elif REGRESSED[qoi] == "logit":
        inside = (y >= 0) & (y <= 1)
        y = np.where(inside, np.clip(y, FLOOR, 1 - FLOOR), y)
    return y


class ExtrapolationWarning(UserWarning):
    """A query outside the training box or nearest to a failed training sample."""


def _check_points(kappa, width, speed):
    arrays = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in (kappa, width, speed)))
    for name, a in zip(PARAMETERS, arrays, strict=True):
        bad = ~(np.isfinite(a) & (a > 0))
        if bad.any():
            raise ParameterError(f"{name} = {a[bad][0]!r} {PARAMETER_UNITS[name]}: must be a positive finite number")
    return [a.ravel() for a in arrays]


class Surrogate:
    """GP surrogate of the bearing QoIs.

    Parameters: ``features`` ("auto", or one of ``transforms.FEATURES``: "auto" fits every
    feature set per QoI from the initial hyperparameters, keeps the one of largest log
    marginal likelihood and refits it with the restarts), ``restarts``
    (optimiser restarts per fit), ``seed`` (their random state), ``verbose`` (tqdm on stderr).
    Fitted attributes end in ``_``; ``features_`` is the feature set chosen per QoI.  The peak
    pressure is one GP in ``posteriors_``, or, where the dataset records the peak's location and
    both of its branches have enough samples, the ``peakgate.PeakGate`` ``peak_gate_`` instead.
    """

    kind = "gp"

    def __init__(self, features: str = "auto", restarts: int = 5, seed: int = 0, verbose: bool = False):
        self.features = features
        self.restarts = restarts
        self.seed = seed
        self.verbose = verbose

    # ------------------------------------------------------------------ fit
    def fit(self, dataset) -> "Surrogate":
        """Fit every QoI on the converged samples (``status == 0``) of a campaign dataset."""
        from tqdm import tqdm

        if self.features not in ("auto",) + tf.FEATURES:
            raise ParameterError(f"features {self.features!r}: expected auto or one of {', '.join(tf.FEATURES)}")
        if int(self.restarts) < 0:
            raise ParameterError(f"restarts = {self.restarts}: must be >= 0")
        missing = [q for q in list(REGRESSED) + list(PARAMETERS) + ["status"] if q not in dataset.variables]
        if missing:
            raise ParameterError(f"dataset lacks {', '.join(missing)}: not a bearing campaign dataset")
        status = np.asarray(dataset["status"].values)
        ok = status == 0
        if ok.sum() < 4:
            raise ParameterError(f"dataset has {int(ok.sum())} converged samples: at least 4 are needed")
        self.bounds_ = {p: tuple(float(v) for v in np.ravel(dataset.attrs[f"bounds_{p}"])) for p in PARAMETERS}
        raw = {p: np.asarray(dataset[p].values, float) for p in PARAMETERS}
        self.train_inputs_ = {p: raw[p][ok] for p in PARAMETERS}
        self.failed_inputs_ = {p: raw[p][status == 1] for p in PARAMETERS}
        self.mesh_level_ = str(dataset.attrs.get("mesh_level", "unknown"))
        self.fom_source_sha256_ = str(dataset.attrs.get("fom_source_sha256", "unrecorded"))
        self.units_ = {q: str(dataset[q].attrs.get("units", "1")) for q in list(REGRESSED) + list(DERIVED)
                       if q in dataset.variables}
        for q in DERIVED:
            self.units_.setdefault(q, "1")
        candidates = tf.FEATURES if self.features == "auto" else (self.features,)
        X = {f: self.train_features(f) for f in candidates}
        self.train_outputs_, self.transforms_, self.posteriors_, self.features_ = {}, {}, {}, {}
        self.log_marginal_likelihood_, self.feature_log_marginal_likelihood_, self.variance_scale_ = {}, {}, {}
        self.peak_gate_ = None
        on_backing = self._peak_on_backing(dataset, ok)
        for i, q in enumerate(tqdm(REGRESSED, desc="train-gp", unit="qoi", disable=not self.verbose)):
            y = regressed_values(dataset, q, ok)
            kind = tf.choose_transform(y, REGRESSED[q])
            z = tf.forward(kind, y)
            self.train_outputs_[q] = y
            self.transforms_[q] = kind
            if q == "peak_pressure" and on_backing is not None and kind == "log" and PeakGate.applies(on_backing):
                self.peak_gate_ = PeakGate.fit(X, z, on_backing, self.restarts, self.seed + i)
                continue
            best, fits = choose_and_fit(X, z, self.restarts, self.seed + i)
            self.features_[q] = best
            self.feature_log_marginal_likelihood_[q] = {f: float(g.log_marginal_likelihood_value_)
                                                        for f, g in fits.items()}
            self.log_marginal_likelihood_[q] = float(fits[best].log_marginal_likelihood_value_)
            self.posteriors_[q], self.variance_scale_[q] = fitted_posterior(fits[best], X[best])
        return self

    @staticmethod
    def _peak_on_backing(dataset, ok: np.ndarray):
        """Per converged sample, whether its peak pressure sits on the backing surface (None where
        the dataset does not record the peak's location)."""
        if PEAK_LOCATION not in dataset.variables:
            return None
        from ..params import BearingGeometry

        return on_backing_surface(np.asarray(dataset[PEAK_LOCATION].values, float)[ok], BearingGeometry().inner_radius)

    @property
    def n_train(self) -> int:
        """Number of training samples (converged samples of the training set)."""
        return int(np.size(self.train_inputs_["kappa"]))

    def train_features(self, kind: str) -> np.ndarray:
        """(n_train, 3) unit-cube features ``kind`` of the training inputs."""
        return tf.features(*(self.train_inputs_[p] for p in PARAMETERS), self.bounds_, kind)

    # ------------------------------------------------------------------ predict
    @property
    def qoi_names(self) -> list[str]:
        return list(REGRESSED) + list(DERIVED)

    def _check_fitted(self):
        if not hasattr(self, "posteriors_"):
            raise ParameterError("this Surrogate is not fitted: call fit(dataset) or Surrogate.load(path)")

    def latent(self, kappa, width, speed, qois=None, std: bool = True) -> dict:
        """{qoi: (m, s)} latent Gaussian per point, for the regressed QoIs ``qois`` (default all);
        without ``std``, {qoi: (m, None)}: the means alone, at a fraction of the cost."""
        self._check_fitted()
        k, w, s = _check_points(kappa, width, speed)
        wanted = tuple(qois or REGRESSED)
        gate = self.peak_gate_ if "peak_pressure" in wanted else None
        feats = [self._member(q)[1] for q in wanted]
        X = {f: tf.features(k, w, s, self.bounds_, f) for f in set(feats) | set(gate.features.values() if gate else ())}
        stack = self._stack(wanted)
        means, stds = [], []
        for start in range(0, k.size, POINT_BLOCK):
            block = {f: a[start:start + POINT_BLOCK] for f, a in X.items()}
            m, sd = stack.predict(np.stack([block[f] for f in feats]), std)
            if gate:
                j = wanted.index("peak_pressure")
                m[j], s_j = gate.combine((m[j], None if sd is None else sd[j]), block, std)
                if std:
                    sd[j] = s_j
            means.append(m)
            stds.append(sd)
        m = np.concatenate(means, axis=1)
        sd = np.concatenate(stds, axis=1) if std else [None] * len(wanted)
        return {q: (m[i], sd[i]) for i, q in enumerate(wanted)}

    def _member(self, q: str) -> tuple[Posterior, str]:
        """(posterior, feature set) of the stacked GP that stands for ``q``: the gate's surface
        indicator in a gated peak pressure's place (all of them on the whole training set)."""
        if q == "peak_pressure" and self.peak_gate_:
            return self.peak_gate_.posteriors["surface"], self.peak_gate_.features["surface"]
        return self.posteriors_[q], self.features_[q]

    def _stack(self, qois: tuple) -> PosteriorStack:
        """The posteriors of ``qois`` (``_member``) stacked for one batched evaluation, built once
        per set of QoIs."""
        return self._cached(qois, lambda: PosteriorStack([self._member(q)[0] for q in qois]))

    def _cached(self, key, build):
        """``build()``, computed once per key for the fitted state: the cache is dropped whenever
        ``posteriors_`` is replaced (by ``fit`` or ``load``)."""
        cache = self.__dict__.get("_cache")
        if cache is None or cache[0] is not self.posteriors_:
            cache = self._cache = (self.posteriors_, {})
        if key not in cache[1]:
            cache[1][key] = build()
        return cache[1][key]

    def predict(self, kappa, width, speed, qois=None, warn: bool = True) -> dict:
        """{qoi: {"mean", "median", "lower95", "upper95"}} arrays over the points (SI units).

        Warns (``ExtrapolationWarning``) when a point lies outside the training box or
        nearest to a failed training sample (``extrapolation``); ``warn=False`` skips that check,
        for callers that report ``extrapolation`` themselves (``query``, ``map``)."""
        wanted, need = self._wanted(qois)
        lat = self.latent(kappa, width, speed, need)
        flags = self.extrapolation(kappa, width, speed) if warn else np.zeros(0, bool)
        if flags.any():
            warnings.warn(f"{int(flags.sum())} of {flags.size} points outside the training box or in a region "
                          "of failed training samples: the answer there is an extrapolation", ExtrapolationWarning,
                          stacklevel=2)
        out = {}
        by_transform = {}  # one vectorised back-transform per transform kind, not one per QoI
        for q in wanted:
            if q not in DERIVED:
                by_transform.setdefault(self.transforms_[q], []).append(q)
        for kind, qs in by_transform.items():
            bands = tf.predictive(kind, np.stack([lat[q][0] for q in qs]), np.stack([lat[q][1] for q in qs]))
            out.update({q: {b: v[i] for b, v in bands.items()} for i, q in enumerate(qs)})
        for q in wanted:
            if q in DERIVED:
                out[q] = self._ratio(*lat[DERIVED[q]], self.transforms_[DERIVED[q]])
        return {q: out[q] for q in wanted}

    def median(self, kappa, width, speed, qois=None) -> dict:
        """{qoi: median T⁻¹(m)} arrays over the points (SI units), from the latent means alone: no
        product with L⁻ᵀ, for uses that need no interval (a map's contour lines); a ratio is
        f/(1 − f) of its fraction's median.  No extrapolation check."""
        wanted, need = self._wanted(qois)
        lat = self.latent(kappa, width, speed, need, std=False)
        out = {}
        for q in wanted:
            f = tf.inverse(self.transforms_[DERIVED.get(q, q)], lat[DERIVED.get(q, q)][0])
            out[q] = f / (1.0 - f) if q in DERIVED else f
        return out

    def _wanted(self, qois) -> tuple[list, list]:
        """(the QoIs asked for, default all; the regressed QoIs they need), checked by name."""
        wanted = list(qois) if qois is not None else self.qoi_names
        unknown = [q for q in wanted if q not in self.qoi_names]
        if unknown:
            raise ParameterError(f"unknown QoI {unknown[0]!r}: expected one of {', '.join(self.qoi_names)}")
        return wanted, sorted({DERIVED.get(q, q) for q in wanted}, key=list(REGRESSED).index)

    @staticmethod
    def _ratio(m, s, kind) -> dict:
        """r = f/(1 − f) of the fraction f = T⁻¹(N(m, s²)): median and bounds mapped; the mean is the
        lognormal mean when T is the logit (r = exp z), else the median (r has a pole at f = 1)."""
        f = {b: tf.inverse(kind, m + c * tf.Z95 * s) for b, c in (("median", 0), ("lower95", -1), ("upper95", 1))}
        r = {b: v / (1.0 - v) for b, v in f.items()}
        if kind == "logit":
            r["mean"] = np.exp(m + 0.5 * s * s)
        else:
            r["mean"] = r["median"].copy()
            pole = (f["lower95"] < 1.0) & (f["upper95"] > 1.0)
            r["lower95"] = np.where(pole, -np.inf, r["lower95"])
            r["upper95"] = np.where(pole, np.inf, r["upper95"])
        return {b: r[b] for b in ("mean", "median", "lower95", "upper95")}

    def extrapolation_reasons(self, kappa, width, speed) -> list[str]:
        """Per point: "" inside the trusted region, else why not: outside the training box (the
        dataset's design bounds), or nearest (in the unit cube of log₁₀κ, w, log₁₀Ω) to a failed
        training sample rather than to a converged one."""
        outside, near_failed = self._extrapolation_masks(kappa, width, speed)
        why = [[] for _ in range(near_failed.size)]
        for name, mask in zip(PARAMETERS, outside, strict=True):
            lo, hi = self.bounds_[name]
            for i in np.flatnonzero(mask):
                why[i].append(f"outside the training box in {name} [{lo:.4g}, {hi:.4g}] {PARAMETER_UNITS[name]}")
        for i in np.flatnonzero(near_failed):
            why[i].append("nearest to a failed training sample")
        return ["; ".join(r) for r in why]

    def _extrapolation_masks(self, kappa, width, speed) -> tuple[np.ndarray, np.ndarray]:
        """((3, m) outside the training box per parameter, (m,) nearest to a failed training sample)."""
        self._check_fitted()
        k, w, s = _check_points(kappa, width, speed)
        outside = np.array([(a < self.bounds_[name][0] * (1 - 1e-9)) | (a > self.bounds_[name][1] * (1 + 1e-9))
                            for name, a in zip(PARAMETERS, (k, w, s), strict=True)])
        ok, bad = self._cached("design features", self._design_features)
        near_failed = np.zeros(k.size, bool)
        if bad.size:
            q = tf.features(k, w, s, self.bounds_, "log")
            near_failed = squared_distances(q, bad).min(1) < squared_distances(q, ok).min(1)
        return outside, near_failed

    def _design_points(self) -> tuple[dict, dict]:
        """Inputs of the converged and of the failed training samples."""
        return self.train_inputs_, self.failed_inputs_

    def _design_features(self) -> tuple[np.ndarray, np.ndarray]:
        """(log₁₀κ, w, log₁₀Ω) unit-cube features of the converged and of the failed training samples."""
        return tuple(tf.features(*(points[p] for p in PARAMETERS), self.bounds_, "log")
                     for points in self._design_points())

    def extrapolation(self, kappa, width, speed) -> np.ndarray:
        """Boolean per point: True where ``extrapolation_reasons`` gives a reason."""
        outside, near_failed = self._extrapolation_masks(kappa, width, speed)
        return outside.any(axis=0) | near_failed

    # ------------------------------------------------------------------ files
    def save(self, path: str) -> None:
        """Write the fitted model as a netCDF file (data only, never pickle), atomically."""
        from .io import save_surrogate

        self._check_fitted()
        save_surrogate(self, path)

    @classmethod
    def load(cls, path: str) -> "Surrogate":
        """Rebuild a fitted surrogate from its file without refitting (``io.load_surrogate``)."""
        from .io import load_surrogate

        return load_surrogate(path)
