"""The full model's terms on a few sampled elements, at any width, in a local numbering.

A hyper-reduced model evaluates the bearing's own terms (``fom.problem.BiotCellTerm``,
``fom.film.FilmTerm``, ``fom.contact.ContactTerm``) and their ``local()`` kernels on a small
set of cells and lubricating-surface facets.  :func:`extract` copies, from a full
``BearingModel`` built at the reference width ``W_REF``, the quadrature data of those
elements (a dict of plain arrays, saved with the reduced model); :class:`SampledBearing`
rebuilds the term objects from them for a query (width, speed, kappa) without the mesh.

Width.  Every width is the same reference mesh mapped by Z = (w/2) zeta
(``fom.bearing_mesh``), i.e. the pure stretch X -> diag(1, 1, s) X with s = w / W_REF of
the reference model's coordinates.  Under it (exactly, the mesh being affine):
gradients of shape functions scale as diag(1, 1, 1/s) grad N, Hessians as D H D,
volume weights dx by s, quadrature points' z by s; the facets' covariant tangents a1, a2
have their z components scaled by s and everything derived from them (area, normal,
tangential gradients) is recomputed here.  What does not depend on the width: the rigid
rotation velocity (-Y, X, 0), hence the SUPG streamline length h_e = 2|v|/sum|v.grad N|
(v has no z component and the x, y components of the gradients are unchanged), the SUPG
tau, the rigid gap h0 (X, Y only) and the film's surface velocity (the lubricating facets
are ruled along z, their normals horizontal; checked against the full model at other
widths in tests/test_rom.py).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..fom.bearing import E_Y, LENGTH, BearingModel
from ..fom.contact import ContactTerm, PenaltyLaw
from ..fom.film import FilmTerm
from ..fom.problem import BiotCellTerm
from ..fom.scaling import Scales
from ..fom.space import MixedSpace
from ..params import BearingGeometry

W_REF = 2e-3  # reference width [m]: Z = zeta in units of L = 1 mm


def _scale_vec(a, s):
    """z component of the last axis times s (a copy)."""
    out = np.array(a, float)
    out[..., 2] *= s
    return out


def _scale_grad(a, s):
    """z component of the last axis divided by s (gradients, a copy)."""
    out = np.array(a, float)
    out[..., 2] /= s
    return out


def extract(model: BearingModel, cells, film_facets, contact_facets) -> dict:
    """Quadrature data (reference width) of the given cells, film facets (indices into
    ``model.film_surface``) and contact facets (indices into ``model.ls``)."""
    if abs(model.geometry.width - W_REF) > 1e-15:
        raise ValueError("extract needs a model built at the reference width W_REF")
    s = model.space
    c = np.asarray(cells, np.int64)
    out = {
        "cell_index": c,
        "cell_nodes2": s.basis_u.element_dofs.T[c].astype(np.int64),
        "cell_vertices": s.basis_p.element_dofs.T[c].astype(np.int64),
        "cell_dN2": s.dN2[c], "cell_hess2": s.hess2[c], "cell_N1": s.N1[c], "cell_dN1": s.dN1[c],
        "cell_dx": s.dx[c], "cell_xq": s.xq[c], "cell_vel": model.cells.vel[c],
        "cell_h_stream": model.h_stream[c], "cell_vnorm": model.vnorm[c],
        "prm": model.cells.prm.copy(),
    }
    for key, surf, idx, proj in (("film", model.film_surface, film_facets, model._film_proj_y),
                                 ("contact", model.ls, contact_facets, model._ls_proj_y)):
        f = np.asarray(idx, np.int64)
        out.update({
            f"{key}_index": f, f"{key}_nodes2": surf.nodes2[f].astype(np.int64),
            f"{key}_vertices": surf.vertices[f].astype(np.int64),
            f"{key}_a1": surf.a1[f], f"{key}_a2": surf.a2[f], f"{key}_xq": surf.xq[f],
            f"{key}_proj_y": proj[f],
        })
        if key == "film":
            out["film_vt"] = model.film.vt[f]
    sq = model.ls
    out.update({"tri_N2": sq.N2, "tri_dN2": sq.dN2, "tri_N1": sq.N1, "tri_wref": sq.wref,
                "n_nodes2": np.array(s.n_nodes2), "n_vertices": np.array(s.n_p)})
    return out


class SubSpace:
    """The ``MixedSpace`` interface the terms use, on a few cells in a local numbering:
    local state x_loc = [u at ``nodes2`` (interleaved), p at ``vertices``]."""

    split = MixedSpace.split

    def __init__(self, nodes2, vertices, e2, e1, dN2, hess2, N1, dN1, dx, xq):
        self.nodes2, self.vertices = nodes2, vertices
        self.n_nodes2 = nodes2.size
        self.n_u = 3 * nodes2.size
        self.n_p = vertices.size
        self.n = self.n_u + self.n_p
        self.basis_u = SimpleNamespace(element_dofs=np.ascontiguousarray(e2.T))
        self.basis_p = SimpleNamespace(element_dofs=np.ascontiguousarray(e1.T))
        udofs = (3 * e2[:, :, None] + np.arange(3)).reshape(-1, 30)
        self.cell_dofs = np.ascontiguousarray(np.hstack([udofs, self.n_u + e1]).astype(np.int64))
        self.dN2, self.hess2, self.N1, self.dN1 = dN2, hess2, N1, dN1
        self.dx, self.xq = dx, xq

    def global_dofs(self, n_u_global: int) -> np.ndarray:
        """Global DOF index of every local DOF."""
        return np.concatenate([(3 * self.nodes2[:, None] + np.arange(3)).ravel(), n_u_global + self.vertices])


def _sub_surface(data, key, space, local_node, local_vertex, s):
    """A ``SurfaceQuadrature``-like object of the sampled facets at stretch s, local numbering."""
    S = SimpleNamespace()
    S.space = space
    S.nodes2 = local_node[data[f"{key}_nodes2"]]
    S.vertices = local_vertex[data[f"{key}_vertices"]]
    S.udofs = (3 * S.nodes2[:, :, None] + np.arange(3)).reshape(-1, 18)
    S.pdofs = space.n_u + S.vertices
    S.N2, S.dN2, S.N1, S.wref = data["tri_N2"], data["tri_dN2"], data["tri_N1"], data["tri_wref"]
    S.a1, S.a2 = _scale_vec(data[f"{key}_a1"], s), _scale_vec(data[f"{key}_a2"], s)
    S.xq = _scale_vec(data[f"{key}_xq"], s)
    # geometry derived from a1, a2 as in fom.film.SurfaceQuadrature
    cr = np.cross(S.a1, S.a2)
    S.area2 = np.linalg.norm(cr, axis=1)
    S.normal = cr / S.area2[:, None]
    S.dA = S.wref[None, :] * S.area2[:, None]
    a1, a2 = S.a1, S.a2
    G = np.stack([np.stack([np.einsum("fi,fi->f", a1, a1), np.einsum("fi,fi->f", a1, a2)], -1),
                  np.stack([np.einsum("fi,fi->f", a2, a1), np.einsum("fi,fi->f", a2, a2)], -1)], -2)
    dN1 = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    coef = np.einsum("fij,cj->fci", np.linalg.inv(G), dN1)
    S.grad_t = coef[:, :, 0, None] * a1[:, None, :] + coef[:, :, 1, None] * a2[:, None, :]
    S.n_facets = S.nodes2.shape[0]
    # the methods of the full surface, bound to this object
    from ..fom.film import SurfaceQuadrature as SQ

    for name in ("subset", "displacement_at", "pressure_at", "gap", "deformed_area_vector"):
        setattr(S, name, getattr(SQ, name).__get__(S))
    return S


class SampledBearing:
    """The bearing's terms on the sampled elements of ``data`` at one width, with the
    attributes ``BearingModel.set_kappa`` / ``set_wall`` use (they are called unbound on it).

    ``cell_weights``, ``film_weights``, ``contact_weights``: per sampled element (0 skips
    an element in the kernels; cells kept for the QoIs or the error indicator only)."""

    @classmethod
    def at(cls, data: dict, material, interference: float, options, kappa: float, width: float,
           speed: float) -> "SampledBearing":
        """The sampled bearing of ``data`` at the parameter point (kappa [m^2], width [m],
        speed [rad/s]): ``material`` with that permeability, the geometry of that width and speed."""
        geometry = BearingGeometry(width=float(width), speed=float(speed), interference=float(interference))
        return cls(data, material.replace(kappa=float(kappa)), geometry, options, float(width))

    def __init__(self, data: dict, material, geometry, options, width: float):
        self.material, self.geometry, self.options = material, geometry, options
        s = float(width) / W_REF
        self.stretch = s
        e2, e1 = data["cell_nodes2"], data["cell_vertices"]
        nodes2 = np.unique(np.concatenate([e2.ravel(), data["film_nodes2"].ravel(), data["contact_nodes2"].ravel()]))
        verts = np.unique(np.concatenate([e1.ravel(), data["film_vertices"].ravel(),
                                          data["contact_vertices"].ravel()]))
        local_node = np.full(int(np.ravel(data["n_nodes2"])[0]), -1, np.int64)
        local_node[nodes2] = np.arange(nodes2.size)
        local_vertex = np.full(int(np.ravel(data["n_vertices"])[0]), -1, np.int64)
        local_vertex[verts] = np.arange(verts.size)
        D = np.array([1.0, 1.0, 1.0 / s])
        self.space = sp = SubSpace(
            nodes2, verts, local_node[e2], local_vertex[e1],
            np.ascontiguousarray(_scale_grad(data["cell_dN2"], s)),
            np.ascontiguousarray(data["cell_hess2"] * D[:, None] * D[None, :]),
            np.ascontiguousarray(data["cell_N1"]), np.ascontiguousarray(_scale_grad(data["cell_dN1"], s)),
            np.ascontiguousarray(data["cell_dx"] * s), np.ascontiguousarray(_scale_vec(data["cell_xq"], s)))
        self.scales = sc = Scales(length=LENGTH, stress=material.shear_modulus, time=1.0 / geometry.speed)
        mu, lam = sc.moduli(material)
        self.storage = sc.storage(material)
        self.cells = BiotCellTerm(sp, mu, lam, material.alpha, sc.mobility(material))
        self.cells.prm[:] = data["prm"]
        self.cells.vel = np.ascontiguousarray(data["cell_vel"])
        self.h_stream = np.asarray(data["cell_h_stream"], float)
        self.vnorm = np.asarray(data["cell_vnorm"], float)
        self.ro = geometry.outer_radius / LENGTH
        self.delta_target = geometry.interference / LENGTH
        self.law = PenaltyLaw(options.contact, LENGTH, sc.stress)
        cs = _sub_surface(data, "contact", sp, local_node, local_vertex, s)
        self.contact_surface = cs
        self._ls_proj_y = np.asarray(data["contact_proj_y"], float)
        self.contact = ContactTerm(cs, self.law, E_Y, np.zeros_like(self._ls_proj_y))
        fs_ = _sub_surface(data, "film", sp, local_node, local_vertex, s)
        self.film_surface = fs_
        self._film_proj_y = np.asarray(data["film_proj_y"], float)
        cond = sc.stress * sc.time / (12.0 * material.viscosity)  # as BearingModel: c = G T / (12 eta)
        self.film = FilmTerm(fs_, cond, np.asarray(data["film_vt"], float), E_Y, np.zeros_like(self._film_proj_y),
                             options.film_eps / LENGTH, fs=1.0)
        self.terms = {"cells": self.cells, "film": self.film, "contact": self.contact}
        self.kappa = None
        BearingModel.set_kappa(self, material.kappa)
        BearingModel.set_wall(self, self.delta_target)

    def set_kappa(self, kappa: float):
        BearingModel.set_kappa(self, kappa)

    def local_dofs(self, name: str) -> np.ndarray:
        """(n_el, n_loc) local DOFs of a term's sampled elements."""
        t = self.terms[name]
        return t.dofs if name != "cells" else self.space.cell_dofs
