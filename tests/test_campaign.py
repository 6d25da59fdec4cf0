"""Campaign runner: executor equivalence, failures, resume after SIGKILL, run-folder hygiene.

The model is the cheap confined-compression FOM (a real solve: the load-relaxation of
a cube of the bearing material), so every test runs real Newton iterations in seconds."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from porosurrogate.params import ParameterError
from porosurrogate.snapshots import campaign, store
from porosurrogate.snapshots.design import Design, sobol
from porosurrogate.snapshots.models import ConfinedCompressionModel

MODEL = ConfinedCompressionModel(mesh="coarse", steps=3)
QOIS = list(ConfinedCompressionModel.QOIS)


def _qois(ds):
    return np.column_stack([ds[q].values for q in QOIS])


def _assert_same(a, b, rtol=1e-8):
    np.testing.assert_array_equal(a["status"].values, b["status"].values)
    # solver tolerance: Newton stops at rtol 1e-10 of the load; values near zero get an absolute floor
    np.testing.assert_allclose(_qois(a), _qois(b), rtol=rtol, atol=1e-9 * np.abs(_qois(b)).max())


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    d = tmp_path_factory.mktemp("serial")
    design = sobol(10, seed=7)
    rep = campaign.run_campaign(design, MODEL, str(d / "run"), executor="serial", progress=False, chain_length=3)
    return design, rep, store.combine(str(d / "run"), str(d / "serial.nc"))


def test_serial_campaign_completes(serial):
    design, rep, ds = serial
    assert rep.ok == 10 and rep.failed == 0 and rep.solved_now == 10
    assert (ds["status"].values == 0).all() and (ds["newton_iterations"].values > 0).all()
    # chains of 3 step kappa down and each sample but a chain's first was seeded by its predecessor
    for c in range(int(ds["chain"].max()) + 1):
        idx = np.flatnonzero(ds["chain"].values == c)
        order = idx[np.argsort(-ds["kappa"].values[idx])]
        assert ds["seeded_from"].values[order[0]] == -1
        np.testing.assert_array_equal(ds["seeded_from"].values[order[1:]], order[:-1])
    # physics sanity of the model: at t_end the solid carries what the fluid does not
    frac = ds["fluid_load_fraction_bottom"].values
    assert ((frac > -1e-6) & (frac < 1)).all()


def test_pool_and_dask_equal_serial(serial, tmp_path):
    design, _, ref = serial
    pool = campaign.run_campaign(design, MODEL, str(tmp_path / "pool"), executor="pool", workers=2,
                                 progress=False, chain_length=3)
    dask = campaign.run_campaign(design, MODEL, str(tmp_path / "dask"), executor="dask", workers=2,
                                 progress=False, chain_length=3)
    assert pool.ok == dask.ok == 10
    _assert_same(store.combine(str(tmp_path / "pool")), ref)
    _assert_same(store.combine(str(tmp_path / "dask")), ref)


def test_failed_sample_is_recorded_and_the_chain_goes_on(tmp_path):
    # sample 1 has an impossible permeability; it sits between two good ones of the same chain
    design = Design(kappa=[1e-13, -1.0, 1e-15, 1e-14], width=[3e-3, 3e-3, 3e-3, 4e-3], speed=[1, 1, 1, 2])
    rep = campaign.run_campaign(design, MODEL, str(tmp_path / "run"), executor="serial", progress=False)
    assert rep.ok == 3 and rep.failed == 1
    ds = store.combine(str(tmp_path / "run"), str(tmp_path / "f.nc"))
    np.testing.assert_array_equal(ds["status"].values, [0, 1, 0, 0])
    msg = str(ds["message"].values[1])
    assert msg.startswith("ParameterError: kappa = -1") and "allowed" in msg
    assert np.isnan(ds["settlement"].values[1]) and np.isnan(ds["u"].values[1]).all()
    assert np.isfinite(ds["u"].values[[0, 2, 3]]).all()
    # the sample after the failure is seeded from the last converged state, not the failed one
    assert ds["seeded_from"].values[1] != 1 and ds["seeded_from"].values[2] in (0, 3)


def test_run_dir_guards(serial, tmp_path):
    design = sobol(4, seed=1)
    run = str(tmp_path / "run")
    campaign.run_campaign(design, MODEL, run, executor="serial", progress=False)
    with pytest.raises(ParameterError, match="already holds a campaign .* --resume"):
        campaign.run_campaign(design, MODEL, run, executor="serial", progress=False)
    with pytest.raises(ParameterError, match="different campaign \\(fingerprint"):
        campaign.run_campaign(sobol(4, seed=2), MODEL, run, executor="serial", progress=False, resume=True)
    with pytest.raises(ParameterError, match="different campaign \\(model"):
        campaign.run_campaign(design, ConfinedCompressionModel(steps=4), run, executor="serial",
                              progress=False, resume=True)
    rep = campaign.run_campaign(design, MODEL, run, executor="serial", progress=False, resume=True)
    assert rep.solved_now == 0 and rep.ok == 4


def test_resume_cleans_partial_and_corrupt_files(tmp_path):
    design = sobol(6, seed=3)
    run = str(tmp_path / "run")
    campaign.run_campaign(design, MODEL, run, executor="serial", progress=False)
    ref = store.combine(run)
    files = store.finished_samples(run)
    # a temporary file as a kill during a write leaves it, and a truncated record (disk fault)
    with open(os.path.join(run, "samples", ".tmp-sample-abc.npz"), "wb") as fh:
        fh.write(b"PK\x03\x04partial")
    with open(files[2], "r+b") as fh:
        fh.truncate(100)
    os.remove(files[4])
    rep = campaign.run_campaign(design, MODEL, run, executor="serial", progress=False, resume=True)
    assert rep.solved_now == 2 and rep.ok == 6
    assert sorted(os.listdir(os.path.join(run, "samples"))) == sorted(os.path.basename(p) for p in files.values())
    _assert_same(store.combine(run), ref, rtol=1e-10)


KILL_SCRIPT = textwrap.dedent("""
    import sys
    from porosurrogate.snapshots import campaign
    from porosurrogate.snapshots.design import sobol
    from porosurrogate.snapshots.models import ConfinedCompressionModel
    campaign.run_campaign(sobol(16, seed=9), ConfinedCompressionModel(mesh="coarse", steps=12), sys.argv[1],
                          executor="pool", workers=2, chain_length=4, progress=False)
""")


def test_sigkill_then_resume_gives_every_sample_once(tmp_path):
    run = str(tmp_path / "run")
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, run], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and len(store.finished_samples(run)) < 3 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the runner and its pool workers, mid-campaign
    proc.wait()
    done = len(store.finished_samples(run))
    assert 3 <= done < 16, f"kill landed outside the campaign ({done} samples; {proc.stderr.read()[-500:]})"
    for path in store.finished_samples(run).values():  # what was written is complete
        store.read_sample(path)
    model = ConfinedCompressionModel(mesh="coarse", steps=12)
    rep = campaign.run_campaign(sobol(16, seed=9), model, run, executor="serial", progress=False, chain_length=4,
                                resume=True)
    assert rep.ok == 16 and rep.solved_now == 16 - done
    names = sorted(os.listdir(os.path.join(run, "samples")))
    assert names == [f"sample-{i:06d}.npz" for i in range(16)]  # each exactly once, nothing else
    resumed = store.combine(run)
    fresh = campaign.run_campaign(sobol(16, seed=9), model, str(tmp_path / "fresh"), executor="serial",
                                  progress=False, chain_length=4)
    assert fresh.ok == 16
    _assert_same(resumed, store.combine(str(tmp_path / "fresh")), rtol=1e-10)


def test_cli_generate_resume_and_errors(tmp_path, capsys):
    from porosurrogate.cli import main

    out = str(tmp_path / "c.nc")
    args = ["generate", "--design", "lhs", "--n", "3", "--model", "confined-compression", "--quiet", "--out", out]
    assert main(args) == 0 and os.path.exists(out)
    assert main(args) == 2
    assert "already holds a campaign" in capsys.readouterr().err
    assert main(args + ["--resume", "--json", str(tmp_path / "r.json")]) == 0
    import json

    r = json.loads((tmp_path / "r.json").read_text())
    assert r["campaign"]["solved_now"] == 0 and r["dataset"]["ok"] == 3
    assert main(["generate", "--design", "sobol", "--n", "4", "--bounds", "width=1e-4:2e-3", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "width bounds 0.0001:0.002 m" in err and "allowed" in err
    assert main(["generate", "--design", "sobol", "--out", out]) == 2
    assert "needs --n" in capsys.readouterr().err


@pytest.mark.slow
def test_bearing_serial_pool_and_dask_agree(tmp_path):
    """Acceptance 1 on the real bearing (coarse mesh): two cold starts, two chains."""
    from porosurrogate.snapshots.models import BearingModel

    model = BearingModel(mesh="coarse")
    design = Design(kappa=[1e-13, 1e-13], width=[3e-3, 4e-3], speed=[1.0, 2.0])
    sets = {}
    for ex in ("serial", "pool", "dask"):
        rep = campaign.run_campaign(design, model, str(tmp_path / ex), executor=ex, workers=2, chain_length=1,
                                    progress=False)
        assert rep.ok == 2, store.combine(str(tmp_path / ex))["message"].values
        sets[ex] = store.combine(str(tmp_path / ex))
    names = store.qoi_names(sets["serial"])
    assert "fluid_load_bs" in names and "min_gap" in names
    for ex in ("pool", "dask"):
        for q in names:
            np.testing.assert_allclose(sets[ex][q].values, sets["serial"][q].values, rtol=1e-6,
                                       atol=1e-9 * np.abs(sets["serial"][q].values).max(), err_msg=q)


class _DiesAtKappa(ConfinedCompressionModel):
    """The cube model, but the worker process dies (as if killed by the OOM killer) at one kappa."""

    def solve(self, point, initial=None):
        if point["kappa"] == 2e-15:
            os._exit(9)
        return super().solve(point, initial)


def test_dead_worker_is_reported_and_resume_completes(tmp_path):
    design = Design(kappa=[1e-14, 2e-15, 3e-16, 4e-13], width=[3e-3, 4e-3, 5e-3, 6e-3], speed=[1, 1, 1, 1])
    run = str(tmp_path / "run")
    with pytest.raises(campaign.CampaignError, match="worker process died.*--resume"):
        campaign.run_campaign(design, _DiesAtKappa(mesh="coarse", steps=3), run, executor="pool", workers=2,
                              chain_length=1, progress=False)
    assert 1 not in store.finished_samples(run)
    rep = campaign.run_campaign(design, MODEL, run, executor="serial", chain_length=1, progress=False, resume=True)
    assert rep.ok == 4


class _SeededSolvesFail(ConfinedCompressionModel):
    """The cube model, but any solve started from a neighbour raises (as a far neighbour can
    make the bearing's Newton iteration diverge); cold solves are the real model."""

    def solve(self, point, initial=None):
        if initial is not None:
            from porosurrogate.fom.newton import ConvergenceError

            raise ConvergenceError("continuation step 1 (from the neighbour): diverged", [1.0])
        return super().solve(point, initial)


def test_failed_seeded_solve_is_retried_cold_and_retry_failed(serial, tmp_path):
    design, _, ref = serial
    model = _SeededSolvesFail(mesh="coarse", steps=3)
    rep = campaign.run_campaign(design, model, str(tmp_path / "cold"), executor="serial", chain_length=3,
                                progress=False)
    assert rep.ok == 10
    ds = store.combine(str(tmp_path / "cold"))
    assert (ds["seeded_from"].values == -1).all()
    _assert_same(ds, ref)  # a cold start and a seeded start converge to the same solution
    # without the cold retry the seeded samples fail; --resume --retry-failed then re-solves only those
    run = str(tmp_path / "nocold")
    rep = campaign.run_campaign(design, model, run, executor="serial", chain_length=3, progress=False,
                                cold_retry=False)
    n_first = len(design.kappa) - rep.failed
    assert rep.failed == 10 - len(store.combine(run)["chain"].to_series().unique())
    first = store.combine(run)
    failed = first["status"].values == 1
    assert all(str(m).startswith("ConvergenceError: continuation step 1") for m in first["message"].values[failed])
    assert (first["seeded_from"].values[failed] >= 0).all() and (first["seeded_from"].values[~failed] == -1).all()
    with pytest.raises(ParameterError, match="--retry-failed needs --resume"):
        campaign.run_campaign(design, model, run, executor="serial", chain_length=3, retry_failed=True)
    rep = campaign.run_campaign(design, model, run, executor="serial", chain_length=3, progress=False,
                                resume=True, retry_failed=True)
    assert rep.ok == 10 and rep.solved_now == 10 - n_first
    _assert_same(store.combine(run), ref)


def test_sample_timeout_is_recorded_and_the_chain_goes_on(tmp_path):
    # sample 0 (kappa largest, first of the chain) is a long relaxation on the default cube mesh
    # (~50 Newton solves); with a 0.3 s budget it is stopped; the cheap coarse samples are not
    slow = ConfinedCompressionModel(mesh="default", steps=40)
    design = Design(kappa=[1e-13, 1e-14], width=[3e-3, 3e-3], speed=[1.0, 1.0])
    t0 = time.perf_counter()
    rep = campaign.run_campaign(design, slow, str(tmp_path / "run"), executor="serial", progress=False,
                                sample_timeout=0.3, chain_length=2)
    ds = store.combine(str(tmp_path / "run"))
    np.testing.assert_array_equal(ds["status"].values, [1, 1])
    assert str(ds["message"].values[0]).startswith("SampleTimeout: the solve exceeded the time budget of 0.3 s")
    assert time.perf_counter() - t0 < 10
    assert (ds["wall_time"].values < 2.0).all()
    rep = campaign.run_campaign(design, MODEL, str(tmp_path / "ok"), executor="pool", workers=2,
                                progress=False, sample_timeout=60, chain_length=1)
    assert rep.ok == 2
    assert campaign.call_with_timeout(lambda: 7, 0.05) == 7
    time.sleep(0.1)  # the disarmed watchdog must not fire afterwards
    with pytest.raises(ParameterError, match="sample timeout = -1 s"):
        campaign.run_campaign(design, MODEL, str(tmp_path / "bad"), executor="serial", sample_timeout=-1)


def test_a_changed_reference_mesh_is_refused(tmp_path):
    """Samples of one campaign must share the reference mesh (the FOM code may change between runs)."""
    design = sobol(3, seed=4)
    run = str(tmp_path / "run")
    campaign.run_campaign(design, MODEL, run, executor="serial", progress=False)
    info = _edit_campaign_file(run, mesh_fingerprint="0" * 64)  # as if the campaign had started with another mesh
    assert info["mesh_fingerprint"] == store.mesh_fingerprint(MODEL.reference_mesh())
    with pytest.raises(ParameterError, match="reference mesh .* has changed since the campaign"):
        campaign.run_campaign(design, MODEL, run, executor="serial", progress=False, resume=True)
    with pytest.raises(ParameterError, match="reference mesh .* has changed since the campaign"):
        store.combine(run)
    with pytest.raises(campaign.CampaignError, match="another reference mesh"):
        campaign.run_chain(MODEL, run, [0], [design.point(0)], fields=True, limit_threads=False)


def _edit_campaign_file(run, **changes):
    """Overwrite entries of a run's campaign file; returns its entries as they were."""
    import json

    path = os.path.join(run, store.CAMPAIGN_FILE)
    with open(path) as fh:
        info = json.load(fh)
    with open(path, "w") as fh:
        json.dump({**info, **changes}, fh)
    return info


def test_a_changed_fom_source_is_refused(tmp_path):
    design = sobol(3, seed=4)
    run = str(tmp_path / "run")
    campaign.run_campaign(design, MODEL, run, executor="serial", progress=False)
    assert store.read_sample(store.sample_path(run, 0))["fom_source"] == store.fom_source_fingerprint()
    assert store.combine(run).attrs["fom_source_sha256"] == store.fom_source_fingerprint()
    _edit_campaign_file(run, fom_source_sha256="f" * 64)  # as if the FOM had been edited since the campaign started
    with pytest.raises(ParameterError, match="source .* has changed since the campaign"):
        campaign.run_campaign(design, MODEL, run, executor="serial", progress=False, resume=True)
    with pytest.raises(ParameterError, match="samples 0, 1, 2 .* another revision of the FOM source"):
        store.combine(run)
    with pytest.raises(campaign.CampaignError, match="FOM source differs"):
        campaign.run_chain(MODEL, run, [0], [design.point(0)], fields=True, limit_threads=False)


def test_scheduler_address_and_csv_design_from_the_cli(serial, tmp_path):
    """--scheduler ADDR (an existing dask scheduler) with a --design file CSV gives the serial QoIs."""
    from distributed import LocalCluster

    from porosurrogate.cli import main

    design, _, ref = serial
    csv = tmp_path / "points.csv"
    csv.write_text("kappa,width,speed\n" + "".join(f"{float(k)!r},{float(w)!r},{float(s)!r}\n" for k, w, s in
                                                  zip(design.kappa, design.width, design.speed)))
    out = str(tmp_path / "s.nc")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert main(["generate", "--design", "file", "--points", str(csv), "--model", "confined-compression",
                     "--param", "viscosity=1e-3", "--chain-length", "3", "--scheduler", cluster.scheduler_address,
                     "--quiet", "--out", out]) == 0
    ds = store.open_dataset(out)
    # the CLI's model has steps=6 (its default), the fixture's 3: compare the step-independent QoI
    np.testing.assert_allclose(ds["undrained_pressure"].values, ref["undrained_pressure"].values, rtol=1e-8)
    assert ds.attrs["design_kind"] == "file" and (ds["status"].values == 0).all()
