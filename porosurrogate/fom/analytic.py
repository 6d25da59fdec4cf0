"""Analytical small-strain solutions of one-dimensional confined compression.

Layer of height H, drained at the top (p = 0), sealed and fixed at the bottom,
rollers on the sides.  Small-strain Biot: S p_t + alpha eps_t = k p_zz and
M eps - alpha p = sigma_total (M = lam + 2 mu, the aggregate modulus).
Compression and settlement are positive.
"""

from __future__ import annotations

import numpy as np


def consolidation_coefficient(k: float, M: float, alpha: float, S: float) -> float:
    """c = k M / (S M + alpha^2) [m^2/s]."""
    return k * M / (S * M + alpha**2)


def terzaghi(t, load: float, H: float, k: float, M: float, alpha: float, S: float, n_terms: int = 400):
    """Biot/Terzaghi consolidation under a step load (compression positive) applied at t = 0.

    Returns (settlement [m], bottom pressure [Pa]) at times t [s]:
        p0 = alpha q / (alpha^2 + S M)                      (undrained pressure)
        p(z, t) = p0 sum_m 2/M_m sin(M_m zeta/H) exp(-M_m^2 c t / H^2),  zeta = H - z,
        w(t) = q H / M - alpha/M int p dz,   M_m = pi (2m + 1)/2.
    """
    t = np.atleast_1d(np.asarray(t, float))
    c = consolidation_coefficient(k, M, alpha, S)
    p0 = alpha * load / (alpha**2 + S * M)
    m = np.arange(n_terms)
    Mm = np.pi * (2 * m + 1) / 2.0
    decay = np.exp(-np.outer(t, Mm**2) * c / H**2)
    p_bottom = p0 * (decay * (2.0 / Mm * (-1.0) ** m)).sum(axis=1)
    p_integral = p0 * H * (decay * (2.0 / Mm**2)).sum(axis=1)
    settlement = load * H / M - alpha / M * p_integral
    return settlement, p_bottom


def mow_ramp_stress(t, strain: float, t_ramp: float, H: float, k: float, M: float, n_terms: int = 400):
    """Surface stress (compression positive) of the ramp-and-hold test, alpha = 1, S = 0.

    Mow, Kuei, Lai and Armstrong (1980): with V0 = strain H / t_ramp and
    lambda_n = c n^2 pi^2 / H^2 (c = k M),
        f(t) = M V0 / H [t + sum_n 2/lambda_n (1 - exp(-lambda_n t))],   t >= 0,
        sigma(t) = f(t) - f(t - t_ramp) H(t - t_ramp).
    """
    t = np.atleast_1d(np.asarray(t, float))
    c = k * M
    V0 = strain * H / t_ramp
    n = np.arange(1, n_terms + 1)
    lam = c * (n * np.pi / H) ** 2

    def f(s):
        s = np.maximum(s, 0.0)
        return M * V0 / H * (s + (2.0 / lam * (1.0 - np.exp(-np.outer(s, lam)))).sum(axis=1))

    return f(t) - np.where(t > t_ramp, f(t - t_ramp), 0.0)
