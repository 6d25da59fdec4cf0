"""Quantities of interest of the bearing: pure functions of (model, state), SI results.

Forces are along the wall normal e_y, for the full width (twice the half
model), positive when they press the ring against its support (compression):

* backing surface BS (r = R_i, outward reference normal N ~ -e_r, u = 0 there so
  n da = N dA exactly):
      fluid_load_bs = int_BS p (-N_y) dA,      solid_load_bs = int_BS (P_s N) . e_y dA,
  P_s = mu (F - F^-T) + lam (J - 1) J F^-T the effective (solid) first Piola stress;
  the total-stress reaction is solid_load_bs + alpha * fluid_load_bs
  (P = P_s - alpha p J F^-T, DESIGN.md section 2);
* lubricating surface LS:
      fluid_load_ls = int_film p (n da) . e_y   (film pressure on the deformed surface),
      solid_load_ls = int_LS p_c(h) dA          (penalty contact, along e_y);
  their sum is the wall load W;
* fractions F_f/(F_f + F_s) and ratios F_f/F_s per surface;
* force_balance_residual = |W - (R_BS + R_cuts)| / |W| where R_BS and R_cuts are
  the total-stress reactions (P N) . e_y integrated by facet quadrature over the
  backing surface and both sector cuts (a discretisation check independent of
  the assembled residual);
* peak_pressure / min_pressure over the P1 vertices, with their location
  (theta [rad], r [m], z [m]); peak_von_mises of the Cauchy stress (the pore
  pressure is hydrostatic, so total and effective stress have the same von
  Mises value) over the cell quadrature points; min_gap over the LS
  quadrature points (the gap h = (R_o - delta) - (X* + u) . e_y).
"""

from __future__ import annotations

import numpy as np
from skfem import ElementTetP1, ElementTetP2, FacetBasis


def _facet_bases(model):
    cache = getattr(model, "_qoi_bases", None)
    if cache is None:
        m = model.mesh
        b = m.boundaries
        cache = {}
        for name in ("backing", "inflow", "outflow"):
            fb2 = FacetBasis(m, ElementTetP2(), facets=b[name], intorder=4)
            fb1 = FacetBasis(m, ElementTetP1(), facets=b[name], quadrature=fb2.quadrature)
            cache[name] = (fb2, fb1)
        model._qoi_bases = cache
    return cache


def _effective_piola(model, F):
    """P_s (.., 3, 3) nondimensional from F (.., 3, 3)."""
    mu, lam = model.scales.moduli(model.material)
    J = np.linalg.det(F)
    FiT = np.swapaxes(np.linalg.inv(F), -1, -2)
    return mu * (F - FiT) + lam * ((J - 1.0) * J)[..., None, None] * FiT, J, FiT


def _surface_loads(model, x, name):
    """(int (P_s N).e_y, int p (-N_y), int (P N).e_y) over a named surface, nondimensional, half width."""
    fb2, fb1 = _facet_bases(model)[name]
    u, p = model.space.split(x)
    grads = np.stack([fb2.interpolate(u[:, i]).grad for i in range(3)])  # (i, j, F, Q)
    F = np.eye(3)[:, :, None, None] + grads
    F = F.transpose(2, 3, 0, 1)
    Ps, J, FiT = _effective_piola(model, F)
    N = fb2.normals.transpose(1, 2, 0)  # (F, Q, 3)
    pq = fb1.interpolate(p).value
    dx = fb2.dx
    solid = (np.einsum("fqij,fqj->fqi", Ps, N)[..., 1] * dx).sum()
    fluid = (pq * (-N[..., 1]) * dx).sum()
    PN = np.einsum("fqij,fqj->fqi", Ps - model.material.alpha * (pq * J)[..., None, None] * FiT, N)
    total = (PN[..., 1] * dx).sum()
    return solid, fluid, total


def cell_fields(model, x):
    """J (E, Q) and von Mises stress (E, Q) [Pa] at the cell quadrature points."""
    s = model.space
    u, _ = s.split(x)
    ue = u[s.basis_u.element_dofs.T]  # (E, 10, 3)
    F = np.eye(3) + np.einsum("eai,eqaj->eqij", ue, s.dN2)
    mu, lam = model.scales.moduli(model.material)
    J = np.linalg.det(F)
    B = np.einsum("eqik,eqjk->eqij", F, F)
    sig = (mu * (B - np.eye(3)) + (lam * (J - 1.0) * J)[..., None, None] * np.eye(3)) / J[..., None, None]
    dev = sig - np.trace(sig, axis1=-2, axis2=-1)[..., None, None] / 3.0 * np.eye(3)
    vm = np.sqrt(1.5 * np.einsum("eqij,eqij->eq", dev, dev))
    return J, vm * model.scales.stress


def surface_fields(model, x):
    """Per LS facet quadrature point: gap [m], contact pressure [Pa], film pressure [Pa] (0 off the film)."""
    h = model.contact.gap(x)
    pc = model.law(h)[0]
    pq = model.ls.pressure_at(x)
    sc = model.scales
    return h * sc.length, pc * sc.stress, pq * sc.stress


def compute_qoi(model, x) -> dict:
    """All bearing QoIs (SI, full width) of the state x; see the module docstring."""
    sc = model.scales
    f = 2.0 * sc.force  # full width
    solid_bs, fluid_bs, total_bs = _surface_loads(model, x, "backing")
    cuts = sum(_surface_loads(model, x, k)[2] for k in ("inflow", "outflow"))
    pc = model.law(model.contact.gap(x))[0]
    solid_ls = (pc * model.ls.dA).sum()
    fluid_ls = 0.0
    if model.film is not None:
        S = model.film_surface
        _, _, nda = S.deformed_area_vector(x)
        fluid_ls = (S.wref[None, :] * S.pressure_at(x) * nda[..., 1]).sum()
    wall = fluid_ls + solid_ls
    fbr = abs(wall - (total_bs + cuts)) / max(abs(wall), 1e-300)
    u, p = model.space.split(x)
    P = model.mesh.p
    theta = np.arctan2(P[0], P[1])
    r = np.hypot(P[0], P[1]) * sc.length
    z = P[2] * sc.length
    imax, imin = int(np.argmax(p)), int(np.argmin(p))
    _, vm = cell_fields(model, x)
    h = model.contact.gap(x)

    def frac(a, b):
        return a / (a + b) if (a + b) != 0 else 0.0

    def ratio(a, b):
        return a / b if b != 0 else float("inf")

    q = {
        "fluid_load_bs": fluid_bs * f, "solid_load_bs": solid_bs * f,
        "fluid_load_ls": fluid_ls * f, "solid_load_ls": solid_ls * f,
        "fluid_load_fraction_bs": frac(fluid_bs, solid_bs), "fluid_load_fraction_ls": frac(fluid_ls, solid_ls),
        "fluid_solid_ratio_bs": ratio(fluid_bs, solid_bs), "fluid_solid_ratio_ls": ratio(fluid_ls, solid_ls),
        "peak_pressure": float(p[imax] * sc.stress),
        "peak_pressure_theta": float(theta[imax]), "peak_pressure_r": float(r[imax]), "peak_pressure_z": float(z[imax]),
        "min_pressure": float(p[imin] * sc.stress),
        "min_pressure_theta": float(theta[imin]), "min_pressure_r": float(r[imin]), "min_pressure_z": float(z[imin]),
        "peak_von_mises": float(vm.max()),
        "min_gap": float(h.min() * sc.length),
        "total_load": wall * f,
        "backing_reaction": (total_bs + cuts) * f,
        "force_balance_residual": float(fbr),
    }
    return {k: float(v) for k, v in q.items()}
