"""The reduced model's additions to the shared validation report (``porosurrogate validate``)."""

from __future__ import annotations

import os
import time
from types import SimpleNamespace

import numpy as np

from ..params import ParameterError

ERROR_FOR_INDICATOR = "max over the main QoIs (each load, total load, peak pressure) of the relative error"


def spearman(a, b) -> float:
    """Spearman rank correlation (average ranks for ties)."""
    from scipy.stats import spearmanr

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 3:
        return float("nan")
    return float(spearmanr(a, b).statistic)


def check_dataset(model, ds):
    level = str(ds.attrs.get("mesh_level", ""))
    if level != model.meta["mesh_level"]:
        raise ParameterError(f"the dataset's mesh level is {level!r}, the reduced model's "
                             f"{model.meta['mesh_level']!r}")
    if "u" not in ds.variables:
        raise ParameterError("the dataset has no fields (u, p): the reduced model's field errors need them")


def field_errors(model, ds, indices, solutions) -> dict:
    """Relative (nodal Euclidean) errors of the reconstructed p and u at the dataset samples."""
    ep, eu = [], []
    for i, s in zip(indices, solutions, strict=True):
        f = s.fields()
        p, u = np.asarray(ds["p"].values[i], float), np.asarray(ds["u"].values[i], float)
        ep.append(np.linalg.norm(f["p"] - p) / max(np.linalg.norm(p), 1e-300))
        eu.append(np.linalg.norm(f["u"] - u) / max(np.linalg.norm(u), 1e-300))
    return {"p": np.array(ep), "u": np.array(eu)}


def validation_extras(model, ds, indices, rel_errors: dict, fom: bool = False) -> dict:
    """The added keys of the issue (see ``ReducedModel.validation_extras``)."""
    from .model import QOI_MAIN

    check_dataset(model, ds)
    indices = np.asarray(indices, int)
    sols = getattr(model, "last_solutions_", None)
    if sols is None or len(sols) != indices.size:
        k = ds["kappa"].values[indices]
        model.predict(k, ds["width"].values[indices], ds["speed"].values[indices])
        sols = model.last_solutions_
    good = [j for j, s in enumerate(sols) if s.failed is None]
    if not good:
        raise ParameterError("the reduced model failed at every test point")
    online = np.array([sols[j].online_time for j in good])
    fom_rec = np.asarray(ds["wall_time"].values, float)[indices]
    fe = field_errors(model, ds, indices, sols)
    true_err = np.max(np.vstack([np.abs(np.asarray(rel_errors[n], float)) for n in QOI_MAIN if n in rel_errors]),
                      axis=0) if any(n in rel_errors for n in QOI_MAIN) else fe["p"]
    ind = np.array([s.error_indicator for s in sols])
    split = {k: float(np.median([sols[j].timing[k] for j in good])) for k in sols[good[0]].timing}
    out = {
        "online_time": float(np.median(online)), "online_time_max": float(online.max()),
        "online_time_split": split,
        "fom_time": float(np.median(fom_rec)), "speedup": float(np.median(fom_rec) / np.median(online)),
        "field_rel_l2": {"p": float(np.nanmedian(fe["p"])), "u": float(np.nanmedian(fe["u"]))},
        "field_rel_l2_max": {"p": float(np.nanmax(fe["p"])), "u": float(np.nanmax(fe["u"]))},
        "failures": [{"index": int(indices[j]), "message": sols[j].failed} for j in range(len(sols))
                     if sols[j].failed is not None],
        "field_rel_l2_per_point": {"p": fe["p"].tolist(), "u": fe["u"].tolist()},
        "field_norm": "nodal Euclidean (relative l2 over the P1 vertices for p, the P2 nodes for u)",
        "indicator_rank_correlation": spearman(ind[good], true_err[good]),
        "indicator_rank_correlation_field_p": spearman(ind[good], fe["p"][good]),
        "indicator": "hierarchical estimate ||p - p_h|| / ||p||, p_h: one Newton step of the half-basis sub-model",
        **{f"{name}_rank_correlation": spearman(np.array([sols[j].indicators[name] for j in good]), true_err[good])
           for name in ("force_balance_defect", "sampled_residual")},
        "indicator_against": ERROR_FOR_INDICATOR,
        "error_indicator": ind.tolist(),
        "newton_iterations": [int(s.newton["iterations"]) for s in sols],
        "newton_continuation_steps": [int(s.newton.get("continuation_steps", 0)) for s in sols],
        "sampled_elements": model.sampled_elements, "reduced_dimension": model.reduced_dimension,
        "basis": {"u": model.r_u, "p": model.r_p},
    }
    if fom:
        out.update(fom_resolve(model, ds, indices, online))
    return out


def fom_resolve(model, ds, indices, online) -> dict:
    """Re-solve the full model at each point in this process: cold (the start-up procedure)
    and from the nearest training sample's state (reconstructed from the basis exactly: the
    training states lie in its span up to the POD tolerance)."""
    from ..fom.bearing import solve_bearing
    from ..fom.newton import ConvergenceError
    from ..params import BearingGeometry
    from ..snapshots.store import open_datasets
    from .basis import states_from_dataset

    cold, seeded, failed = [], [], []
    src = model.meta.get("dataset", "")  # the training dataset's path, or the paths concatenated
    paths = [src] if isinstance(src, str) else list(src)
    train = open_datasets(paths) if paths and all(os.path.isfile(p) for p in paths) else None
    for i in indices:
        k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
        mat = model.material.replace(kappa=k)
        geo = BearingGeometry(width=w, speed=om, interference=model.interference)
        t0 = time.perf_counter()
        try:
            solve_bearing(mat, geo, mesh=model.meta["mesh_level"], options=model.options)
            cold.append(time.perf_counter() - t0)
        except ConvergenceError as exc:  # the start-up cannot reach every point: kept apart
            cold.append(float("nan"))
            failed.append({"index": int(i), "kind": "cold", "seconds": time.perf_counter() - t0,
                           "message": str(exc)[:300]})
        m = model.answering_model(k, w, om)
        j = m.nearest(k, w, om)
        if train is not None:  # the nearest training sample's stored state
            pos = int(np.flatnonzero(np.asarray(train["sample"].values) == m.arrays["train_sample"][j])[0])
            x0 = states_from_dataset(train, [pos], model.length, model.stress)[:, 0]
        else:  # its reconstruction from the basis
            x0 = m.V @ m.arrays["train_q"][j]
        init = SimpleNamespace(x=x0, kappa=float(m.arrays["train_kappa"][j]))
        t0 = time.perf_counter()
        try:
            solve_bearing(mat, geo, mesh=model.meta["mesh_level"], options=model.options, initial=init)
            seeded.append(time.perf_counter() - t0)
        except ConvergenceError as exc:
            seeded.append(float("nan"))
            failed.append({"index": int(i), "kind": "seeded", "seconds": time.perf_counter() - t0,
                           "message": str(exc)[:300]})
    on = float(np.nanmedian(online))
    mc, ms = float(np.nanmedian(cold)), float(np.nanmedian(seeded))
    return {"fom_cold_time": mc, "speedup_cold": mc / on,
            "fom_seeded_time": ms, "speedup_seeded": ms / on, "fom_failures": failed,
            "fom_cold_times": cold, "fom_seeded_times": seeded,
            "fom_seed": "training dataset state" if train is not None else "training state reconstructed from the basis"}
