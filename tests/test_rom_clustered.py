"""The reduced model of local bases (porosurrogate.rom.clustered): training, the cluster
choice, files, commands."""

import json
import os

import numpy as np
import pytest

from porosurrogate.params import ParameterError

HERE = os.path.dirname(os.path.abspath(__file__))
TRAIN = os.path.join(HERE, "..", "datasets", "bearing_train.nc")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(path, model, dataset): `train-rom --clusters 2 --cluster-size 5` on the shipped training set."""
    from porosurrogate.cli import main
    from porosurrogate.rom import load_rom
    from porosurrogate.snapshots.store import open_dataset

    if not os.path.isfile(TRAIN):
        pytest.skip("datasets/bearing_train.nc is missing")
    path = str(tmp_path_factory.mktemp("clustered") / "c2.nc")
    assert main(["train-rom", "--dataset", TRAIN, "--clusters", "2", "--cluster-size", "5", "--ecsw-tol", "1e-3",
                 "--out", path, "--quiet"]) == 0
    return path, load_rom(path), open_dataset(TRAIN)


def test_members_keep_their_film_cells_exact(trained):
    """By default each member's ECSW fit leaves the cells under the film zone at weight 1."""
    from porosurrogate.fom.bearing import BearingGeometry, BearingModel
    from porosurrogate.rom.train import film_cells

    _, rom, _ = trained
    m = rom.members[0]
    ref = BearingModel(m.material, BearingGeometry(width=m.meta["w_ref"], speed=1.0, interference=m.interference),
                       m.meta["mesh_level"], m.options)
    cells = film_cells(ref)
    assert 0 < cells.size < m.meta["n_cells"] // 10 and rom.meta["exact_film_cells"]
    for mm in rom.members:
        sd = mm.sample_data
        assert np.isin(cells, sd["cell_index"]).all()
        assert np.all(sd["cell_weight"][np.isin(sd["cell_index"], cells)] == 1.0)
        assert mm.meta["ecsw"]["exact_film_cells"] == cells.size


def _sample(ds, sample_id):
    pos = int(np.flatnonzero(np.asarray(ds["sample"].values) == sample_id)[0])
    return pos, tuple(float(ds[c].values[pos]) for c in ("kappa", "width", "speed"))


def test_members_are_the_samples_nearest_each_centre(trained):
    from porosurrogate.rom.clustered import ClusteredReducedModel
    from porosurrogate.rom.model import scaled_parameters

    _, rom, ds = trained
    assert isinstance(rom, ClusteredReducedModel) and len(rom.members) == 2
    ok = np.flatnonzero(np.asarray(ds["status"].values) == 0)
    z = scaled_parameters(*(ds[c].values[ok] for c in ("kappa", "width", "speed")), rom.bounds)
    for c, m in enumerate(rom.members):
        near = np.asarray(ds["sample"].values)[ok[np.argsort(np.linalg.norm(z - rom.centres[c], axis=1))[:5]]]
        assert sorted(m.arrays["train_sample"].tolist()) == sorted(near.tolist()) == rom.meta["members"][c]
        assert m.reduced_dimension == 10  # all 5 snapshots per block


def test_a_query_is_answered_by_the_nearest_centres_model(trained):
    _, rom, ds = trained
    for c, m in enumerate(rom.members):
        pos, (k, w, s) = _sample(ds, m.arrays["train_sample"][0])
        expect = int(np.argmin(np.linalg.norm(rom.centres - _scaled(rom, k, w, s), axis=1)))
        sol = rom.solve(k, w, s)
        assert sol.cluster == expect == rom.cluster_of(k, w, s)
        assert sol.model is rom.members[expect]
        if expect == c:  # a training sample of the answering model: its basis holds the state
            assert sol.qoi["total_load"] == pytest.approx(float(ds["total_load"].values[pos]), rel=1e-3)


def test_a_failed_solve_falls_back_to_the_next_nearest_centres_model(trained, monkeypatch):
    """The nearest centre's model fails (its solve raises ConvergenceError): the next nearest
    answers and the solution says which were tried; when every model tried fails, the error
    names the clusters."""
    from porosurrogate.fom.newton import ConvergenceError

    _, rom, ds = trained
    _, (k, w, s) = _sample(ds, rom.members[0].arrays["train_sample"][0])
    first, second = (int(c) for c in rom.clusters_by_distance(k, w, s)[:2])

    def fails(*args, **kwargs):
        raise ConvergenceError("reduced Newton stalled (test)", [1.0, 0.5])

    monkeypatch.setattr(rom.members[first], "solve", fails)
    sol = rom.solve(k, w, s)
    assert sol.cluster == second and sol.newton["clusters_tried"] == [first, second]
    assert sol.model is rom.members[second] and np.isfinite(sol.qoi["total_load"])
    monkeypatch.setattr(rom.members[second], "solve", fails)
    with pytest.raises(ConvergenceError, match=rf"stalled \(test\) -- and the models of clusters \[{second}\] failed"):
        rom.solve(k, w, s)
    rom.predict(k, w, s)  # the validation path: a NaN answer that still names the clusters tried
    (failed,) = rom.last_solutions_
    assert failed.failed and np.isnan(failed.qoi["total_load"]) and failed.newton["clusters_tried"] == [first, second]


def _scaled(rom, k, w, s):
    from porosurrogate.rom.model import scaled_parameters

    return scaled_parameters([k], [w], [s], rom.bounds)[0]


def test_save_load_roundtrip_and_edited_member_refused(trained, tmp_path):
    import netCDF4

    from porosurrogate.rom import load_rom

    path, rom, ds = trained
    _, (k, w, s) = _sample(ds, rom.members[1].arrays["train_sample"][2])
    again = str(tmp_path / "again.nc")
    rom.save(again)
    a, b = rom.solve(k, w, s), load_rom(again).solve(k, w, s)
    assert a.qoi == b.qoi and a.cluster == b.cluster
    raw = open(path, "rb").read()
    edited = tmp_path / "edited.nc"
    edited.write_bytes(raw)
    with netCDF4.Dataset(str(edited), "a") as nc:
        nc.groups["cluster_1"].variables["s_cell_weight"][0] = 123.0
    with pytest.raises(ParameterError, match="group cluster_1.*content"):
        load_rom(str(edited))
    edited.write_bytes(raw)
    with netCDF4.Dataset(str(edited), "a") as nc:  # the layout edited: another member list
        meta = json.loads(nc.getncattr("meta_json"))
        meta["members"][0][0] += 1
        nc.setncattr("meta_json", json.dumps(meta, sort_keys=True))
    with pytest.raises(ParameterError, match="content_sha256"):
        load_rom(str(edited))


def test_validate_and_rom_commands_report_the_answering_model(trained, tmp_path, capsys):
    from porosurrogate.cli import main

    path, rom, ds = trained
    pos = [_sample(ds, m.arrays["train_sample"][0])[0] for m in rom.members]
    subset = tmp_path / "two.nc"
    ds.isel(sample=pos).to_netcdf(subset, engine="netcdf4")
    assert main(["validate", "--model", path, "--dataset", str(subset), "--json", "-", "--quiet"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["model"] == "rom" and rep["n_test"] == 2
    assert len(rep["sampled_elements"]["cells_per_cluster"]) == 2
    assert rep["clusters_tried"] == [[rom.cluster_of(*_sample(ds, m.arrays["train_sample"][0])[1])]
                                     for m in rom.members]  # each member's own sample: no fallback
    _, (k, w, s) = _sample(ds, rom.members[0].arrays["train_sample"][0])
    assert main(["rom", "--model", path, "--kappa", repr(k), "--width", repr(w), "--speed", repr(s),
                 "--json", "-", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cluster"] == rom.cluster_of(k, w, s) and out["reduced_dimension"] == 10


@pytest.mark.parametrize("argv,needle", [
    (["--clusters", "2", "--size", "4"], "--tol and --size are not used with --clusters"),
    (["--cluster-size", "4"], "--cluster-size is only used with --clusters"),
    (["--clusters", "0"], "clusters = 0 is out of range"),
    (["--clusters", "2", "--workers", "0"], "workers = 0 is out of range"),
])
def test_train_rom_cluster_options_bad_input_exit_2(argv, needle, tmp_path, capsys):
    from porosurrogate.cli import main

    out = tmp_path / "r.nc"
    assert main(["train-rom", "--dataset", TRAIN, "--out", str(out), "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_train_rom_help_states_the_cluster_defaults(capsys):
    from porosurrogate.cli import main
    from porosurrogate.rom.clustered import DEFAULT_CLUSTER_ECSW_TOL, DEFAULT_CLUSTER_SIZE

    with pytest.raises(SystemExit):
        main(["train-rom", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default {DEFAULT_CLUSTER_SIZE})" in text
    assert f"(default {DEFAULT_CLUSTER_ECSW_TOL:.0e}, the same with --clusters)".replace("e-0", "e-") in text
