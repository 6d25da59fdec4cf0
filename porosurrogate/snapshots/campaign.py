"""Campaign runner: continuation chains of full-order solves on a local process pool,
dask.distributed, or serially in this process.

One task per chain (``design.chains``): a worker solves the chain's samples in
order, seeding each from the last converged state, and writes every finished
sample atomically into the run folder (``store.write_sample``) before starting
the next.  A failed sample (any exception from the model: ``ConvergenceError``,
``ParameterError``, ...) is recorded with status "failed" and its message, and
the chain goes on from the last converged state.  ``resume=True`` skips
samples whose record is already in the run folder and reuses their stored
state as a seed, so a resumed campaign computes exactly what an uninterrupted
one computes.

Executors: ``"pool"`` (``concurrent.futures.ProcessPoolExecutor``, spawn start
method), ``"dask"`` (a ``distributed.LocalCluster`` of ``workers`` processes, or
the scheduler at ``scheduler``), ``"serial"``.  Workers run with one BLAS/OpenMP
thread each.  With a remote scheduler the run folder must be on a file system
that the client and every worker share (workers write the sample files).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..params import ParameterError
from . import store
from .design import Design, chains as make_chains

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
EXECUTORS = ("serial", "pool", "dask")
EXTERNAL_SEED = -2  # ``seeded_from`` of a sample started from another dataset's state


class CampaignError(RuntimeError):
    """The campaign machinery (not a solve) failed, e.g. a worker process died."""


class SampleTimeout(Exception):
    """A solve exceeded the campaign's per-sample time budget."""


def call_with_timeout(fn, timeout: float | None):
    """Call ``fn()``; if it runs longer than ``timeout`` seconds, raise SampleTimeout in it.

    A watchdog thread raises the exception asynchronously in the calling thread
    (``PyThreadState_SetAsyncExc``), so this works in a pool process's main thread and
    in a dask worker's task thread alike.  It is delivered at the next Python bytecode:
    a long call into compiled code (one sparse factorisation) finishes first."""
    if not timeout:
        return fn()
    import ctypes
    import threading

    tid = threading.get_ident()
    lock = threading.Lock()
    armed = [True]

    fired = [False]

    def fire():
        with lock:
            if armed[0]:
                fired[0] = True
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), ctypes.py_object(SampleTimeout))

    timer = threading.Timer(timeout, fire)
    timer.daemon = True
    timer.start()
    try:
        return fn()
    except BaseException as exc:
        # delivered inside a compiled call (numba) it surfaces as SystemError: name it for what it is
        if fired[0] and not isinstance(exc, SampleTimeout):
            raise SampleTimeout() from exc
        raise
    finally:
        with lock:  # a SampleTimeout set just before this is delivered here, inside the caller's try
            armed[0] = False
        timer.cancel()


@contextlib.contextmanager
def single_thread_environment():
    """Set the BLAS/OpenMP thread variables to 1 (inherited by spawned workers); restore after."""
    old = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: "1" for k in THREAD_VARS})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def limit_worker_threads():
    """Inside a worker: one thread for the BLAS/OpenMP libraries already loaded, and the
    environment for those loaded later (MKL, for PARDISO)."""
    os.environ.update({k: "1" for k in THREAD_VARS})
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # threadpoolctl is optional; the environment already says 1
        pass
    try:
        import numba

        numba.set_num_threads(1)  # the cell kernel is parallel (prange)
    except Exception:  # pragma: no cover
        pass


@contextlib.contextmanager
def _threadpool_limit():
    """One thread for the already-loaded BLAS/OpenMP libraries of this process, restored after."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        yield
        return
    try:  # load MKL (PARDISO) now, so that the limit below reaches it
        from ..fom.mkl_pardiso import load_library

        load_library()
    except OSError:
        pass
    numba_threads = None
    try:
        import numba

        numba_threads = numba.get_num_threads()
        numba.set_num_threads(1)
    except Exception:  # pragma: no cover - numba is a dependency
        pass
    try:
        with threadpool_limits(1):
            yield
    finally:
        if numba_threads is not None:
            numba.set_num_threads(numba_threads)


def model_spec(model) -> dict:
    return {"name": model.name, "options": {f.name: getattr(model, f.name) for f in dataclasses.fields(model)
                                            if f.name != "name"}}


@dataclass
class Seed:
    """A converged neighbour handed to the next solve of a chain: its state ``x`` and its
    parameters (SI).  The bearing reads ``.x`` and ``.kappa`` (to continue in log kappa
    from the neighbour if a direct Newton solve from it fails)."""

    x: np.ndarray
    kappa: float
    width: float
    speed: float
    interference: float
    index: int


def solve_record(model, point: dict, initial, timeout: float | None = None,
                 budget: float | None = None, solve=None) -> tuple[dict, object]:
    """One solve turned into a sample record (status ok/failed); returns (record, result or None).

    ``timeout`` [s]: a solve running longer is stopped and recorded as failed;
    ``budget`` [s]: the sample's whole budget, for the message (default ``timeout``);
    ``solve``: the call that solves (default ``model.solve(point, initial)``).  A failed
    record's ``error`` is the exception's type name (not stored)."""
    t0 = time.perf_counter()
    try:
        res = call_with_timeout(solve or (lambda: model.solve(point, initial)), timeout)
    except SampleTimeout:
        return {"status": "failed", "message": f"SampleTimeout: the solve exceeded the time budget of "
                                               f"{budget or timeout:g} s", "error": "SampleTimeout",
                "qoi": {}, "newton_iterations": -1, "wall_time": time.perf_counter() - t0}, None
    except Exception as exc:  # recorded, the campaign goes on
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        return {"status": "failed", "message": msg, "error": type(exc).__name__, "qoi": {}, "newton_iterations": -1,
                "wall_time": time.perf_counter() - t0}, None
    stats = res.stats if isinstance(res.stats, dict) else vars(res.stats)
    iters = stats.get("newton_iterations", stats.get("iterations", -1))
    rec = {"status": "ok", "message": "", "qoi": {k: float(v) for k, v in res.qoi.items()},
           "newton_iterations": int(iters), "wall_time": time.perf_counter() - t0,
           "x": np.asarray(res.x, float)}
    return rec, res


def run_chain(model, run_dir: str, chain: list[int], points: list[dict], fields: bool,
              limit_threads: bool = True, cold_retry: bool = True,
              timeout: float | None = None, seed: Seed | None = None,
              path_retry: bool = True) -> list[tuple[int, str]]:
    """Solve one chain in order, writing each sample's record; returns [(index, status)].

    ``seed``: the converged state that starts the chain's first sample (default: a cold
    start), e.g. the nearest sample of another dataset (adaptive sampling); give it
    ``index = EXTERNAL_SEED`` (-2), which is what ``seeded_from`` then records.
    Samples already recorded in ``run_dir`` are not solved again; an ok record's
    stored state seeds the next sample exactly as in the run that wrote it.
    ``cold_retry``: a seeded solve that fails is retried from a cold start
    (``initial=None``); the record then has ``seeded_from = -1`` and its wall time
    includes the failed attempt.  ``timeout`` [s] is the time budget of a sample,
    shared by the seeded attempt, the path retry and the cold retry; when a cold retry
    follows, the path retry ends by ``PATH_SHARE`` of the budget.  ``path_retry``: a
    seeded solve that fails (other than by a ``ParameterError`` or the time budget) is first
    retried along the straight path from the seed to the sample (``paths.homotopy``); for a
    model with ``path_step`` (the bearing) the path's first step is the direct solve itself and
    replaces ``model.solve``'s own fallbacks (``_direct_path``).  Solved along a path, the
    record keeps ``seeded_from`` = the seed and its message says so ("path retry: ..."); if
    the path fails too, its message joins the cold retry's.  ``path_retry=False``: the seeded
    ``model.solve`` and the cold retry only, as before.  ``limit_threads`` (in a worker
    process) sets one BLAS/OpenMP thread for good."""
    if limit_threads:
        limit_worker_threads()
    info = store.read_campaign(run_dir)
    expected = info.get("mesh_fingerprint")
    if expected and store.mesh_fingerprint(model.reference_mesh()) != expected:
        raise CampaignError(f"this worker's {model.name!r} model has another reference mesh than the campaign in "
                            f"{run_dir!r} (different code on the worker?)")
    source = store.fom_source_fingerprint()
    if info.get("fom_source_sha256") and source != info["fom_source_sha256"]:
        raise CampaignError(f"this worker's FOM source differs from the one the campaign in {run_dir!r} started "
                            f"with (the code changed, or another version on the worker)")
    out = []
    for index, point in zip(chain, points, strict=True):
        path = store.sample_path(run_dir, index)
        if os.path.exists(path):
            try:
                rec = store.read_sample(path)
            except ValueError:
                rec = None
            if rec is not None:
                if rec["status"] == "ok" and rec["x"] is not None:
                    seed = Seed(x=rec["x"], index=index, **point)
                out.append((index, rec["status"]))
                continue
        share = PATH_SHARE * timeout if timeout and cold_retry else None
        if seed is not None and path_retry and _direct_path(model, point, seed):
            rec, res = _path_retry(model, point, seed, None, timeout, share)
        else:
            rec, res = solve_record(model, point, seed, timeout)
            rec["seeded_from"] = -1 if seed is None else seed.index
            if res is None and seed is not None and path_retry and rec.get("error") != "ParameterError" \
                    and _has_coordinates(point, seed):
                rec, res = _path_retry(model, point, seed, rec, timeout, share)
        left = None if not timeout else timeout - rec["wall_time"]
        if res is None and seed is not None and cold_retry and (left is None or left > 0):
            spent, first, spent_path = rec["wall_time"], rec["message"], rec.get("path_retry", False)
            rec, res = solve_record(model, point, None, left, budget=timeout)
            rec["seeded_from"] = -1
            rec["wall_time"] += spent
            if res is None:
                before = "the path retry" if spent_path else "the seeded attempt"
                rec["message"] = f"{rec['message']} (cold retry; {before}: {first})"
        if res is not None:
            if fields:
                f = res.fields()
                rec["u"], rec["p"] = f["u"], f["p"]
            seed = Seed(x=rec["x"], index=index, **point)
        rec["fom_source"] = source
        store.write_sample(run_dir, index, rec)
        out.append((index, rec["status"]))
    return out


# the fraction of a sample's time budget by which the path retry must end when a cold retry follows:
# measured on `default`, two test samples whose direct step and path from a neighbour 1.5 decades
# faster used the whole 900 s converged from a cold start-up in 149 s and 165 s (datasets/README.md)
PATH_SHARE = 0.5


def _has_coordinates(point: dict, seed: Seed) -> bool:
    """Whether a path can join seed and point (finite, positive kappa and speed)."""
    from . import paths

    try:
        paths.coordinates(point), paths.coordinates(vars(seed))
    except ValueError:  # an impossible point (e.g. a negative speed)
        return False
    return True


def _direct_path(model, point: dict, seed: Seed) -> bool:
    """A model with ``path_step`` (the bearing) starts the path retry with the direct step itself
    (the path's first step is the whole way: the same Newton solve ``model.solve`` starts with),
    instead of after ``model.solve``'s own fallbacks: measured, the bearing's (log kappa
    continuation at the sample's width and speed) took the whole 600 s budget in every failed
    sample of the default-level campaigns (docs/snapshots.md, path retry)."""
    return getattr(model, "path_step", None) is not None and _has_coordinates(point, seed)


def _path_retry(model, point: dict, seed: Seed, rec: dict | None, timeout: float | None,
                share: float | None = None) -> tuple[dict, object]:
    """The homotopy from ``seed`` within what is left of ``timeout`` after the failed seeded attempt
    ``rec`` (None: the path's first step is the whole way, the direct attempt itself), and ending
    by ``share`` [s] of the budget (None: no such limit); returns the (record, result or None) to
    go on with (wall time: all attempts)."""
    from . import paths

    spent, first = (0.0, "") if rec is None else (rec["wall_time"], rec["message"])
    left = None if not timeout else timeout - spent
    allowed = left if share is None else min(left, share - spent)
    if allowed is not None and allowed <= 0:
        return rec, None
    info = paths.PathInfo(origin=seed.index)
    new, res = solve_record(model, point, seed, allowed, budget=timeout,
                            solve=lambda: paths.homotopy(model, seed, point, info=info,
                                                         first_step=1.0 if rec is None else 0.25)[0])
    new["seeded_from"] = seed.index
    new["wall_time"] += spent
    before = "" if rec is None else f" (the seeded attempt: {first})"
    if res is not None:
        new["newton_iterations"] = info.newton_iterations
        if rec is not None or len(info.steps) > 1:  # not the plain direct solve
            new["message"] = (f"path retry: solved along the straight path from sample {seed.index}, "
                              f"{info.summary()}{before or ' (the direct step failed)'}")
        return new, res
    if new.get("error") == "SampleTimeout":
        if allowed < left:
            new["message"] = (f"SampleTimeout: the path retry used its share ({share:g} s) of the sample's "
                              f"time budget of {timeout:g} s")
        new["message"] += (f" (in the path retry from sample {seed.index}, at {info.reached:.3g} of the way, "
                           f"{info.summary()})")
    new["message"] += before
    new["path_retry"] = True
    return new, None


@dataclass
class CampaignReport:
    samples: int
    ok: int
    failed: int
    solved_now: int
    wall_time: float
    executor: str
    workers: int
    run_dir: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def prepare_run_dir(run_dir: str, design: Design, model, fields: bool, chain_length: int, resume: bool,
                    retry_failed: bool = False) -> dict:
    """Create the run folder, or check that it holds this campaign when resuming."""
    info = {
        "schema": store.SCHEMA, "schema_version": store.SCHEMA_VERSION,
        "design": design.to_dict(), "fingerprint": design.fingerprint(),
        "model": model_spec(model), "fields": bool(fields), "chain_length": int(chain_length),
        "chains": make_chains(design, chain_length),
        "mesh_fingerprint": store.mesh_fingerprint(model.reference_mesh()),
        "fom_source_sha256": store.fom_source_fingerprint(),
    }
    path = os.path.join(run_dir, store.CAMPAIGN_FILE)
    if os.path.exists(path):
        if not resume:
            n = len(store.finished_samples(run_dir))
            raise ParameterError(
                f"run folder {run_dir!r} already holds a campaign ({n} finished samples): pass --resume "
                f"to continue it, or choose another --run-dir")
        old = store.read_campaign(run_dir)
        if old.get("mesh_fingerprint", info["mesh_fingerprint"]) != info["mesh_fingerprint"]:
            raise ParameterError(
                f"the reference mesh of model {model.name!r} (level {model.mesh!r}) has changed since the campaign "
                f"in {run_dir!r} started (different code?): its samples cannot be continued; start a new run folder")
        if old.get("fom_source_sha256", info["fom_source_sha256"]) != info["fom_source_sha256"]:
            raise ParameterError(
                f"the full-order model's source (porosurrogate/fom, params.py) has changed since the campaign in "
                f"{run_dir!r} started: its samples cannot be continued with this code; start a new run folder")
        for key in ("fingerprint", "model", "fields", "chain_length"):
            if old.get(key) != info[key]:
                raise ParameterError(
                    f"run folder {run_dir!r} holds a different campaign ({key} = {old.get(key)!r}, "
                    f"this one {info[key]!r}): resume with the same options or choose another --run-dir")
        store.clean_run_dir(run_dir)
        if retry_failed:
            for path in store.finished_samples(run_dir).values():
                if store.read_sample(path)["status"] == "failed":
                    os.remove(path)
        return old
    if os.path.isdir(run_dir) and store.finished_samples(run_dir):
        raise ParameterError(f"run folder {run_dir!r} has sample files but no {store.CAMPAIGN_FILE}: "
                             f"choose another --run-dir")
    store.write_campaign(run_dir, info)
    return info


def _client(workers: int, scheduler: str | None):
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    import logging

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_campaign(design: Design, model, run_dir: str, *, executor: str = "pool", workers: int = 1,
                 scheduler: str | None = None, fields: bool = True, resume: bool = False,
                 chain_length: int = 6, progress: bool = True, retry_failed: bool = False,
                 cold_retry: bool = True, sample_timeout: float | None = None,
                 seeds: dict | None = None, path_retry: bool = True) -> CampaignReport:
    """Run (or resume) a campaign into ``run_dir``; see the module docstring.

    ``seeds``: {index of a chain's first sample: Seed} starting those chains from given
    states (``run_chain``'s ``seed``) instead of a cold start.
    ``workers`` is the number of worker processes (pool or local dask cluster);
    ``scheduler`` a dask scheduler address (``executor="dask"`` implied).
    ``retry_failed`` (with ``resume``) solves the samples recorded as failed again;
    ``path_retry`` retries a failed seeded solve along the path from its seed, and
    ``cold_retry`` then from a cold start (see ``run_chain``);
    ``sample_timeout`` [s] is each sample's time budget (None: unlimited)."""
    if sample_timeout is not None and not sample_timeout > 0:
        raise ParameterError(f"sample timeout = {sample_timeout:g} s is out of range: allowed (0, inf) s")
    from tqdm.auto import tqdm

    if scheduler:
        executor = "dask"
    if executor not in EXECUTORS:
        raise ParameterError(f"executor = {executor!r} is unknown: allowed {', '.join(EXECUTORS)}")
    if int(workers) != workers or workers < 1:
        raise ParameterError(f"workers = {workers} is out of range: allowed integers >= 1")
    t0 = time.perf_counter()
    if retry_failed and not resume:
        raise ParameterError("--retry-failed needs --resume (it re-solves the failed samples of a run folder)")
    info = prepare_run_dir(run_dir, design, model, fields, chain_length, resume, retry_failed)
    n = len(design)
    done_before = set(store.finished_samples(run_dir))
    todo = [ch for ch in info["chains"] if not set(ch) <= done_before]
    seeds = seeds or {}
    payload = [(ch, [design.point(i) for i in ch], seeds.get(ch[0])) for ch in todo]
    bar = tqdm(total=n, initial=len(done_before), desc="snapshots", unit="sample", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)

    def refresh():
        k = len(store.finished_samples(run_dir))
        if k > bar.n:
            bar.update(k - bar.n)

    try:
        if executor == "serial" or not payload:
            with _threadpool_limit():
                for ch, pts, seed in payload:
                    run_chain(model, run_dir, ch, pts, fields, limit_threads=False, cold_retry=cold_retry,
                              timeout=sample_timeout, seed=seed, path_retry=path_retry)
                    refresh()
        elif executor == "pool":
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            from concurrent.futures.process import BrokenProcessPool

            with single_thread_environment():
                pool = ProcessPoolExecutor(max_workers=min(workers, len(payload)),
                                           mp_context=multiprocessing.get_context("spawn"))
            try:
                futures = [pool.submit(run_chain, model, run_dir, ch, pts, fields, True, cold_retry, sample_timeout,
                                       seed, path_retry) for ch, pts, seed in payload]
                _wait(futures, refresh)
            except CampaignError:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            except BrokenProcessPool:
                pool.shutdown(wait=False, cancel_futures=True)
                raise CampaignError(
                    f"a worker process died (out of memory or killed?); the finished samples are kept in "
                    f"{run_dir}: rerun with --resume") from None
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown()
        else:
            with single_thread_environment():
                client, cluster = _client(workers, scheduler)
            try:
                futures = [client.submit(run_chain, model, run_dir, ch, pts, fields, True, cold_retry, sample_timeout,
                                         seed, path_retry, pure=False)
                           for ch, pts, seed in payload]
                _wait(futures, refresh)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
        refresh()
    finally:
        bar.close()
    recs = [store.read_sample(p) for p in store.finished_samples(run_dir).values()]
    ok = sum(r["status"] == "ok" for r in recs)
    return CampaignReport(samples=n, ok=ok, failed=len(recs) - ok, solved_now=len(recs) - len(done_before),
                          wall_time=time.perf_counter() - t0, executor=executor,
                          workers=1 if executor == "serial" else int(workers), run_dir=run_dir)


def _wait(futures, refresh, poll: float = 0.5):
    """Poll until every future is done (progress from the run folder), then re-raise task errors."""
    pending = list(futures)
    while pending:
        time.sleep(poll)
        refresh()
        for f in [f for f in pending if f.done()]:
            pending.remove(f)
            f.result()  # a worker crash or a bug in the runner surfaces here


def generate(design: Design, model, out: str, run_dir: str | None = None, **options) -> tuple:
    """Run a campaign and combine it into ``out`` (netCDF); returns (report, dataset)."""
    run_dir = run_dir or (os.path.splitext(out)[0] + ".run")
    report = run_campaign(design, model, run_dir, **options)
    ds = store.combine(run_dir, out)
    return report, ds
