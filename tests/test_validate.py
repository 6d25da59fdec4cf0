"""The shared validation path: `porosurrogate validate` on the shipped surrogate and test set,
its JSON against errors computed here from the predictions, the parity plot, and bad input."""

import json
import os
import warnings

import numpy as np
import pytest

from porosurrogate.cli import main
from porosurrogate.snapshots.store import open_dataset
from porosurrogate.surrogate import COARSE_MODEL, Surrogate
from porosurrogate.validate import load_model, qoi_errors

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TEST = os.path.join(ROOT, "datasets", "bearing_test.nc")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("validate")
    out, png = d / "v.json", d / "parity.png"
    assert main(["validate", "--model", COARSE_MODEL, "--dataset", TEST, "--json", str(out), "--plot", str(png),
                 "--quiet"]) == 0
    return json.loads(out.read_text()), png


def test_report_shape_and_values(report):
    rep, png = report
    assert rep["model"] == "gp" and rep["mesh_level"] == "coarse" and png.stat().st_size > 20_000
    ds = open_dataset(TEST)
    ok = np.flatnonzero(ds.status.values == 0)
    assert rep["n_test"] == ok.size
    model = Surrogate.load(COARSE_MODEL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pred = model.predict(*(ds[p].values[ok] for p in ("kappa", "width", "speed")))
    for q, e in rep["qoi"].items():
        y = ds[q].values[ok]
        rel = np.abs(pred[q]["mean"] - y) / np.abs(y)
        assert e["median_rel_error"] == pytest.approx(np.median(rel), rel=1e-9)
        assert e["max_rel_error"] == pytest.approx(rel.max(), rel=1e-9)
        inside = np.mean((pred[q]["lower95"] <= y) & (y <= pred[q]["upper95"]))
        assert e["coverage95"] == pytest.approx(inside)
        assert e["units"] == ds[q].attrs["units"]
    total = ds["total_load"].values[ok]
    e = rep["qoi"]["solid_load_ls"]
    err = np.abs(pred["solid_load_ls"]["mean"] - ds["solid_load_ls"].values[ok])
    assert e["max_total_load_error"] == pytest.approx((err / total).max(), rel=1e-9)
    assert 0 < rep["query_time"] < 0.05


def test_shipped_model_accuracy_does_not_regress(report):
    """Guards of the measured accuracy (docs/surrogate.md), with some room: a worse model or a
    broken transform fails here."""
    q = report[0]["qoi"]
    for name in ("fluid_load_bs", "solid_load_bs", "total_load"):
        assert q[name]["median_rel_error"] < 0.01 and q[name]["max_rel_error"] < 0.06, name
    assert q["fluid_load_fraction_bs"]["max_abs_error"] < 0.02
    assert q["peak_pressure"]["median_rel_error"] < 0.02
    for name, e in q.items():
        assert e["coverage95"] >= 0.8, name


def test_qoi_errors_counts_coverage_at_the_bounds():
    import xarray as xr

    ds = xr.Dataset({"total_load": ("sample", [1.0, 2.0, 4.0]), "fluid_load_bs": ("sample", [0.5, 1.0, 1.0])})
    pred = {"fluid_load_bs": {"mean": np.array([0.5, 1.5, 0.0]), "lower95": np.array([0.5, 0.0, -1.0]),
                              "upper95": np.array([0.6, 0.9, 0.5])}}
    out, rel = qoi_errors(pred, ds, np.arange(3), ["fluid_load_bs"])
    e = out["fluid_load_bs"]
    np.testing.assert_allclose(rel["fluid_load_bs"], [0.0, 0.5, 1.0])
    assert e["coverage95"] == pytest.approx(1 / 3)  # a bound equal to the truth counts as inside
    assert e["max_total_load_error"] == pytest.approx(0.25)
    assert e["n_answered"] == 3
    # a point without an answer (a failed reduced solve) is counted and left out, not a NaN median
    pred["fluid_load_bs"]["mean"][1] = np.nan
    e = qoi_errors(pred, ds, np.arange(3), ["fluid_load_bs"])[0]["fluid_load_bs"]
    assert e["n_answered"] == 2 and e["median_rel_error"] == pytest.approx(0.5)
    assert e["max_rel_error"] == pytest.approx(1.0) and e["coverage95"] == pytest.approx(0.5)


def test_bad_model_file(tmp_path, capsys):
    assert main(["validate", "--model", TEST, "--dataset", TEST]) == 2  # a dataset is not a model
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model kind" in err[0]
    with pytest.raises(Exception, match="does not exist"):
        load_model(str(tmp_path / "none.nc"))
    assert main(["validate", "--dataset", str(tmp_path / "none.nc"), "--plot", str(tmp_path / "p.png")]) == 2
    assert not (tmp_path / "p.png").exists()


def test_parity_plot_of_a_qoi_count_that_does_not_fill_its_grid(tmp_path):
    """Five QoIs on a grid of four columns: the three spare panels are blanked, not an error."""
    import xarray as xr

    from porosurrogate.plots import plot_parity

    names = ["a", "b", "c", "d", "e"]
    ds = xr.Dataset({q: ("sample", np.arange(1.0, 4.0)) for q in names})
    pred = {q: {"mean": np.arange(1.0, 4.0) * 1.01} for q in names}
    rep = {"model": "gp", "n_test": 3, "mesh_level": "coarse",
           "qoi": {q: {"median_rel_error": 0.01, "max_rel_error": 0.01, "units": "N"} for q in names}}
    png = tmp_path / "parity.png"
    plot_parity(ds, np.arange(3), pred, rep, str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
