"""Leave-one-out diagnosis of a multi-fidelity surrogate's discrepancy GPs, on its own training data.

    python bench/mf_discrepancy.py [--model porosurrogate/data/bearing_gp_mf.nc]
                                   [--high datasets/bearing_default_train.nc]

Per regressed QoI, in the latent variable z = T(y) at the high-level training samples:

- |δ|: the discrepancy z_hi − m_lo (the low level's posterior mean), median and the three largest;
- leave-one-out error of δ's GP, r_i = α_i / [K⁻¹]_ii (closed form, fitted hyperparameters),
  against that of a constant shift (ρ = 1, δ = mean of the other samples' discrepancies);
- root mean square of the leave-one-out z-scores r_i √[K⁻¹]_ii (1 = calibrated intervals).

Also the samples' force-balance residual where |δ| is largest.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from porosurrogate.snapshots.store import open_dataset  # noqa: E402
from porosurrogate.surrogate import Surrogate  # noqa: E402
from porosurrogate.surrogate import transforms as tf  # noqa: E402
from porosurrogate.surrogate.gp import REGRESSED, regressed_values  # noqa: E402


def leave_one_out(posterior) -> tuple[np.ndarray, np.ndarray]:
    """(errors, z-scores) of the GP's leave-one-out predictions of its own latent targets."""
    Kinv_diag = (np.linalg.inv(posterior.L) ** 2).sum(axis=0)  # diag of K⁻¹ = L⁻ᵀ L⁻¹
    r = posterior.alpha / Kinv_diag
    return posterior.z_std * r, r * np.sqrt(Kinv_diag)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=os.path.join(ROOT, "porosurrogate", "data", "bearing_gp_mf.nc"))
    ap.add_argument("--high", default=os.path.join(ROOT, "datasets", "bearing_default_train.nc"))
    args = ap.parse_args(argv)
    mf = Surrogate.load(args.model)
    high = open_dataset(args.high)
    ok = np.asarray(high["status"].values) == 0
    fb = np.asarray(high["force_balance_residual"].values, float)[ok]
    print(f"# {args.model} on {args.high}: {int(ok.sum())} converged high-level samples\n")
    print("| QoI | median abs δ | largest abs δ (force balance) | LOO co-kriging median / rms | "
          "LOO shift median / rms | LOO z rms |")
    print("|---|---|---|---|---|---|")
    for q in REGRESSED:
        z = tf.forward(mf.transforms_[q], regressed_values(high, q, ok))
        m_lo, _ = mf.low_.posteriors_[q].predict(mf.train_features(mf.features_[q]))
        d = z - m_lo
        top = np.argsort(-np.abs(d))[:3]
        err, zscore = leave_one_out(mf.posteriors_[q])
        shift = d - (d.sum() - d) / (d.size - 1)
        print(f"| {q} | {np.median(np.abs(d)):.4f} | "
              + ", ".join(f"{abs(d[i]):.3f} ({100 * fb[i]:.1f} %)" for i in top)
              + f" | {np.median(np.abs(err)):.4f} / {np.sqrt(np.mean(err ** 2)):.4f}"
              f" | {np.median(np.abs(shift)):.4f} / {np.sqrt(np.mean(shift ** 2)):.4f}"
              f" | {np.sqrt(np.mean(zscore ** 2)):.2f} |")
    print("\n# latent units (log: relative, logit: log-odds); rho per QoI: "
          + ", ".join(f"{q} {r:.3f}" for q, r in mf.rho_.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
