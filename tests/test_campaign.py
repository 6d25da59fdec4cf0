"""Campaign runner: executor equivalence, failures, resume after SIGKILL, run-folder hygiene.

The model is the cheap confined-compression FOM (a real solve: the load-relaxation of
a cube of the bearing material), so every test runs real Newton iterations in seconds.
Where seeding matters (executors, resume, cold retry) it is ``seed_path_model.SeedPathModel``:
the cube plus a memory of the chain's seeds, so that a wrong seed changes a QoI at order one."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from itertools import pairwise

import numpy as np
import pytest

from porosurrogate.params import ParameterError
from porosurrogate.snapshots import campaign, store
from porosurrogate.snapshots.design import Design, chains, sobol
from porosurrogate.snapshots.models import ConfinedCompressionModel
from seed_path_model import SeedPathModel, expected_memory, register

MODEL = ConfinedCompressionModel(mesh="coarse", steps=3)
PATH = SeedPathModel(mesh="coarse", steps=3)
QOIS = list(ConfinedCompressionModel.QOIS)

# Each QoI with its own relative tolerance and its own absolute floor, in its own units.  The
# cube's Newton iterations stop at 1e-10 of the 10 kPa load (measured: a cold and a seeded solve
# of one sample differ by at most 1.3e-10 relative, 1.1e-7 Pa, 2.2e-14 m, 1e-11 in the
# fraction); the floors are 1e-9 of the load for stresses and pressures, 1e-9 for the fraction
# and 1e-15 m (1e-11 of the smallest settlement) for the settlement.  The memory and the seed's
# kappa are exact functions of the seeds.
TOL = {
    "settlement": (1e-8, 1e-15),
    "bottom_pressure": (1e-8, 1e-5),
    "top_solid_stress": (1e-8, 1e-5),
    "bottom_solid_stress": (1e-8, 1e-5),
    "fluid_load_fraction_bottom": (1e-8, 1e-9),
    "undrained_pressure": (1e-8, 1e-5),
    "memory": (1e-14, 0.0),
    "seed_kappa": (0.0, 0.0),
}


@pytest.fixture(scope="module", autouse=True)
def _seed_path_registered():
    """store.combine finds the seed-path model's QoI units through the model registry."""
    with pytest.MonkeyPatch.context() as mp:
        register(mp)
        yield


def _assert_same(a, b, rtol=None):
    """Same status, chains and seeds, and every QoI within its own tolerance (``rtol`` overrides
    the relative ones)."""
    for v in ("status", "chain", "seeded_from"):
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    names = store.qoi_names(b)
    assert store.qoi_names(a) == names
    for q in names:
        r, floor = TOL[q]
        np.testing.assert_allclose(a[q].values, b[q].values, rtol=r if rtol is None else min(r, rtol), atol=floor,
                                   err_msg=q)


def _expected_seeds(design, chain_length, fails=lambda seed, i: False, cold_retry=True):
    """seeded_from and status the runner must record, walking each chain by hand: a sample is
    seeded by the last converged one of its chain; ``fails(seed, i)`` says whether the seeded
    solve of i fails (then a cold retry, or status failed)."""
    n = len(design)
    seeded, status = np.full(n, -1), np.zeros(n, int)
    for ch in chains(design, chain_length):
        seed = None
        for i in ch:
            if seed is not None and fails(seed, i):
                if not cold_retry:
                    seeded[i], status[i] = seed, 1
                    continue
            elif seed is not None:
                seeded[i] = seed
            seed = i
    return seeded, status


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    d = tmp_path_factory.mktemp("serial")
    design = sobol(10, seed=7)
    rep = campaign.run_campaign(design, PATH, str(d / "run"), executor="serial", progress=False, chain_length=3)
    return design, rep, store.combine(str(d / "run"), str(d / "serial.nc"))


def test_serial_campaign_completes(serial):
    design, rep, ds = serial
    assert rep.ok == 10 and rep.failed == 0 and rep.solved_now == 10
    assert (ds["status"].values == 0).all() and (ds["newton_iterations"].values > 0).all()
    # chains of 3 step kappa down and each sample but a chain's first was seeded by its predecessor
    assert int(ds["chain"].max()) + 1 == 4
    for c in range(4):
        idx = np.flatnonzero(ds["chain"].values == c)
        order = idx[np.argsort(-ds["kappa"].values[idx])]
        assert ds["seeded_from"].values[order[0]] == -1
        np.testing.assert_array_equal(ds["seeded_from"].values[order[1:]], order[:-1])
    # ... and was handed that predecessor's state and parameters
    np.testing.assert_array_equal(ds["memory"].values, expected_memory(design.kappa, ds["seeded_from"].values))
    seeded = ds["seeded_from"].values >= 0
    np.testing.assert_array_equal(ds["seed_kappa"].values[seeded], design.kappa[ds["seeded_from"].values[seeded]])
    assert (ds["seed_kappa"].values[~seeded] == 0).all()
    # physics sanity of the model: at t_end the solid carries what the fluid does not
    frac = ds["fluid_load_fraction_bottom"].values
    assert ((frac > -1e-6) & (frac < 1)).all()


def test_pool_and_dask_equal_serial(serial, tmp_path):
    design, _, ref = serial
    pool = campaign.run_campaign(design, PATH, str(tmp_path / "pool"), executor="pool", workers=2,
                                 progress=False, chain_length=3)
    dask = campaign.run_campaign(design, PATH, str(tmp_path / "dask"), executor="dask", workers=2,
                                 progress=False, chain_length=3)
    assert pool.ok == dask.ok == 10
    _assert_same(store.combine(str(tmp_path / "pool")), ref)
    _assert_same(store.combine(str(tmp_path / "dask")), ref)


def test_failed_sample_is_recorded_and_the_chain_goes_on(tmp_path):
    # sample 1 has an impossible speed; by kappa it is second of the one chain [0, 1, 3, 2]
    design = Design(kappa=[1e-13, 3e-14, 1e-15, 1e-14], width=[3e-3, 3e-3, 3e-3, 4e-3], speed=[1, -1.0, 1, 2])
    assert chains(design, 6) == [[0, 1, 3, 2]]
    rep = campaign.run_campaign(design, PATH, str(tmp_path / "run"), executor="serial", progress=False)
    assert rep.ok == 3 and rep.failed == 1
    ds = store.combine(str(tmp_path / "run"), str(tmp_path / "f.nc"))
    np.testing.assert_array_equal(ds["status"].values, [0, 1, 0, 0])
    msg = str(ds["message"].values[1])
    assert msg.startswith("ParameterError: speed = -1") and "allowed" in msg
    assert msg.endswith("(cold retry; the seeded attempt: ParameterError: speed = -1 is out of range: "
                        "allowed (0, inf) rad/s)"), msg
    assert np.isnan(ds["settlement"].values[1]) and np.isnan(ds["u"].values[1]).all()
    assert np.isfinite(ds["u"].values[[0, 2, 3]]).all()
    # the failed sample's last attempt was the cold retry (-1); the one after it is seeded by the last
    # converged state (0), not by 1
    np.testing.assert_array_equal(ds["seeded_from"].values, [-1, -1, 3, 0])
    ok = [0, 2, 3]
    np.testing.assert_array_equal(ds["memory"].values[ok], expected_memory(design.kappa, [-1, 0, 3, 0])[ok])
    np.testing.assert_array_equal(ds["seed_kappa"].values[ok], [0.0, 1e-14, 1e-13])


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
    with pytest.raises(ParameterError, match="different campaign \\(fields = True, this one False\\)"):
        campaign.run_campaign(design, MODEL, run, executor="serial", progress=False, resume=True, fields=False)
    with pytest.raises(ParameterError, match="different campaign \\(chain_length = 6, this one 2\\)"):
        campaign.run_campaign(design, MODEL, run, executor="serial", progress=False, resume=True, chain_length=2)
    before = {p: os.path.getmtime(p) for p in store.finished_samples(run).values()}
    rep = campaign.run_campaign(design, MODEL, run, executor="serial", progress=False, resume=True)
    assert rep.solved_now == 0 and rep.ok == 4
    assert {p: os.path.getmtime(p) for p in store.finished_samples(run).values()} == before  # nothing rewritten
    # sample files without campaign.json: not a run folder to write into
    os.remove(os.path.join(run, store.CAMPAIGN_FILE))
    with pytest.raises(ParameterError, match="has sample files but no campaign.json"):
        campaign.run_campaign(design, MODEL, run, executor="serial", progress=False)
    with pytest.raises(ParameterError, match="has no readable campaign.json"):
        store.combine(run)


def test_resume_cleans_partial_and_corrupt_files(tmp_path):
    design = sobol(6, seed=3)
    run = str(tmp_path / "run")
    campaign.run_campaign(design, PATH, run, executor="serial", progress=False)
    ref = store.combine(run)
    assert (ref["seeded_from"].values[[2, 4]] >= 0).all()  # both re-solved samples need their seeds
    files = store.finished_samples(run)
    # a temporary file as a kill during a write leaves it, and a truncated record (disk fault)
    with open(os.path.join(run, "samples", ".tmp-sample-abc.npz"), "wb") as fh:
        fh.write(b"PK\x03\x04partial")
    with open(files[2], "r+b") as fh:
        fh.truncate(100)
    os.remove(files[4])
    rep = campaign.run_campaign(design, PATH, run, executor="serial", progress=False, resume=True)
    assert rep.solved_now == 2 and rep.ok == 6
    assert sorted(os.listdir(os.path.join(run, "samples"))) == sorted(os.path.basename(p) for p in files.values())
    _assert_same(store.combine(run), ref, rtol=1e-10)


KILL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[2])
    from porosurrogate.snapshots import campaign
    from porosurrogate.snapshots.design import sobol
    from seed_path_model import SeedPathModel
    campaign.run_campaign(sobol(16, seed=9), SeedPathModel(mesh="coarse", steps=12), sys.argv[1],
                          executor="pool", workers=2, chain_length=4, progress=False)
""")


def test_sigkill_then_resume_gives_every_sample_once(tmp_path):
    run = str(tmp_path / "run")
    log = tmp_path / "runner.log"  # a file, not /dev/null or a pipe: some sandboxes have no /dev/null
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, run, os.path.dirname(__file__)],
                                start_new_session=True, stdout=out, stderr=subprocess.STDOUT)
    deadline = time.time() + 120
    while time.time() < deadline and len(store.finished_samples(run)) < 3 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the runner and its pool workers, mid-campaign
    proc.wait()
    finished = store.finished_samples(run)
    done = len(finished)
    assert 3 <= done < 16, f"kill landed outside the campaign ({done} samples; {log.read_text()[-500:]})"
    for path in finished.values():  # what was written is complete
        store.read_sample(path)
    # the kill cut a chain: the resume must seed its next sample from a stored record
    cut = [ch for ch in chains(sobol(16, seed=9), 4) if 0 < len(set(ch) & set(finished)) < len(ch)]
    assert cut and all(ch[0] in finished for ch in cut)
    model = SeedPathModel(mesh="coarse", steps=12)
    rep = campaign.run_campaign(sobol(16, seed=9), model, run, executor="serial", progress=False, chain_length=4,
                                resume=True)
    assert rep.ok == 16 and rep.solved_now == 16 - done
    names = sorted(os.listdir(os.path.join(run, "samples")))
    assert names == [f"sample-{i:06d}.npz" for i in range(16)]  # each exactly once, nothing else
    resumed = store.combine(run)
    fresh = campaign.run_campaign(sobol(16, seed=9), model, str(tmp_path / "fresh"), executor="serial",
                                  progress=False, chain_length=4)
    assert fresh.ok == 16
    uninterrupted = store.combine(str(tmp_path / "fresh"))
    # the same seeds (seeded_from, seed_kappa, memory) and the same numbers as the uninterrupted run
    _assert_same(resumed, uninterrupted, rtol=1e-10)
    assert (uninterrupted["seeded_from"].values >= 0).sum() == 12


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


def test_failed_seeded_solve_is_retried_cold_and_retry_failed(serial, tmp_path):
    """Seeded solves from a neighbour with over 100 times the sample's kappa fail (3 of the 6
    seeded samples of this design); each is retried cold, and the next sample of its chain is
    seeded by the retried state.  Without the cold retry they fail; --resume --retry-failed
    then re-solves exactly those and gives what the run with cold retries gave."""
    design, _, ref = serial
    model = SeedPathModel(mesh="coarse", steps=3, far=100.0)

    def far(seed, i):
        return design.kappa[seed] > 100.0 * design.kappa[i]

    seeds, status = _expected_seeds(design, 3, far)
    retried = np.array([i for ch in chains(design, 3) for s, i in pairwise(ch) if far(s, i)])
    assert retried.size == 3 and (seeds >= 0).sum() == 3  # some seeded solves fail, some do not
    run_cold = str(tmp_path / "cold")
    rep = campaign.run_campaign(design, model, run_cold, executor="serial", chain_length=3, progress=False,
                                path_retry=False)  # the path retry would solve them (tests/test_paths.py)
    assert rep.ok == 10
    cold = store.combine(run_cold)
    np.testing.assert_array_equal(cold["seeded_from"].values, seeds)
    np.testing.assert_array_equal(cold["memory"].values, expected_memory(design.kappa, seeds))
    assert (cold["seed_kappa"].values[retried] == 0).all()
    for q in QOIS:  # a cold start and a seeded start converge to the same solution
        np.testing.assert_allclose(cold[q].values, ref[q].values, rtol=TOL[q][0], atol=TOL[q][1], err_msg=q)
    # without the cold retry the far-seeded samples fail; --resume --retry-failed then re-solves only those
    run = str(tmp_path / "nocold")
    rep = campaign.run_campaign(design, model, run, executor="serial", chain_length=3, progress=False,
                                cold_retry=False, path_retry=False)
    assert rep.failed == 3
    first = store.combine(run)
    seeds_nc, status_nc = _expected_seeds(design, 3, far, cold_retry=False)
    np.testing.assert_array_equal(first["status"].values, status_nc)
    np.testing.assert_array_equal(np.flatnonzero(status_nc), np.sort(retried))
    np.testing.assert_array_equal(first["seeded_from"].values, seeds_nc)
    assert all(str(m).startswith("ConvergenceError: continuation step 1 (from the neighbour")
               for m in first["message"].values[retried])
    with pytest.raises(ParameterError, match="--retry-failed needs --resume"):
        campaign.run_campaign(design, model, run, executor="serial", chain_length=3, retry_failed=True)
    kept = {i: os.path.getmtime(p) for i, p in store.finished_samples(run).items() if i not in retried}
    rep = campaign.run_campaign(design, model, run, executor="serial", chain_length=3, progress=False,
                                resume=True, retry_failed=True, path_retry=False)
    assert rep.ok == 10 and rep.solved_now == 3
    assert {i: os.path.getmtime(p) for i, p in store.finished_samples(run).items() if i not in retried} == kept
    _assert_same(store.combine(run), cold)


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
                                                  zip(design.kappa, design.width, design.speed, strict=True)))
    out = str(tmp_path / "s.nc")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert main(["generate", "--design", "file", "--points", str(csv), "--model", "confined-compression",
                     "--param", "viscosity=1e-3", "--chain-length", "3", "--scheduler", cluster.scheduler_address,
                     "--quiet", "--out", out]) == 0
    ds = store.open_dataset(out)
    # the CLI's model has steps=6 (its default), the fixture's 3: compare the step-independent QoI
    np.testing.assert_allclose(ds["undrained_pressure"].values, ref["undrained_pressure"].values, rtol=1e-8)
    assert ds.attrs["design_kind"] == "file" and (ds["status"].values == 0).all()
