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


def propose(surrogate, qoi: str, batch: int, n_candidates: int = 2048, seed: int = 0) -> dict:
    """A batch of ``batch`` design points for QoI ``qoi`` (module docstring).

    Returns {"kappa", "width", "speed": (batch,) SI arrays, "score": (batch,) the score of
    each point when it was picked}.  Derived QoIs (fluid/solid ratios) use the fluid load
    fraction they are computed from."""
    from .gp import DERIVED

    if int(batch) != batch or batch < 1:
        raise ParameterError(f"batch = {batch} is out of range: allowed integers >= 1")
    base = DERIVED.get(qoi, qoi)
    if base not in surrogate.posteriors_:
        raise ParameterError(f"unknown QoI {qoi!r}: expected one of {', '.join(surrogate.qoi_names)}")
    post, kind, feat = surrogate.posteriors_[base], surrogate.transforms_[base], surrogate.features_[base]
    cand = candidates(surrogate.bounds_, n_candidates, seed)
    X = tf.features(cand["kappa"], cand["width"], cand["speed"], surrogate.bounds_, feat)
    mean, _ = post.predict(X)
    # covariance of the standardised latent observations given the training data:
    # C(a, b) = c k(a, b) + (σ²_n + ε) δ(a, b) − vₐ·v_b with v = L⁻¹ k(X_train, ·); a fictitious
    # observation has the training data's noise σ²_n + ε (ε the fit's jitter)
    V = (post.constant * matern52(X, post.X, post.length_scale)) @ post._Linv.T
    var0 = post.constant + post.noise - np.einsum("ij,ij->i", V, V)
    fixed_X, fixed_V = np.empty((0, X.shape[1])), np.empty((0, V.shape[1]))
    failed = surrogate.failed_inputs_
    if np.size(failed["kappa"]):
        fixed_X = tf.features(failed["kappa"], failed["width"], failed["speed"], surrogate.bounds_, feat)
        fixed_V = (post.constant * matern52(fixed_X, post.X, post.length_scale)) @ post._Linv.T

    def conditional_variance(S: np.ndarray, VS: np.ndarray) -> np.ndarray:
        """Candidates' latent variance after fictitious noisy observations at the feature points S."""
        if not len(S):
            return var0
        C_SS = (post.constant * matern52(S, S, post.length_scale) + (post.noise + JITTER) * np.eye(len(S))
                - VS @ VS.T)
        C_aS = post.constant * matern52(X, S, post.length_scale) - V @ VS.T
        chol = np.linalg.cholesky(C_SS)
        W = np.linalg.solve(chol, C_aS.T)
        return var0 - np.einsum("ij,ij->j", W, W)

    picks, scores = [], []
    for _ in range(int(batch)):
        S, VS = np.vstack([fixed_X, X[picks]]), np.vstack([fixed_V, V[picks]])
        s = post.z_std * np.sqrt(np.maximum(conditional_variance(S, VS), 0.0))
        sc = score(kind, mean, s)
        sc[picks] = -np.inf
        j = int(np.argmax(sc))
        picks.append(j)
        scores.append(float(sc[j]))
    out = {p: cand[p][picks] for p in ("kappa", "width", "speed")}
    out["score"] = np.array(scores)
    return out
