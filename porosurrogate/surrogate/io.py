"""Surrogate model files: netCDF-4 written and read with netCDF4 alone (data, never pickle).

Schema ``porosurrogate.surrogate`` version 3.  The global attribute ``kind`` is ``"gp"`` (one
GP per QoI, stored in the root group) or ``"gp-mf"`` (multi-fidelity: the low level's GPs in
group ``low``, the residual GPs δ with their ``rho`` (qoi) in group ``high``, each group laid
out as a ``gp`` root).  Dimensions ``qoi`` (regressed QoIs), ``train``, ``feature`` (3),
``failed``.  Variables: ``train_kappa``/``train_width``/``train_speed`` (train; SI),
``failed_kappa``/... (failed), ``train_outputs`` (qoi, train; SI, untransformed),
``constant``, ``noise``, ``z_mean``, ``z_std``, ``log_marginal_likelihood`` (qoi),
``length_scale`` (qoi, feature), ``alpha`` (qoi, train).  A peak pressure modelled by its surface
gate (``peakgate``) is not in ``qoi``; its group ``peak_pressure_gate`` holds ``on_backing`` and
``train_outputs`` (train), per member (dimension ``member``: surface, backing, contact)
``constant``, ``noise``, ``z_mean``, ``z_std``, ``length_scale`` (member, feature), and the
weights ``alpha_surface`` (train), ``alpha_backing`` (backing), ``alpha_contact`` (contact); its
``metadata`` attribute gives the members' feature sets, log marginal likelihoods and variance
scales.  The Cholesky factor of each GP is not
stored (version 1 stored it, n² numbers per QoI): the loader recomputes it from the training
points and hyperparameters, exactly as the fit does (``Posterior.factored``).
The global attribute ``metadata`` is a JSON object: QoI names, transforms, units, design
bounds, feature set, fit settings.  ``mesh_level`` and ``fom_source_sha256`` are the
training dataset's.  Loading checks every shape, that every number is finite, and that
the stored weights solve the kernel system of the stored data and hyperparameters, so an
edited file is refused with a one-line message.
"""

from __future__ import annotations

import json
import os
from datetime import datetime, timezone

import numpy as np

from ..fileschema import check_schema
from ..params import ParameterError
from . import transforms as tf
from .peakgate import BRANCHES, MEMBERS, PeakGate, gate_targets
from .posterior import Posterior

SCHEMA = "porosurrogate.surrogate"
SCHEMA_VERSION = 3
KINDS = ("gp", "gp-mf")
_PER_QOI = ("constant", "noise", "z_mean", "z_std", "log_marginal_likelihood")
_HYPER = ("constant", "noise", "z_mean", "z_std")
GATE_GROUP = "peak_pressure_gate"


def _gp_metadata(model) -> str:
    from .gp import DERIVED

    return json.dumps({
        "qoi": list(model.posteriors_), "derived": DERIVED,
        "transforms": model.transforms_, "units": model.units_,
        "bounds": {k: list(v) for k, v in model.bounds_.items()},
        "features": model.features_, "features_setting": model.features,
        "restarts": int(model.restarts), "seed": int(model.seed), "mesh_level": model.mesh_level_,
        "kernel": "ConstantKernel * Matern(nu=2.5, anisotropic) + WhiteKernel; normalize_y; alpha=1e-10; "
                  "constant and noise multiplied by variance_scale = max(1, leave-one-out estimate)",
        "variance_scale": dict(model.variance_scale_),
    }, sort_keys=True)


def _variable(g, name, dims, data, units="1") -> None:
    v = g.createVariable(name, "f8", dims, zlib=True, complevel=4)
    v.units = units
    v[...] = data


def _write_gate(g, gate: PeakGate, outputs: np.ndarray) -> None:
    """A ``PeakGate`` into the new subgroup ``GATE_GROUP`` of ``g`` (which holds the ``train`` and
    ``feature`` dimensions); ``outputs`` are the training samples' peak pressures [Pa]."""
    gg = g.createGroup(GATE_GROUP)
    gg.setncattr("metadata", json.dumps({"features": gate.features, "variance_scale": gate.variance_scale,
                                         "log_marginal_likelihood": gate.log_marginal_likelihood}, sort_keys=True))
    gg.createDimension("member", len(MEMBERS))
    for b in BRANCHES:
        gg.createDimension(b, int(gate.posteriors[b].alpha.size))
    _variable(gg, "on_backing", ("train",), gate.on_backing.astype(float))
    _variable(gg, "train_outputs", ("train",), outputs, "Pa")
    post = [gate.posteriors[m] for m in MEMBERS]
    for key in _HYPER:
        _variable(gg, key, ("member",), [getattr(p, key) for p in post])
    _variable(gg, "length_scale", ("member", "feature"), np.array([p.length_scale for p in post]))
    for m, dim in zip(MEMBERS, ("train",) + BRANCHES, strict=True):
        _variable(gg, f"alpha_{m}", (dim,), gate.posteriors[m].alpha)


def _write_gp(g, model, extra=None) -> None:
    """One level's GPs into the netCDF group (or root) ``g``; ``extra`` maps name -> per-QoI values."""
    names = list(model.posteriors_)
    n, nf = model.n_train, len(model.failed_inputs_["kappa"])
    g.setncattr("metadata", _gp_metadata(model))
    for dim, size in (("qoi", len(names)), ("train", n), ("feature", 3), ("failed", nf)):
        g.createDimension(dim, size)

    for p in ("kappa", "width", "speed"):
        unit = {"kappa": "m2", "width": "m", "speed": "rad/s"}[p]
        _variable(g, f"train_{p}", ("train",), model.train_inputs_[p], unit)
        _variable(g, f"failed_{p}", ("failed",), model.failed_inputs_[p], unit)
    _variable(g, "train_outputs", ("qoi", "train"), np.array([model.train_outputs_[q] for q in names]))
    post = [model.posteriors_[q] for q in names]
    for key in _HYPER:
        _variable(g, key, ("qoi",), [getattr(p, key) for p in post])
    _variable(g, "log_marginal_likelihood", ("qoi",), [model.log_marginal_likelihood_[q] for q in names])
    _variable(g, "length_scale", ("qoi", "feature"), np.array([p.length_scale for p in post]))
    _variable(g, "alpha", ("qoi", "train"), np.array([p.alpha for p in post]))
    for key, values in (extra or {}).items():
        _variable(g, key, ("qoi",), [values[q] for q in names])
    if model.peak_gate_:
        _write_gate(g, model.peak_gate_, model.train_outputs_["peak_pressure"])


def save_surrogate(model, path: str) -> None:
    """Write a fitted ``Surrogate`` or ``MultiFidelitySurrogate`` to ``path`` (temporary name, then rename)."""
    import netCDF4

    from .. import __version__
    from ..commands.common import atomic_write

    def write(tmp):
        with netCDF4.Dataset(tmp, "w", format="NETCDF4") as nc:
            nc.setncatts({
                "schema": SCHEMA, "schema_version": np.int32(SCHEMA_VERSION), "kind": model.kind,
                "title": "porosurrogate Gaussian-process surrogate of the bearing QoIs",
                "package_version": __version__, "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "mesh_level": model.mesh_level_, "fom_source_sha256": model.fom_source_sha256_,
            })
            if model.kind == "gp":
                _write_gp(nc, model)
            else:
                nc.setncattr("low_mesh_level", model.low_.mesh_level_)
                nc.setncattr("low_fom_source_sha256", model.low_.fom_source_sha256_)
                _write_gp(nc.createGroup("low"), model.low_)
                _write_gp(nc.createGroup("high"), model, extra={"rho": model.rho_})

    atomic_write(path, write)


def _read_gp(g, path: str, model, where: str = "", offset=None, extra=()):
    """Fill ``model`` from the group ``g``; ``offset(q, X)`` is subtracted from the latent targets
    before the weights are checked (the low level's contribution ρ m_lo for a residual GP)."""
    from .gp import DERIVED, PARAMETERS, REGRESSED

    try:
        meta = json.loads(g.getncattr("metadata"))
        names = list(meta["qoi"])
        data = {k: np.asarray(v[...], float) for k, v in g.variables.items()}
    except Exception as exc:
        raise ParameterError(f"{path}{where} is truncated or corrupt ({type(exc).__name__}: {exc})") from None
    gated = GATE_GROUP in g.groups
    if sorted(names + ["peak_pressure"] * gated) != sorted(REGRESSED) or dict(meta.get("derived", {})) != DERIVED:
        raise ParameterError(f"{path}{where} regresses {names}{' and a gated peak_pressure' * gated}: this "
                             f"porosurrogate expects {list(REGRESSED)}")
    feats = meta.get("features")
    if not isinstance(feats, dict) or set(feats) != set(names) or not set(feats.values()) <= set(tf.FEATURES):
        raise ParameterError(f"{path}{where}: features {feats!r} must give one of {tf.FEATURES} per QoI")
    bad_tf = {q: t for q, t in meta.get("transforms", {}).items() if t not in tf.TRANSFORMS}
    if bad_tf or set(meta.get("transforms", {})) != set(REGRESSED):
        raise ParameterError(f"{path}{where}: transforms {meta.get('transforms')!r} are not one of "
                             f"{tf.TRANSFORMS} per QoI")
    nq = len(names)
    n = data.get("train_kappa", np.empty(0)).size
    nf = data.get("failed_kappa", np.empty(0)).size
    shapes = {f"train_{p}": (n,) for p in PARAMETERS} | {f"failed_{p}": (nf,) for p in PARAMETERS} | {
        "train_outputs": (nq, n), "length_scale": (nq, 3), "alpha": (nq, n)
    } | {k: (nq,) for k in _PER_QOI + tuple(extra)}
    for k, shape in shapes.items():
        if k not in data:
            raise ParameterError(f"{path}{where} lacks variable {k!r}")
        if data[k].shape != shape:
            raise ParameterError(f"{path}{where}: variable {k} has shape {data[k].shape}, expected {shape}")
        if not np.all(np.isfinite(data[k])):
            raise ParameterError(f"{path}{where}: variable {k} holds non-finite values")
    if n < 4:
        raise ParameterError(f"{path}{where} holds {n} training points: at least 4 are needed")

    model.features, model.restarts, model.seed = (meta.get("features_setting", "auto"), meta.get("restarts", 0),
                                                  meta.get("seed", 0))
    model.features_ = dict(feats)
    model.bounds_ = {p: tuple(float(x) for x in meta["bounds"][p]) for p in PARAMETERS}
    model.train_inputs_ = {p: data[f"train_{p}"] for p in PARAMETERS}
    model.failed_inputs_ = {p: data[f"failed_{p}"] for p in PARAMETERS}
    model.mesh_level_ = str(meta.get("mesh_level", "unknown"))
    model.units_ = dict(meta["units"])
    model.transforms_ = dict(meta["transforms"])
    model.variance_scale_ = {q: float(v) for q, v in meta.get("variance_scale", {}).items()}
    model.train_outputs_, model.posteriors_, model.log_marginal_likelihood_ = {}, {}, {}
    for i, q in enumerate(names):
        X = model.train_features(model.features_[q])
        y = data["train_outputs"][i]
        target = tf.forward(model.transforms_[q], y)
        if offset is not None:
            target = target - offset(q, i, X)
        hyper = {k: data[k][i] for k in _HYPER + ("length_scale",)}
        model.posteriors_[q] = _checked_posterior(X, hyper, data["alpha"][i], target, f"{path}{where}", q)
        model.train_outputs_[q] = y
        model.log_marginal_likelihood_[q] = float(data["log_marginal_likelihood"][i])
    model.peak_gate_ = _read_gate(g[GATE_GROUP], model, f"{path}{where} (group {GATE_GROUP})") if gated else None
    return {k: data[k] for k in extra}


def _checked_posterior(X, hyper: dict, alpha, target, where: str, what: str) -> Posterior:
    """The posterior of stored hyperparameters ``hyper`` (constant, noise, z_mean, z_std,
    length_scale) and weights, refactored (``Posterior.factored``); a one-line ParameterError
    at ``where`` naming the GP ``what`` unless it is positive definite and the weights solve the
    kernel system for the latent ``target``."""
    try:
        post = Posterior.factored(X, hyper["constant"], hyper["length_scale"], hyper["noise"], hyper["z_mean"],
                                  hyper["z_std"], alpha)
    except np.linalg.LinAlgError:
        raise ParameterError(f"{where}: the hyperparameters of {what} do not give a positive-definite kernel matrix "
                             "(edited file?)") from None
    z = (np.asarray(target, float) - post.z_mean) / post.z_std
    if not np.all(np.isfinite(z)):
        raise ParameterError(f"{where}: the training outputs of {what} are outside its transform's domain "
                             "(edited file?)")
    if np.abs(post.L @ (post.L.T @ post.alpha) - z).max() > 1e-6 * max(1.0, np.abs(z).max()):
        raise ParameterError(f"{where}: the stored weights of {what} do not match its training outputs and "
                             "hyperparameters (edited file?)")
    return post


def _read_gate(g, model, where: str) -> PeakGate:
    """The ``PeakGate`` of the group ``g``, checked like the QoIs' GPs; sets the model's peak-pressure
    training outputs."""
    try:
        meta = json.loads(g.getncattr("metadata"))
        data = {k: np.asarray(v[...], float) for k, v in g.variables.items()}
        feats = {m: meta["features"][m] for m in MEMBERS}
    except Exception as exc:
        raise ParameterError(f"{where} is truncated or corrupt ({type(exc).__name__}: {exc})") from None
    if not set(feats.values()) <= set(tf.FEATURES):
        raise ParameterError(f"{where}: features {feats!r} must give one of {tf.FEATURES} per member")
    n = model.n_train
    flags = data.get("on_backing", np.empty(0))
    if flags.shape != (n,) or not np.all((flags == 0) | (flags == 1)):
        raise ParameterError(f"{where}: on_backing must hold {n} flags of 0 or 1")
    on_backing = flags == 1
    sizes = {"surface": n, "backing": int(on_backing.sum()), "contact": int((~on_backing).sum())}
    shapes = {"train_outputs": (n,), "length_scale": (len(MEMBERS), 3)} | {k: (len(MEMBERS),) for k in _HYPER} | {
        f"alpha_{m}": (sizes[m],) for m in MEMBERS}
    for k, shape in shapes.items():
        if k not in data or data[k].shape != shape:
            raise ParameterError(f"{where}: variable {k} has shape {data[k].shape if k in data else None}, "
                                 f"expected {shape}")
        if not np.all(np.isfinite(data[k])):
            raise ParameterError(f"{where}: variable {k} holds non-finite values")
    y = data["train_outputs"]
    targets = gate_targets(tf.forward("log", y), on_backing)
    rows = {"surface": slice(None), "backing": on_backing, "contact": ~on_backing}
    posteriors = {}
    for j, m in enumerate(MEMBERS):
        hyper = {k: data[k][j] for k in _HYPER + ("length_scale",)}
        posteriors[m] = _checked_posterior(model.train_features(feats[m])[rows[m]], hyper, data[f"alpha_{m}"],
                                           targets[m], where, f"member {m}")
    model.train_outputs_["peak_pressure"] = y
    return PeakGate(on_backing, posteriors, feats, {m: float(v) for m, v in meta["log_marginal_likelihood"].items()},
                    {m: float(v) for m, v in meta["variance_scale"].items()})


def load_surrogate(path: str):
    """Read a surrogate file (``gp`` or ``gp-mf``); a missing, foreign, truncated or edited file
    raises ParameterError with one line."""
    import netCDF4

    from .gp import Surrogate
    from .multifidelity import MultiFidelitySurrogate

    if not os.path.isfile(path):
        raise ParameterError(f"model file {path!r} does not exist")
    try:
        nc = netCDF4.Dataset(path, "r")
    except Exception as exc:
        raise ParameterError(f"{path} is not a readable netCDF file ({type(exc).__name__})") from None
    with nc:
        attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
        check_schema(path, attrs, SCHEMA, SCHEMA_VERSION, "surrogate model")
        kind = attrs.get("kind")
        if kind not in KINDS:
            raise ParameterError(f"{path} has kind = {kind!r}, expected one of {', '.join(KINDS)}")
        if kind == "gp":
            model = Surrogate()
            _read_gp(nc, path, model)
        else:
            if set(nc.groups) != {"low", "high"}:
                raise ParameterError(f"{path} (kind gp-mf) must hold the groups low and high, found "
                                     f"{sorted(nc.groups)}")
            low = Surrogate()
            _read_gp(nc["low"], path, low, where=" (group low)")
            low.fom_source_sha256_ = str(attrs.get("low_fom_source_sha256", "unrecorded"))
            model = MultiFidelitySurrogate()
            model.low_ = low
            high = nc["high"]
            rho = np.asarray(high["rho"][...], float) if "rho" in high.variables else None  # checked in _read_gp

            def offset(q, i, X):
                points = (model.train_inputs_[p] for p in ("kappa", "width", "speed"))
                return rho[i] * low.latent(*points, [q], std=False)[q][0]

            stored = _read_gp(high, path, model, where=" (group high)", offset=offset, extra=("rho",))
            model.rho_ = {q: float(r) for q, r in zip(model.posteriors_, stored["rho"], strict=True)}
    model.mesh_level_ = str(attrs.get("mesh_level", model.mesh_level_))
    model.fom_source_sha256_ = str(attrs.get("fom_source_sha256", "unrecorded"))
    return model
