"""Transfer of a bearing state between mesh levels (nested iteration).

Every level is a structured (theta, r, zeta) grid of hexahedra split into tetrahedra
(``bearing_mesh``), so a point is located by a binary search per parametric axis and a
barycentric test among the six tetrahedra of its hexahedron (robust where the target's
curved surfaces lie outside the source's faceted ones).  The fields are then evaluated with
the source's own P2 (u) and P1 (p) bases on that physical tetrahedron, at the target's P2
nodes and vertices; a target point up to a chord sagitta outside the source polyhedron gets
the polynomial of its tetrahedron extrapolated.  The result starts Newton on the target
level; it is an interpolant, not a projection.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from skfem import CellBasis, ElementTetP1, ElementTetP2

from .bearing_mesh import parametric_coordinates, parametric_points


def _finder(model):
    """element_finder(x, y, z) (model length units) for the model's mesh: the tetrahedron containing the point
    in parametric coordinates (a tensor grid of hexahedra, six tetrahedra each)."""
    length = model.scales.length
    p = parametric_points(model.level, model.geometry, length)
    t = model.mesh.t
    half_width = 0.5 * model.geometry.width / length
    axes = [np.unique(p[i]) for i in range(3)]
    n = [a.size - 1 for a in axes]

    def hexes(q):
        idx = [np.clip(np.searchsorted(a, c) - 1, 0, k - 1) for a, c, k in zip(axes, q, n)]
        return (idx[0] * n[1] + idx[1]) * n[2] + idx[2]

    per_hex = np.argsort(hexes(p[:, t].mean(axis=1)), kind="stable").reshape(-1, 6)
    v0 = p[:, t[0]]
    edges = np.stack([p[:, t[k]] - v0 for k in (1, 2, 3)], axis=-1)  # (3, E, 3): edge vectors as columns
    inv = np.linalg.inv(edges.transpose(1, 0, 2))  # (E, 3, 3)
    lo, hi = p.min(axis=1)[:, None], p.max(axis=1)[:, None]

    def find(x, y, z):
        q = np.clip(parametric_coordinates(np.array([x, y, z], float), half_width), lo, hi)
        cand = per_hex[hexes(q)]  # (N, 6)
        lam = np.einsum("ncij,jnc->nci", inv[cand], q[:, :, None] - v0[:, cand])
        worst = np.minimum(1.0 - lam.sum(-1), lam.min(-1))
        return cand[np.arange(cand.shape[0]), np.argmax(worst, axis=1)]

    return find


def prolongate(x_from: np.ndarray, model_from, model_to) -> np.ndarray:
    """The state x_from of ``model_from`` interpolated onto ``model_to`` (same material and
    geometry, another mesh level); constrained DOFs of the target are left to its solve."""
    find = _finder(model_from)
    mesh = dataclasses.replace(model_from.mesh)  # a copy that locates points by `find`
    mesh.element_finder = lambda mapping=None: find
    b2 = CellBasis(mesh, ElementTetP2(), intorder=1)
    b1 = CellBasis(mesh, ElementTetP1(), intorder=1)
    u, p = model_from.space.split(x_from)
    u_to = b2.probes(model_to.space.nodes2_coordinates().T) @ u
    p_to = b1.probes(model_to.mesh.p) @ p
    return np.concatenate([u_to.ravel(), p_to])
