"""The campaign's path retry (``snapshots.paths.homotopy`` and its hook in ``run_chain``).

``ReachModel`` is a fake model whose "Newton iteration" converges only from a seed within
``reach`` of the point in the design coordinates (log10 kappa, width/1 mm, log10 speed), and
never beyond a fold at ``fold_kappa`` when coming from above; its state is the point's
coordinates, so a step handed anything but the last converged state shows.  The campaign test
uses the real confined-compression cube (``seed_path_model``), whose seeded solve fails from a
neighbour with more than ``far`` times the sample's kappa."""

import math
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from porosurrogate.fom.newton import ConvergenceError
from porosurrogate.snapshots import campaign, paths, store
from porosurrogate.snapshots.campaign import Seed
from porosurrogate.snapshots.design import Design, chains
from seed_path_model import SeedPathModel, register

A = {"kappa": 1e-13, "width": 3e-3, "speed": 1.0, "interference": 1e-4}
B = {"kappa": 1e-16, "width": 6e-3, "speed": 5.0, "interference": 1e-4}


def _scaled(point):
    c = paths.coordinates(point)
    return np.array([c[0], c[1] * 1e3, c[2], c[3] * 1e3])


class ReachModel:
    """Fake model: converges from a seed within ``reach`` (Euclidean, in log10 kappa, width in mm,
    log10 speed) of the point; cold solves and points below ``fold_kappa`` fail.  Counts calls;
    ``delay`` [s] per call (a slow model)."""

    def __init__(self, reach=0.5, fold_kappa=0.0, delay=0.0):
        self.reach, self.fold_kappa, self.delay = reach, fold_kappa, delay
        self.calls, self.jumps = 0, []

    def solve(self, point, initial=None):
        self.calls += 1
        t_end = time.perf_counter() + self.delay
        while time.perf_counter() < t_end:  # Python-level waiting: a timeout can interrupt it
            time.sleep(0.005)
        if initial is None:
            raise ConvergenceError("cold start not available", [1.0])
        x0 = np.asarray(initial.x, float)
        seed_point = {n: getattr(initial, n) for n in paths.NAMES}
        np.testing.assert_array_equal(x0, _scaled(seed_point))  # the state is the seed's own
        jump = float(np.linalg.norm(_scaled(point) - x0))
        self.jumps.append(jump)
        if jump > self.reach or point["kappa"] < self.fold_kappa:
            raise ConvergenceError(f"diverged (jump {jump:.3g})", [1.0, 2.0])
        return SimpleNamespace(x=_scaled(point), qoi={"k": math.log10(point["kappa"])},
                               stats={"newton_iterations": 3})


def _seed(point, index=7):
    return Seed(x=_scaled(point), index=index, **point)


def test_the_path_reaches_a_point_a_direct_solve_does_not():
    model = ReachModel(reach=0.8)
    distance = float(np.linalg.norm(_scaled(B) - _scaled(A)))  # 4.4: 3 decades, 3 mm, 0.7 decade
    with pytest.raises(ConvergenceError):
        model.solve(B, _seed(A))
    res, info = paths.homotopy(model, _seed(A), B)
    np.testing.assert_allclose(res.x, _scaled(B), rtol=1e-12)
    assert res.qoi["k"] == pytest.approx(-16.0)
    ok = [s for s in info.steps if s[1]]
    assert ok[-1][0] == 1.0 and info.reached == 1.0
    assert len(ok) >= math.ceil(distance / 0.8)  # no converged step is longer than the model's reach
    assert len(info.steps) > len(ok)  # some steps were too long and were halved
    assert info.newton_iterations == 3 * len(ok)
    # every attempt goes beyond the last converged fraction of the way
    t_prev = 0.0
    for t, converged, _, _ in info.steps:
        assert t > t_prev
        if converged:
            t_prev = t


def test_a_fold_stops_the_path_where_the_branch_ends():
    # the branch from A ends at kappa = 1e-15, two thirds of the way in log kappa
    model = ReachModel(reach=10.0, fold_kappa=1e-15)
    with pytest.raises(paths.PathError) as err:
        paths.homotopy(model, _seed(A), B, min_step=1.0 / 64)
    e = err.value
    assert 2.0 / 3.0 - 1.0 / 64 <= e.reached < 2.0 / 3.0
    assert e.point["kappa"] >= 1e-15
    assert "limit point" in str(e) and "path retry from sample 7" in str(e)
    # a model failing everywhere: no step converged
    with pytest.raises(paths.PathError, match="no step converged"):
        paths.homotopy(ReachModel(reach=0.0), _seed(A), B)


def test_the_deadline_and_impossible_points():
    now = [0.0]

    class Clocked(ReachModel):
        def solve(self, point, initial=None):
            now[0] += 10.0  # every step takes 10 s of the fake clock
            return super().solve(point, initial)

    with pytest.raises(paths.PathError, match="out of time") as err:
        paths.homotopy(Clocked(reach=0.5), _seed(A), B, deadline=25.0, clock=lambda: now[0])
    assert len(err.value.steps) == 3  # steps started at t = 0, 10, 20 s; none after 25 s
    with pytest.raises(ValueError, match="speed = -1"):
        paths.homotopy(ReachModel(), _seed(A), {**B, "speed": -1.0})


@pytest.fixture(scope="module", autouse=True)
def _seed_path_registered():
    from porosurrogate.snapshots import models

    with pytest.MonkeyPatch.context() as mp:
        register(mp)
        mp.setitem(models.MODELS, "slow-path", SlowPathModel)  # store.combine rebuilds the model by name
        yield


# one chain, decreasing kappa; the second sample is 1000x below the first, the third 10x below it
DESIGN = Design(kappa=[1e-12, 1e-15, 1e-16], width=[3e-3, 3.2e-3, 3.1e-3], speed=[1.0, 1.2, 1.1])


def _run(model, run_dir, **options):
    """``run_campaign`` of DESIGN in one chain, in this process: (report, combined dataset)."""
    rep = campaign.run_campaign(DESIGN, model, str(run_dir), executor="serial", chain_length=3, progress=False,
                                **options)
    return rep, store.combine(str(run_dir))


def test_run_chain_retries_along_the_path_before_the_cold_retry(tmp_path):
    """Seeded solves from a neighbour with over 30x the sample's kappa fail: sample 1 (1000x) is
    solved by the path retry (seeded_from stays 0, the memory QoI has the path's history, the seed
    kappa is the last path state's, not 0 as after a cold retry); sample 2 (10x) is a plain
    seeded solve from 1.  Without the path retry sample 1 is retried cold."""
    assert chains(DESIGN, 3) == [[0, 1, 2]]
    model = SeedPathModel(mesh="coarse", steps=3, far=30.0)
    rep, ds = _run(model, tmp_path / "path")
    assert rep.ok == 3
    np.testing.assert_array_equal(ds["seeded_from"].values, [-1, 0, 1])
    msg = str(ds["message"].values[1])
    assert msg.startswith("path retry: solved along the straight path from sample 0"), msg
    assert "(the seeded attempt: ConvergenceError: continuation step 1 (from the neighbour" in msg
    seed_kappa = float(ds["seed_kappa"].values[1])
    assert 1e-15 < seed_kappa <= 30 * 1e-15  # the last step of the path came from within reach
    assert str(ds["message"].values[2]) == "" and ds["seed_kappa"].values[2] == 1e-15
    assert ds["newton_iterations"].values[1] > 0
    # the same without the path retry: the cold retry solves sample 1
    rep, cold = _run(model, tmp_path / "cold", path_retry=False)
    assert rep.ok == 3
    np.testing.assert_array_equal(cold["seeded_from"].values, [-1, -1, 1])
    assert cold["seed_kappa"].values[1] == 0.0 and str(cold["message"].values[1]) == ""
    # both give the cube's QoIs (they do not depend on the seed beyond Newton's tolerance)
    np.testing.assert_allclose(ds["settlement"].values, cold["settlement"].values, rtol=1e-8)


@dataclass
class SlowPathModel(SeedPathModel):
    """The seed-path cube whose seeded solves fail from more than ``far`` x the kappa, and whose
    every seeded solve first waits ``delay`` seconds (a slow path)."""

    delay: float = 0.0
    name: str = "slow-path"

    def solve(self, point, initial=None):
        if initial is not None:
            t_end = time.perf_counter() + self.delay
            while time.perf_counter() < t_end:
                time.sleep(0.005)
        return super().solve(point, initial)


def test_the_path_retry_keeps_to_the_sample_budget(tmp_path):
    """A path of 0.4 s steps with a 1.5 s budget and no cold retry: sample 1 is stopped inside the
    path retry, the record says so and the budget holds."""
    model = SlowPathModel(mesh="coarse", steps=3, far=30.0, delay=0.4)
    run = str(tmp_path / "slow")
    t0 = time.perf_counter()
    design = Design(kappa=DESIGN.kappa[:2], width=DESIGN.width[:2], speed=DESIGN.speed[:2])
    campaign.run_campaign(design, model, run, executor="serial", chain_length=3, progress=False,
                          sample_timeout=1.5, cold_retry=False)
    ds = store.combine(run)
    np.testing.assert_array_equal(ds["status"].values, [0, 1])
    msg = str(ds["message"].values[1])
    assert msg.startswith("SampleTimeout: the solve exceeded the time budget of 1.5 s (in the path retry from "
                          "sample 0, at"), msg
    assert "(the seeded attempt: ConvergenceError" in msg
    assert 1.5 <= ds["wall_time"].values[1] < 2.2
    assert time.perf_counter() - t0 < 20


def test_the_path_retry_leaves_the_cold_retry_its_share(tmp_path):
    """Seeded attempt and path steps of 0.5 s each, budget 5.4 s: the path needs 7 x 0.5 s (six
    steps, two of them halved), so with a cold retry to follow it is stopped at PATH_SHARE (2.7 s:
    no step starts after it, and the sixth would start at 3.0 s) and the cold start-up solves the
    sample within the budget; without one the path has the whole budget and solves it (3.5 s of
    waiting: 1.9 s left for the runner's own work on a loaded host; 4 s with 0.4 s steps failed
    once beside three other processes on the 2 cores)."""
    assert campaign.PATH_SHARE == 0.5
    model = SlowPathModel(mesh="coarse", steps=3, far=30.0, delay=0.5)
    design = Design(kappa=DESIGN.kappa[:2], width=DESIGN.width[:2], speed=DESIGN.speed[:2])
    got = {}
    for cold in (True, False):
        run = str(tmp_path / f"cold-{cold}")
        campaign.run_campaign(design, model, run, executor="serial", chain_length=3, progress=False,
                              sample_timeout=5.4, cold_retry=cold)
        got[cold] = store.combine(run)
    ds = got[True]
    np.testing.assert_array_equal(ds["status"].values, [0, 0])
    assert int(ds["seeded_from"].values[1]) == -1 and ds["seed_kappa"].values[1] == 0.0  # the cold start-up's
    assert 2.7 <= ds["wall_time"].values[1] < 5.4
    ds = got[False]
    np.testing.assert_array_equal(ds["status"].values, [0, 0])
    assert int(ds["seeded_from"].values[1]) == 0
    assert str(ds["message"].values[1]).startswith("path retry: solved along the straight path from sample 0")
    assert ds["wall_time"].values[1] >= 3.5


@dataclass
class StepModel(SeedPathModel):
    """The seed-path cube with a ``path_step`` (its seeded solve, failing from over ``far`` x the
    kappa); its ``solve`` refuses a seed from another point (it would be the bearing's fallback
    path), so the runner must reach every sample by path steps and hand ``solve`` the converged
    state at the sample itself."""

    name: str = "step-path"

    def path_step(self, point, initial):
        return SeedPathModel.solve(self, point, initial)

    def solve(self, point, initial=None):
        if initial is not None and any(getattr(initial, n) != point[n] for n in paths.NAMES):
            raise AssertionError(f"solve from another point ({initial.kappa:g} -> {point['kappa']:g})")
        return super().solve(point, initial)


def test_a_model_with_path_steps_goes_straight_to_the_path(tmp_path):
    """With ``path_step`` the direct step is the path's first: sample 1 (1000x below its seed) is
    solved by the path without any fallback of ``solve``; sample 2 (10x) by the direct step,
    with no note; the QoIs are those of the cold retry's run."""
    from porosurrogate.snapshots import models

    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(models.MODELS, "step-path", StepModel)
        rep, ds = _run(StepModel(mesh="coarse", steps=3, far=30.0), tmp_path / "step")
        assert rep.ok == 3
    np.testing.assert_array_equal(ds["seeded_from"].values, [-1, 0, 1])
    msg = str(ds["message"].values[1])
    assert msg.startswith("path retry: solved along the straight path from sample 0,") and \
        msg.endswith("(the direct step failed)"), msg
    assert str(ds["message"].values[2]) == ""
    cold, cold_ds = _run(SeedPathModel(mesh="coarse", steps=3, far=30.0), tmp_path / "cold", path_retry=False)
    assert cold.ok == 3
    np.testing.assert_allclose(ds["settlement"].values, cold_ds["settlement"].values, rtol=1e-8)
