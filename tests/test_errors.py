"""Error paths users hit: each bad input is a one-line message naming the value, exit status 2,
and nothing written (DESIGN.md section 4); a campaign that loses a worker exits 1 the same way.
Also the dataset validation of ``snapshots.store`` and its run-folder checks."""

import json
import os

import numpy as np
import pytest
import xarray as xr

from porosurrogate.cli import main
from porosurrogate.params import ParameterError
from porosurrogate.snapshots import campaign, store
from porosurrogate.snapshots.design import Design
from porosurrogate.snapshots.models import ConfinedCompressionModel

MODEL = ConfinedCompressionModel(mesh="coarse", steps=3)


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _refused(capsys, tmp_path, argv, fragment, status=2):
    """Run the command in this process; it must fail with ``status``, one line on stderr holding
    ``fragment``, nothing on stdout, and no file created or changed under tmp_path."""
    keep = tmp_path / "keep.json"
    keep.write_text("keep")
    before = _files(tmp_path)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code = main(argv)
    out = capsys.readouterr()
    assert code == status, out.err
    err = out.err.strip()
    assert len(err.splitlines()) == 1 and fragment in err, err
    assert err.startswith(f"porosurrogate {argv[0]}: error: ")
    assert out.out == ""
    assert _files(tmp_path) == before and keep.read_text() == "keep"
    return err


# ---------------------------------------------------------------------------- relax-sweep
@pytest.mark.parametrize("args,fragment", [
    (["--kappa-min", "0"], "kappa-min = 0 is out of range: allowed (0, inf) m^2"),
    (["--kappa-min=-1e-16"], "kappa-min = -1e-16 is out of range"),
    (["--kappa-min", "nan"], "kappa-min = nan is not a finite number"),
    (["--kappa-max", "inf"], "kappa-max = inf is not a finite number"),
    (["--kappa-min", "1e-15", "--kappa-max", "1e-16"], "kappa-max = 1e-16 is out of range: allowed (1e-15, inf)"),
    (["--n", "1"], "n = 1 is out of range: allowed integers >= 2"),
    (["--preset", "steel"], "preset = 'steel' is unknown"),
])
def test_relax_sweep_bad_input(args, fragment, capsys, tmp_path):
    _refused(capsys, tmp_path, ["relax-sweep", *args, "--mesh", "coarse", "--json", "{tmp}/keep.json",
                                "--plot", "{tmp}/s.png", "--quiet"], fragment)


# ---------------------------------------------------------------------------- sweep
@pytest.mark.parametrize("args,fragment", [
    (["--kappa-min", "0"], "kappa-min = 0.0 is out of range: allowed (0, inf) m^2"),
    (["--kappa-max", "nan"], "kappa-max = nan is out of range"),
    (["--kappa-min", "1e-14", "--kappa-max", "1e-15"], "kappa-max = 1e-15 must be >= kappa-min = 1e-14"),
    (["--n", "0"], "n = 0 is out of range: allowed [2, inf)"),
    (["--n", "1"], "n = 1 is out of range: allowed [2, inf)"),
    (["--n", "0", "--kappa-min", "1e-15", "--kappa-max", "1e-15"], "n = 0 is out of range: allowed [1, inf)"),
    (["--width", "3e-3,abc"], "--width 'abc' is not a number"),
    (["--width", "3e-3,0.5e-3"], "width = 0.0005"),
    (["--speed", "-1"], "speed = -1 is out of range"),
])
def test_sweep_bad_input(args, fragment, capsys, tmp_path):
    _refused(capsys, tmp_path, ["sweep", *args, "--json", "{tmp}/keep.json", "--plot", "{tmp}/s.png", "--quiet"],
             fragment)


# ---------------------------------------------------------------------------- generate
@pytest.mark.parametrize("args,fragment", [
    (["--design", "sobol"], "--design sobol needs --n"),
    (["--design", "lhs", "--n", "three"], "--n 'three' is not an integer"),
    (["--design", "sobol", "--n", "0"], "n = 0 is out of range: allowed integers >= 1"),
    (["--design", "grid", "--n", "4x2"], "--n '4x2' must be an integer or NKxNWxNS for a grid"),
    (["--design", "grid", "--n", "0"], "n = 0 is out of range: allowed integers >= 1"),
    (["--design", "grid", "--n", "3x0x2"], "n = 0 is out of range: allowed integers >= 1"),
    (["--design", "file"], "design 'file' needs --points CSV"),
    (["--design", "file", "--n", "3", "--points", "p.csv"], "--n is not used with --design file"),
    (["--design", "sobol", "--n", "4", "--bounds", "width=1e-4:2e-3"], "width bounds 0.0001:0.002 m"),
    (["--design", "sobol", "--n", "4", "--bounds", "kappa=1e-13:1e-16"], "low 1e-13 must be below high 1e-16"),
    (["--design", "sobol", "--n", "4", "--bounds", "kappa=1e-16"], "--bounds 'kappa=1e-16' must be NAME=LO:HI"),
    (["--design", "sobol", "--n", "4", "--bounds", "omega=1:2"], "unknown design parameter 'omega'"),
    (["--design", "sobol", "--n", "4", "--bounds", "speed=0:1"], "speed = 0"),
    (["--design", "sobol", "--n", "4", "--interference", "0"], "--interference 0 is out of range"),
    (["--design", "sobol", "--n", "4", "--param", "kappa=1e-15"], "--param kappa is not allowed here"),
    (["--design", "sobol", "--n", "4", "--param", "alpha=2"], "alpha = 2"),
    (["--design", "sobol", "--n", "4", "--workers", "0"], "--workers 0 is out of range: allowed integers >= 1"),
    (["--design", "sobol", "--n", "4", "--chain-length", "0"], "--chain-length 0 is out of range"),
    (["--design", "sobol", "--n", "4", "--sample-timeout", "-1"], "sample timeout = -1 s is out of range"),
    (["--design", "sobol", "--n", "4", "--retry-failed"], "--retry-failed needs --resume"),
    (["--design", "lhs", "--n", "4", "--skip", "8"], "--skip 8 is only used with --design sobol"),
    (["--design", "sobol", "--n", "4", "--skip", "-1"], "skip = -1 is out of range: allowed integers >= 0"),
])
def test_generate_bad_design_and_options(args, fragment, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(capsys, tmp_path, ["generate", *args, "--model", "confined-compression", "--quiet",
                                "--out", "{tmp}/c.nc", "--json", "{tmp}/keep.json"], fragment)


def test_generate_bad_output_name(capsys, tmp_path):
    _refused(capsys, tmp_path, ["generate", "--design", "sobol", "--n", "2", "--out", "{tmp}/c.h5",
                                "--json", "{tmp}/keep.json"], "--out '" + str(tmp_path) + "/c.h5' must end in .nc")


@pytest.mark.parametrize("text,fragment", [
    ("kappa,width,speed\n1e-15,3e-3,1\n1e-15,3e-3\n", "p.csv:3: expected 3 values, found 2"),
    ("kappa,width,speed\n1e-15,3e-3,1\n1e-15,abc,1\n", "width = 'abc' on line 3"),
    ("kappa,width,speed\n1e-15,3e-3,1\n0,3e-3,1\n", "kappa = 0 on line 3 of "),
    ("kappa,width,speed\n1e-15,3e-3,-2\n", "speed = -2 on line 2 of "),
    ("kappa,width,speed\n1e-15,20e-3,1\n", "width = 0.02 m on line 2"),
    ("kappa,width,omega\n1e-15,3e-3,1\n", "expected exactly kappa,width,speed"),
    ("kappa,width,speed\n", "has a header but no points"),
    ("", "is empty: expected a header row kappa,width,speed"),
])
def test_generate_bad_csv_rows(text, fragment, capsys, tmp_path):
    (tmp_path / "p.csv").write_text(text)
    _refused(capsys, tmp_path, ["generate", "--design", "file", "--points", "{tmp}/p.csv", "--model",
                                "confined-compression", "--quiet", "--out", "{tmp}/c.nc"], fragment)


def test_generate_missing_csv(capsys, tmp_path):
    _refused(capsys, tmp_path, ["generate", "--design", "file", "--points", "{tmp}/none.csv", "--out", "{tmp}/c.nc"],
             "cannot read points file")


class DiesAtKappa(ConfinedCompressionModel):
    """The cube model, but the worker process dies (as if killed by the OOM killer) at kappa 2e-15."""

    def solve(self, point, initial=None):
        if point["kappa"] == 2e-15:
            os._exit(9)
        return super().solve(point, initial)


def test_generate_campaign_error_exits_1_and_writes_no_dataset(capsys, tmp_path, monkeypatch):
    """A pool worker dies: one line naming --resume, exit status 1, no dataset (the finished
    samples stay in the run folder for the resume)."""
    from porosurrogate.snapshots import models

    monkeypatch.setitem(models.MODELS, "dies", DiesAtKappa)
    csv = tmp_path / "p.csv"
    csv.write_text("kappa,width,speed\n1e-14,3e-3,1\n2e-15,4e-3,1\n3e-16,5e-3,1\n")
    out, run = tmp_path / "c.nc", tmp_path / "c.run"
    code = main(["generate", "--design", "file", "--points", str(csv), "--model", "dies", "--workers", "2",
                 "--chain-length", "1", "--quiet", "--out", str(out), "--json", str(tmp_path / "r.json")])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1
    assert err.startswith("porosurrogate generate: error: a worker process died") and "--resume" in err
    assert not out.exists() and not (tmp_path / "r.json").exists()
    assert (run / "campaign.json").exists() and 1 not in store.finished_samples(str(run))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]


# ---------------------------------------------------------------------------- dataset
@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    design = Design(kappa=[1e-14, 1e-15], width=[3e-3, 4e-3], speed=[1.0, 1.0])
    campaign.run_campaign(design, MODEL, str(d / "run"), executor="serial", progress=False)
    store.combine(str(d / "run"), str(d / "set.nc"))
    return str(d / "set.nc"), str(d / "run")


@pytest.mark.parametrize("args,fragment", [
    (["--sample", "2"], "--sample 2 is out of range: allowed 0 .. 1"),
    (["--sample", "-1"], "--sample -1 is out of range: allowed 0 .. 1"),
    (["--sample", "0", "--vtu", "{tmp}/s.vtk"], "must end in .vtu"),
])
def test_dataset_export_bad_sample_and_suffix(args, fragment, small_dataset, capsys, tmp_path):
    path, _ = small_dataset
    if "--vtu" not in args:
        args = [*args, "--vtu", "{tmp}/s.vtu"]
    _refused(capsys, tmp_path, ["dataset", "export", path, *args, "--quiet"], fragment)


def test_dataset_export_without_fields(small_dataset, capsys, tmp_path):
    _, run = small_dataset
    nf = tmp_path / "nf.nc"
    store.combine(run, str(nf), fields=False)
    _refused(capsys, tmp_path, ["dataset", "export", str(nf), "--sample", "0", "--vtu", "{tmp}/s.vtu"],
             "has no fields (generated with --no-fields)")


# ---------------------------------------------------------------------------- store: dataset validation
def _schema_file(tmp_path, name, drop=(), version=1, sample_dim="sample"):
    n = 2
    data = {v: (sample_dim, np.zeros(n)) for v in store.REQUIRED if v not in drop}
    path = tmp_path / name
    xr.Dataset(data, attrs={"schema": store.SCHEMA, "schema_version": version}).to_netcdf(path)
    return str(path)


def test_open_dataset_refuses_incomplete_and_wrong_version_files(tmp_path):
    assert store.open_dataset(_schema_file(tmp_path, "ok.nc")).sizes["sample"] == 2
    with pytest.raises(ParameterError, match="lacks required variables status, wall_time \\(schema 1\\)"):
        store.open_dataset(_schema_file(tmp_path, "a.nc", drop=("status", "wall_time")))
    with pytest.raises(ParameterError, match="has no 'sample' dimension"):
        store.open_dataset(_schema_file(tmp_path, "b.nc", sample_dim="point"))
    with pytest.raises(ParameterError, match="schema_version = 'one': this porosurrogate reads schema_version 1"):
        store.open_dataset(_schema_file(tmp_path, "c.nc", version="one"))
    with pytest.raises(ParameterError, match="schema_version = 1.5: this porosurrogate reads schema_version 1"):
        store.open_dataset(_schema_file(tmp_path, "d.nc", version=1.5))
    assert store.open_dataset(_schema_file(tmp_path, "e.nc", version=1.0)).sizes["sample"] == 2
    no_version = tmp_path / "f.nc"
    xr.Dataset({"a": ("sample", np.zeros(2))}, attrs={"schema": store.SCHEMA}).to_netcdf(no_version)
    with pytest.raises(ParameterError, match="schema_version = None"):
        store.open_dataset(str(no_version))


# ---------------------------------------------------------------------------- store: run folder
@pytest.fixture
def run_folder(small_dataset, tmp_path):
    """A copy of the small campaign's run folder, to tamper with."""
    import shutil

    _, run = small_dataset
    dst = tmp_path / "run"
    shutil.copytree(run, dst)
    return str(dst)


def _rewrite_sample(run, i, **changes):
    rec = store.read_sample(store.sample_path(run, i))
    rec.update(changes)
    store.write_sample(run, i, rec)


def test_combine_refuses_undeclared_qois(run_folder, tmp_path):
    rec = store.read_sample(store.sample_path(run_folder, 0))
    _rewrite_sample(run_folder, 0, qoi={**rec["qoi"], "creep": 1.0, "settlement_theta": 0.5})
    with pytest.raises(ParameterError, match="QoIs without units in model 'confined-compression': creep; declare"):
        store.combine(run_folder, str(tmp_path / "x.nc"))
    assert not (tmp_path / "x.nc").exists()


def test_combine_refuses_missing_and_misshaped_fields(run_folder, tmp_path):
    rec = store.read_sample(store.sample_path(run_folder, 1))
    _rewrite_sample(run_folder, 1, p=rec["p"][:-1])
    with pytest.raises(ParameterError, match=r"sample 1 .* has fields of shape \(\d+, 3\), \(\d+,\), the reference "
                                             r"mesh needs .*: the mesh changed during the campaign"):
        store.combine(run_folder)
    _rewrite_sample(run_folder, 1, p=None, u=None)
    with pytest.raises(ParameterError, match="sample 1 .* has no fields: rerun without --fields"):
        store.combine(run_folder, str(tmp_path / "x.nc"))
    assert not (tmp_path / "x.nc").exists()
    assert "u" not in store.combine(run_folder, fields=False)  # without fields the records still combine


def test_corrupt_campaign_file_and_sample_records(run_folder, capsys, tmp_path):
    path = os.path.join(run_folder, store.CAMPAIGN_FILE)
    with open(path) as fh:
        text = fh.read()
    with open(path, "w") as fh:
        fh.write(text[: len(text) // 2])
    with pytest.raises(ParameterError, match="campaign.json is not valid JSON: .* at line"):
        store.combine(run_folder)
    with pytest.raises(ParameterError, match="is not valid JSON"):
        campaign.run_campaign(Design(kappa=[1e-14, 1e-15], width=[3e-3, 4e-3], speed=[1.0, 1.0]), MODEL,
                              run_folder, executor="serial", progress=False, resume=True)
    # a record with an unknown status is unreadable, and a resume would recompute it
    sample = store.sample_path(run_folder, 0)
    rec = store.read_sample(sample)
    store.write_sample(run_folder, 0, {**rec, "status": "maybe"})
    with pytest.raises(ValueError, match="unknown status 'maybe'"):
        store.read_sample(sample)
    with open(sample, "wb") as fh:
        fh.write(b"not a zip file")
    with pytest.raises(ValueError, match="unreadable sample record"):
        store.read_sample(sample)
    assert store.clean_run_dir(run_folder) == {"temporary": 0, "corrupt": 1}


def test_generate_resume_with_changed_fields_or_chain_length(capsys, tmp_path):
    csv = tmp_path / "p.csv"
    csv.write_text("kappa,width,speed\n1e-14,3e-3,1\n1e-15,4e-3,1\n")
    base = ["generate", "--design", "file", "--points", str(csv), "--model", "confined-compression", "--quiet",
            "--out", str(tmp_path / "c.nc")]
    assert main(base) == 0
    kept = (tmp_path / "c.nc").read_bytes()
    capsys.readouterr()
    (tmp_path / "c.nc").unlink()
    for extra, fragment in ((["--no-fields"], "fields = True, this one False"),
                            (["--chain-length", "1"], "chain_length = 6, this one 1")):
        sub = tmp_path / "t"
        sub.mkdir(exist_ok=True)
        err = _refused(capsys, sub, [*base, "--resume", *extra, "--json", "{tmp}/keep.json"], fragment)
        assert "resume with the same options or choose another --run-dir" in err
        assert not (tmp_path / "c.nc").exists()
    assert main([*base, "--resume", "--json", str(tmp_path / "r.json")]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["campaign"]["solved_now"] == 0
    assert len((tmp_path / "c.nc").read_bytes()) == len(kept)
