"""Quantities of interest from reduced coordinates, without a pass over the mesh.

The same definitions as ``fom.qoi.compute_qoi`` (names, SI units, full width):

* backing surface and sector cuts: the deformation gradient at each facet quadrature
  point is linear in the displacement coordinates, F = I + sum_j q_j grad(u_j), so the
  per-mode gradients (and the per-mode pressures) at those points are precomputed at the
  reference width (:func:`surface_tensors`); online the solid stress P_s(F) is evaluated
  there (``fom.qoi._effective_piola``) with the gradients' z components divided by the
  width stretch s and the facet weights times s (the surfaces are ruled along z: their
  normals have no z component, checked when the tensors are built);
* lubricating surface: film load and contact load (and the minimum gap) on the sampled
  film / contact-band facets, which carry every facet of the film zone with weight 1
  (the contact pressure off the band is checked negligible on the training states);
* peak / minimum pore pressure: p = V_p q_p at all vertices (a small dense product);
* peak von Mises stress: over the QoI cells (the cells where the training states had their
  largest von Mises stress, ``cell_vm``; all sampled cells if there are none), by the full
  model's ``cell_fields`` on those cells alone.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..fom.qoi import _effective_piola, _facet_bases, cell_fields

SURFACES = ("backing", "inflow", "outflow")


def peak_von_mises(sampled, x_loc: np.ndarray, cells: np.ndarray) -> float:
    """The largest von Mises stress [Pa] at the quadrature points of the sampled ``cells`` (local
    positions; all sampled cells if empty): ``fom.qoi.cell_fields`` on a view of those cells."""
    s = sampled.space
    if not cells.size:
        return float(cell_fields(sampled, x_loc)[1].max())
    space = SimpleNamespace(split=s.split, dN2=s.dN2[cells],
                            basis_u=SimpleNamespace(element_dofs=s.basis_u.element_dofs[:, cells]))
    view = SimpleNamespace(space=space, scales=sampled.scales, material=sampled.material)
    return float(cell_fields(view, x_loc)[1].max())


def surface_tensors(model, Vu: np.ndarray, Vp: np.ndarray) -> dict:
    """Per-mode displacement gradients (r_u, 3, 3, F, Q) and pressures (r_p, F, Q) at the
    facet quadrature points of the backing surface and the cuts (reference-width model)."""
    out = {}
    for name in SURFACES:
        fb2, fb1 = _facet_bases(model)[name]
        N = fb2.normals.transpose(1, 2, 0)
        if np.abs(N[..., 2]).max() > 1e-10:
            raise ValueError(f"surface {name} has normals with a z component: the width map would change them")
        grads = np.empty((Vu.shape[1], 3, 3) + fb2.dx.shape)
        for j in range(Vu.shape[1]):
            u = Vu[:, j].reshape(-1, 3)
            grads[j] = np.stack([fb2.interpolate(u[:, i]).grad for i in range(3)])
        pres = np.stack([np.asarray(fb1.interpolate(Vp[:, j])) for j in range(Vp.shape[1])])
        out[f"qoi_{name}_grad"] = grads
        out[f"qoi_{name}_p"] = pres
        out[f"qoi_{name}_normal"] = N
        out[f"qoi_{name}_dx"] = np.asarray(fb2.dx)
    return out


def _surface_loads(arrays, name, qu, qp, sampled):
    """(solid, fluid, total) integrals over a surface, nondimensional, half width (as fom.qoi),
    of the ``SampledBearing`` ``sampled`` (its width stretch, moduli and Biot coefficient).
    ``qu`` (r_u,) or a batch (B, r_u), ``qp`` likewise: batched arguments give (B,) integrals
    (``rom.goal``'s differences)."""
    s, alpha = sampled.stretch, sampled.material.alpha
    g = np.tensordot(qu, arrays[f"qoi_{name}_grad"], axes=(-1, 0))  # (.., i, j, F, Q)
    g[..., 2, :, :] /= s
    F = np.eye(3)[:, :, None, None] + g
    F = np.moveaxis(F, (-4, -3), (-2, -1))  # (.., F, Q, i, j)
    Ps, J, FiT = _effective_piola(sampled, F)
    N = arrays[f"qoi_{name}_normal"]
    pq = np.tensordot(qp, arrays[f"qoi_{name}_p"], axes=(-1, 0))  # (.., F, Q)
    dx = arrays[f"qoi_{name}_dx"] * s
    solid = (np.einsum("...fqij,fqj->...fqi", Ps, N)[..., 1] * dx).sum(axis=(-2, -1))
    fluid = (pq * (-N[..., 1]) * dx).sum(axis=(-2, -1))
    PN = np.einsum("...fqij,fqj->...fqi", Ps - alpha * (pq * J)[..., None, None] * FiT, N)
    total = (PN[..., 1] * dx).sum(axis=(-2, -1))
    return solid, fluid, total


def _lubricated_loads(sampled, x_loc):
    """(film load, contact load, gap at the contact quadrature points) on the lubricating
    surface's sampled facets, nondimensional, half width (as fom.qoi)."""
    cs = sampled.contact_surface
    h = sampled.contact.gap(x_loc)
    solid = (sampled.law(h)[0] * cs.dA).sum()
    S = sampled.film_surface
    _, _, nda = S.deformed_area_vector(x_loc)
    fluid = (S.wref[None, :] * S.pressure_at(x_loc) * nda[..., 1]).sum()
    return fluid, solid, h


LOADS = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls")


def reduced_loads(arrays, r_u: int, sampled, q: np.ndarray, x_loc: np.ndarray) -> np.ndarray:
    """The four :data:`LOADS` (nondimensional, half width) at the reduced coordinates q, x_loc =
    V_loc q (only its rows on the film and contact facets are read)."""
    solid_bs, fluid_bs, _ = _surface_loads(arrays, "backing", q[:r_u], q[r_u:], sampled)
    fluid_ls, solid_ls, _ = _lubricated_loads(sampled, x_loc)
    return np.array([fluid_bs, solid_bs, fluid_ls, solid_ls])


def reduced_qoi(rom, sampled, q: np.ndarray, x_loc: np.ndarray) -> dict:
    """All bearing QoIs (the names and SI units of ``fom.qoi.compute_qoi``)."""
    a = rom.arrays
    ru = rom.r_u
    qu, qp = q[:ru], q[ru:]
    sc = sampled.scales
    f = 2.0 * sc.force
    solid_bs, fluid_bs, total_bs = _surface_loads(a, "backing", qu, qp, sampled)
    cuts = sum(_surface_loads(a, k, qu, qp, sampled)[2] for k in ("inflow", "outflow"))
    fluid_ls, solid_ls, h = _lubricated_loads(sampled, x_loc)
    wall = fluid_ls + solid_ls
    fbr = abs(wall - (total_bs + cuts)) / max(abs(wall), 1e-300)
    p = a["Vp_vertices"] @ qp
    imax, imin = int(np.argmax(p)), int(np.argmin(p))
    theta, rad, zeta = a["vertex_theta"], a["vertex_r"], a["vertex_zeta"]
    width = sampled.geometry.width
    vm_max = peak_von_mises(sampled, x_loc, rom.vm_cells_local)

    def frac(u, v):
        return u / (u + v) if (u + v) != 0 else 0.0

    def ratio(u, v):
        return u / v if v != 0 else float("inf")

    out = {
        "fluid_load_bs": fluid_bs * f, "solid_load_bs": solid_bs * f,
        "fluid_load_ls": fluid_ls * f, "solid_load_ls": solid_ls * f,
        "fluid_load_fraction_bs": frac(fluid_bs, solid_bs), "fluid_load_fraction_ls": frac(fluid_ls, solid_ls),
        "fluid_solid_ratio_bs": ratio(fluid_bs, solid_bs), "fluid_solid_ratio_ls": ratio(fluid_ls, solid_ls),
        "peak_pressure": float(p[imax] * sc.stress),
        "peak_pressure_theta": float(theta[imax]), "peak_pressure_r": float(rad[imax]),
        "peak_pressure_z": float(zeta[imax] * width / 2.0),
        "min_pressure": float(p[imin] * sc.stress),
        "min_pressure_theta": float(theta[imin]), "min_pressure_r": float(rad[imin]),
        "min_pressure_z": float(zeta[imin] * width / 2.0),
        "peak_von_mises": vm_max,
        "min_gap": float(h.min() * sc.length),
        "total_load": wall * f,
        "backing_reaction": (total_bs + cuts) * f,
        "force_balance_residual": float(fbr),
    }
    return {k: float(v) for k, v in out.items()}
