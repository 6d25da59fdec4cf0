"""Design-space maps: a 2D slice of (κ, w, Ω) through a surrogate, on a regular grid.

Axes run over the model's design bounds, log-spaced for κ and Ω (as the campaigns
sample them), linear for w; the third parameter is held at a given value.  A grid point
is *uncertain* where the 95 % interval of the mapped QoI is wider than a threshold:
absolute for fractions (default 0.1), relative to |mean| otherwise (default 0.2).
"""

from __future__ import annotations

import numpy as np

from ..params import ParameterError
from .gp import PARAMETER_UNITS, PARAMETERS

LOG_AXIS = {"kappa": True, "width": False, "speed": True}


def is_fraction(qoi: str) -> bool:
    return "fraction" in qoi


def default_threshold(qoi: str) -> float:
    return 0.1 if is_fraction(qoi) else 0.2


def middle(model, name: str) -> float:
    lo, hi = model.bounds_[name]
    return float(np.sqrt(lo * hi) if LOG_AXIS[name] else 0.5 * (lo + hi))


def axis(model, name: str, n: int) -> np.ndarray:
    lo, hi = model.bounds_[name]
    return np.logspace(np.log10(lo), np.log10(hi), n) if LOG_AXIS[name] else np.linspace(lo, hi, n)


def design_map(model, x: str, y: str, qoi: str, fixed: float | None = None, resolution: int = 100,
               threshold: float | None = None, contour_qoi: str = "peak_pressure") -> dict:
    """Gridded prediction of ``qoi`` (and ``contour_qoi``) over parameters ``x`` and ``y``.

    Returns a dict with the axes, the third parameter and its value, and (ny, nx) arrays:
    ``mean``, ``median``, ``lower95``, ``upper95`` of ``qoi``, ``contour`` (median of
    ``contour_qoi``, from the latent means alone), ``extrapolation`` and ``uncertain`` (booleans)."""
    for name in (x, y):
        if name not in PARAMETERS:
            raise ParameterError(f"map axis {name!r}: expected one of {', '.join(PARAMETERS)}")
    if x == y:
        raise ParameterError(f"--x and --y are both {x!r}: choose two different parameters")
    if not 2 <= int(resolution) <= 1000:
        raise ParameterError(f"resolution = {resolution} is out of range: allowed [2, 1000]")
    if qoi not in model.qoi_names:
        raise ParameterError(f"unknown QoI {qoi!r}: expected one of {', '.join(model.qoi_names)}")
    third = next(p for p in PARAMETERS if p not in (x, y))
    value = middle(model, third) if fixed is None else float(fixed)
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"{third} = {value} is out of range: allowed (0, inf) {PARAMETER_UNITS[third]}")
    thr = default_threshold(qoi) if threshold is None else float(threshold)
    if not (np.isfinite(thr) and thr > 0):
        raise ParameterError(f"uncertainty threshold = {threshold} is out of range: allowed (0, inf)")
    ax, ay = axis(model, x, int(resolution)), axis(model, y, int(resolution))
    gx, gy = np.meshgrid(ax, ay)
    args = {x: gx.ravel(), y: gy.ravel(), third: np.full(gx.size, value)}
    pred = model.predict(args["kappa"], args["width"], args["speed"], [qoi], warn=False)
    contour = model.median(args["kappa"], args["width"], args["speed"], [contour_qoi])[contour_qoi]
    flags = model.extrapolation(args["kappa"], args["width"], args["speed"])
    width = pred[qoi]["upper95"] - pred[qoi]["lower95"]
    limit = thr if is_fraction(qoi) else thr * np.abs(pred[qoi]["mean"])
    shape = gx.shape
    out = {"x": x, "y": y, "x_values": ax, "y_values": ay, "third": third, "third_value": value,
           "qoi": qoi, "contour_qoi": contour_qoi, "threshold": thr,
           "threshold_kind": "absolute" if is_fraction(qoi) else "relative to |mean|",
           "units": model.units_[qoi], "contour_units": model.units_[contour_qoi],
           "extrapolation": flags.reshape(shape), "uncertain": (width > limit).reshape(shape),
           "contour": contour.reshape(shape)}
    for b in ("mean", "median", "lower95", "upper95"):
        out[b] = pred[qoi][b].reshape(shape)
    return out


def to_xarray(m: dict):
    """The map as an xarray Dataset with units (for ``--nc``)."""
    import xarray as xr

    dims = (m["y"], m["x"])
    coords = {m["x"]: (m["x"], m["x_values"], {"units": PARAMETER_UNITS[m["x"]]}),
              m["y"]: (m["y"], m["y_values"], {"units": PARAMETER_UNITS[m["y"]]})}
    q = m["qoi"]
    data = {f"{q}_{b}": (dims, m[b], {"units": m["units"], "long_name": f"{q}, {b} of the GP predictive"})
            for b in ("mean", "median", "lower95", "upper95")}
    data[f"{m['contour_qoi']}_median"] = (dims, m["contour"], {"units": m["contour_units"]})
    data["extrapolation"] = (dims, m["extrapolation"].astype("i1"),
                             {"units": "1", "long_name": "outside the training box or nearest a failed sample"})
    data["uncertain"] = (dims, m["uncertain"].astype("i1"),
                         {"units": "1", "long_name": f"95 % interval wider than {m['threshold']:g} "
                                                     f"({m['threshold_kind']})"})
    return xr.Dataset(data, coords=coords, attrs={
        "title": f"porosurrogate design map of {q}", m["third"]: m["third_value"],
        f"{m['third']}_units": PARAMETER_UNITS[m["third"]]})
