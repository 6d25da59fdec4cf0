"""Two-level multi-fidelity surrogate: autoregressive co-kriging in the recursive form.

For each QoI, in the latent variable z = T(y) of the low-fidelity model (the same transform
on both levels),

    z_hi(x) = ρ · z_lo(x) + δ(x),

with z_lo the low-fidelity GP (``Surrogate`` fitted on the cheap level) and δ an
independent GP of the same kernel family fitted on the residuals z_hi(x_h) − ρ m_lo(x_h)
at the high-fidelity samples x_h (Kennedy & O'Hagan 2000; the recursive, nested-design-free
form of Le Gratiet & Garnier 2014: the low level enters through its posterior mean m_lo).
ρ (with a constant mean of δ) is the generalised-least-squares estimate under δ's covariance,
alternated with refitting δ's hyperparameters (two rounds, from the ordinary least-squares
slope; ρ kept in [−3, 3]). The
predictive latent Gaussian is

    m = ρ m_lo(x) + m_δ(x),     s² = ρ² s_lo²(x) + s_δ²(x),

so the intervals carry the low level's uncertainty; it is mapped back exactly as the
single-fidelity model's (``transforms.predictive``).  The answers are calibrated to the high
level (``mesh_level_``).
"""

from __future__ import annotations

import numpy as np

from ..params import ParameterError
from . import transforms as tf
from .gp import PARAMETERS, REGRESSED, Surrogate, regressed_values

RHO_BOUNDS = (-3.0, 3.0)
GLS_ROUNDS = 2


class MultiFidelitySurrogate(Surrogate):
    """Co-kriging surrogate of the bearing QoIs from a cheap and an accurate mesh level.

    ``fit(low, high)`` takes two campaign datasets (e.g. coarse and default); the rest of the
    API (``predict``, ``extrapolation``, ``save``, ``load``) is the single-fidelity one."""

    kind = "gp-mf"

    def fit(self, low, high) -> "MultiFidelitySurrogate":
        from tqdm import tqdm

        from .gp import fit_gp, fitted_posterior

        self.low_ = Surrogate(features=self.features, restarts=self.restarts, seed=self.seed,
                              verbose=self.verbose).fit(low)
        lo = self.low_
        status = np.asarray(high["status"].values)
        ok = status == 0
        if ok.sum() < 4:
            raise ParameterError(f"high-fidelity dataset has {int(ok.sum())} converged samples: at least 4 are needed")
        self.bounds_ = lo.bounds_
        raw = {p: np.asarray(high[p].values, float) for p in PARAMETERS}
        self.train_inputs_ = {p: raw[p][ok] for p in PARAMETERS}
        self.failed_inputs_ = {p: np.concatenate([lo.failed_inputs_[p], raw[p][status == 1]]) for p in PARAMETERS}
        self.features_ = dict(lo.features_)
        self.peak_gate_ = None
        if lo.peak_gate_:  # δ of a gated peak pressure takes the features of its dominant (backing) branch
            self.features_["peak_pressure"] = lo.peak_gate_.features["backing"]
        self.mesh_level_ = str(high.attrs.get("mesh_level", "unknown"))
        self.fom_source_sha256_ = str(high.attrs.get("fom_source_sha256", "unrecorded"))
        self.units_ = dict(lo.units_)
        self.transforms_ = dict(lo.transforms_)
        self.train_outputs_, self.posteriors_, self.rho_, self.log_marginal_likelihood_ = {}, {}, {}, {}
        self.variance_scale_ = {}
        for i, q in enumerate(tqdm(REGRESSED, desc="train-gp (high)", unit="qoi", disable=not self.verbose)):
            y = regressed_values(high, q, ok)
            z = tf.forward(self.transforms_[q], y)
            if not np.all(np.isfinite(z)):
                raise ParameterError(f"high-fidelity QoI {q} has values outside the low level's {self.transforms_[q]} "
                                     "transform (or non-finite values)")
            X = self.train_features(self.features_[q])
            m_lo = lo.latent(*(self.train_inputs_[p] for p in PARAMETERS), [q], std=False)[q][0]

            # (rho, mean) by generalised least squares under the residual GP's covariance, which is
            # refitted after each update (Le Gratiet & Garnier's universal co-kriging estimate)
            A = np.column_stack([m_lo, np.ones_like(m_lo)])
            rho = float(np.linalg.lstsq(A, z, rcond=None)[0][0])
            for _ in range(GLS_ROUNDS):
                K = fit_gp(X, z - rho * m_lo, 0, self.seed + i).kernel_(X) + 1e-10 * np.eye(z.size)
                WA = np.linalg.solve(K, A)
                rho = float(np.linalg.solve(A.T @ WA, WA.T @ z)[0])
            rho = float(np.clip(rho, *RHO_BOUNDS))
            gpr = fit_gp(X, z - rho * m_lo, self.restarts, self.seed + i)
            self.rho_[q] = rho
            self.train_outputs_[q] = y
            self.log_marginal_likelihood_[q] = float(gpr.log_marginal_likelihood_value_)
            self.posteriors_[q], self.variance_scale_[q] = fitted_posterior(gpr, X)
        return self

    @property
    def low_mesh_level_(self) -> str:
        """The mesh level of the low-fidelity data."""
        return self.low_.mesh_level_

    def _design_points(self) -> tuple[dict, dict]:
        lo = self.low_
        return ({p: np.concatenate([lo.train_inputs_[p], self.train_inputs_[p]]) for p in PARAMETERS},
                self.failed_inputs_)

    def latent(self, kappa, width, speed, qois=None, std: bool = True) -> dict:
        """{qoi: (m, s)}: ρ m_lo + m_δ and √(ρ² s_lo² + s_δ²) per point (s None without ``std``)."""
        self._check_fitted()
        lo = self.low_.latent(kappa, width, speed, qois, std)
        hi = Surrogate.latent(self, kappa, width, speed, qois, std)
        out = {}
        for q, (m_l, s_l) in lo.items():
            m_d, s_d = hi[q]
            r = self.rho_[q]
            out[q] = (r * m_l + m_d, np.sqrt((r * s_l) ** 2 + s_d ** 2) if std else None)
        return out
