"""Adaptive sampling: grow a surrogate's training data where it is least certain.

Loop, ``n`` full-order solves in batches of ``batch``:

1. propose a batch by the uncertainty of one QoI or several (``surrogate.acquisition.propose``,
   criterion ``eigf`` (default): largest expected departure from the nearest observation,
   ``width``: largest 95 % interval width, or ``ivr``: largest reduction of the integrated variance;
   greedy, spread out by conditioning on each pick);
2. solve it with the campaign runner (``campaign.run_campaign``, one chain per point),
   each point started from the state of the nearest converged sample (unit cube of
   log₁₀κ, w, log₁₀Ω) among the seed datasets' samples (which need fields) and the
   points solved so far; a point without such a neighbour starts cold;
3. refit the surrogate (same settings) on its own training data plus every new sample,
   failed ones included (they mark holes and are not proposed again); after the last batch
   only if the caller wants the refitted model (``refit_last``; ``generate --adaptive`` writes
   the samples alone, and a user refits with ``train-gp``).

Each batch is a campaign of its own in ``run_dir/batch-NN`` (resumable: the proposals are
deterministic, so a resumed run proposes the same points); the new samples of all batches
are written as one campaign dataset (design kind ``adaptive``) for ``train-gp --dataset
TRAIN.nc MORE.nc``.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from ..params import ParameterError
from . import campaign, store
from .design import Design, to_unit

PARAMETERS = ("kappa", "width", "speed")


def training_dataset(surrogate):
    """The surrogate's own training data (converged and failed samples) as a campaign-like
    xarray Dataset (status, parameters, regressed QoIs), for ``surrogate.gp.merge``."""
    import xarray as xr

    ok, bad = surrogate.train_inputs_, surrogate.failed_inputs_
    n_ok, n_bad = len(ok["kappa"]), len(bad["kappa"])
    S = ("sample",)
    coords = {p: (S, np.concatenate([ok[p], bad[p]])) for p in PARAMETERS}
    data = {"status": (S, np.r_[np.zeros(n_ok, np.int8), np.ones(n_bad, np.int8)])}
    for q, y in surrogate.train_outputs_.items():
        data[q] = (S, np.r_[y, np.full(n_bad, np.nan)], {"units": surrogate.units_.get(q, "1")})
    attrs = {f"bounds_{p}": np.array(v, float) for p, v in surrogate.bounds_.items()}
    attrs.update(mesh_level=surrogate.mesh_level_, fom_source_sha256=surrogate.fom_source_sha256_)
    return xr.Dataset(data, coords=coords, attrs=attrs)


class SeedPool:
    """Converged states to start new solves from, searched by distance in the design's unit cube."""

    def __init__(self, bounds: dict, interference: float):
        self.bounds, self.interference = bounds, interference
        self.params = {p: [] for p in PARAMETERS}
        self.states = []

    def add(self, kappa: float, width: float, speed: float, x: np.ndarray) -> None:
        for p, v in zip(PARAMETERS, (kappa, width, speed), strict=True):
            self.params[p].append(float(v))
        self.states.append(np.asarray(x, float))

    def add_dataset(self, ds, model) -> int:
        """Add the converged samples of a campaign dataset with fields; returns how many."""
        if "u" not in ds.variables:
            raise ParameterError("a seed dataset needs fields (u, p): generate it with --fields")
        ok = np.flatnonzero(np.asarray(ds["status"].values) == 0)
        for i in ok:
            x = model.state(np.asarray(ds["u"].values[i], float), np.asarray(ds["p"].values[i], float))
            self.add(*(float(ds[p].values[i]) for p in PARAMETERS), x)
        return len(ok)

    def nearest(self, point: dict):
        """A ``campaign.Seed`` from the pool's nearest state to ``point`` (None if the pool is empty)."""
        if not self.states:
            return None
        pool = to_unit(*(np.asarray(self.params[p]) for p in PARAMETERS), self.bounds)
        at = to_unit(*(np.atleast_1d(point[p]) for p in PARAMETERS), self.bounds)
        j = int(((pool - at) ** 2).sum(1).argmin())
        return campaign.Seed(x=self.states[j], kappa=self.params["kappa"][j], width=self.params["width"][j],
                             speed=self.params["speed"][j], interference=self.interference,
                             index=campaign.EXTERNAL_SEED)


def run_adaptive(surrogate, model, n: int, out: str, *, qoi="fluid_load_fraction_bs", batch: int = 8,
                 seed_datasets=(), run_dir: str | None = None, resume: bool = False, workers: int = 1,
                 sample_timeout: float | None = None, fields: bool = True, progress: bool = True,
                 n_candidates: int = 2048, interference: float = 0.1e-3, criterion: str = "eigf",
                 refit_last: bool = True):
    """Run ``n`` adaptive full-order solves (module docstring); returns (dataset, refitted surrogate, log),
    the surrogate None when ``refit_last`` is False (the fit on every sample is skipped).

    ``surrogate``: a fitted single-fidelity ``Surrogate`` of ``model``'s mesh level and FOM
    source; ``qoi``: a QoI name or a list, ``criterion``: "eigf" (default), "width" or "ivr" (``acquisition.propose``); ``seed_datasets``: campaign datasets with fields whose states start the solves;
    ``log``: per batch the proposed points, their scores and the outcome."""
    from ..surrogate import Surrogate
    from ..surrogate.acquisition import propose
    from ..surrogate.gp import merge

    if getattr(surrogate, "kind", "") != "gp":
        raise ParameterError(f"adaptive sampling refines a single-fidelity surrogate (kind gp); this model is "
                             f"{getattr(surrogate, 'kind', '?')!r}: pass the gp model of one mesh level")
    if int(n) != n or n < 1:
        raise ParameterError(f"n = {n} is out of range: allowed integers >= 1")
    if int(batch) != batch or batch < 1:
        raise ParameterError(f"batch = {batch} is out of range: allowed integers >= 1")
    batch = min(int(batch), int(n))
    if surrogate.mesh_level_ != model.mesh:
        raise ParameterError(f"--mesh {model.mesh} differs from the model's training mesh level "
                             f"{surrogate.mesh_level_!r}: adaptive points must be of the level the model learns")
    source = store.fom_source_fingerprint()
    if surrogate.fom_source_sha256_ != source:
        raise ParameterError("the model was trained on samples of another revision of the full-order model "
                             "(fom_source_sha256 differs from this code's): its data cannot be extended")
    run_dir = run_dir or (os.path.splitext(out)[0] + ".run")
    label = qoi if isinstance(qoi, str) else ", ".join(qoi)
    base = training_dataset(surrogate)
    pool = SeedPool(surrogate.bounds_, interference)
    for ds in seed_datasets:
        if str(ds.attrs.get("fom_source_sha256")) != source or str(ds.attrs.get("mesh_level")) != model.mesh:
            raise ParameterError("a seed dataset is of another mesh level or FOM revision than --mesh and this code")
        if not np.allclose(ds["interference"].values, interference, rtol=1e-9):
            raise ParameterError(f"a seed dataset has another interference than {interference:g} m")
        pool.add_dataset(ds, model)
    settings = dict(features=surrogate.features, restarts=surrogate.restarts, seed=surrogate.seed)
    current, parts, log = surrogate, [], []
    done = 0
    for b in range((int(n) + int(batch) - 1) // int(batch)):
        size = min(int(batch), int(n) - done)
        pts = propose(current, qoi, size, n_candidates=n_candidates, seed=b, criterion=criterion)
        design = Design(pts["kappa"], pts["width"], pts["speed"], kind="file", bounds=dict(surrogate.bounds_),
                        interference=interference)
        seeds = {}
        for i in range(size):
            s = pool.nearest(design.point(i))
            if s is not None:
                seeds[i] = s
        bdir = os.path.join(run_dir, f"batch-{b:02d}")
        again = resume and os.path.exists(os.path.join(bdir, store.CAMPAIGN_FILE))
        if progress:
            print(f"adaptive batch {b + 1}: {size} points by {label} uncertainty ({criterion})", file=sys.stderr)
        campaign.run_campaign(design, model, bdir, executor="pool" if workers > 1 else "serial", workers=workers,
                              fields=fields, resume=again, chain_length=1, progress=progress,
                              sample_timeout=sample_timeout, seeds=seeds)
        part = store.combine(bdir, fields=fields)
        for i, path in store.finished_samples(bdir).items():
            rec = store.read_sample(path)
            if rec["status"] == "ok" and rec["x"] is not None:
                pool.add(*(design.point(i)[p] for p in PARAMETERS), rec["x"])
        parts.append(part)
        done += size
        status = np.asarray(part["status"].values)
        log.append({"batch": b, "points": [{**design.point(i), "score": float(pts["score"][i]),
                                            "status": int(status[i])} for i in range(size)]})
        if done < int(n) or refit_last:
            current = Surrogate(**settings).fit(merge([base] + parts))
        else:
            current = None
    attrs = {"design_kind": "adaptive", "design_seed": "none", "adaptive_qoi": label, "adaptive_criterion": criterion,
             "adaptive_batch": np.int32(batch)}
    for p in PARAMETERS:
        attrs[f"bounds_{p}"] = np.array(surrogate.bounds_[p], float)
    ds = store.concat(parts, [f"batch {b}" for b in range(len(parts))], attrs, fields=fields)
    if out is not None:
        store.write_dataset(ds, out)
    return ds, current, log
