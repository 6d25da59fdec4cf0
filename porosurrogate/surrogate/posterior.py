"""The posterior of one fitted Gaussian process, evaluated with numpy alone.

Kernel (scikit-learn's ``ConstantKernel * Matern(nu=2.5) + WhiteKernel``, anisotropic):

    k(x, x') = c · (1 + √5 d + 5d²/3) · exp(−√5 d) + σ²_n δ(x, x'),   d = ‖(x − x') / ℓ‖

on unit-cube features x, for standardised latent outputs ẑ = (z − z̄)/z_s.  With
L Lᵀ = K(X, X) + (σ²_n + ε) I and α = (L Lᵀ)⁻¹ ẑ (both taken from the fitted scikit-learn
regressor), the predictive latent Gaussian at x* is

    m = z̄ + z_s · k*ᵀ α,     s² = z_s² · (c + σ²_n − ‖L⁻¹ k*‖²),

exactly scikit-learn's ``predict(return_std=True)`` (whose variance includes the white
noise, i.e. the scatter of a new full-order solve about the smooth trend).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SQRT5 = np.sqrt(5.0)
JITTER = 1e-10  # ε: scikit-learn's ``alpha``, added to the diagonal of the standardised K(X, X)


def matern52(A: np.ndarray, B: np.ndarray, length_scale: np.ndarray) -> np.ndarray:
    """Matérn-5/2 correlation between the rows of A (n, d) and B (m, d)."""
    a, b = A / length_scale, B / length_scale
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    d = np.sqrt(np.maximum(d2, 0.0))
    return (1.0 + SQRT5 * d + (5.0 / 3.0) * d2.clip(0.0)) * np.exp(-SQRT5 * d)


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
        self._Linv = np.linalg.solve(self.L, np.eye(len(self.L)))

    def predict(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent predictive mean and standard deviation at the rows of Xs (m, d)."""
        Ks = self.constant * matern52(Xs, self.X, self.length_scale)
        mean = Ks @ self.alpha
        v = Ks @ self._Linv.T
        var = self.constant + self.noise - np.einsum("ij,ij->i", v, v)
        return self.z_mean + self.z_std * mean, self.z_std * np.sqrt(np.maximum(var, 0.0))

    def factor_error(self) -> float:
        """max |L Lᵀ − K(X, X) − σ²_n I| / (c + σ²_n): about 1e-10 for a consistent state (edited-file check)."""
        K = self.constant * matern52(self.X, self.X, self.length_scale)
        LLt = self.L @ self.L.T
        np.fill_diagonal(K, K.diagonal() + self.noise)
        return float(np.abs(LLt - K).max() / (self.constant + self.noise))
