"""Gaussian-process surrogate: transforms, the numpy posterior against scikit-learn, interval
coverage where the truth is known, extrapolation, model files, and the query/map/train-gp CLI."""

import json
import os
import pickle
import subprocess
import sys
import warnings

import netCDF4
import numpy as np
import pytest
import xarray as xr

from porosurrogate.cli import main
from porosurrogate.params import ParameterError
from porosurrogate.surrogate import COARSE_MODEL, DEFAULT_MODEL, DERIVED, REGRESSED, ExtrapolationWarning, Surrogate
from porosurrogate.surrogate import transforms as tf
from porosurrogate.surrogate.posterior import Posterior

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(ROOT, "datasets", "bearing_train.nc")
# the shipped coarse model's training data: the first 768 points of the Sobol' sequence, in four campaigns
# (datasets/README.md); the multi-fidelity model's coarse level is the first 128 alone (docs/surrogate.md)
TRAIN_SHIPPED = [TRAIN] + [os.path.join(ROOT, "datasets", f)
                           for f in ("bearing_train_ext.nc", "bearing_train_ext2.nc", "bearing_train_ext3.nc")]
TRAIN_DEFAULT = os.path.join(ROOT, "datasets", "bearing_default_train.nc")
BOUNDS = {"kappa": (1e-17, 1e-12), "width": (1.5e-3, 8e-3), "speed": (0.1, 10.0)}


def truth(kappa, width, speed):
    """Smooth synthetic QoIs of the right signs and ranges (a stand-in bearing)."""
    a = (np.log10(kappa) + 17) / 5 - np.log10(speed) / 4   # ~ mobility
    b = (width - 1.5e-3) / 6.5e-3
    f_bs = 1.0 / (1.0 + np.exp(3.0 * (a - 0.6) + 0.5 * b))
    f_ls = 1.0 / (1.0 + np.exp(2.5 * (a - 0.8) - 0.3 * b))
    total = 0.05 + 0.3 * b + 0.02 * np.sin(3 * a)
    return {
        "fluid_load_bs": total * f_bs, "solid_load_bs": total * (1 - f_bs) - 0.03,
        "fluid_load_ls": total * f_ls, "solid_load_ls": total * (1 - f_ls), "total_load": total,
        "fluid_load_fraction_bs": f_bs, "fluid_load_fraction_ls": f_ls,
        "peak_pressure": 1e3 * np.exp(2 * (1 - a) + b), "peak_von_mises": 2e4 * (1 + 0.3 * a * b),
        "min_gap": 8.7e-7 * (1 + 0.01 * a),
    }


def synthetic_dataset(n=64, seed=3, failed=()):
    from scipy.stats import qmc

    u = qmc.Sobol(3, seed=seed).random(n)
    k = 10 ** (-17 + 5 * u[:, 0])
    w = 1.5e-3 + 6.5e-3 * u[:, 1]
    s = 10 ** (-1 + 2 * u[:, 2])
    status = np.zeros(n, np.int8)
    status[list(failed)] = 1
    vals = truth(k, w, s)
    data = {q: ("sample", np.where(status == 0, v, np.nan), {"units": "N" if "load" in q and "fraction" not in q
                                                             else "1"}) for q, v in vals.items()}
    data["status"] = ("sample", status)
    ds = xr.Dataset(data, coords={"kappa": ("sample", k), "width": ("sample", w), "speed": ("sample", s)})
    ds.attrs.update({f"bounds_{p}": np.array(v) for p, v in BOUNDS.items()})
    ds.attrs.update(mesh_level="synthetic", fom_source_sha256="test")
    return ds


@pytest.fixture(scope="module")
def fitted():
    return Surrogate(restarts=1, seed=0).fit(synthetic_dataset())


# ----------------------------------------------------------------------------- transforms
def test_transforms_round_trip_and_quantiles():
    rng = np.random.default_rng(0)
    for kind, y in (("identity", rng.normal(size=50)), ("log", rng.uniform(1e-8, 1e3, 50)),
                    ("logit", rng.uniform(1e-6, 1 - 1e-6, 50))):
        np.testing.assert_allclose(tf.inverse(kind, tf.forward(kind, y)), y, rtol=1e-10, atol=1e-15)
    # mean and bounds of the back-transformed Gaussian against sampling
    m, s = np.array([0.3]), np.array([0.8])
    z = m + s * rng.standard_normal(400_000)
    for kind in ("log", "logit"):
        p = tf.predictive(kind, m, s)
        yz = tf.inverse(kind, z)
        assert p["mean"][0] == pytest.approx(yz.mean(), rel=5e-3)
        assert np.mean(yz < p["lower95"][0]) == pytest.approx(0.025, abs=2e-3)
        assert np.mean(yz > p["upper95"][0]) == pytest.approx(0.025, abs=2e-3)
        assert p["lower95"][0] < p["median"][0] < p["upper95"][0]


def test_choose_transform_falls_back_to_identity():
    assert tf.choose_transform([0.1, 2.0], "log") == "log"
    assert tf.choose_transform([-0.1, 2.0], "log") == "identity"
    assert tf.choose_transform([0.1, 0.9], "logit") == "logit"
    assert tf.choose_transform([0.1, 1.2], "logit") == "identity"


def test_mobility_feature_is_log_kappa_over_speed():
    X = tf.features([1e-15, 1e-14], [3e-3, 3e-3], [1.0, 10.0], BOUNDS, "mobility")
    assert X[0, 0] == pytest.approx(X[1, 0])  # same kappa/Omega
    assert np.all((X >= 0) & (X <= 1))


# ----------------------------------------------------------------------------- posterior
def test_lower_triangular_inverse_by_halving():
    """The recursive inverse of a lower triangular matrix (odd sizes, several levels) is lower
    triangular and inverts it to round-off, as the general solve does."""
    from porosurrogate.surrogate.posterior import lower_triangular_inverse

    rng = np.random.default_rng(3)
    for n, block in ((1, 64), (37, 64), (201, 16)):
        A = rng.standard_normal((n, n))
        L = np.linalg.cholesky(A @ A.T + n * np.eye(n))
        X = lower_triangular_inverse(L, block)
        assert np.array_equal(X, np.tril(X))
        assert np.abs(L @ X - np.eye(n)).max() < 1e-13
        np.testing.assert_allclose(X, np.linalg.inv(L), rtol=0, atol=1e-13 * np.abs(X).max())


def test_numpy_posterior_equals_scikit_learn():
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    rng = np.random.default_rng(1)
    X = rng.uniform(size=(40, 3))
    y = np.sin(4 * X[:, 0]) + X[:, 1] ** 2 + 0.01 * rng.standard_normal(40)
    kernel = ConstantKernel(1.0) * Matern(length_scale=[0.5, 0.5, 0.5], nu=2.5) + WhiteKernel(1e-4)
    gpr = GaussianProcessRegressor(kernel, alpha=1e-10, normalize_y=True, random_state=0).fit(X, y)
    k = gpr.kernel_
    post = Posterior(X=X, constant=k.k1.k1.constant_value, length_scale=np.asarray(k.k1.k2.length_scale),
                     noise=k.k2.noise_level, z_mean=float(gpr._y_train_mean), z_std=float(gpr._y_train_std),
                     alpha=gpr.alpha_.ravel(), L=gpr.L_)
    Xs = rng.uniform(size=(200, 3))
    m_ref, s_ref = gpr.predict(Xs, return_std=True)
    m, s = post.predict(Xs)
    # round-off on the outputs' scale (~1): BLAS builds sum in other orders, and a mean near zero
    # differed by 2.7e-12 (1.9e-10 relative) on numpy 2.4.6; a wrong posterior is off by >= 1e-4
    np.testing.assert_allclose(m, m_ref, rtol=1e-10, atol=1e-10 * np.abs(m_ref).max())
    np.testing.assert_allclose(s, s_ref, rtol=1e-7)
    assert post.factor_error() < 1e-8


def test_leave_one_out_amplitude_against_refactoring():
    """λ of ``loo_variance_scale`` against n refits with one sample left out (same hyperparameters,
    standardised units); the rescaled posterior keeps the mean, scales the variance by λ and has
    λ = 1."""
    from porosurrogate.surrogate.posterior import JITTER, matern52

    rng = np.random.default_rng(3)
    X = rng.uniform(size=(30, 3))
    z = np.sin(3 * X[:, 0]) + X[:, 2]
    z = (z - z.mean()) / z.std()
    ell, c, noise = np.array([0.4, 0.7, 0.5]), 1.3, 1e-3
    K = c * matern52(X, X, ell) + (noise + JITTER) * np.eye(30)
    L = np.linalg.cholesky(K)
    post = Posterior(X=X, constant=c, length_scale=ell, noise=noise, z_mean=0.0, z_std=1.0,
                     alpha=np.linalg.solve(K, z), L=L)
    sq = []
    for i in range(30):
        keep = np.arange(30) != i
        k_i = K[keep, i]
        m = k_i @ np.linalg.solve(K[np.ix_(keep, keep)], z[keep])
        var = K[i, i] - k_i @ np.linalg.solve(K[np.ix_(keep, keep)], k_i)
        sq.append((z[i] - m) ** 2 / var)
    lam = post.loo_variance_scale()
    assert lam == pytest.approx(np.mean(sq), rel=1e-8) and lam != pytest.approx(1.0, abs=0.05)
    Xs = rng.uniform(size=(50, 3))
    m0, s0 = post.predict(Xs)
    m1, s1 = post.scaled(lam).predict(Xs)
    np.testing.assert_allclose(m1, m0, rtol=0, atol=1e-8)
    np.testing.assert_allclose(s1, np.sqrt(lam) * s0, rtol=1e-6)
    assert post.scaled(lam).loo_variance_scale() == pytest.approx(1.0, rel=1e-6)
    assert post.scaled(lam).factor_error() < 1e-8


# ----------------------------------------------------------------------------- fit / predict
def test_coverage_on_a_known_function(fitted):
    rng = np.random.default_rng(7)
    n = 300
    k = 10 ** rng.uniform(-17, -12, n)
    w = rng.uniform(1.5e-3, 8e-3, n)
    s = 10 ** rng.uniform(-1, 1, n)
    pred = fitted.predict(k, w, s)
    y = truth(k, w, s)
    for q in REGRESSED:
        inside = np.mean((pred[q]["lower95"] <= y[q]) & (y[q] <= pred[q]["upper95"]))
        assert 0.85 <= inside <= 1.0, (q, inside)
        rel = np.abs(pred[q]["mean"] - y[q]) / np.abs(y[q])
        assert np.median(rel) < 0.02, (q, np.median(rel))
    f = y["fluid_load_fraction_bs"]
    r = pred["fluid_solid_ratio_bs"]
    inside = np.mean((r["lower95"] <= f / (1 - f)) & (f / (1 - f) <= r["upper95"]))
    assert inside >= 0.85


def test_transforms_chosen_from_the_data(fitted):
    assert fitted.transforms_["solid_load_bs"] == "identity"  # the synthetic solid BS load changes sign
    assert fitted.transforms_["fluid_load_fraction_ls"] == "logit"
    assert fitted.transforms_["peak_pressure"] == "log"


def test_extrapolation_flag_and_warning():
    ds = synthetic_dataset(n=32, failed=(5,))
    model = Surrogate(restarts=0).fit(ds)
    inside = (1e-15, 4e-3, 1.0)
    fk, fw, fs = (float(ds[p].values[5]) for p in ("kappa", "width", "speed"))
    flags = model.extrapolation([inside[0], 1e-11, fk], [inside[1], 4e-3, fw], [inside[2], 1.0, fs])
    assert flags.tolist() == [False, True, True]
    reasons = model.extrapolation_reasons([1e-11, fk], [4e-3, fw], [1.0, fs])
    assert "kappa" in reasons[0] and "failed" in reasons[1]
    with pytest.warns(ExtrapolationWarning):
        model.predict(1e-11, 4e-3, 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.predict(*inside)  # no warning inside


def test_bad_query_points(fitted):
    for bad in ((np.nan, 3e-3, 1.0), (1e-15, -1.0, 1.0), (1e-15, 3e-3, 0.0)):
        with pytest.raises(ParameterError):
            fitted.predict(*bad)
    with pytest.raises(ParameterError, match="unknown QoI"):
        fitted.predict(1e-15, 3e-3, 1.0, ["nope"])
    with pytest.raises(ParameterError, match="not fitted"):
        Surrogate().predict(1e-15, 3e-3, 1.0)


# ----------------------------------------------------------------------------- files
def test_save_load_reproduces_predictions(fitted, tmp_path):
    path = str(tmp_path / "m.nc")
    fitted.save(path)
    back = Surrogate.load(path)
    pts = (np.logspace(-16.5, -12.5, 7), np.linspace(2e-3, 7e-3, 7), np.logspace(-0.8, 0.8, 7))
    a, b = fitted.predict(*pts), back.predict(*pts)
    for q in fitted.qoi_names:
        for key in ("mean", "lower95", "upper95"):
            np.testing.assert_allclose(b[q][key], a[q][key], rtol=1e-12)
    assert back.transforms_ == fitted.transforms_ and back.mesh_level_ == "synthetic"


def _edit(path, fn):
    with netCDF4.Dataset(path, "a") as nc:
        fn(nc)


def test_bad_model_files(fitted, tmp_path):
    good = str(tmp_path / "good.nc")
    fitted.save(good)
    raw = open(good, "rb").read()
    cases = {}
    p = tmp_path / "truncated.nc"
    p.write_bytes(raw[: len(raw) // 2])
    cases["truncated"] = (str(p), "not a readable netCDF|truncated")
    p = tmp_path / "text.nc"
    p.write_text("hello")
    cases["text"] = (str(p), "not a readable netCDF")
    for name, edit, msg in (
        ("schema", lambda nc: nc.setncattr("schema", "other"), "not a porosurrogate surrogate"),
        ("version", lambda nc: nc.setncattr("schema_version", "x"), "schema_version"),
        ("kind", lambda nc: nc.setncattr("kind", "rom"), "kind"),
        ("nan", lambda nc: nc.variables["alpha"].__setitem__((0, 0), np.nan), "non-finite"),
        ("alpha", lambda nc: nc.variables["alpha"].__setitem__((0, 0), 123.0), "weights .* do not match"),
        ("hyper", lambda nc: nc.variables["length_scale"].__setitem__((1, 0), 9.0), "weights .* do not match"),
        ("not-pd", lambda nc: nc.variables["noise"].__setitem__(1, -9.0), "not give a positive-definite"),
        ("outputs", lambda nc: nc.variables["train_outputs"].__setitem__((2, 3), 0.5), "do not match"),
    ):
        q = tmp_path / f"{name}.nc"
        q.write_bytes(raw)
        _edit(str(q), edit)
        cases[name] = (str(q), msg)
    for path, msg in cases.values():
        with pytest.raises(ParameterError, match=msg):
            Surrogate.load(path)
    with pytest.raises(ParameterError, match="does not exist"):
        Surrogate.load(str(tmp_path / "missing.nc"))


# ----------------------------------------------------------------------------- peak-pressure gate
def kinked_dataset(n, seed):
    """``synthetic_dataset`` whose peak pressure is the larger of two smooth branches, recorded
    (``peak_pressure_r``) at the backing surface's radius where the first is the larger."""
    from porosurrogate.params import BearingGeometry

    ds = synthetic_dataset(n=n, seed=seed)
    a = (np.log10(ds.kappa.values) + 17) / 5 - np.log10(ds.speed.values) / 4
    backing, contact = kinked_branches(a, ds.width.values)
    ds["peak_pressure"].values = np.maximum(backing, contact)
    geometry = BearingGeometry()
    ds["peak_pressure_r"] = ("sample", np.where(backing >= contact, geometry.inner_radius, geometry.outer_radius))
    return ds


def kinked_branches(a, width):
    """The two branches: flat in the mobility-like a on the backing surface, rising in the contact."""
    b = (width - 1.5e-3) / 6.5e-3
    return 5e3 * np.exp(0.1 * a + 0.2 * b), 5e3 * np.exp(2.0 * (a - 0.5) + 0.1 * b)


@pytest.fixture(scope="module")
def gated():
    return Surrogate(restarts=0, seed=0).fit(kinked_dataset(160, 5))


def test_peak_gate_follows_a_kink(gated):
    """On the maximum of two smooth branches the gate is used, and beats one smooth GP of the same
    data where the kink is, in the median (the single GP: the same fit without the peak's location)."""
    from porosurrogate.surrogate.peakgate import MIN_BRANCH

    gate = gated.peak_gate_
    assert gate is not None and "peak_pressure" not in gated.posteriors_
    assert min(gate.on_backing.sum(), (~gate.on_backing).sum()) >= MIN_BRANCH
    single = Surrogate(restarts=0, seed=0).fit(kinked_dataset(160, 5).drop_vars("peak_pressure_r"))
    assert single.peak_gate_ is None
    rng = np.random.default_rng(2)
    k, w, s = 10 ** rng.uniform(-17, -12, 400), rng.uniform(1.5e-3, 8e-3, 400), 10 ** rng.uniform(-1, 1, 400)
    a = (np.log10(k) + 17) / 5 - np.log10(s) / 4
    true = np.maximum(*kinked_branches(a, w))
    near = np.abs(a - 0.5) < 0.1  # the branches cross at a ≈ 0.5
    err = {name: np.abs(m.predict(k, w, s, ["peak_pressure"])["peak_pressure"]["median"] / true - 1)
           for name, m in (("gate", gated), ("single", single))}
    assert near.sum() > 20
    # (the maximum is set by the points whose surface the indicator gets wrong: there the answer is
    # the lower branch, as off as the branches are apart; docs/surrogate.md)
    assert np.median(err["gate"][near]) < 0.1 * np.median(err["single"][near]), \
        {n: np.median(e[near]) for n, e in err.items()}
    p = gated.predict(k, w, s, ["peak_pressure"])["peak_pressure"]
    coverage = np.mean((p["lower95"] <= true) & (true <= p["upper95"]))
    assert 0.9 <= coverage <= 1.0, coverage


def test_peak_gate_widens_where_the_surface_is_uncertain(gated):
    """Where the surface indicator's interval holds 0 the latent interval covers both branches'."""
    from porosurrogate.surrogate.peakgate import BRANCHES

    gate = gated.peak_gate_
    rng = np.random.default_rng(4)
    k, w, s = 10 ** rng.uniform(-17, -12, 400), rng.uniform(1.5e-3, 8e-3, 400), 10 ** rng.uniform(-1, 1, 400)
    X = {f: tf.features(k, w, s, gated.bounds_, f) for f in tf.FEATURES}
    m_t, s_t = gate.posteriors["surface"].predict(X[gate.features["surface"]])
    m, sd = gate.combine((m_t, s_t), X)
    unsure = np.abs(m_t) < tf.Z95 * s_t
    assert 0 < unsure.sum() < unsure.size
    for b in BRANCHES:
        mb, sb = gate.posteriors[b].predict(X[gate.features[b]])
        assert np.all(m[unsure] - tf.Z95 * sd[unsure] <= mb[unsure] - tf.Z95 * sb[unsure] + 1e-12)
        assert np.all(m[unsure] + tf.Z95 * sd[unsure] >= mb[unsure] + tf.Z95 * sb[unsure] - 1e-12)
        sure = ~unsure & ((m_t > 0) == (b == "contact"))
        np.testing.assert_array_equal(m[sure], mb[sure])
        np.testing.assert_array_equal(sd[sure], sb[sure])


def test_prediction_in_point_blocks_equals_one_block(gated, monkeypatch):
    """The batched evaluation in blocks of points (gate included) gives what one block gives, to
    the round-off of the GEMM form of the squared distances, which BLAS blocks by the batch's size."""
    from porosurrogate.surrogate import gp

    rng = np.random.default_rng(8)
    pts = (10 ** rng.uniform(-17, -12, 50), rng.uniform(1.5e-3, 8e-3, 50), 10 ** rng.uniform(-1, 1, 50))
    whole = gated.latent(*pts)
    monkeypatch.setattr(gp, "POINT_BLOCK", 7)
    for q, (m, s) in gated.latent(*pts).items():
        np.testing.assert_allclose(m, whole[q][0], rtol=1e-8, atol=1e-8, err_msg=q)
        # (a deviation ~1e-5 at a training point is c + σ²_n − ‖v‖² after cancellation: absolute round-off)
        np.testing.assert_allclose(s, whole[q][1], rtol=1e-8, atol=1e-6, err_msg=q)


def test_median_from_the_means_alone_equals_predict(gated):
    """``median`` (latent means only, no variance product) is ``predict``'s median, for a gated
    model and for the shipped multi-fidelity one."""
    rng = np.random.default_rng(9)
    pts = (10 ** rng.uniform(-17, -12, 40), rng.uniform(1.5e-3, 8e-3, 40), 10 ** rng.uniform(-1, 1, 40))
    for model in (gated, Surrogate.load(DEFAULT_MODEL)):
        full, med = model.predict(*pts, warn=False), model.median(*pts)
        assert set(med) == set(model.qoi_names)
        for q in model.qoi_names:
            np.testing.assert_allclose(med[q], full[q]["median"], rtol=1e-12, err_msg=q)


def test_peak_gate_save_load_and_bad_files(gated, tmp_path):
    path = str(tmp_path / "gated.nc")
    gated.save(path)
    back = Surrogate.load(path)
    assert back.peak_gate_.features == gated.peak_gate_.features
    pts = (np.logspace(-16.5, -12.5, 7), np.linspace(2e-3, 7e-3, 7), np.logspace(-0.8, 0.8, 7))
    a, b = gated.predict(*pts), back.predict(*pts)
    for q in gated.qoi_names:
        for key in ("mean", "lower95", "upper95"):
            np.testing.assert_allclose(b[q][key], a[q][key], rtol=1e-12)
    raw = open(path, "rb").read()
    for name, edit, msg in (
        ("flag", lambda g: g.variables["on_backing"].__setitem__(0, 0.5), "on_backing"),
        ("member-alpha", lambda g: g.variables["alpha_contact"].__setitem__(0, 9.0), "weights of member contact"),
        ("outputs", lambda g: g.variables["train_outputs"].__setitem__(1, 1.0), "do not match"),
        ("nan", lambda g: g.variables["noise"].__setitem__(1, np.nan), "non-finite"),
    ):
        q = tmp_path / f"{name}.nc"
        q.write_bytes(raw)
        _edit(str(q), lambda nc, edit=edit: edit(nc.groups["peak_pressure_gate"]))
        with pytest.raises(ParameterError, match=msg):
            Surrogate.load(str(q))
    q = tmp_path / "no-gate.nc"  # the gate's group removed: the file no longer regresses the peak pressure
    q.write_bytes(raw)
    _edit(str(q), lambda nc: nc.renameGroup("peak_pressure_gate", "other"))
    with pytest.raises(ParameterError, match="expects"):
        Surrogate.load(str(q))


def test_adaptive_sampling_refuses_a_gated_peak_pressure(gated):
    from porosurrogate.surrogate.acquisition import propose

    with pytest.raises(ParameterError, match="gated"):
        propose(gated, "peak_pressure", 2, n_candidates=64)
    assert propose(gated, "fluid_load_fraction_bs", 2, n_candidates=64)["kappa"].shape == (2,)


def test_multifidelity_over_a_gated_low_level(tmp_path):
    """A gated coarse level feeds co-kriging through its latent Gaussian, and saves and loads."""
    from porosurrogate.surrogate import MultiFidelitySurrogate

    mf = MultiFidelitySurrogate(restarts=0).fit(kinked_dataset(160, 5), kinked_dataset(16, 9))
    assert mf.low_.peak_gate_ is not None and mf.peak_gate_ is None
    path = str(tmp_path / "mf_gated.nc")
    mf.save(path)
    back = Surrogate.load(path)
    pts = (np.logspace(-16.5, -12.5, 7), np.linspace(2e-3, 7e-3, 7), np.logspace(-0.8, 0.8, 7))
    a, b = mf.predict(*pts), back.predict(*pts)
    np.testing.assert_allclose(b["peak_pressure"]["upper95"], a["peak_pressure"]["upper95"], rtol=1e-12)


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ['PORO_SENTINEL']}",))


def test_loading_never_unpickles(tmp_path, monkeypatch):
    sentinel = tmp_path / "ran"
    monkeypatch.setenv("PORO_SENTINEL", str(sentinel))
    path = tmp_path / "evil.nc"
    path.write_bytes(pickle.dumps(_Payload()))
    with pytest.raises(ParameterError):
        Surrogate.load(str(path))
    assert main(["query", "--model", str(path), "--kappa", "1e-15", "--width", "3e-3", "--speed", "1"]) == 2
    assert not sentinel.exists()


# ----------------------------------------------------------------------------- shipped model + CLI
def test_query_cli_json_and_batch(tmp_path, capsys):
    assert main(["query", "--kappa", "1e-15", "--width", "3.5e-3", "--speed", "1", "--json", "-"]) == 0
    out = json.loads(capsys.readouterr().out)
    pt = out["points"][0]
    assert out["model"]["mesh_level"] == "default" and out["model"]["calibrated_to"] == "default mesh"
    assert out["model"]["kind"] == "gp-mf" and out["model"]["low_mesh_level"] == "coarse"
    assert pt["extrapolation"] is False
    assert set(pt["qoi"]) == set(REGRESSED) | set(DERIVED)
    f = pt["qoi"]["fluid_load_fraction_bs"]
    assert f["lower95"] < f["median"] < f["upper95"] and f["units"] == "1"
    csv = tmp_path / "pts.csv"
    csv.write_text("speed,kappa,width\n1,1e-15,3.5e-3\n2,1e-10,4e-3\n")
    assert main(["query", "--points", str(csv), "--qoi", "total_load", "--json", "-"]) == 0
    captured = capsys.readouterr()
    pts = json.loads(captured.out)["points"]
    assert [p["extrapolation"] for p in pts] == [False, True]
    # the same point alone and in a batch: equal to round-off (k*.alpha loses ~1e-10 with large weights)
    assert pts[0]["qoi"]["total_load"]["mean"] == pytest.approx(pt["qoi"]["total_load"]["mean"], rel=1e-8)
    assert "warning" in captured.err and "outside the training box in kappa" in captured.err


@pytest.mark.parametrize("argv", [
    ["--kappa", "nan", "--width", "3.5e-3", "--speed", "1"],
    ["--kappa", "1e-15", "--width", "-1", "--speed", "1"],
    ["--kappa", "1e-15", "--width", "3.5e-3"],
    ["--kappa", "1e-15", "--width", "3.5e-3", "--speed", "1", "--model", "/nonexistent/model.nc"],
    ["--kappa", "1e-15", "--width", "3.5e-3", "--speed", "1", "--qoi", "nope"],
])
def test_query_cli_errors(argv, capsys):
    assert main(["query", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("porosurrogate query: error:")


def test_query_cli_bad_csv_row(tmp_path, capsys):
    csv = tmp_path / "pts.csv"
    csv.write_text("kappa,width,speed\n1e-15,3.5e-3,1\n1e-15,abc,1\n")
    assert main(["query", "--points", str(csv)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 3" in err[0]


def test_query_does_not_import_the_fem_stack():
    code = ("import sys; from porosurrogate.cli import main; "
            "main(['query', '--kappa', '1e-15', '--width', '3.5e-3', '--speed', '1', '--quiet']); "
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    for heavy in ("sklearn", "xarray", "skfem", "numba", "dask", "scipy", "matplotlib"):
        assert heavy not in out, heavy


def _first_samples(path, n, out):
    """The first ``n`` samples of a shipped campaign, QoIs only, written to ``out`` (a small training set)."""
    from porosurrogate.snapshots.store import open_dataset

    ds = open_dataset(path)
    keep = [v for v in ds.data_vars if ds[v].dims == ("sample",)]
    ds[keep].isel(sample=slice(0, n)).to_netcdf(out)
    return str(out)


def test_train_gp_cli_writes_the_fit_of_its_datasets(tmp_path, capsys):
    """``train-gp`` on 40 coarse samples, and with ``--high-fidelity`` on 16 default ones, writes the
    model that the Python API fits from the same data and settings (predictions to 1e-12; one feature
    set, no restarts, to keep it short), with its JSON summary;
    bad options are one line and exit 2."""
    from porosurrogate.snapshots.store import open_dataset
    from porosurrogate.surrogate import MultiFidelitySurrogate

    low = _first_samples(TRAIN, 40, tmp_path / "low.nc")
    high = _first_samples(TRAIN_DEFAULT, 16, tmp_path / "high.nc")
    k, w, s = [1e-15, 3e-14], [3.5e-3, 6e-3], [1.0, 4.0]
    for extra, name, make in (
            ([], "gp", lambda: Surrogate(features="mobility", restarts=0).fit(open_dataset(low))),
            (["--high-fidelity", high], "gp-mf", lambda: MultiFidelitySurrogate(features="mobility", restarts=0)
             .fit(open_dataset(low), open_dataset(high)))):
        out = tmp_path / f"{name}.nc"
        assert main(["train-gp", "--dataset", low, *extra, "--features", "mobility", "--restarts", "0",
                     "--out", str(out), "--quiet", "--json", "-"]) == 0
        summary = json.loads(capsys.readouterr().out)
        ref = make()
        assert summary["model"] == name and summary["n_train"] == ref.n_train
        assert summary["mesh_level"] == ("default" if extra else "coarse")
        assert ("rho" in summary) == bool(extra)
        a, b = Surrogate.load(str(out)).predict(k, w, s, warn=False), ref.predict(k, w, s, warn=False)
        for q in a:
            for key in ("mean", "lower95", "upper95"):
                np.testing.assert_allclose(a[q][key], b[q][key], rtol=1e-12, err_msg=f"{name} {q} {key}")
    for argv, msg in ((["--dataset", low, "--out", str(tmp_path / "m.h5")], "must end in .nc"),
                      (["--dataset", low, "--out", str(tmp_path / "m.nc"), "--restarts", "-1"],
                       "--restarts -1 is out of range"),
                      (["--dataset", low, high, "--out", str(tmp_path / "m.nc")], "differ in mesh_level")):
        assert main(["train-gp", *argv, "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], err
    assert not (tmp_path / "m.nc").exists()


def test_map_cli(tmp_path, capsys):
    png, nc = tmp_path / "map.png", tmp_path / "map.nc"
    assert main(["map", "--x", "kappa", "--y", "speed", "--width", "4e-3", "--resolution", "30",
                 "--out", str(png), "--nc", str(nc), "--json", "-"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10_000 and summary["width"] == 4e-3
    with xr.open_dataset(nc) as ds:
        assert ds["fluid_load_fraction_bs_mean"].shape == ds["peak_pressure_median"].shape == (30, 30)
        assert ds["kappa"].attrs["units"] == "m2" and ds["fluid_load_fraction_bs_lower95"].attrs["units"] == "1"
        assert np.all(ds["fluid_load_fraction_bs_lower95"] <= ds["fluid_load_fraction_bs_upper95"])
    for argv in (["--x", "width", "--y", "width"], ["--width", "4e-3"], ["--resolution", "1"],
                 ["--qoi", "nope"], ["--speed", "-2"]):
        assert main(["map", *argv, "--out", str(tmp_path / "bad.png")]) == 2
        assert not (tmp_path / "bad.png").exists()


def _groups(name, ga, gb):
    """(path, group of a, group of b) of two netCDF trees, recursively; their group names must agree."""
    assert set(ga.groups) == set(gb.groups), name
    yield name, ga, gb
    for g in ga.groups:
        yield from _groups(f"{name}/{g}", ga.groups[g], gb.groups[g])


FITTED_METADATA = {"variance_scale": 2e-3, "log_marginal_likelihood": 1e-9}  # key: relative tolerance of a refit


def _metadata_without_fitted(attrs: dict) -> tuple[dict, dict]:
    """(the file attributes with the fitted numbers taken out of the metadata, those numbers): the
    leave-one-out amplitude λ and the log marginal likelihoods per QoI or branch are fitted state,
    the rest is settings."""
    attrs = dict(attrs)
    if "metadata" not in attrs:
        return attrs, {}
    meta = json.loads(attrs["metadata"])
    fitted = {key: meta.pop(key) for key in FITTED_METADATA if key in meta}
    attrs["metadata"] = meta
    return attrs, fitted


def _same_file(a_path, b_path, exact: bool = False):
    """b is the file a, to round-off (``exact``: a re-save) or, for a refit, with the fitted state to
    the optimiser's tolerance: L-BFGS-B stops in flat directions of the marginal likelihood ~1e-4
    apart across scipy/BLAS builds (log marginal likelihood equal to 1e-9: ~4e-11 measured), which
    moves the leave-one-out amplitude λ by up to ~4e-6 and the predicted means by up to ~3e-6 (the mean of a
    log QoI, exp(m + s²/2), moves with λ; measured on session 33's host against the shipped files)."""
    with netCDF4.Dataset(a_path) as a, netCDF4.Dataset(b_path) as b:
        skip = {"created", "package_version"}
        for name, ga, gb in _groups("", a, b):
            attrs_a, fit_a = _metadata_without_fitted({k: ga.getncattr(k) for k in ga.ncattrs() if k not in skip})
            attrs_b, fit_b = _metadata_without_fitted({k: gb.getncattr(k) for k in gb.ncattrs() if k not in skip})
            assert attrs_a == attrs_b, name
            assert {k: set(v) for k, v in fit_a.items()} == {k: set(v) for k, v in fit_b.items()}, name
            for key, values in fit_a.items():
                rel = 0.0 if exact else FITTED_METADATA[key]
                for q, value in values.items():
                    assert fit_b[key][q] == pytest.approx(value, rel=rel, abs=0.0), (name, key, q)
            assert set(ga.variables) == set(gb.variables)
            for v in ga.variables:
                data = v.startswith(("train_", "failed_")) or v in ("train_outputs", "on_backing")
                want = np.asarray(ga.variables[v][...])
                fitted = not (exact or data)
                atol = 1e-4 * np.abs(want).max() if fitted and want.size else 0.0
                np.testing.assert_allclose(gb.variables[v][...], want, rtol=2e-3 if fitted else 1e-12, atol=atol,
                                           err_msg=f"{name}/{v}")
    shipped, refit = Surrogate.load(a_path), Surrogate.load(str(b_path))
    pts = (np.logspace(-16.5, -12.5, 9), np.linspace(2e-3, 7e-3, 9), np.logspace(-0.8, 0.8, 9))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = shipped.predict(*pts), refit.predict(*pts)
    for q in shipped.qoi_names:
        np.testing.assert_allclose(b[q]["mean"], a[q]["mean"], rtol=1e-12 if exact else 2e-5, err_msg=q)


def test_shipped_coarse_model_holds_the_shipped_data_and_refits_its_fraction():
    """The default suite's check of the shipped coarse model (the whole refit, ~9 min on 761
    samples, is the slow test below): its stored training data are the regressed values of the
    shipped datasets exactly, and one QoI, the BS fluid load fraction, refits from them with the
    recorded settings to the same feature choice, hyperparameters and leave-one-out amplitude."""
    from porosurrogate.snapshots.store import open_dataset
    from porosurrogate.surrogate.gp import PARAMETERS, choose_and_fit, fitted_posterior, merge, regressed_values

    model = Surrogate.load(COARSE_MODEL)
    data = merge([open_dataset(p) for p in TRAIN_SHIPPED])
    status = np.asarray(data["status"].values)
    ok = status == 0
    assert model.n_train == int(ok.sum()) and model.restarts == 5 and model.seed == 0
    for p in PARAMETERS:
        np.testing.assert_array_equal(model.train_inputs_[p], np.asarray(data[p].values, float)[ok])
        np.testing.assert_array_equal(model.failed_inputs_[p], np.asarray(data[p].values, float)[status == 1])
    for q in REGRESSED:
        np.testing.assert_array_equal(model.train_outputs_[q], regressed_values(data, q, ok), err_msg=q)
    # the peak pressure is gated by its surface (650 of 761 samples on the backing surface)
    from porosurrogate.params import BearingGeometry
    from porosurrogate.surrogate.peakgate import on_backing_surface

    r = np.asarray(data["peak_pressure_r"].values, float)[ok]
    np.testing.assert_array_equal(model.peak_gate_.on_backing, on_backing_surface(r, BearingGeometry().inner_radius))
    q = "fluid_load_fraction_bs"
    i = list(REGRESSED).index(q)
    z = tf.forward(model.transforms_[q], regressed_values(data, q, ok))
    X = {f: model.train_features(f) for f in tf.FEATURES}
    best, fits = choose_and_fit(X, z, model.restarts, model.seed + i)
    assert best == model.features_[q]
    post, lam = fitted_posterior(fits[best], X[best])
    shipped = model.posteriors_[q]
    assert lam == pytest.approx(model.variance_scale_[q], rel=2e-3)
    np.testing.assert_allclose(post.length_scale, shipped.length_scale, rtol=2e-3)
    assert post.constant == pytest.approx(shipped.constant, rel=2e-3)
    np.testing.assert_allclose(post.alpha, shipped.alpha, rtol=2e-3, atol=1e-4 * np.abs(shipped.alpha).max())


@pytest.mark.slow
def test_shipped_coarse_model_is_train_gp_of_the_shipped_dataset(tmp_path):
    """The shipped coarse model file is what ``train-gp`` writes from the shipped training set
    with the default settings: same variables (to round-off) and the same metadata."""
    out, js = tmp_path / "refit.nc", tmp_path / "fit.json"
    assert main(["train-gp", "--dataset", *TRAIN_SHIPPED, "--out", str(out), "--json", str(js), "--quiet"]) == 0
    _same_file(COARSE_MODEL, out)
    # the leave-one-out amplitude: reported, never below 1, and the scaled GP's own LOO scale is 1
    scale = json.load(open(js))["variance_scale"]
    model = Surrogate.load(str(out))
    assert scale == pytest.approx(model.variance_scale_) and min(scale.values()) >= 1.0 and max(scale.values()) > 1.0
    # (1 up to the jitter ε = 1e-10, which the scaling keeps: a departure of at most (λ − 1) ε / σ²_n,
    # σ²_n the scaled noise; 1.2e-5 against that bound's 3.7e-5 for the BS fluid load, σ²_n = 4.5e-7)
    from porosurrogate.surrogate.posterior import JITTER

    for q, lam in scale.items():
        post = model.posteriors_[q]
        loo = post.loo_variance_scale()
        if lam > 1:
            assert abs(loo - 1.0) <= 1e-8 + (lam - 1.0) * JITTER / post.noise, (q, lam, loo, post.noise)
        else:
            assert loo <= 1.0 + 1e-9, (q, lam, loo)


def test_shipped_default_model_is_multifidelity_and_resaves_to_itself(tmp_path):
    """The model ``query`` uses without --model is a co-kriging calibrated to default, and a
    loaded model saves to the same file (the refit from the shipped sets is the slow test below)."""
    model = Surrogate.load(DEFAULT_MODEL)
    assert model.kind == "gp-mf" and model.mesh_level_ == "default" and model.low_mesh_level_ == "coarse"
    resaved = tmp_path / "resaved.nc"
    model.save(str(resaved))
    _same_file(DEFAULT_MODEL, resaved, exact=True)


@pytest.mark.slow
def test_shipped_default_model_is_the_multifidelity_train_gp(tmp_path):
    """The shipped default model is the co-kriging of the shipped coarse and default training
    sets, as ``train-gp --high-fidelity`` writes it (~1-1.5 min)."""
    out = tmp_path / "refit_mf.nc"
    assert main(["train-gp", "--dataset", TRAIN, "--high-fidelity", TRAIN_DEFAULT, "--out", str(out),
                 "--quiet"]) == 0
    _same_file(DEFAULT_MODEL, out)


# ----------------------------------------------------------------------------- multi-fidelity
def _two_level(n_low=64, n_high=12):
    low = synthetic_dataset(n=n_low, seed=3)
    high = synthetic_dataset(n=n_high, seed=11)
    # the cheap level: the truth distorted smoothly (a discretisation error of a few per cent)
    for q in REGRESSED:
        v = low[q].values
        a = (np.log10(low.kappa.values) + 17) / 5
        low[q].values = v * (1.0 + 0.06 * np.cos(2 * a)) if np.all(v > 0) and "fraction" not in q else \
            v + 0.03 * np.cos(2 * a) * np.std(v)
    low.attrs["mesh_level"], high.attrs["mesh_level"] = "cheap", "accurate"
    return low, high


def test_multifidelity_beats_either_level_alone(tmp_path):
    from porosurrogate.surrogate import MultiFidelitySurrogate

    low, high = _two_level()
    mf = MultiFidelitySurrogate(restarts=0).fit(low, high)
    lo_only = mf.low_  # the low level alone: the same fit
    hi_only = Surrogate(restarts=0).fit(high)
    rng = np.random.default_rng(5)
    k, w, s = 10 ** rng.uniform(-17, -12, 200), rng.uniform(1.5e-3, 8e-3, 200), 10 ** rng.uniform(-1, 1, 200)
    y = truth(k, w, s)
    err = {}
    for name, m in (("mf", mf), ("low", lo_only), ("high", hi_only)):
        p = m.predict(k, w, s, ["total_load", "peak_pressure", "fluid_load_bs"])
        err[name] = np.mean([np.median(np.abs(p[q]["mean"] - y[q]) / y[q]) for q in p])
    assert err["mf"] < 0.5 * err["high"] and err["mf"] < err["low"], err
    assert mf.mesh_level_ == "accurate" and mf.low_mesh_level_ == "cheap"
    path = str(tmp_path / "mf.nc")
    mf.save(path)
    back = Surrogate.load(path)
    assert back.kind == "gp-mf" and back.rho_ == pytest.approx(mf.rho_)
    a, b = mf.predict(k[:9], w[:9], s[:9]), back.predict(k[:9], w[:9], s[:9])
    for q in a:
        np.testing.assert_allclose(b[q]["upper95"], a[q]["upper95"], rtol=1e-12)
    with netCDF4.Dataset(path, "a") as nc:
        nc["high"]["rho"][0] = 2.5
    with pytest.raises(ParameterError, match="group high"):
        Surrogate.load(path)
