"""Reynolds thin film on the lubricating surface (DESIGN.md sections 2 and 7).

Everything here is nondimensional with the bearing's scales (``scaling.Scales``:
length L, stress G, time T): lengths in L, pressures in G, fluid rows in L^3/T.

Surface quadrature
------------------
:class:`SurfaceQuadrature` holds, for a set of boundary facets (flat triangles
of the affine tetrahedral mesh), the six P2 nodes and three P1 vertices of each
facet (oriented so that X,xi x X,eta points out of the body), a triangle
quadrature, the P2 / P1 shape values, the reference area element and the
tangential gradients of the P1 functions.  Film and contact terms are
vectorised over facets x quadrature points and follow the ``Problem`` term
protocol: ``dofs`` (F, n_loc) and ``local(x, elements, weights, want_matrix)``,
so a hyper-reduced model evaluates them on a weighted facet subset.

Gap
---
At a facet quadrature point X_q the gap to the rigid plane wall with unit normal
d (pointing from the body to the wall) is

    h = h0_q - d . u(X_q),

where h0_q is supplied by the caller (the bearing projects X_q onto the exact
circle r = R_o, so the facet sagitta does not enter the gap).

Film (Reynolds) term
--------------------
Film pressure = pore pressure trace (p_L = p).  Steady film mass conservation
div_t Q_f = q . n with Q_f = -h_f^3/(12 eta) grad_t p + (U h_f / 2) t and the
Darcy flux q . n leaving the body gives, added to the pressure rows of the body
(q . n enters the body's weak form as a boundary term),

    R_p[phi] = fs * int_LS ( c h_f^3 grad_t p . grad_t phi  -  (h_f/2) v_t . grad_t phi ) dA,

with c = G T / (12 eta) (nondimensional conductance coefficient), v_t the
surface (material) velocity projected on the facet plane (v = U t), and the
smoothed positive film thickness h_f = (h + sqrt(h^2 + eps^2)) / 2, so trial
iterates with h < 0 never give a negative (anti-diffusive) conductance.  The
film equation is posed on the reference lubricating surface (Lagrangian
surface coordinates); the deformation enters through h.

The film pressure also loads the body: the traction -p n on the deformed
surface, with n da = (x,xi x x,eta) dxi deta (Nanson, exact for the P2
surface), adds to the momentum rows

    R_u[v] = int_LS p (x,xi x x,eta) . v dxi deta.

Both contributions are differentiated consistently (elastohydrodynamic
coupling through h and through n da).
"""

from __future__ import annotations

import numpy as np
from skfem.quadrature import get_quadrature
from skfem.refdom import RefTri

# Levi-Civita symbol
EPS3 = np.zeros((3, 3, 3))
EPS3[0, 1, 2] = EPS3[1, 2, 0] = EPS3[2, 0, 1] = 1.0
EPS3[0, 2, 1] = EPS3[2, 1, 0] = EPS3[1, 0, 2] = -1.0


def p2_triangle(xi: np.ndarray):
    """P2 Lagrange values (Q, 6) and parametric gradients (Q, 6, 2) on the reference triangle.

    Node order: vertices 0, 1, 2 at (0,0), (1,0), (0,1), then edge midpoints
    (0-1), (1-2), (2-0)."""
    s, t = xi
    L = np.array([1.0 - s - t, s, t])  # (3, Q)
    dL = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])  # (3, 2)
    N = np.empty((xi.shape[1], 6))
    dN = np.empty((xi.shape[1], 6, 2))
    for a in range(3):
        N[:, a] = L[a] * (2.0 * L[a] - 1.0)
        dN[:, a, :] = (4.0 * L[a] - 1.0)[:, None] * dL[a]
    for a, (i, j) in enumerate([(0, 1), (1, 2), (2, 0)]):
        N[:, 3 + a] = 4.0 * L[i] * L[j]
        dN[:, 3 + a, :] = 4.0 * (L[i][:, None] * dL[j] + L[j][:, None] * dL[i])
    return N, dN


class SurfaceQuadrature:
    """Quadrature data of boundary facets of a ``MixedSpace``.

    Parameters
    ----------
    space : MixedSpace.
    facets : (F,) facet indices of the surface.
    outward : callable X (F, 3) -> (F, 3) a vector pointing out of the body at the facet
        centroids (used only to orient the facets).
    order : triangle quadrature degree.
    """

    def __init__(self, space, facets, outward, order: int = 4):
        mesh = space.mesh
        self.space = space
        self.facets = np.asarray(facets, np.int64)
        nv = mesh.p.shape[1]
        tri = mesh.facets[:, self.facets].T.copy()  # (F, 3)
        P = mesh.p.T
        cent = P[tri].mean(axis=1)
        nrm = np.cross(P[tri[:, 1]] - P[tri[:, 0]], P[tri[:, 2]] - P[tri[:, 0]])
        flip = np.einsum("fi,fi->f", nrm, outward(cent)) < 0
        tri[flip, 1], tri[flip, 2] = tri[flip, 2].copy(), tri[flip, 1].copy()
        # P2 edge nodes: nv + edge index (scikit-fem's ElementTetP2 numbering)
        ed = mesh.edges
        keys = np.minimum(ed[0], ed[1]) * nv + np.maximum(ed[0], ed[1])
        order_e = np.argsort(keys)
        skeys = keys[order_e]

        def edge_of(a, b):
            k = np.minimum(a, b) * nv + np.maximum(a, b)
            pos = np.searchsorted(skeys, k)
            if not np.all(skeys[np.minimum(pos, skeys.size - 1)] == k):
                raise ValueError("facet edge not found in the mesh's edge list")
            return order_e[pos]

        e01 = edge_of(tri[:, 0], tri[:, 1])
        e12 = edge_of(tri[:, 1], tri[:, 2])
        e20 = edge_of(tri[:, 2], tri[:, 0])
        self.vertices = tri  # (F, 3) P1 DOFs / P2 vertex nodes
        self.nodes2 = np.column_stack([tri, nv + e01, nv + e12, nv + e20])  # (F, 6)
        udofs = (3 * self.nodes2[:, :, None] + np.arange(3)).reshape(-1, 18)
        self.udofs = udofs
        self.pdofs = space.n_u + tri
        xi, self.wref = get_quadrature(RefTri, order)
        self.N2, self.dN2 = p2_triangle(xi)  # (Q, 6), (Q, 6, 2)
        self.N1 = np.column_stack([1.0 - xi[0] - xi[1], xi[0], xi[1]])  # (Q, 3)
        X0, X1, X2 = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
        self.a1, self.a2 = X1 - X0, X2 - X0  # (F, 3) covariant tangents
        cr = np.cross(self.a1, self.a2)
        self.area2 = np.linalg.norm(cr, axis=1)  # |a1 x a2| = 2 * facet area
        self.normal = cr / self.area2[:, None]
        self.xq = X0[:, None, :] + xi[0][None, :, None] * self.a1[:, None, :] + xi[1][None, :, None] * self.a2[:, None, :]
        self.dA = self.wref[None, :] * self.area2[:, None]  # (F, Q) reference area weights
        # tangential gradients of the three P1 functions (F, 3, 3): sum_ij G^-1_ij dN/dxi_j a_i
        G = np.stack([np.stack([np.einsum("fi,fi->f", self.a1, self.a1), np.einsum("fi,fi->f", self.a1, self.a2)], -1),
                      np.stack([np.einsum("fi,fi->f", self.a2, self.a1), np.einsum("fi,fi->f", self.a2, self.a2)], -1)], -2)
        Gi = np.linalg.inv(G)
        dN1 = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
        coef = np.einsum("fij,cj->fci", Gi, dN1)  # (F, 3, 2)
        self.grad_t = coef[:, :, 0, None] * self.a1[:, None, :] + coef[:, :, 1, None] * self.a2[:, None, :]

    @property
    def n_facets(self) -> int:
        return self.facets.size

    def subset(self, elements):
        return slice(None) if elements is None else np.asarray(elements)

    def displacement_at(self, x: np.ndarray, sel=slice(None)) -> np.ndarray:
        """u at quadrature points (F_sel, Q, 3)."""
        u = x[: self.space.n_u].reshape(-1, 3)
        return np.einsum("qa,fai->fqi", self.N2, u[self.nodes2[sel]])

    def pressure_at(self, x: np.ndarray, sel=slice(None)) -> np.ndarray:
        p = x[self.space.n_u:]
        return np.einsum("qc,fc->fq", self.N1, p[self.vertices[sel]])

    def gap(self, x: np.ndarray, h0: np.ndarray, direction: np.ndarray, sel=slice(None)) -> np.ndarray:
        """h = h0 - d . u at quadrature points (F_sel, Q)."""
        return h0[sel] - np.einsum("fqi,i->fq", self.displacement_at(x, sel), direction)

    def deformed_area_vector(self, x: np.ndarray, sel=slice(None)):
        """x,xi and x,eta (F, Q, 3) and n da / (dxi deta) = x,xi x x,eta (F, Q, 3)."""
        u = x[: self.space.n_u].reshape(-1, 3)[self.nodes2[sel]]  # (F, 6, 3)
        x1 = self.a1[sel][:, None, :] + np.einsum("qa,fai->fqi", self.dN2[:, :, 0], u)
        x2 = self.a2[sel][:, None, :] + np.einsum("qa,fai->fqi", self.dN2[:, :, 1], u)
        return x1, x2, np.cross(x1, x2)


def smoothed_thickness(h: np.ndarray, eps: float):
    """h_f = (h + sqrt(h^2 + eps^2))/2 > 0 and dh_f/dh."""
    r = np.sqrt(h * h + eps * eps)
    return 0.5 * (h + r), 0.5 * (1.0 + h / r)


class FilmTerm:
    """Reynolds film + film-pressure traction on a set of surface facets (see module docstring).

    Parameters
    ----------
    surface : SurfaceQuadrature of the film facets.
    conductance : c = G T / (12 eta), nondimensional (h in units of L).
    velocity : (F, Q, 3) nondimensional surface velocity (projected here on each facet plane).
    direction : (3,) unit wall normal d (gap h = h0 - d . u).
    h0 : (F, Q) rigid-body gap at the quadrature points (mutable: the wall moves).
    eps : smoothing thickness of h_f (units of L).
    fs : fluid row scale, the same as the volume term's.
    traction : include the film-pressure load on the body (False: a rigid film test).

    Local DOFs per facet: 18 displacement (3 a + i over the six P2 nodes), then 3 pressure.
    """

    name = "film"

    def __init__(self, surface: SurfaceQuadrature, conductance: float, velocity: np.ndarray, direction,
                 h0: np.ndarray, eps: float, fs: float = 1.0, traction: bool = True):
        self.surface = surface
        self.dofs = np.ascontiguousarray(np.hstack([surface.udofs, surface.pdofs]))
        self.conductance = float(conductance)
        n = surface.normal[:, None, :]
        self.vt = velocity - np.einsum("fqi,fqi->fq", velocity, n * np.ones_like(velocity))[..., None] * n
        self.direction = np.asarray(direction, float)
        self.h0 = np.asarray(h0, float)
        self.eps = float(eps)
        self.fs = float(fs)
        self.traction = bool(traction)

    def local(self, x, elements=None, weights=None, want_matrix=True):
        S = self.surface
        sel = S.subset(elements)
        gt = S.grad_t[sel]  # (F, 3c, 3i)
        nF = gt.shape[0]
        wf = np.ones(nF) if weights is None else np.asarray(weights, float)
        dA = S.dA[sel] * wf[:, None]  # (F, Q)
        pe = x[S.space.n_u:][S.vertices[sel]]  # (F, 3)
        h = S.gap(x, self.h0, self.direction, sel)
        hf, dhf = smoothed_thickness(h, self.eps)
        c = self.conductance
        gp = np.einsum("fc,fci->fi", pe, gt)  # grad_t p (F, 3), constant per facet
        gpg = np.einsum("fi,fci->fc", gp, gt)  # (F, 3c)
        vg = np.einsum("fqi,fci->fqc", self.vt[sel], gt)  # (F, Q, 3c)
        cond = c * hf**3
        fs = self.fs
        Rp = fs * (np.einsum("fq,fc->fc", dA * cond, gpg) - 0.5 * np.einsum("fq,fqc->fc", dA * hf, vg))
        R = np.zeros((nF, 21))
        R[:, 18:] = Rp
        if self.traction:
            x1, x2, nda = S.deformed_area_vector(x, sel)
            pq = np.einsum("qc,fc->fq", S.N1, pe)
            wq = S.wref[None, :] * wf[:, None]  # (F, Q) parametric weights
            R[:, :18] = np.einsum("fq,qa,fqi->fai", wq * pq, S.N2, nda).reshape(nF, 18)
        if not want_matrix:
            return R, None
        K = np.zeros((nF, 21, 21))
        # fluid / pressure
        K[:, 18:, 18:] = fs * np.einsum("f,fci,fdi->fcd", (dA * cond).sum(axis=1), gt, gt)
        # fluid / displacement through h: dh/du_bk = -N_b d_k
        dRdh = fs * (3.0 * c * hf**2 * dhf)[:, :, None] * gpg[:, None, :] - fs * 0.5 * dhf[:, :, None] * vg  # (F,Q,3c)
        Kpu = -np.einsum("fq,fqc,qb,k->fcbk", dA, dRdh, S.N2, self.direction)
        K[:, 18:, :18] = Kpu.reshape(nF, 3, 18)
        if self.traction:
            # momentum / pressure
            K[:, :18, 18:] = np.einsum("fq,qa,fqi,qd->faid", wq, S.N2, nda, S.N1).reshape(nF, 18, 3)
            # momentum / displacement: d(x1 x x2)_i/du_bk = dN_b,xi eps_ikm x2_m + dN_b,eta eps_imk x1_m
            A = np.einsum("ikm,fqm->fqik", EPS3, x2)
            B = np.einsum("imk,fqm->fqik", EPS3, x1)
            dn = (S.dN2[None, :, :, 0, None, None] * A[:, :, None] + S.dN2[None, :, :, 1, None, None] * B[:, :, None])
            # dn: (F, Q, b, i, k)
            Kuu = np.einsum("fq,qa,fqbik->faibk", wq * pq, S.N2, dn)
            K[:, :18, :18] = Kuu.reshape(nF, 18, 18)
        return R, K

    def film_thickness(self, x):
        return smoothed_thickness(self.surface.gap(x, self.h0, self.direction), self.eps)[0]


def plane_slider_pressure(xs, length, h_in, h_out, viscosity, speed):
    """Analytical pressure [Pa] of the infinitely wide plane slider bearing.

    Gap h(x) = h_in + (h_out - h_in) x / length, sliding speed ``speed`` along +x
    (one surface moving, the other at rest), p(0) = p(length) = 0:
    p = 6 eta U / m [ (1/h_in - 1/h) - h*/2 (1/h_in^2 - 1/h^2) ],  m = dh/dx,
    h* = 2 h_in h_out / (h_in + h_out)."""
    m = (h_out - h_in) / length
    h = h_in + m * np.asarray(xs)
    hs = 2.0 * h_in * h_out / (h_in + h_out)
    return 6.0 * viscosity * speed / m * ((1.0 / h_in - 1.0 / h) - 0.5 * hs * (1.0 / h_in**2 - 1.0 / h**2))


def plane_slider_load(length, h_in, h_out, viscosity, speed):
    """Analytical load per unit width [N/m]: 6 eta U L^2/(h_in - h_out)^2 [ln(h_in/h_out) - 2(h_in - h_out)/(h_in + h_out)]."""
    d = h_in - h_out
    return 6.0 * viscosity * speed * length**2 / d**2 * (np.log(h_in / h_out) - 2.0 * d / (h_in + h_out))
