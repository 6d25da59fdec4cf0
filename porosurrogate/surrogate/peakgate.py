"""The peak pore pressure as one of two smooth branches, chosen by the surface it sits on.

The QoI is the maximum of p over every vertex (docs/theory.md).  Its location switches with
the design between a backing-surface vertex (r = inner radius; 650 of the 761 converged
coarse training samples) and a point at or beneath the contact (the others), so the QoI is
the larger of two smooth branches and has a kink along the switch, which one smooth GP rounds
off and overshoots (docs/surrogate.md, "Why the misses stay").  The gate models each branch
on its own samples and the switch separately, all with the kernel and latent transform of
the single GP (``gp.make_kernel``, log), each on the feature set of largest log marginal
likelihood (``gp.choose_and_fit``):

- ``backing``: z = log p_peak on the samples whose peak is on the backing surface;
- ``contact``: z = log p_peak on the others;
- ``surface``: the indicator t = −1 (backing) / +1 (contact) on every sample, regressed as a
  GP (least-squares classification); the sign of its posterior mean m_t picks the branch.

The predictive latent Gaussian (m, s) is the picked branch's.  Where the surface is uncertain,
|m_t| < 1.96 s_t, the interval m ± 1.96 s is widened, symmetric about m, to cover both
branches' 95 % intervals: near the switch either branch may be the maximum.

Used where each branch has at least ``MIN_BRANCH`` converged training samples; with fewer the
peak pressure keeps one GP (measured: with the first 128 Sobol' points, 19 contact samples, the
gate's maximum test error was 31.8 % against the single GP's 12.3 %; docs/surrogate.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import transforms as tf

MIN_BRANCH = 32
BRANCHES = ("backing", "contact")
MEMBERS = ("surface",) + BRANCHES


def on_backing_surface(peak_r: np.ndarray, inner_radius: float) -> np.ndarray:
    """True where the peak pressure's radial position is the backing surface's (r = inner radius)."""
    return np.isclose(np.asarray(peak_r, float), inner_radius, rtol=1e-6, atol=0.0)


def gate_targets(z: np.ndarray, on_backing: np.ndarray) -> dict:
    """{member: latent targets}: the indicator ∓1 on every sample, log p_peak on each branch's samples."""
    return {"surface": np.where(on_backing, -1.0, 1.0), "backing": z[on_backing], "contact": z[~on_backing]}


@dataclass
class PeakGate:
    """Three fitted GPs (``MEMBERS``): their posteriors, feature sets, log marginal likelihoods and
    leave-one-out variance scales, and the training samples' surface (``on_backing``)."""

    on_backing: np.ndarray   # (n,) bool
    posteriors: dict         # member -> Posterior
    features: dict           # member -> feature set name
    log_marginal_likelihood: dict
    variance_scale: dict

    @staticmethod
    def applies(on_backing: np.ndarray) -> bool:
        """Whether both branches have at least ``MIN_BRANCH`` samples."""
        return min(int(on_backing.sum()), int((~on_backing).sum())) >= MIN_BRANCH

    @classmethod
    def fit(cls, X: dict, z: np.ndarray, on_backing: np.ndarray, restarts: int, seed: int) -> "PeakGate":
        """Fit the members on the features ``X`` {set: (n, 3)} of all samples, latent targets z = log p_peak."""
        from .gp import choose_and_fit, fitted_posterior

        targets = gate_targets(z, on_backing)
        rows = {"surface": slice(None), "backing": on_backing, "contact": ~on_backing}
        post, feats, lml, lam = {}, {}, {}, {}
        for j, member in enumerate(MEMBERS):
            Xm = {f: a[rows[member]] for f, a in X.items()}
            best, fits = choose_and_fit(Xm, targets[member], restarts, seed + 100 * (j + 1))
            feats[member], lml[member] = best, float(fits[best].log_marginal_likelihood_value_)
            post[member], lam[member] = fitted_posterior(fits[best], Xm[best])
        return cls(np.asarray(on_backing, bool), post, feats, lml, lam)

    def combine(self, surface: tuple, X: dict, std: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Latent (m, s) per point from the surface member's (m_t, s_t) ``surface`` and the query
        features ``X`` {set: (m, 3)} (module docstring); without ``std`` the means alone (m, None)
        from the surface member's mean m_t."""
        m_t, s_t = surface
        (m_b, s_b), (m_c, s_c) = (self.posteriors[b].predict(X[self.features[b]], std) for b in BRANCHES)
        contact = m_t > 0.0
        m = np.where(contact, m_c, m_b)
        if not std:
            return m, None
        s = np.where(contact, s_c, s_b)
        lower = np.minimum(m_b - tf.Z95 * s_b, m_c - tf.Z95 * s_c)
        upper = np.maximum(m_b + tf.Z95 * s_b, m_c + tf.Z95 * s_c)
        covering = np.maximum(m - lower, upper - m) / tf.Z95
        unsure = np.abs(m_t) < tf.Z95 * s_t
        return m, np.where(unsure, np.maximum(s, covering), s)

