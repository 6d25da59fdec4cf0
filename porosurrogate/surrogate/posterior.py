"""The posterior of one fitted Gaussian process, evaluated with numpy alone.

Kernel (scikit-learn's ``ConstantKernel * Matern(nu=2.5) + WhiteKernel``, anisotropic):

    k(x, x') = c · (1 + √5 d + 5d²/3) · exp(−√5 d) + σ²_n δ(x, x'),   d = ‖(x − x') / ℓ‖

on unit-cube features x, for standardised latent outputs ẑ = (z − z̄)/z_s.  With
L Lᵀ = K(X, X) + (σ²_n + ε) I and α = (L Lᵀ)⁻¹ ẑ (both taken from the fitted scikit-learn
regressor), the predictive latent Gaussian at x* is

    m = z̄ + z_s · k*ᵀ α,     s² = z_s² · (c + σ²_n − ‖L⁻¹ k*‖²),

exactly scikit-learn's ``predict(return_std=True)`` (whose variance includes the white
noise, i.e. the scatter of a new full-order solve about the smooth trend).

Amplitude by cross-validation.  The length scales are scikit-learn's maximum-likelihood
estimates; the amplitude (c and σ²_n together) is then rescaled by the leave-one-out estimate
(Bachoc 2013; Rasmussen & Williams eq. 5.12: the LOO residual of sample i is αᵢ / [K⁻¹]ᵢᵢ, its
predictive variance 1 / [K⁻¹]ᵢᵢ)

    λ = (1/n) Σᵢ αᵢ² / [K⁻¹]ᵢᵢ,      c, σ²_n → λc, λσ²_n   (refactored with the same ε),

which leaves the mean unchanged and scales every predictive variance by λ, so that the
standardised LOO residuals of the training samples have unit mean square (``Posterior.scaled``).
The fit applies it only where λ > 1 (``gp.fitted_posterior``): it widens intervals that the
training data show to be too narrow and never narrows the likelihood's.

``PosteriorStack`` evaluates several such GPs on the same training samples (one per QoI,
each with its own features and hyperparameters) in one batched product, so a query of all
QoIs costs a few numpy calls instead of a few per QoI.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

SQRT5 = np.sqrt(5.0)
JITTER = 1e-10  # ε: scikit-learn's ``alpha``, added to the diagonal of the standardised K(X, X)
VARIANCE_BLOCK_WIDTH = 32  # columns per block of L⁻ᵀ in the variance product, which skips its zero triangle


def lower_triangular_inverse(L: np.ndarray, block: int = 64) -> np.ndarray:
    """L⁻¹ of a lower triangular L by recursive halving, [[A, 0], [B, C]]⁻¹ = [[A⁻¹, 0],
    [−C⁻¹ B A⁻¹, C⁻¹]], in matrix products (~2n³/3 flops against ~8n³/3 for a general solve with
    the identity; numpy has no triangular solver, and scipy is not imported to answer a query).
    Measured on the shipped coarse model's 761 × 761 factors: 6× faster than
    ``np.linalg.solve(L, I)``, with |L X − I| 8e-15 against 1e-13."""
    n = len(L)
    if n <= block:
        return np.tril(np.linalg.solve(L, np.eye(n)))
    h = n // 2
    A_inv, C_inv = lower_triangular_inverse(L[:h, :h], block), lower_triangular_inverse(L[h:, h:], block)
    out = np.zeros_like(L)
    out[:h, :h], out[h:, h:] = A_inv, C_inv
    out[h:, :h] = -C_inv @ (L[h:, :h] @ A_inv)
    return out


def squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, m) squared Euclidean distances between the rows of a (n, d) and b (m, d)."""
    return (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T


def matern52(A: np.ndarray, B: np.ndarray, length_scale: np.ndarray) -> np.ndarray:
    """Matérn-5/2 correlation between the rows of A (n, d) and B (m, d)."""
    return matern52_of_squared_distance(squared_distances(A / length_scale, B / length_scale))


def matern52_of_squared_distance(d2: np.ndarray) -> np.ndarray:
    """(1 + √5 d + 5d²/3) exp(−√5 d) = (1 + s(1 + s/3)) e⁻ˢ, s = √5 d, of squared scaled distances
    d² (negative round-off clipped); in place on three arrays of d²'s shape (a map's kernel arrays
    are large, and fresh temporaries cost more than the arithmetic)."""
    s = np.maximum(d2, 0.0)
    np.sqrt(s, out=s)
    s *= SQRT5
    e = np.negative(s)
    np.exp(e, out=e)
    k = s * (1.0 / 3.0)
    k += 1.0
    k *= s
    k += 1.0
    k *= e
    return k


@dataclass
class Posterior:
    """Stored state of one fitted GP; ``predict`` is a few dense products."""

    X: np.ndarray             # (n, d) training features
    constant: float           # c
    length_scale: np.ndarray  # (d,) ℓ
    noise: float              # σ²_n
    z_mean: float             # z̄
    z_std: float              # z_s
    alpha: np.ndarray         # (n,)
    L: np.ndarray             # (n, n) lower Cholesky factor

    @classmethod
    def from_sklearn(cls, gpr, X: np.ndarray) -> "Posterior":
        """The state of a fitted ``GaussianProcessRegressor`` with kernel ``gp.make_kernel()``."""
        k = gpr.kernel_
        return cls(X=X, constant=float(k.k1.k1.constant_value), length_scale=np.asarray(k.k1.k2.length_scale, float),
                   noise=float(k.k2.noise_level), z_mean=float(np.ravel(gpr._y_train_mean)[0]),
                   z_std=float(np.ravel(gpr._y_train_std)[0]), alpha=np.asarray(gpr.alpha_, float).ravel(),
                   L=np.asarray(gpr.L_, float))

    def __post_init__(self):
        self._Linv = lower_triangular_inverse(self.L)

    def loo_variance_scale(self) -> float:
        """λ = mean over the training samples of αᵢ² / [K⁻¹]ᵢᵢ: the mean square of the standardised
        leave-one-out residuals (1 for a posterior whose amplitude is the LOO estimate).  [K⁻¹]ᵢᵢ
        from the general solve L⁻¹ = solve(L, I), by which the shipped model files were fitted: λ
        is stored to the last digit, and ``lower_triangular_inverse`` would move it by ~1e-13."""
        Linv = np.linalg.solve(self.L, np.eye(len(self.L)))
        return float(np.mean(self.alpha ** 2 / (np.tril(Linv) ** 2).sum(axis=0)))

    @classmethod
    def factored(cls, X, constant, length_scale, noise, z_mean, z_std, alpha) -> "Posterior":
        """The posterior of stored hyperparameters and weights, its factor L computed here:
        L Lᵀ = c K(X, X) + (σ²_n + ε) I.  Raises ``np.linalg.LinAlgError`` if that matrix is not
        positive definite."""
        X, length_scale = np.asarray(X, float), np.asarray(length_scale, float)
        K = constant * matern52(X, X, length_scale)
        K[np.diag_indices_from(K)] += noise + JITTER
        return cls(X=X, constant=float(constant), length_scale=length_scale, noise=float(noise),
                   z_mean=float(z_mean), z_std=float(z_std), alpha=np.asarray(alpha, float), L=np.linalg.cholesky(K))

    def scaled(self, lam: float) -> "Posterior":
        """The posterior with the kernel amplitude (c, σ²_n) multiplied by ``lam``, refactored by
        ``factored`` with the same jitter ε: the mean and the variances × ``lam`` up to ε (~1e-10).
        ``scaled(1.0)`` is the same posterior with the factor computed here instead of by
        scikit-learn, which is what a model file's loader recomputes bit for bit."""
        z = self.L @ (self.L.T @ self.alpha)  # the standardised training targets
        post = Posterior.factored(self.X, self.constant * lam, self.length_scale, self.noise * lam, self.z_mean,
                                  self.z_std, self.alpha)
        post.alpha = np.linalg.solve(post.L.T, np.linalg.solve(post.L, z))
        return post

    def predict(self, Xs: np.ndarray, std: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Latent predictive mean and standard deviation (None if not ``std``) at the rows of Xs
        (m, d): the stack of this one posterior, so that it and a ``PosteriorStack`` holding it
        agree bit for bit."""
        m, s = self._alone().predict(np.asarray(Xs, float)[None], std)
        return m[0], None if s is None else s[0]

    def standardised(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``PosteriorStack.standardised`` of this one posterior: k*ᵀα, v = L⁻¹k* (m, n) and c + σ²_n − ‖v‖²."""
        return tuple(a[0] for a in self._alone().standardised(np.asarray(Xs, float)[None]))

    def _alone(self) -> "PosteriorStack":
        if "_stack" not in self.__dict__:
            self._stack = PosteriorStack([self])
        return self._stack

    def factor_error(self) -> float:
        """max |L Lᵀ − K(X, X) − σ²_n I| / (c + σ²_n): about 1e-10 for a consistent state (edited-file check)."""
        K = self.constant * matern52(self.X, self.X, self.length_scale)
        LLt = self.L @ self.L.T
        np.fill_diagonal(K, K.diagonal() + self.noise)
        return float(np.abs(LLt - K).max() / (self.constant + self.noise))


class PosteriorStack:
    """Q posteriors over the same n training samples, evaluated together.

    Arrays: X (Q, n, d) training features per GP, c, σ²_n, z̄, z_s (Q,), ℓ (Q, d), α (Q, n),
    and L⁻ᵀ (upper triangular) as B column blocks, block [lo, hi) holding only its rows < hi, so
    that v = k* L⁻ᵀ = [k*[:hi] L⁻ᵀ[:hi, lo:hi] for each block] reads (B + 1)/(2B) of the n × n
    numbers per QoI (B = ⌈n / ``VARIANCE_BLOCK_WIDTH``⌉: 20 blocks at n = 634; the single
    query's cost is that memory traffic);
    ``predict`` takes the query features per GP, (Q, m, d), and returns the latent means and
    standard deviations (Q, m), equal to ``Posterior.predict`` of each member to round-off.
    """

    def __init__(self, members: list[Posterior]):
        sizes = {p.X.shape for p in members}
        if len(sizes) != 1:
            raise ValueError(f"stacked posteriors need one training-set shape, got {sorted(sizes)}")
        self.length_scale = np.stack([p.length_scale for p in members])[:, None, :]
        self.X_scaled = np.stack([p.X for p in members]) / self.length_scale
        self.X_sq = (self.X_scaled ** 2).sum(-1)[:, None, :]
        self.constant = np.array([p.constant for p in members])[:, None]
        self.noise = np.array([p.noise for p in members])[:, None]
        self.z_mean = np.array([p.z_mean for p in members])[:, None]
        self.z_std = np.array([p.z_std for p in members])[:, None]
        self.alpha = np.stack([p.alpha for p in members])[:, :, None]
        LinvT = np.stack([p._Linv.T for p in members])
        n = LinvT.shape[1]
        edges = np.linspace(0, n, -(-n // VARIANCE_BLOCK_WIDTH) + 1).astype(int)
        self.LinvT_blocks = [(int(hi), np.ascontiguousarray(LinvT[:, :hi, lo:hi]))
                             for lo, hi in pairwise(edges)]

    def standardised(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At the query features Xs (Q, m, d), in standardised latent units: the means k*ᵀα (Q, m),
        v = L⁻¹k* (Q, m, n) and the variances c + σ²_n − ‖v‖² (Q, m)."""
        Ks = self._cross_kernel(Xs)
        v = np.concatenate([Ks[:, :, :hi] @ block for hi, block in self.LinvT_blocks], axis=-1)
        return (Ks @ self.alpha)[:, :, 0], v, self.constant + self.noise - (v * v).sum(-1)

    def _cross_kernel(self, Xs: np.ndarray) -> np.ndarray:
        """c k(x*, X) (Q, m, n) between the query features Xs (Q, m, d) and the training features."""
        a = Xs / self.length_scale
        return self.constant[:, :, None] * matern52_of_squared_distance(
            (a * a).sum(-1)[:, :, None] + self.X_sq - 2.0 * a @ self.X_scaled.transpose(0, 2, 1))

    def predict(self, Xs: np.ndarray, std: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Latent means and standard deviations (Q, m) at the query features Xs (Q, m, d); without
        ``std`` the means alone (None for the deviations), which skips the product with L⁻ᵀ, the
        O(n²) part of the cost."""
        if not std:
            return self.z_mean + self.z_std * (self._cross_kernel(Xs) @ self.alpha)[:, :, 0], None
        mean, _, var = self.standardised(Xs)
        return self.z_mean + self.z_std * mean, self.z_std * np.sqrt(np.maximum(var, 0.0))
