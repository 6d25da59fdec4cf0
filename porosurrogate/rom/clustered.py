"""Reduced model of local bases: C POD-Galerkin models, each on the training samples near one
cluster of the parameter space (docs/rom.md, section 8).

Offline: k-means (seeded) of the converged training samples' scaled parameters
z = (log10(kappa/Omega), w, log10 Omega) in the unit cube of their bounds into C clusters;
cluster c's model is a :class:`ReducedModel` trained (POD of all its snapshots, K + K modes, its
own ECSW sample) on the K samples nearest to centre c, so neighbouring clusters overlap.
Online: a query is solved by the model of the nearest centre, from that model's nearest
training sample; where that solve fails, by the next nearest centres' models (3 tries in all).
Every answer is a :class:`ReducedSolution` of one member; the validation
interface (``predict``, ``validation_extras``) is the single model's.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ..params import ParameterError
from .model import KIND, ReducedModel, ValidationInterface, scaled_parameters

DEFAULT_CLUSTERS = 8
DEFAULT_CLUSTER_SIZE = 48  # samples (and modes per block) per cluster; 32 and 48 measured (docs/rom.md, 8)
DEFAULT_TRIES = 3  # models tried per query: the nearest centre's, then the next nearest where it fails
DEFAULT_CLUSTER_ECSW_TOL = 1e-3  # with the film cells exact, the only setting measured within a third of the
# unreduced QoI errors (docs/rom.md, section 8; 1e-2 lost the local basis' gain at 2 of 4 test points)


class ClusteredReducedModel(ValidationInterface):
    """C reduced models of local bases and the rule that picks one (``kind = "rom"``).

    ``meta``: the cluster layout (``centres`` in the unit cube of ``param_lo``/``param_hi``,
    ``members``: the training sample ids of each cluster) and the training settings;
    ``members``: the C :class:`ReducedModel` objects."""

    kind = KIND

    def __init__(self, meta: dict, members: list):
        if len(members) != len(meta["centres"]):
            raise ParameterError(f"clustered reduced model: {len(members)} member models for "
                                 f"{len(meta['centres'])} cluster centres (inconsistent file)")
        self.meta = meta
        self.members = list(members)
        self.centres = np.asarray(meta["centres"], float)
        self.bounds = (np.asarray(meta["param_lo"], float), np.asarray(meta["param_hi"], float))
        first = self.members[0]
        self.material, self.interference, self.options = first.material, first.interference, first.options
        self.length, self.stress = first.length, first.stress
        self.r_u, self.r_p = first.r_u, first.r_p

    @property
    def reduced_dimension(self) -> int:
        return max(m.reduced_dimension for m in self.members)

    @property
    def sampled_elements(self) -> dict:
        """The largest member's counts (what one online solve touches at most), and each member's cells."""
        per = [m.sampled_elements for m in self.members]
        out = {k: max(p[k] for p in per) for k in per[0]}
        out["cells_per_cluster"] = [p["cells"] for p in per]
        return out

    def clusters_by_distance(self, kappa, width, speed) -> np.ndarray:
        """The clusters in order of their centres' distance to the point (scaled parameters)."""
        z = scaled_parameters([kappa], [width], [speed], self.bounds)[0]
        return np.argsort(np.linalg.norm(self.centres - z, axis=1), kind="stable")

    def cluster_of(self, kappa, width, speed) -> int:
        """The cluster whose centre is nearest to the point."""
        return int(self.clusters_by_distance(kappa, width, speed)[0])

    def answering_model(self, kappa, width, speed) -> ReducedModel:
        """The nearest centre's model (the one that answers unless its solve fails)."""
        self.members[0]._check_point(kappa, width, speed)
        return self.members[self.cluster_of(kappa, width, speed)]

    def clusters_to_try(self, kappa, width, speed) -> np.ndarray:
        """The clusters whose models a solve tries, in order: the ``meta["tries"]`` nearest centres."""
        return self.clusters_by_distance(kappa, width, speed)[: int(self.meta.get("tries", DEFAULT_TRIES))]

    def solve(self, kappa, width, speed, check: bool = False, start=None):
        """The reduced solve of the nearest centre's model; where it fails (every fallback of
        ``ReducedModel.solve`` included), of the next nearest centres' models, up to
        ``meta["tries"]`` models in all (``DEFAULT_TRIES``).  ``start``: a position among the first
        model's training samples.  The solution's ``cluster`` names the model that answered,
        its ``newton["clusters_tried"]`` every one tried; a failure of all raises the nearest
        one's ConvergenceError, naming the others."""
        from ..fom.newton import ConvergenceError

        self.members[0]._check_point(kappa, width, speed)
        order = self.clusters_to_try(kappa, width, speed)
        t0, failures = time.perf_counter(), []
        for j, c in enumerate(order):
            try:
                sol = self.members[c].solve(kappa, width, speed, check=check, start=start if j == 0 else None)
            except ConvergenceError as exc:
                failures.append((int(c), exc))
                continue
            sol.cluster = int(c)
            sol.newton["clusters_tried"] = [f[0] for f in failures] + [int(c)]
            sol.online_time = time.perf_counter() - t0  # the failed models' time included
            return sol
        first = failures[0][1]
        raise ConvergenceError(f"{first} -- and the models of clusters {[f[0] for f in failures[1:]]} failed too "
                               "(the next nearest centres)", list(first.history)) from None

    def validation_extras(self, dataset, indices, rel_errors: dict, fom: bool = False) -> dict:
        """The shared keys, and ``clusters_tried``: per test point the clusters whose models were
        tried, the answering one last (where every try failed, all of them)."""
        out = super().validation_extras(dataset, indices, rel_errors, fom=fom)
        out["clusters_tried"] = [s.newton["clusters_tried"] for s in self.last_solutions_]
        return out

    def failed_solution(self, kappa, width, speed, exc):
        """The NaN solution of a point where every model tried failed (``solve`` raised)."""
        c = self.cluster_of(kappa, width, speed)
        sol = self.members[c].failed_solution(kappa, width, speed, exc)
        sol.cluster = c
        sol.newton["clusters_tried"] = [int(t) for t in self.clusters_to_try(kappa, width, speed)]
        return sol

    def full_model(self, width, speed, kappa):
        return self.members[0].full_model(width, speed, kappa)

    def save(self, path: str) -> None:
        from .io import save_rom

        save_rom(self, path)


def cluster_layout(z: np.ndarray, clusters: int, size: int, seed: int = 0):
    """(centres (C, 3), for each centre the positions of the ``size`` rows of ``z`` nearest to it,
    nearest first): k-means++ (``scipy.cluster.vq.kmeans2``, seeded) of the scaled parameters z."""
    from scipy.cluster.vq import kmeans2

    centres, _ = kmeans2(z, clusters, seed=seed, minit="++")
    return centres, [np.argsort(np.linalg.norm(z - c, axis=1))[:size] for c in centres]


def _train_member(args):
    """One cluster's model, as (meta, arrays) (a worker process returns plain data)."""
    dataset, indices, kw = args
    from .train import train_rom

    rom = train_rom(dataset, indices=indices, progress=False, **kw)
    rom.arrays.pop("Vp_vertices", None)
    return rom.meta, rom.arrays


def train_clustered_rom(dataset, clusters: int = DEFAULT_CLUSTERS, cluster_size: int = DEFAULT_CLUSTER_SIZE,
                        hyper: bool = True, ecsw_tol: float = DEFAULT_CLUSTER_ECSW_TOL,
                        exact_film_cells: bool = True, seed: int = 0,
                        workers: int = 1, progress: bool = True, allow_stale: bool = False,
                        **train_kw) -> ClusteredReducedModel:
    """Train C = ``clusters`` local models on a snapshot dataset (its path, a list of paths to
    concatenate, or an open dataset when ``workers`` is 1).  Each member keeps all ``cluster_size`` = K snapshots of its cluster
    per block (K + K modes) and, by default, its film cells exact in its ECSW fit;
    ``train_kw`` go to :func:`train_rom` (e.g. ``band_weight``)."""
    from ..snapshots.store import open_datasets
    from .train import _training_samples

    t0 = time.perf_counter()
    for name, v, lo in (("clusters", clusters, 1), ("cluster size", cluster_size, 2), ("workers", workers, 1)):
        if not isinstance(v, (int, np.integer)) or v < lo:
            raise ParameterError(f"{name} = {v!r} is out of range: an integer >= {lo}")
    by_path = isinstance(dataset, (str, list, tuple))
    ds = open_datasets(dataset) if by_path else dataset
    if workers > 1 and not by_path:
        raise ParameterError("training on several workers needs the dataset's path, not an open dataset")
    ok, *_ = _training_samples(ds, allow_stale)
    if clusters > ok.size:
        raise ParameterError(f"clusters = {clusters} is out of range: at most the {ok.size} converged samples")
    K = min(int(cluster_size), ok.size)
    k, w, om = (np.asarray(ds[c].values, float)[ok] for c in ("kappa", "width", "speed"))
    raw = scaled_parameters(k, w, om, (np.zeros(3), np.ones(3)))
    lo, hi = raw.min(axis=0), raw.max(axis=0)
    z = scaled_parameters(k, w, om, (lo, hi))
    centres, near = cluster_layout(z, int(clusters), K, seed)
    members = [np.sort(ok[m]) for m in near]
    kw = dict(train_kw, tol=None, size=(K, K), hyper=hyper, ecsw_tol=ecsw_tol, exact_film_cells=exact_film_cells,
              allow_stale=allow_stale)
    jobs = [(dataset, m, kw) for m in members]
    import contextlib
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from tqdm.auto import tqdm

    from ..snapshots.campaign import limit_worker_threads

    # one BLAS thread per worker: two workers of two threads each on 2 cores made the ECSW fit
    # 1.9x slower (docs/rom.md, section 8)
    pool = (ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                initializer=limit_worker_threads) if workers > 1 else contextlib.nullcontext())
    with pool:
        parts = list(tqdm((pool.map if workers > 1 else map)(_train_member, jobs), total=len(jobs),
                          desc="train-rom: cluster models", file=sys.stderr, leave=False, disable=not progress))
    roms = [ReducedModel(m, a) for m, a in parts]
    sample = np.asarray(ds["sample"].values)
    first = roms[0].meta
    meta = {"layout": "clusters", "n_clusters": int(clusters), "cluster_size": K, "seed": int(seed),
            "centres": centres.tolist(), "param_lo": lo.tolist(), "param_hi": hi.tolist(),
            "members": [sample[m].astype(int).tolist() for m in members],
            "choice": "nearest centre in (log10(kappa/speed), width, log10 speed) scaled to the training bounds",
            "tries": DEFAULT_TRIES, "hyper": bool(hyper), "ecsw_tol": ecsw_tol if hyper else None,
            "exact_film_cells": bool(exact_film_cells and hyper), "n_train": int(ok.size),
            "mesh_level": first["mesh_level"], "fom_source_sha256": first["fom_source_sha256"],
            "dataset": first["dataset"], "offline_seconds": time.perf_counter() - t0}
    return ClusteredReducedModel(meta, roms)
