"""Meshes of the bearing: an 80 deg ring sector, half the width, from one reference mesh.

Reference (parametric) coordinates (theta, r, zeta): theta in [-Theta/2, Theta/2]
(radians, theta = 0 at the contact, measured from +y towards +x), r in
[R_i, R_o], zeta in [0, 1] (0 = symmetry plane, 1 = side wall).  A structured
grid of hexahedra, each split into six tetrahedra, is mapped to

    X = r sin(theta),  Y = r cos(theta),  Z = (w/2) zeta,

so every width has the same topology, DOF numbering and boundary tags (what POD
needs).  The wall is the plane y = R_o - delta, tangent to the ring at theta = 0.

Grading (where the pressure has boundary layers): in theta toward the contact
(uniform cells over |theta| <= theta_f, then geometric growth to the cuts),
in r geometrically toward the lubricating surface r = R_o (where the surface open
to the bath has a drainage boundary layer of thickness ~ sqrt(c_v L/U)) with a halved
cell at the backing surface (the stress integral of the force balance), in zeta toward the side wall.

Named boundaries (facet indices): ``backing`` (r = R_i), ``lubricating``
(r = R_o), ``symmetry`` (zeta = 0), ``side`` (zeta = 1), ``inflow``
(theta = +Theta/2, where material enters for Omega > 0 about +z) and
``outflow`` (theta = -Theta/2).

Coordinates of the returned ``MeshTet`` are in units of ``length`` (1 mm by
default: the bearing's nondimensional length scale).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from skfem import MeshTet

from ..params import BearingGeometry, check_mesh_level
from .mesh import graded_points

# per level: (cells over the fine zone on each side, cells from the fine zone to each cut,
#             cells through the thickness, cells across the half width,
#             half-angle of the fine zone [deg], thickness end-cell ratio, width end-cell ratio)
LEVELS = {
    "coarse": (5, 4, 6, 5, 4.0, 12.0, 20.0),
    "default": (10, 6, 9, 8, 4.0, 30.0, 40.0),
    "fine": (14, 8, 12, 11, 4.0, 45.0, 60.0),
}


def theta_points(level: str, sector_deg: float = 80.0) -> np.ndarray:
    """Graded angles [rad] from -sector/2 to +sector/2, uniform over the fine zone."""
    n_fine, n_out, _, _, fine_deg, _, _ = LEVELS[level]
    half = np.deg2rad(sector_deg / 2.0)
    tf = min(np.deg2rad(fine_deg), 0.5 * half)
    dfine = tf / n_fine
    # geometric growth from the fine cell size dfine to the cut in n_out cells
    span = half - tf
    # solve dfine * (q + q^2 + ... + q^n) = span for the growth factor q
    lo, hi = 1.0, 10.0
    for _ in range(200):
        q = 0.5 * (lo + hi)
        s = dfine * q * (q**n_out - 1.0) / (q - 1.0)
        lo, hi = (q, hi) if s < span else (lo, q)
    cells = dfine * q ** np.arange(1, n_out + 1)
    cells *= span / cells.sum()
    pos = np.concatenate([np.linspace(0.0, tf, n_fine + 1), tf + np.cumsum(cells)])
    return np.concatenate([-pos[::-1], pos[1:]])


def _two_sided(n: int, ratio: float) -> np.ndarray:
    """n + 1 points on [0, 1]: geometric cells shrinking toward 1 (largest/smallest = ratio),
    with the cell at 0 cut to 0.35 of its neighbour (the backing surface carries the stress integral of the
    force-balance check and the clamped/free corner with the side wall)."""
    if n < 3:
        return graded_points(n, ratio)
    q = ratio ** (1.0 / (n - 2))
    h = np.concatenate([[0.35 * q ** (n - 2)], q ** np.arange(n - 1)[::-1]])
    return np.concatenate([[0.0], np.cumsum(h) / h.sum()])


def _parametric(level: str, geometry: BearingGeometry, length: float):
    _, _, n_r, n_z, _, r_ratio, z_ratio = LEVELS[level]
    th = theta_points(level, geometry.sector_deg)
    r = (geometry.inner_radius + geometry.thickness * _two_sided(n_r, r_ratio)) / length
    z = graded_points(n_z, z_ratio)
    m = MeshTet.init_tensor(th, r, z)
    ri, ro = geometry.inner_radius / length, geometry.outer_radius / length
    half = np.deg2rad(geometry.sector_deg / 2.0)
    tol_r = 1e-9 * ro
    m = m.with_boundaries(
        {
            "backing": lambda x: np.abs(x[1] - ri) < tol_r,
            "lubricating": lambda x: np.abs(x[1] - ro) < tol_r,
            "symmetry": lambda x: np.abs(x[2]) < 1e-12,
            "side": lambda x: np.abs(x[2] - 1.0) < 1e-12,
            "inflow": lambda x: np.abs(x[0] - half) < 1e-12,
            "outflow": lambda x: np.abs(x[0] + half) < 1e-12,
        }
    )
    return m


def map_points(param: np.ndarray, half_width: float) -> np.ndarray:
    """(3, N) parametric (theta, r, zeta) -> physical (X, Y, Z) with Z = half_width * zeta."""
    th, r, z = param
    return np.array([r * np.sin(th), r * np.cos(th), half_width * z])


def bearing_mesh(level: str, geometry: BearingGeometry, length: float = 1e-3) -> MeshTet:
    """The tetrahedral half-width ring-sector mesh of ``level`` in units of ``length`` [m].

    The parametric mesh is attached as attribute-free data: ``reference_param``
    (3, N) can be recomputed with :func:`parametric_points`.
    """
    check_mesh_level(level)
    m0 = _parametric(level, geometry, length)
    p = map_points(m0.p, 0.5 * geometry.width / length)
    return dataclasses.replace(m0, doflocs=p)


def parametric_points(level: str, geometry: BearingGeometry, length: float = 1e-3) -> np.ndarray:
    """(3, N) parametric vertex coordinates (theta [rad], r [length], zeta [-])."""
    return _parametric(level, geometry, length).p


def reference_mesh(level: str, geometry: BearingGeometry | None = None):
    """Width-independent reference mesh (points (N, 3), tets (E, 4)).

    points[:, 0:2] are X, Y in metres; points[:, 2] is zeta in [0, 1]
    (Z = (w/2) zeta for a bearing of width w).  Vertex numbering equals that of
    every solve on this level, and the first N entries of the P2 node numbering.
    """
    g = geometry or BearingGeometry()
    m0 = _parametric(level, g, 1e-3)
    p = map_points(m0.p, 1.0)
    pts = np.column_stack([p[0] * 1e-3, p[1] * 1e-3, p[2]])
    return pts, m0.t.T.copy()
