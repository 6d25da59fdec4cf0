"""Designs: reproducibility, bounds and scales, stratification, CSV input, continuation chains."""


from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from porosurrogate.params import ParameterError
from porosurrogate.snapshots import design as dz


def test_sobol_reproducible_and_inside_default_bounds():
    a, b, c = dz.sobol(32, seed=3), dz.sobol(32, seed=3), dz.sobol(32, seed=4)
    np.testing.assert_array_equal(a.kappa, b.kappa)
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()
    lk = np.log10(a.kappa)
    assert lk.min() >= -17 and lk.max() <= -12
    assert a.width.min() >= 1.5e-3 and a.width.max() <= 8e-3
    assert a.speed.min() >= 0.1 and a.speed.max() <= 10
    # log-uniform: about half the points below the geometric middle 1e-14.5, none of the design outside
    assert 10 <= (lk < -14.5).sum() <= 22


def test_sobol_power_of_two_is_balanced_on_every_axis():
    d = dz.sobol(64, seed=0)
    u = dz.to_unit(d.kappa, d.width, d.speed, d.bounds)
    for j in range(3):  # a scrambled Sobol' net of 2^6 points has 8 points in every eighth of each axis
        counts = np.bincount(np.minimum((u[:, j] * 8).astype(int), 7), minlength=8)
        np.testing.assert_array_equal(counts, 8)


def test_lhs_has_one_point_per_stratum():
    d = dz.lhs(17, bounds={"kappa": (1e-16, 1e-13)}, seed=11)
    u = dz.to_unit(d.kappa, d.width, d.speed, d.bounds)
    for j in range(3):
        strata = np.sort(np.floor(u[:, j] * 17).astype(int))
        np.testing.assert_array_equal(strata, np.arange(17))
    assert np.log10(d.kappa).min() >= -16 and np.log10(d.kappa).max() <= -13


def test_unit_map_round_trip():
    d = dz.sobol(9, seed=1)
    u = dz.to_unit(d.kappa, d.width, d.speed, d.bounds)
    back = dz.from_unit(u, d.bounds)
    np.testing.assert_allclose(back["kappa"], d.kappa, rtol=1e-12)
    np.testing.assert_allclose(back["width"], d.width, rtol=1e-12)


def test_grid_counts_and_end_points():
    g = dz.grid((3, 2, 1), bounds={"speed": (0.1, 10.0)})
    assert len(g) == 6
    np.testing.assert_allclose(np.unique(g.kappa), [1e-17, 10**-14.5, 1e-12], rtol=1e-12)
    np.testing.assert_allclose(np.unique(g.width), [1.5e-3, 8e-3])
    np.testing.assert_allclose(g.speed, 1.0)  # one point: geometric middle of [0.1, 10]
    assert dz.parse_grid_n("4x2x3") == (4, 2, 3) and dz.parse_grid_n("5") == 5
    with pytest.raises(ParameterError, match="NKxNWxNS"):
        dz.parse_grid_n("4x2")


def test_bounds_parsing_and_errors():
    b = dz.parse_bounds(["kappa=1e-16:1e-13", "width=2e-3:7e-3"])
    assert b["kappa"] == (1e-16, 1e-13) and b["width"] == (2e-3, 7e-3) and b["speed"] == (0.1, 10.0)
    with pytest.raises(ParameterError, match="width bounds .* allowed \\[0.001, 0.01\\] m"):
        dz.parse_bounds(["width=1e-3:20e-3"])
    with pytest.raises(ParameterError, match="low .* must be below high"):
        dz.parse_bounds(["speed=5:1"])
    with pytest.raises(ParameterError, match="unknown design parameter 'omega'"):
        dz.parse_bounds(["omega=1:2"])
    with pytest.raises(ParameterError, match=r"kappa = -1.*allowed \(0, inf\) m2"):
        dz.parse_bounds(["kappa=-1:1"])
    with pytest.raises(ParameterError, match="n = 0"):
        dz.sobol(0)


def test_csv_points(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("speed,kappa,width\n1.0,1e-15,3.5e-3\n0.1,1e-14,7e-3\n")
    d = dz.from_csv(str(f))
    np.testing.assert_array_equal(d.kappa, [1e-15, 1e-14])
    np.testing.assert_array_equal(d.width, [3.5e-3, 7e-3])
    np.testing.assert_array_equal(d.speed, [1.0, 0.1])
    f.write_text("kappa,width\n1e-15,3e-3\n")
    with pytest.raises(ParameterError, match="expected exactly kappa,width,speed"):
        dz.from_csv(str(f))
    f.write_text("kappa,width,speed\n1e-15,35e-3,1\n")
    with pytest.raises(ParameterError, match="width = 0.035 m on line 2 .* allowed"):
        dz.from_csv(str(f))
    f.write_text("kappa,width,speed\nnan,3e-3,1\n")
    with pytest.raises(ParameterError, match="kappa = nan on line 2"):
        dz.from_csv(str(f))
    with pytest.raises(ParameterError, match="cannot read points file"):
        dz.from_csv(str(tmp_path / "missing.csv"))


def test_design_dict_round_trip():
    d = dz.lhs(5, seed=2)
    e = dz.Design.from_dict(d.to_dict())
    assert e.fingerprint() == d.fingerprint() and e.kind == "lhs" and e.seed == 2 and e.skip == 0
    d = dz.sobol(3, seed=4, skip=5)
    e = dz.Design.from_dict(d.to_dict())
    assert e.fingerprint() == d.fingerprint() and e.skip == 5
    old = {k: v for k, v in d.to_dict().items() if k != "skip"}  # campaign.json written before 'skip'
    assert dz.Design.from_dict(old).skip == 0


def test_sobol_skip_continues_the_sequence():
    whole, rest = dz.sobol(12, seed=3), dz.sobol(7, seed=3, skip=5)
    for name in ("kappa", "width", "speed"):
        np.testing.assert_array_equal(getattr(rest, name), getattr(whole, name)[5:])
    assert not np.array_equal(dz.sobol(7, seed=3).kappa, rest.kappa)
    with pytest.raises(ParameterError, match="skip = 1.5 is out of range"):
        dz.sobol(2, skip=1.5)
    with pytest.raises(ParameterError, match="only allowed with design 'sobol'"):
        dz.make_design("lhs", 4, skip=2)


def test_shipped_sobol_extensions_are_the_continued_sequence():
    """bearing_train_ext.nc (run from a CSV before --skip existed), bearing_train_ext2.nc and
    bearing_train_ext3.nc hold points 128-383, 384-639 and 640-767 of the training design's
    sequence: ``generate --design sobol --n 256 --seed 1 --skip 128``, ``--skip 384`` and
    ``--n 128 --skip 640``.  Equal to a few ulp, not bit for bit: numpy's SIMD ``10**x`` rounds
    differently on CPUs of other instruction sets (the files were written on another host), while
    a point of another sequence or offset would differ in the first digits."""
    import xarray as xr

    root = Path(__file__).resolve().parents[1] / "datasets"
    for name, n, skip in (("bearing_train_ext.nc", 256, 128), ("bearing_train_ext2.nc", 256, 384),
                          ("bearing_train_ext3.nc", 128, 640)):
        ext = dz.sobol(n, seed=1, skip=skip)
        with xr.open_dataset(root / name) as ds:
            for p in ("kappa", "width", "speed"):
                np.testing.assert_allclose(ds[p].values, getattr(ext, p), rtol=1e-14, atol=0)


def _dist(d, i, j):
    u = dz.to_unit(d.kappa, d.width, d.speed, d.bounds)
    return float(np.hypot(*(u[i, 1:] - u[j, 1:])))


def test_chains_partition_order_and_locality():
    d = dz.sobol(60, seed=5)
    ch = dz.chains(d, max_length=6)
    flat = sorted(i for c in ch for i in c)
    assert flat == list(range(60))  # every sample exactly once
    assert max(len(c) for c in ch) <= 6
    assert [len(c) for c in ch] == sorted((len(c) for c in ch), reverse=True)
    for c in ch:  # kappa steps down along a chain
        assert np.all(np.diff(d.kappa[c]) <= 0)
    # consecutive samples are much closer in (width, log speed) than random pairs
    steps = [_dist(d, a, b) for c in ch for a, b in pairwise(c)]
    rng = np.random.default_rng(0)
    pairs = [_dist(d, *rng.choice(60, 2, replace=False)) for _ in range(500)]
    assert np.mean(steps) < 0.6 * np.mean(pairs)
    # deterministic and independent of anything but the design
    assert dz.chains(dz.sobol(60, seed=5), 6) == ch
    singles = dz.chains(d, 1)
    assert len(singles) == 60 and all(len(c) == 1 for c in singles)
    with pytest.raises(ParameterError, match="chain length"):
        dz.chains(d, 0)
