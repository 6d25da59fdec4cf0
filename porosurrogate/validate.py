"""One validation path for every model against full-order snapshots, and model files by kind.

A model is anything with ``kind`` ("gp", "gp-mf", "rom") and
``predict(kappa, width, speed) -> {qoi: {"mean", ["lower95", "upper95"]}}`` (the QoIs it
answers that the dataset also holds are scored); a model may add
kind-specific figures through ``validation_extras(dataset, indices, rel_errors, fom=...)``.
:func:`validate` predicts at the converged samples (``status == 0``) of a campaign dataset
and returns one JSON shape (DESIGN.md §8)::

    {"model", "n_test", "dataset", "mesh_level", "model_mesh_level",
     "qoi": {NAME: {"median_rel_error", "max_rel_error", "median_abs_error", "max_abs_error",
                    "n_answered", "units", ["coverage95"],
                    ["median_total_load_error", "max_total_load_error"]}},
     "query_time", ...extras}

Relative error |ŷ − y| / |y|; absolute error |ŷ − y| in the QoI's units; for the loads also
|ŷ − y| / (total load), since a small load's relative error is harsh (the solid LS load is
~0.4 % of the wall load at mid κ).  ``coverage95`` is the fraction of test points with
lower95 ≤ y ≤ upper95.  A point the model gives no answer for (NaN, e.g. a reduced solve that
did not converge) is left out of these figures and counted: ``n_answered`` of ``n_test``.  ``query_time`` is the median wall time [s] of one single-point
``predict`` call, what a user's query costs.
"""

from __future__ import annotations

import os
import time

import numpy as np

from .params import ParameterError

LOADS = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls")


def model_kind(path: str) -> str:
    """The ``kind`` global attribute of a model file (netCDF), with one-line errors."""
    import netCDF4

    if not os.path.isfile(path):
        raise ParameterError(f"model file {path!r} does not exist")
    try:
        with netCDF4.Dataset(path, "r") as nc:
            return str(nc.getncattr("kind")) if "kind" in nc.ncattrs() else ""
    except Exception as exc:
        raise ParameterError(f"{path} is not a readable netCDF file ({type(exc).__name__})") from None


def load_model(path: str, kinds=("gp", "gp-mf", "rom")):
    """Load a surrogate or reduced model file, dispatching on its ``kind``."""
    kind = model_kind(path)
    if kind not in kinds:
        raise ParameterError(f"{path} has model kind {kind!r}: expected one of {', '.join(kinds)}")
    if kind in ("gp", "gp-mf"):
        from .surrogate.io import load_surrogate

        return load_surrogate(path)
    from .rom import load_rom

    return load_rom(path)


def model_mesh_level(model) -> str:
    """The mesh level a model's answers are calibrated to (a surrogate's training level, the
    high level of a multi-fidelity one, a reduced model's training level)."""
    level = getattr(model, "mesh_level_", None)
    if level is None:
        level = getattr(model, "meta", {}).get("mesh_level", "unknown")
    return str(level)


def converged(dataset) -> np.ndarray:
    """Positions of the converged samples (status 0) of a dataset."""
    return np.flatnonzero(np.asarray(dataset["status"].values) == 0)


def predictions_at(model, dataset, indices) -> dict:
    """``model.predict`` at the dataset's samples ``indices`` (warnings of extrapolation suppressed)."""
    import warnings

    k, w, s = (np.asarray(dataset[p].values, float)[indices] for p in ("kappa", "width", "speed"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return model.predict(k, w, s)


def single_point_time(model, dataset, indices, repeat: int = 3) -> float:
    """Median wall time [s] of a single-point ``predict`` call over the points ``indices``
    (each point ``repeat`` times when a call takes under 10 ms, else once)."""
    import warnings

    times = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i in indices:
            args = [float(dataset[p].values[i]) for p in ("kappa", "width", "speed")]
            for _ in range(repeat):
                t0 = time.perf_counter()
                model.predict(*args)
                times.append(time.perf_counter() - t0)
                if times[-1] > 0.01:
                    break
    return float(np.median(times))


def qoi_errors(pred: dict, dataset, indices, names) -> tuple[dict, dict]:
    """Per-QoI error summary and the per-point relative errors (NaN where the model gave no
    answer, e.g. a reduced solve that failed; the summary is over the answered points and
    ``n_answered`` says how many)."""
    out, rel_all = {}, {}
    total = np.asarray(dataset["total_load"].values, float)[indices]
    for q in names:
        y = np.asarray(dataset[q].values, float)[indices]
        m = np.asarray(pred[q]["mean"], float)
        err = np.abs(m - y)
        with np.errstate(divide="ignore", invalid="ignore"):  # a true value of 0: 0 if matched, else inf
            rel = np.where(y != 0, err / np.abs(y), np.where(err == 0, 0.0, np.inf))
        rel_all[q] = rel
        ok = np.isfinite(m)
        entry = {"n_answered": int(ok.sum()), "units": str(dataset[q].attrs.get("units", "1"))}
        if ok.any():
            entry.update({"median_rel_error": float(np.median(rel[ok])), "max_rel_error": float(rel[ok].max()),
                          "median_abs_error": float(np.median(err[ok])), "max_abs_error": float(err[ok].max())})
            if q in LOADS:
                entry["median_total_load_error"] = float(np.median(err[ok] / total[ok]))
                entry["max_total_load_error"] = float((err[ok] / total[ok]).max())
            if "lower95" in pred[q]:
                inside = (pred[q]["lower95"][ok] <= y[ok]) & (y[ok] <= pred[q]["upper95"][ok])
                entry["coverage95"] = float(inside.mean())
        out[q] = entry
    return out, rel_all


def validate(model, dataset, dataset_path: str = "", fom: bool = False) -> tuple[dict, dict]:
    """(report, predictions): the report of ``model`` on the converged samples of ``dataset`` (the
    JSON shape above) and the predictions at those samples, in dataset order (for a parity plot)."""
    idx = converged(dataset)
    if idx.size == 0:
        raise ParameterError(f"dataset {dataset_path!r} has no converged samples to validate on")
    query_time = single_point_time(model, dataset, idx[: min(idx.size, 16)])
    pred = predictions_at(model, dataset, idx)
    names = [q for q in pred if q in dataset.variables]
    summary, rel = qoi_errors(pred, dataset, idx, names)
    out = {"model": model.kind, "n_test": int(idx.size), "dataset": dataset_path,
           "mesh_level": str(dataset.attrs.get("mesh_level", "unknown")), "model_mesh_level": model_mesh_level(model),
           "qoi": summary, "query_time": query_time}
    extras = getattr(model, "validation_extras", None)
    if extras is not None:
        out.update(extras(dataset, idx, rel, fom=fom))
    return out, pred
