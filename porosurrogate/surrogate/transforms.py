"""Input features and output transforms of the Gaussian-process surrogate (numpy only).

Inputs.  A design point (κ [m²], w [m], Ω [rad/s]) is mapped to the unit cube of one of
two feature sets, each scaled by the dataset's design bounds:

- ``"log"``: (log₁₀κ, w, log₁₀Ω), the coordinates the campaigns sample in;
- ``"mobility"``: (log₁₀(κ/Ω), w, log₁₀Ω).  The pressure equation's nondimensional
  mobility is k̂ = κG/(ηΩL²) (docs/theory.md), so at fixed material κ and Ω act mostly
  through κ/Ω; an axis-aligned (ARD) kernel can then give that group its own length scale.
  The κ/Ω axis spans [κ_lo/Ω_hi, κ_hi/Ω_lo].
- ``"drainage"``: (log₁₀(κ/(Ω w²)), w, log₁₀Ω): the mobility over the square of the width,
  the ratio of the rotation period to a drainage time w²/(kM) across the width to the
  drained side walls.

Outputs.  Each QoI is regressed in a latent variable z = T(y) with a Gaussian predictive
N(m, s²), mapped back through T⁻¹.  T is monotone, so the 95 % interval is exactly
[T⁻¹(m − 1.96 s), T⁻¹(m + 1.96 s)] and the median is T⁻¹(m); the mean is the mean of the
back-transformed Gaussian: m (identity), exp(m + s²/2) (log), E[σ(m + s Z)] by
Gauss–Hermite quadrature (logit).
"""

from __future__ import annotations

import numpy as np

Z95 = 1.959963984540054  # two-sided 95 % normal quantile
FEATURES = ("log", "mobility", "drainage")
TRANSFORMS = ("identity", "log", "logit")

_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(32)  # probabilists' Hermite: weight exp(-x^2/2)
_GH_W = _GH_W / _GH_W.sum()


def features(kappa, width, speed, bounds: dict, kind: str) -> np.ndarray:
    """(n, 3) unit-cube features of design points; ``bounds`` maps kappa/width/speed to (lo, hi) in SI."""
    k, w, s = (np.atleast_1d(np.asarray(a, float)) for a in (kappa, width, speed))
    (k0, k1), (w0, w1), (s0, s1) = (np.asarray(bounds[n], float) for n in ("kappa", "width", "speed"))
    ls0, ls1 = np.log10(s0), np.log10(s1)
    fw = (w - w0) / (w1 - w0)
    fs = (np.log10(s) - ls0) / (ls1 - ls0)
    if kind == "log":
        fk = (np.log10(k) - np.log10(k0)) / (np.log10(k1) - np.log10(k0))
    elif kind == "mobility":
        lo, hi = np.log10(k0) - ls1, np.log10(k1) - ls0
        fk = (np.log10(k) - np.log10(s) - lo) / (hi - lo)
    elif kind == "drainage":
        lo, hi = np.log10(k0) - ls1 - 2 * np.log10(w1), np.log10(k1) - ls0 - 2 * np.log10(w0)
        fk = (np.log10(k) - np.log10(s) - 2 * np.log10(w) - lo) / (hi - lo)
    else:
        raise ValueError(f"features {kind!r}: expected one of {', '.join(FEATURES)}")
    return np.column_stack([fk, fw, fs])


def forward(kind: str, y: np.ndarray) -> np.ndarray:
    """Latent z = T(y)."""
    y = np.asarray(y, float)
    if kind == "identity":
        return y.copy()
    if kind == "log":
        return np.log(y)
    if kind == "logit":
        return np.log(y) - np.log1p(-y)
    raise ValueError(f"transform {kind!r}: expected one of {', '.join(TRANSFORMS)}")


def inverse(kind: str, z: np.ndarray) -> np.ndarray:
    """y = T⁻¹(z)."""
    z = np.asarray(z, float)
    if kind == "identity":
        return z.copy()
    if kind == "log":
        return np.exp(z)
    if kind == "logit":
        return 0.5 * (1.0 + np.tanh(0.5 * z))  # the logistic function without overflow
    raise ValueError(f"transform {kind!r}: expected one of {', '.join(TRANSFORMS)}")


def predictive(kind: str, m: np.ndarray, s: np.ndarray) -> dict:
    """Mean, median and 95 % bounds of T⁻¹(N(m, s²)) per point."""
    m, s = np.asarray(m, float), np.asarray(s, float)
    if kind == "identity":
        mean = m.copy()
    elif kind == "log":
        mean = np.exp(m + 0.5 * s * s)
    elif kind == "logit":
        mean = inverse("logit", m[..., None] + s[..., None] * _GH_X) @ _GH_W
    else:
        raise ValueError(f"transform {kind!r}: expected one of {', '.join(TRANSFORMS)}")
    return {"mean": mean, "median": inverse(kind, m),
            "lower95": inverse(kind, m - Z95 * s), "upper95": inverse(kind, m + Z95 * s)}


def choose_transform(y: np.ndarray, wanted: str) -> str:
    """The QoI's preferred transform if the training values allow it, else identity."""
    y = np.asarray(y, float)
    if wanted == "log" and np.all(y > 0):
        return "log"
    if wanted == "logit" and np.all((y > 0) & (y < 1)):
        return "logit"
    return "identity"
