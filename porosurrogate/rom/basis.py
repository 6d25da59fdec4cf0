"""POD bases of the bearing state: thin SVDs of the displacement and pressure blocks.

The state is the full model's nondimensional unknown vector x = [u/L (3 N2, interleaved),
p/G (N1)] (``fom.space.MixedSpace``), so the two blocks are already on comparable scales;
each block gets its own basis (V = blockdiag(V_u, V_p)).  The snapshots are not centred:
the homogeneous Dirichlet conditions of the bearing then hold for every mode (a mode is a
combination of snapshots, which vanish on the constrained DOFs).
"""

from __future__ import annotations

import numpy as np

from ..params import ParameterError


def states_from_dataset(ds, indices, length: float, stress: float) -> np.ndarray:
    """(n, len(indices)) nondimensional states [u/L raveled, p/G] of the dataset's samples."""
    u = np.asarray(ds["u"].values[indices], float)  # (s, N2, 3) [m]
    p = np.asarray(ds["p"].values[indices], float)  # (s, N1) [Pa]
    return np.ascontiguousarray(np.hstack([u.reshape(len(indices), -1) / length, p / stress]).T)


def band_weights(n_u: int, band_nodes: np.ndarray, band_weight: float) -> np.ndarray:
    """(n_u,) row weights of the displacement block's POD inner product: ``band_weight`` on the
    three components of the contact band's nodes ``band_nodes``, 1 elsewhere."""
    w = np.ones(n_u)
    w[(3 * np.asarray(band_nodes)[:, None] + np.arange(3)).ravel()] = band_weight
    return w


def truncation_size(s: np.ndarray, tol: float) -> int:
    """Smallest r with sum_{i>=r} s_i^2 <= tol * sum s_i^2 (energy left out at most ``tol``)."""
    e = np.asarray(s, float) ** 2
    total = e.sum()
    if total == 0.0:
        return 0
    tail = total - np.cumsum(e)  # tail[r-1] = energy beyond the first r modes
    return int(min(np.searchsorted(-tail, -tol * total) + 1, e.size))


def pod(block: np.ndarray, tol: float | None = None, size: int | None = None):
    """Modes (n, r) and all singular values of a snapshot block (n, s).

    Exactly one of ``tol`` (energy fraction left out) or ``size`` (number of modes)."""
    if (tol is None) == (size is None):
        raise ParameterError("POD: give exactly one of tol or size")
    U, s, _ = np.linalg.svd(block, full_matrices=False)
    if size is None:
        if not (np.isfinite(tol) and 0.0 < tol < 1.0):
            raise ParameterError(f"tol = {tol} is out of range: allowed (0, 1)")
        r = truncation_size(s, tol)
    else:
        r = int(size)
        if r < 1 or r > s.size:
            raise ParameterError(f"size = {size} is out of range: allowed 1 ... {s.size} (the number of snapshots)")
    r = max(1, min(r, int((s > s[0] * 1e-13).sum())))  # never a mode of round-off
    return np.ascontiguousarray(U[:, :r]), s


def projection_error(V: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Relative L2 (Euclidean) error of the orthogonal projection of each column of X onto span V."""
    P = V @ (V.T @ X)
    n = np.linalg.norm(X, axis=0)
    return np.linalg.norm(X - P, axis=0) / np.where(n > 0, n, 1.0)
