"""Meshes of the confined-compression cube (nondimensional: side 1)."""

from __future__ import annotations

import numpy as np
from skfem import MeshTet

# (n_xy, n_z, end-cell ratio) per level: cells across, cells through the height,
# ratio of the largest to the smallest cell through the height
CUBE_LEVELS = {"coarse": (1, 8, 8.0), "default": (2, 20, 12.0), "fine": (3, 40, 12.0)}


def graded_points(n: int, ratio: float) -> np.ndarray:
    """n + 1 points on [0, 1], geometric cells, the smallest at 1 (largest / smallest = ratio)."""
    if n == 1 or ratio == 1.0:
        return np.linspace(0.0, 1.0, n + 1)
    q = ratio ** (1.0 / (n - 1))
    h = q ** np.arange(n)[::-1]
    return np.concatenate([[0.0], np.cumsum(h) / h.sum()])


def cube_mesh(level="default") -> MeshTet:
    """Unit cube of tetrahedra, graded toward the drained top (z = 1).

    ``level`` is a name of ``CUBE_LEVELS`` or a tuple (n_xy, n_z, ratio).

    The confined-compression solution depends on z only, so one or two cells
    across suffice; boundaries: bottom, top, sides (x=0, x=1, y=0, y=1).
    """
    n_xy, n_z, ratio = CUBE_LEVELS[level] if isinstance(level, str) else level
    xy = np.linspace(0.0, 1.0, n_xy + 1)
    z = graded_points(n_z, ratio)
    m = MeshTet.init_tensor(xy, xy, z)
    tol = 1e-9
    return m.with_boundaries(
        {
            "bottom": lambda x: np.abs(x[2]) < tol,
            "top": lambda x: np.abs(x[2] - 1.0) < tol,
            "xmin": lambda x: np.abs(x[0]) < tol,
            "xmax": lambda x: np.abs(x[0] - 1.0) < tol,
            "ymin": lambda x: np.abs(x[1]) < tol,
            "ymax": lambda x: np.abs(x[1] - 1.0) < tol,
        }
    )
