"""Where to solve next: a batch of design points of largest predictive uncertainty.

For one QoI q of a fitted ``Surrogate``, the score of a candidate point x is the width of
its 95 % interval in output units,

    W(x) = T⁻¹(m(x) + 1.96 s(x)) − T⁻¹(m(x) − 1.96 s(x)),

divided by the median T⁻¹(m(x)) when the latent transform T is the log (a relative width
for positive quantities), absolute for fractions (logit) and untransformed outputs.  The
batch is chosen greedily: after each pick, the latent variance is conditioned on a
fictitious observation there (the GP's variance does not depend on the observed value,
so this is exact for fixed hyperparameters; the mean is kept, "kriging believer"), which
lowers the score around the pick and spreads the batch out.  Failed training samples are
conditioned on the same way first, so that points next to a known failure are not
proposed again.  Candidates: a scrambled Sobol' set in the design box plus its 27
corner, edge and face-centre points {0, ½, 1}³ (the variance is largest on the boundary).
"""

from __future__ import annotations

import numpy as np

from ..params import ParameterError
from . import transforms as tf
from .posterior import JITTER, matern52


def candidates(bounds: dict, n: int = 2048, seed: int = 0) -> dict:
    """{kappa, width, speed} SI arrays: ``n`` scrambled Sobol' points of the design box
    (log-uniform in κ and Ω) followed by the 27 points {0, ½, 1}³ of its unit cube."""
    from scipy.stats import qmc

    from ..snapshots.design import from_unit

    u = qmc.Sobol(3, scramble=True, seed=seed).random(int(n))
    g = np.linspace(0.0, 1.0, 3)
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return from_unit(np.vstack([u, lattice]), bounds)


def score(kind: str, m: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Width of the 95 % interval of T⁻¹(N(m, s²)); relative to the median for T = log."""
    upper, lower = tf.inverse(kind, m + tf.Z95 * s), tf.inverse(kind, m - tf.Z95 * s)
    width = upper - lower
    return width / np.abs(tf.inverse(kind, m)) if kind == "log" else width


class _Uncertainty:
    """The score of one QoI over the candidates, conditioned on fictitious observations."""

    def __init__(self, surrogate, qoi: str, cand: dict):
        post, self.kind, feat = surrogate.posteriors_[qoi], surrogate.transforms_[qoi], surrogate.features_[qoi]
        self.post = post
        self.X = tf.features(cand["kappa"], cand["width"], cand["speed"], surrogate.bounds_, feat)
        # covariance of the standardised latent observations given the training data:
        # C(a, b) = c k(a, b) + (σ²_n + ε) δ(a, b) − vₐ·v_b with v = L⁻¹ k(X_train, ·); a fictitious
        # observation has the training data's noise σ²_n + ε (ε the fit's jitter)
        mean, self.V, self.var0 = post.standardised(self.X)
        self.mean = post.z_mean + post.z_std * mean
        failed = surrogate.failed_inputs_
        self.fixed_X = tf.features(failed["kappa"], failed["width"], failed["speed"], surrogate.bounds_, feat)
        self.fixed_V = post.standardised(self.fixed_X)[1]

    def score(self, picks: list) -> np.ndarray:
        """Scores of the candidates after observations at the failed samples and at ``picks``."""
        p = self.post
        S, VS = np.vstack([self.fixed_X, self.X[picks]]), np.vstack([self.fixed_V, self.V[picks]])
        var = self.var0
        if len(S):
            C_SS = p.constant * matern52(S, S, p.length_scale) + (p.noise + JITTER) * np.eye(len(S)) - VS @ VS.T
            C_aS = p.constant * matern52(self.X, S, p.length_scale) - self.V @ VS.T
            W = np.linalg.solve(np.linalg.cholesky(C_SS), C_aS.T)
            var = var - np.einsum("ij,ij->j", W, W)
        return score(self.kind, self.mean, p.z_std * np.sqrt(np.maximum(var, 0.0)))


def propose(surrogate, qoi, batch: int, n_candidates: int = 2048, seed: int = 0) -> dict:
    """A batch of ``batch`` design points for ``qoi`` (a QoI name or a list of them; module docstring).

    Several QoIs: the score is the sum of each QoI's score divided by its largest value over
    the candidates before the batch (each QoI counts alike).  Derived QoIs (fluid/solid
    ratios) use the fluid load fraction they are computed from.  Returns {"kappa", "width",
    "speed": (batch,) SI arrays, "score": (batch,) the score of each point when it was picked}."""
    from .gp import DERIVED

    if int(batch) != batch or batch < 1:
        raise ParameterError(f"batch = {batch} is out of range: allowed integers >= 1")
    names = [qoi] if isinstance(qoi, str) else list(qoi)
    for q in names:
        if DERIVED.get(q, q) not in surrogate.posteriors_:
            raise ParameterError(f"unknown QoI {q!r}: expected one of {', '.join(surrogate.qoi_names)}")
    cand = candidates(surrogate.bounds_, n_candidates, seed)
    terms = [_Uncertainty(surrogate, b, cand) for b in dict.fromkeys(DERIVED.get(q, q) for q in names)]
    norms = [1.0] * len(terms) if len(terms) == 1 else [float(t.score([]).max()) or 1.0 for t in terms]
    picks, scores = [], []
    for _ in range(int(batch)):
        sc = sum(t.score(picks) / n for t, n in zip(terms, norms))
        sc[picks] = -np.inf
        j = int(np.argmax(sc))
        picks.append(j)
        scores.append(float(sc[j]))
    out = {p: cand[p][picks] for p in ("kappa", "width", "speed")}
    out["score"] = np.array(scores)
    return out
