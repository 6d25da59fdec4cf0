"""Where to solve next: a batch of design points chosen by the surrogate's uncertainty.

Three criteria (``propose(..., criterion=...)``).

``"width"`` (maximum variance).  For one QoI q of a fitted ``Surrogate``, the score of a
candidate point x is the width of its 95 % interval in output units,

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

``"ivr"`` (integrated variance reduction, Cohn's active learning; emukit's
``IntegratedVarianceReduction``).  With C the posterior covariance of the standardised
latent function over the candidates (the failed samples and earlier picks conditioned on),
σ²_n + ε the observation noise and g_i the delta-method weight that turns latent variance
into output variance at candidate i (1 for T = log, i.e. relative variance; f(1 − f) with
f = T⁻¹(m) for the logit; 1 for the identity), the score of candidate c is the fraction of
the integrated output variance over the Sobol' candidates that observing c removes,

    R(c) = Σᵢ gᵢ² C(i, c)² / (C(c, c) + σ²_n + ε)  /  Σᵢ gᵢ² C(i, i).

Each pick updates C by the rank-one conditioning C ← C − C(·, c) C(c, ·) / (C(c, c) + σ²_n + ε).
The integral is over the Sobol' candidates only (uniform in the unit cube), so the boundary
counts by its volume, not by the size of its variance.

``"eigf"`` (expected improvement for global fit, Lam & Notz 2008).  The two criteria above
depend on the training inputs and the hyperparameters only, not on the observed values.  This
one also looks at the data: with x_nn the observed point nearest to x in the length-scaled
features x/ℓ and z_nn its latent value,

    E(x) = 2 · 1.96 · g(x) · √((m(x) − z_nn)² + s(x)²),

E[(Z(x) − z_nn)²] in latent units turned into output units by the delta-method weight g
(f(1 − f) for the logit, 1 for the log, relative, and for the identity), so that with the first
term dropped it is the width criterion's small-s form.  The first term is large where the
predicted surface moves far from its nearest observation (steep regions), the second where it
is uncertain.  Batch picks and failed samples count as observations at their predicted mean
(kriging believer) in both terms.
"""

from __future__ import annotations

import numpy as np

from ..params import ParameterError
from . import transforms as tf
from .posterior import JITTER, matern52, squared_distances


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


def _candidate_and_failed_features(surrogate, qoi: str, cand: dict) -> tuple[np.ndarray, np.ndarray]:
    """The QoI's unit-cube features of the candidates and of the surrogate's failed samples."""
    feat, failed = surrogate.features_[qoi], surrogate.failed_inputs_
    return tuple(tf.features(d["kappa"], d["width"], d["speed"], surrogate.bounds_, feat) for d in (cand, failed))


def _output_gain(kind: str, latent_mean: np.ndarray) -> np.ndarray:
    """Delta-method factor g from latent to output spread: f(1 − f) with f = T⁻¹(m) for the logit,
    1 for the log (relative spread) and the identity."""
    if kind == "logit":
        f = tf.inverse(kind, latent_mean)
        return f * (1.0 - f)
    return np.ones_like(latent_mean)


def _covariance(post, A: np.ndarray, VA: np.ndarray, B: np.ndarray, VB: np.ndarray) -> np.ndarray:
    """Posterior covariance of the standardised latent function between the rows of A and B,
    c k(a, b) − vₐ·v_b, with v = L⁻¹ k(X_train, ·) (``Posterior.standardised``).  Noise-free: the
    callers add a fictitious observation's noise σ²_n + ε (ε the fit's jitter) where they need it."""
    return post.constant * matern52(A, B, post.length_scale) - VA @ VB.T


class _Uncertainty:
    """The score of one QoI over the candidates, conditioned on fictitious observations."""

    def __init__(self, surrogate, qoi: str, cand: dict):
        post, self.kind = surrogate.posteriors_[qoi], surrogate.transforms_[qoi]
        self.post = post
        self.X, self.fixed_X = _candidate_and_failed_features(surrogate, qoi, cand)
        mean, self.V, self.var0 = post.standardised(self.X)
        self.mean = post.z_mean + post.z_std * mean
        self.fixed_V = post.standardised(self.fixed_X)[1]

    def latent_std(self, picks: list) -> np.ndarray:
        """Latent standard deviations of the candidates after observations at the failed samples
        and at ``picks``."""
        p = self.post
        S, VS = np.vstack([self.fixed_X, self.X[picks]]), np.vstack([self.fixed_V, self.V[picks]])
        var = self.var0
        if len(S):
            C_SS = _covariance(p, S, VS, S, VS) + (p.noise + JITTER) * np.eye(len(S))
            C_aS = _covariance(p, self.X, self.V, S, VS)
            W = np.linalg.solve(np.linalg.cholesky(C_SS), C_aS.T)
            var = var - np.einsum("ij,ij->j", W, W)
        return p.z_std * np.sqrt(np.maximum(var, 0.0))

    def score(self, picks: list) -> np.ndarray:
        """Scores of the candidates after observations at the failed samples and at ``picks``."""
        return score(self.kind, self.mean, self.latent_std(picks))


class _GlobalFit(_Uncertainty):
    """The expected-improvement-for-global-fit score of one QoI (module docstring)."""

    def __init__(self, surrogate, qoi: str, cand: dict):
        super().__init__(surrogate, qoi, cand)
        ell = self.post.length_scale
        self.Xs = self.X / ell
        observed = surrogate.train_features(surrogate.features_[qoi]) / ell
        z_observed = tf.forward(self.kind, surrogate.train_outputs_[qoi])
        fixed_mean = self.post.z_mean + self.post.z_std * self.post.standardised(self.fixed_X)[0]
        P = np.vstack([observed, self.fixed_X / ell])  # points with a value, scaled by ℓ
        d2 = squared_distances(self.Xs, P)
        j = np.argmin(d2, axis=1)
        # nearest of the training and failed samples, once; the picks are compared in ``score``
        self.d2_nearest = d2[np.arange(len(j)), j]
        self.z_nearest = np.concatenate([z_observed, fixed_mean])[j]
        self.gain = _output_gain(self.kind, self.mean)

    def score(self, picks: list) -> np.ndarray:
        z_nn = self.z_nearest
        if picks:
            d2 = squared_distances(self.Xs, self.Xs[picks])
            j = np.argmin(d2, axis=1)
            closer = d2[np.arange(len(j)), j] < self.d2_nearest
            z_nn = np.where(closer, self.mean[picks][j], z_nn)
        s = self.latent_std(picks)
        return 2.0 * tf.Z95 * self.gain * np.sqrt((self.mean - z_nn) ** 2 + s * s)


class _IntegratedVariance:
    """The integrated-variance-reduction score of one QoI over the candidates (module docstring)."""

    def __init__(self, surrogate, qoi: str, cand: dict, n_integration: int):
        post, kind = surrogate.posteriors_[qoi], surrogate.transforms_[qoi]
        X = np.vstack(_candidate_and_failed_features(surrogate, qoi, cand))
        mean, V, _ = post.standardised(X)
        self.n = len(cand["kappa"])
        self.noise = post.noise + JITTER
        self.C = _covariance(post, X, V, X, V)
        g = _output_gain(kind, post.z_mean + post.z_std * mean[:self.n])
        self.g2 = np.zeros(len(X))
        self.g2[:n_integration] = g[:n_integration] ** 2
        self.total = float(self.g2 @ self.C.diagonal())
        self.applied = 0
        for j in range(self.n, len(X)):
            self._condition(j)

    def _condition(self, j: int):
        c = self.C[:, j].copy()
        self.C -= np.outer(c, c) / (c[j] + self.noise)

    def score(self, picks: list) -> np.ndarray:
        """R of every candidate after conditioning on the failed samples and on ``picks``."""
        for j in picks[self.applied:]:
            self._condition(j)
        self.applied = len(picks)
        C = self.C[:, :self.n]
        return (self.g2 @ (C * C)) / (np.maximum(C.diagonal()[:self.n], 0.0) + self.noise) / self.total


CRITERIA = ("width", "ivr", "eigf")


def propose(surrogate, qoi, batch: int, n_candidates: int = 2048, seed: int = 0, criterion: str = "eigf") -> dict:
    """A batch of ``batch`` design points for ``qoi`` (a QoI name or a list of them) by ``criterion``
    (``"eigf"``, the default, ``"width"`` or ``"ivr"``; module docstring).

    Several QoIs: the score is the sum of each QoI's score divided by its largest value over
    the candidates before the batch (each QoI counts alike).  Derived QoIs (fluid/solid
    ratios) use the fluid load fraction they are computed from.  Returns {"kappa", "width",
    "speed": (batch,) SI arrays, "score": (batch,) the score of each point when it was picked}."""
    from .gp import DERIVED

    if int(batch) != batch or batch < 1:
        raise ParameterError(f"batch = {batch} is out of range: allowed integers >= 1")
    if criterion not in CRITERIA:
        raise ParameterError(f"criterion {criterion!r}: expected one of {', '.join(CRITERIA)}")
    names = [qoi] if isinstance(qoi, str) else list(qoi)
    for q in names:
        if q == "peak_pressure" and surrogate.peak_gate_:
            raise ParameterError("peak_pressure of this model is gated by the surface it sits on (three GPs, "
                                 "docs/surrogate.md): adaptive sampling takes one of the other QoIs")
        if DERIVED.get(q, q) not in surrogate.posteriors_:
            raise ParameterError(f"unknown QoI {q!r}: expected one of {', '.join(surrogate.qoi_names)}")
    cand = candidates(surrogate.bounds_, n_candidates, seed)
    regressed = dict.fromkeys(DERIVED.get(q, q) for q in names)
    if criterion == "width":
        terms = [_Uncertainty(surrogate, b, cand) for b in regressed]
    elif criterion == "eigf":
        terms = [_GlobalFit(surrogate, b, cand) for b in regressed]
    else:
        terms = [_IntegratedVariance(surrogate, b, cand, int(n_candidates)) for b in regressed]
    norms = [1.0] * len(terms) if len(terms) == 1 else [float(t.score([]).max()) or 1.0 for t in terms]
    picks, scores = [], []
    for _ in range(int(batch)):
        sc = sum(t.score(picks) / n for t, n in zip(terms, norms, strict=True))
        sc[picks] = -np.inf
        j = int(np.argmax(sc))
        picks.append(j)
        scores.append(float(sc[j]))
    out = {p: cand[p][picks] for p in ("kappa", "width", "speed")}
    out["score"] = np.array(scores)
    return out
