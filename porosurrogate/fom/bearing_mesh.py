"""Meshes of the bearing: an 80 deg ring sector, half the width, from one reference mesh.

Reference (parametric) coordinates (theta, r, zeta): theta in [-Theta/2, Theta/2]
(radians, theta = 0 at the contact, measured from +y towards +x), r in
[R_i, R_o], zeta in [0, 1] (0 = symmetry plane, 1 = side wall).  A structured
grid of hexahedra, each split into six tetrahedra, is mapped to

    X = r sin(theta),  Y = r cos(theta),  Z = (w/2) zeta,

so every width has the same topology, DOF numbering and boundary tags (what POD
needs).  The wall is the plane y = R_o - delta, tangent to the ring at theta = 0.

Grading (where the fields have layers): in theta a size function (``theta_points``) with
the smallest cells over the contact-edge bands (the film's inlet and outlet wedges), capped
inside the contact, growing linearly away from them and shrinking again toward each sector
cut: the outflow cut, where the clamp u = 0 meets material that lost fluid in the contact,
needs cells of about a degree (one 14-21 deg end cell there made a spurious suction layer
that carried up to 60 % of the net backing-surface fluid load, docs/theory.md); in r
geometrically toward the lubricating surface r = R_o (where the surface open to the bath has
a drainage boundary layer of thickness ~ sqrt(c_v L/U)) and, from ``backing_cell`` at the
backing surface, geometrically away from it (``_radial_points``: the clamped, impermeable
backing surface carries the backing-surface loads and the stress integral of the force
balance, and their fluid/solid split needs the grading), in zeta toward the side wall.

Named boundaries (facet indices): ``backing`` (r = R_i), ``lubricating``
(r = R_o), ``symmetry`` (zeta = 0), ``side`` (zeta = 1), ``inflow``
(theta = +Theta/2, where material enters for Omega > 0 about +z) and
``outflow`` (theta = -Theta/2).

Coordinates of the returned ``MeshTet`` are in units of ``length`` (1 mm by
default: the bearing's nondimensional length scale).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from skfem import MeshTet

from ..params import BearingGeometry, check_mesh_level
from .mesh import graded_points



class Level(NamedTuple):
    """Resolution of one mesh level (angles in degrees)."""

    edge_deg: float  # theta cell size over the contact-edge bands (inlet and outlet wedges)
    contact_deg: float  # largest theta cell inside the contact
    outflow_growth: float  # downstream of the edges (theta < 0) the cell size grows by ~ this x the distance
    inflow_growth: float  # the same upstream (theta > 0)
    outflow_cell_deg: float  # theta cell size reached at the outflow cut theta = -sector/2
    inflow_cell_deg: float  # theta cell size reached at the inflow cut theta = +sector/2
    n_r: int  # cells of the grading toward the lubricating surface (the largest, at the backing
    # surface, is itself graded from backing_cell)
    r_ratio: float  # largest / smallest of them (smallest at the lubricating surface)
    n_z: int  # cells across the half width
    z_ratio: float  # largest / smallest of them (smallest at the side wall)
    backing_cell: float  # r cell at the backing surface [fraction of the thickness]


BACKING_GROWTH = 1.6  # ratio of neighbouring r cells away from the backing surface

# default grows more slowly downstream, where the backing-surface load has its tail.  Its r cells shrink 30-fold
# toward the lubricating surface (39 um there) and its zeta cells 20-fold toward the side wall: against fine at
# kappa = 1e-15 every load is within 2.7 % (solid BS, the least converged; 3.5 % and 5.2 % for solid BS / solid
# LS with ratios 12 and 40 at the same 100 773 DOFs), docs/theory.md, section Bearing
# Every level ends at the outflow cut with a 0.25 deg target (first cell ~0.3 deg): with the 1 deg target of
# sessions 5-13 (first cell 1.35 deg on coarse) the clamped, impermeable cut carried a sign-alternating vertex
# pressure at low mobility that could exceed the contact's peak (docs/theory.md, "Grading in theta").
LEVELS = {
    "coarse": Level(0.2, 0.8, 0.6, 0.6, 0.25, 8.0, 6, 12.0, 5, 20.0, 0.05),
    "default": Level(0.1, 0.4, 0.25, 0.4, 0.25, 8.0, 6, 30.0, 8, 20.0, 0.05),
    "fine": Level(0.07, 0.3, 0.3, 0.3, 0.25, 5.0, 9, 30.0, 11, 60.0, 0.04),
}


def contact_edge_band(geometry: BearingGeometry) -> tuple[float, float]:
    """Angles [deg] between which the rigid gap (R_o - delta) - R_o cos(theta) of the undeformed ring
    rises from 0 (the rigid contact edge) to delta/10: the inlet and outlet wedges of the film."""
    ro, d = geometry.outer_radius, geometry.interference
    return tuple(float(np.rad2deg(np.arccos(1.0 - (d + g) / ro))) for g in (0.0, 0.1 * d))


def _side(t: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Points on [t[0], t[-1]] [deg] whose cells follow the cell size h(t) [deg] sampled on the
    fine grid t: equal integrals of 1/h per cell, the count rounded."""
    n_of_t = np.concatenate([[0.0], np.cumsum(np.diff(t) / (0.5 * (h[1:] + h[:-1])))])
    n = max(1, int(round(n_of_t[-1])))
    return np.interp(np.linspace(0.0, n_of_t[-1], n + 1), n_of_t, t)


def theta_points(level: str, geometry: BearingGeometry | None = None) -> np.ndarray:
    """Graded angles [rad] from -sector/2 (outflow cut) to +sector/2 (inflow cut), with a vertex at 0.

    Cell size h(|theta|) = min(edge + growth dist(|theta|, edge band), cut + growth dist(theta, cut)),
    with the growth of each side (``outflow_growth`` for theta < 0, ``inflow_growth`` for theta > 0),
    and at most ``contact_deg`` inside the contact: the film's inlet and outlet wedges (where
    the gap opens from ~1 um to 10 um within ~0.1 deg and the penalty and the film hand the
    load over) get the smallest cells, the sector cuts about a degree on the outflow side (the
    clamp u = 0 meets material that lost or gained fluid in the contact; a 14-21 deg end cell
    there made a spurious pressure layer carrying up to 60 % of the net backing-surface fluid
    load, docs/theory.md)."""
    g = geometry or BearingGeometry()
    lv = LEVELS[level]
    half = g.sector_deg / 2.0
    lo, hi = contact_edge_band(g)
    t = np.linspace(0.0, half, 40001)

    def side(growth, cut_deg):
        near_edges = lv.edge_deg + growth * (np.maximum(lo - t, 0.0) + np.maximum(t - hi, 0.0))
        near_edges = np.where(t < lo, np.minimum(near_edges, lv.contact_deg), near_edges)
        return _side(t, np.minimum(near_edges, cut_deg + growth * (half - t)))

    outflow = side(lv.outflow_growth, lv.outflow_cell_deg)
    inflow = side(lv.inflow_growth, lv.inflow_cell_deg)
    return np.deg2rad(np.concatenate([-outflow[::-1], inflow[1:]]))


def _radial_points(lv: Level) -> np.ndarray:
    """Points on [0, 1] (0 = backing surface, 1 = lubricating surface): n_r - 1 geometric cells
    shrinking toward 1 (largest / smallest = r_ratio), and in place of the largest (at 0) cells
    growing by BACKING_GROWTH from ``backing_cell``.

    The backing surface is clamped and impermeable; at low kappa the layer is nearly undrained
    (incompressible), so the normal strain vanishes there and the normal traction passes from the
    solid to the pore pressure over a layer the grading must resolve.  Measured on coarse at
    kappa = 1e-15 (w = 3.5 mm): the fluid/solid backing-surface load was 0.121/0.032 N with one
    thin cell (0.06 x the next) and ranged over 0.11-0.22 N of fluid load as that cell's size
    varied, while this grading converges: 0.118/0.034, 0.111/0.038, 0.109/0.039, 0.108/0.039 N
    for backing cells of 0.1, 0.05, 0.025 and 0.0125 of the thickness (docs/theory.md)."""
    h = np.diff(graded_points(lv.n_r - 1, lv.r_ratio))
    largest = h[0]
    m = max(1, int(round(np.log1p(largest * (BACKING_GROWTH - 1.0) / lv.backing_cell) / np.log(BACKING_GROWTH))))
    inner = BACKING_GROWTH ** np.arange(m)
    inner *= largest / inner.sum()
    return np.concatenate([[0.0], np.cumsum(np.concatenate([inner, h[1:]]))])


def _parametric(level: str, geometry: BearingGeometry, length: float):
    lv = LEVELS[level]
    th = theta_points(level, geometry)
    r = (geometry.inner_radius + geometry.thickness * _radial_points(lv)) / length
    z = graded_points(lv.n_z, lv.z_ratio)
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


def parametric_coordinates(X: np.ndarray, half_width: float) -> np.ndarray:
    """Inverse of ``map_points``: (3, N) physical (X, Y, Z) -> (theta, r, zeta)."""
    return np.array([np.arctan2(X[0], X[1]), np.hypot(X[0], X[1]), X[2] / half_width])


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
