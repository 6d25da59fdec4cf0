"""Adaptive sampling: the batch proposal (exact conditioning, spread, failures avoided), the
surrogate's own training data as a dataset, and one real adaptive bearing solve from the CLI."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from porosurrogate.cli import main
from porosurrogate.snapshots.adaptive import SeedPool, training_dataset
from porosurrogate.surrogate import COARSE_MODEL as SHIPPED
from porosurrogate.surrogate import Surrogate
from porosurrogate.surrogate import transforms as tf
from porosurrogate.surrogate.acquisition import candidates, propose, score
from test_surrogate import BOUNDS, synthetic_dataset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(ROOT, "datasets", "bearing_train.nc")


@pytest.fixture(scope="module")
def small():
    return Surrogate(restarts=0, seed=0, features="log").fit(synthetic_dataset(n=24, failed=(5,)))


@pytest.fixture(scope="module")
def clean():
    return Surrogate(restarts=0, seed=0, features="log").fit(synthetic_dataset(n=24))


def _where(c, out, i):
    return int(np.flatnonzero((c["kappa"] == out["kappa"][i]) & (c["width"] == out["width"][i])
                              & (c["speed"] == out["speed"][i]))[0])


def test_picks_are_the_widest_intervals_given_the_earlier_picks(clean):
    """First pick: the widest 95 % interval of the candidates; second pick: the widest after
    adding the first pick to the GP's data (same hyperparameters, mean kept)."""
    from porosurrogate.surrogate.posterior import JITTER, matern52

    q = "peak_pressure"
    out = propose(clean, q, 2, n_candidates=256, criterion="width")
    c = candidates(clean.bounds_, 256)
    m, s = clean.latent(c["kappa"], c["width"], c["speed"], [q])[q]
    widths = score(clean.transforms_[q], m, s)
    j0 = _where(c, out, 0)
    assert j0 == int(np.argmax(widths)) and out["score"][0] == pytest.approx(widths.max(), rel=1e-10)
    post = clean.posteriors_[q]
    X = tf.features(c["kappa"], c["width"], c["speed"], clean.bounds_, clean.features_[q])
    X2 = np.vstack([post.X, X[j0]])
    K2 = post.constant * matern52(X2, X2, post.length_scale) + (post.noise + JITTER) * np.eye(len(X2))
    k2 = post.constant * matern52(X, X2, post.length_scale)
    var2 = post.constant + post.noise - np.einsum("ij,ji->i", k2, np.linalg.solve(K2, k2.T))
    widths2 = score(clean.transforms_[q], m, post.z_std * np.sqrt(np.maximum(var2, 0)))
    widths2[j0] = -np.inf
    assert _where(c, out, 1) == int(np.argmax(widths2))
    assert out["score"][1] == pytest.approx(widths2.max(), rel=1e-4)  # c at its bound: cancellation


def test_several_qois_count_alike(clean):
    c = candidates(clean.bounds_, 256)
    qs = ["peak_pressure", "fluid_load_fraction_ls"]
    lat = clean.latent(c["kappa"], c["width"], c["speed"], qs)
    w = [score(clean.transforms_[q], *lat[q]) for q in qs]
    total = w[0] / w[0].max() + w[1] / w[1].max()
    out = propose(clean, qs, 1, n_candidates=256, criterion="width")
    assert _where(c, out, 0) == int(np.argmax(total)) and out["score"][0] == pytest.approx(total.max())


def test_batch_is_spread_and_scores_fall(clean):
    out = propose(clean, "peak_pressure", 6, n_candidates=512, criterion="width")
    assert np.all(np.diff(out["score"]) <= 1e-12)  # conditioning only lowers the variance
    u = tf.features(out["kappa"], out["width"], out["speed"], clean.bounds_, "log")
    d = np.sqrt(((u[:, None] - u[None]) ** 2).sum(-1))
    assert d[np.triu_indices(6, 1)].min() > 0.1  # no two picks on top of each other


@pytest.mark.parametrize("q", ["peak_pressure", "fluid_load_fraction_bs"])
def test_ivr_picks_the_largest_drop_of_the_integrated_output_variance(small, q):
    """The first two ivr picks against a brute-force count: for every candidate, refactor the GP
    with fictitious observations at the failed sample, the earlier picks and the candidate (same
    hyperparameters), and integrate the drop of the delta-method output variance over the
    Sobol' candidates."""
    from porosurrogate.surrogate.posterior import JITTER, matern52

    n = 96
    c = candidates(small.bounds_, n)
    post, kind = small.posteriors_[q], small.transforms_[q]
    X = tf.features(c["kappa"], c["width"], c["speed"], small.bounds_, small.features_[q])
    failed = tf.features(*(small.failed_inputs_[p] for p in ("kappa", "width", "speed")), small.bounds_,
                         small.features_[q])
    assert len(failed) == 1
    m, _ = post.predict(X)
    g2 = np.ones(len(X)) if kind == "log" else (tf.inverse(kind, m) * (1 - tf.inverse(kind, m))) ** 2
    g2[n:] = 0.0  # the 27 lattice points are candidates, not integration points

    def variances(observed, with_failed=True):
        X2 = np.vstack([post.X, failed, X[observed]]) if with_failed else post.X
        K2 = post.constant * matern52(X2, X2, post.length_scale) + (post.noise + JITTER) * np.eye(len(X2))
        k2 = post.constant * matern52(X, X2, post.length_scale)
        return post.constant - np.einsum("ij,ji->i", k2, np.linalg.solve(K2, k2.T))

    picks = []
    out = propose(small, q, 2, n_candidates=n, criterion="ivr")
    for i in range(2):
        before = g2 @ variances(picks)
        drop = np.array([before - g2 @ variances(picks + [j]) if j not in picks else -np.inf for j in range(len(X))])
        j = _where(c, out, i)
        assert j == int(np.argmax(drop))
        # normalised by the integrated variance before any conditioning; c sits at its upper bound
        # here, so c·k − vᵀv cancels ~6 digits in both counts
        assert out["score"][i] == pytest.approx(drop[j] / (g2 @ variances([], with_failed=False)), rel=1e-3)
        picks.append(j)


def test_eigf_picks_the_largest_expected_departure_from_the_nearest_observation(small):
    """The first two eigf picks against a direct count: the nearest observed point (training
    samples, the failed sample at its predicted mean, then the first pick at its predicted mean)
    by length-scaled distance, and the latent variance refactored with fictitious observations
    at the failed sample and the first pick."""
    from porosurrogate.surrogate.posterior import JITTER, matern52

    q, n = "fluid_load_fraction_bs", 128
    c = candidates(small.bounds_, n)
    post, kind = small.posteriors_[q], small.transforms_[q]
    feat = small.features_[q]
    X = tf.features(c["kappa"], c["width"], c["speed"], small.bounds_, feat)
    failed = tf.features(*(small.failed_inputs_[p] for p in ("kappa", "width", "speed")), small.bounds_, feat)
    m, _ = post.predict(X)
    f = tf.inverse(kind, m)
    P = np.vstack([small.train_features(feat), failed])
    zP = np.concatenate([tf.forward(kind, small.train_outputs_[q]), post.predict(failed)[0]])
    out = propose(small, q, 2, n_candidates=n, criterion="eigf")
    picks = []
    for i in range(2):
        X2 = np.vstack([post.X, failed, X[picks]])
        K2 = post.constant * matern52(X2, X2, post.length_scale) + (post.noise + JITTER) * np.eye(len(X2))
        k2 = post.constant * matern52(X, X2, post.length_scale)
        var = post.constant + post.noise - np.einsum("ij,ji->i", k2, np.linalg.solve(K2, k2.T))
        s2 = post.z_std ** 2 * np.maximum(var, 0.0)
        d = np.linalg.norm((X[:, None, :] - P[None]) / post.length_scale, axis=-1)
        e = 2 * tf.Z95 * f * (1 - f) * np.sqrt((m - zP[np.argmin(d, axis=1)]) ** 2 + s2)
        e[picks] = -np.inf
        j = _where(c, out, i)
        assert j == int(np.argmax(e))
        assert out["score"][i] == pytest.approx(e[j], rel=1e-4)
        picks.append(j)
        P, zP = np.vstack([P, X[j]]), np.append(zP, m[j])


def test_unknown_criterion_is_one_line(clean):
    from porosurrogate.params import ParameterError

    with pytest.raises(ParameterError, match="criterion 'nearest': expected one of width, ivr, eigf"):
        propose(clean, "total_load", 1, 64, criterion="nearest")


@pytest.mark.parametrize("criterion", ["eigf", "width", "ivr"])
def test_points_next_to_failures_are_not_proposed(criterion):
    """Failed samples where a criterion's first pick was keep its next batch away from there."""
    import xarray as xr

    ds = synthetic_dataset(n=24)
    m_ok = Surrogate(restarts=0, features="log").fit(ds)
    a = propose(m_ok, "total_load", 8, 512, criterion=criterion)
    fails = synthetic_dataset(n=24, failed=tuple(range(24)))  # same points, all failed
    at = fails.isel(sample=slice(0, 4)).copy()  # four failed rows at (and beside) the first pick
    at["kappa"] = ("sample", np.full(4, a["kappa"][0]))
    at["width"] = ("sample", np.full(4, a["width"][0]))
    at["speed"] = ("sample", a["speed"][0] * np.array([1.0, 1.1, 0.95, 1.05]))
    merged = xr.concat([ds, at], dim="sample")
    merged.attrs = ds.attrs
    m_fail = Surrogate(restarts=0, features="log").fit(merged)
    b = propose(m_fail, "total_load", 8, 512, criterion=criterion)
    u = lambda o: tf.features(o["kappa"], o["width"], o["speed"], BOUNDS, "log")  # noqa: E731
    far = np.sqrt(((u(b) - u(a)[0]) ** 2).sum(-1))
    assert far.min() > 0.05


def test_training_dataset_refits_to_the_same_model(small):
    again = Surrogate(restarts=0, seed=0, features="log").fit(training_dataset(small))
    k, w, s = np.array([3e-15, 1e-14]), np.array([2e-3, 6e-3]), np.array([0.3, 4.0])
    a, b = small.predict(k, w, s), again.predict(k, w, s)
    for q in a:
        np.testing.assert_allclose(b[q]["mean"], a[q]["mean"], rtol=1e-10)
    assert again.failed_inputs_["kappa"].size == 1


def test_seed_pool_returns_the_nearest_state():
    pool = SeedPool(BOUNDS, 1e-4)
    assert pool.nearest({"kappa": 1e-15, "width": 3e-3, "speed": 1.0}) is None
    pool.add(1e-15, 3e-3, 1.0, np.array([1.0]))
    pool.add(1e-13, 7e-3, 5.0, np.array([2.0]))
    s = pool.nearest({"kappa": 2e-13, "width": 6.5e-3, "speed": 4.0})
    assert s.x[0] == 2.0 and s.index == -2 and s.kappa == 1e-13


@pytest.mark.parametrize("argv, needle", [
    (["--design", "sobol", "--n", "2"], "--design is not used with --adaptive"),
    (["--n", "2", "--model", "bearing"], "give the surrogate file"),
    (["--n", "2", "--batch", "0"], "--batch 0 is out of range"),
    (["--n", "2", "--mesh", "default"], "differs from the model's training mesh level"),
    (["--n", "2", "--qoi", "total_load", "nonsense"], "unknown QoI"),
    (["--n", "x"], "needs --n N, an integer"),
    (["--n", "2", "--skip", "4"], "--skip is not used with --adaptive"),
])
def test_adaptive_cli_errors(argv, needle, tmp_path, capsys):
    base = ["generate", "--adaptive", "--model", SHIPPED, "--out", str(tmp_path / "m.nc"), "--quiet"]
    if "--model" in argv:
        base = ["generate", "--adaptive", "--out", str(tmp_path / "m.nc"), "--quiet"]
    assert main(base + argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "m.nc").exists()


def test_design_is_required_without_adaptive(tmp_path, capsys):
    assert main(["generate", "--out", str(tmp_path / "m.nc"), "--quiet"]) == 2
    assert "--design is required" in capsys.readouterr().err


def test_adaptive_cli_solves_one_point_from_the_nearest_training_state(tmp_path, monkeypatch):
    """One real coarse bearing solve at the shipped model's most uncertain point, started from
    the nearest training sample's state; the new dataset extends the training set.  The command
    writes the samples only: no surrogate is fitted after its last batch."""
    from porosurrogate.snapshots.store import open_dataset
    from porosurrogate.surrogate.gp import merge

    def no_fit(self, *args, **kwargs):
        raise AssertionError("generate --adaptive refitted the surrogate after its last batch")

    monkeypatch.setattr(Surrogate, "fit", no_fit)
    out = tmp_path / "more.nc"
    # the seeded coarse solve takes seconds to tens of seconds at this 2-core machine's normal
    # speed; the timeout allows for a host several times slower (session 25: 300 s was exceeded
    # once in a slow spell, a 1500^2 matmul taking 0.87 s against 0.11-0.16 s normally)
    rc = main(["generate", "--adaptive", "--model", SHIPPED, "--n", "1", "--batch", "1", "--mesh", "coarse",
               "--no-fields", "--seed-from", TRAIN, "--sample-timeout", "900", "--out", str(out),
               "--json", str(tmp_path / "a.json"), "--quiet"])
    assert rc == 0
    ds = open_dataset(str(out))
    log = json.load(open(tmp_path / "a.json"))["adaptive"]["batches"]
    pt = log[0]["points"][0]
    assert ds.attrs["design_kind"] == "adaptive" and int(ds.sizes["sample"]) == 1
    assert float(ds["kappa"][0]) == pytest.approx(pt["kappa"], rel=1e-12)
    assert int(ds["status"][0]) == 0 and int(ds["seeded_from"][0]) == -2
    expected = propose(Surrogate.load(SHIPPED), "fluid_load_fraction_bs", 1, seed=0)
    assert [pt[p] for p in ("kappa", "width", "speed")] == [float(expected[p][0]) for p in ("kappa", "width", "speed")]
    both = merge([open_dataset(TRAIN), ds])
    assert int(both.sizes["sample"]) == int(open_dataset(TRAIN).sizes["sample"]) + 1
