"""Bearing output: VTU fields (meshio) and matplotlib figures (Agg backend), SI units.

* :func:`write_vtu` -- tetrahedra (vertices of the P2/P1 mesh, physical coordinates
  of the undeformed sector, half width) with point data u [m] (P2 values at the
  vertices) and p [Pa]; cell data J and von Mises [Pa] (means over each cell's
  quadrature points); and the lubricating-surface triangles with the gap [m],
  film pressure [Pa] (0 off the film zone) and contact pressure [Pa] (facet means).
  Each field is NaN on the block where it is not defined.
* :func:`plot_solution` -- pressure and von Mises stress on the centre
  (symmetry) plane around the contact (like paper Fig. 6), pressure and solid
  normal stress on the backing surface, mirrored to the full width (like Fig. 8).
* :func:`plot_sweep` -- the four loads against kappa (Fig. 5) and the
  fluid/solid ratio against kappa for each width (Fig. 7d).
"""

from __future__ import annotations

import numpy as np

from ..commands.common import atomic_write


def _vertex_average(model, cell_values):
    """Mean of per-cell values over the cells sharing each vertex."""
    t = model.mesh.t
    n = model.mesh.p.shape[1]
    s = np.bincount(t.ravel(), np.repeat(cell_values[None, :], 4, axis=0).ravel(), minlength=n)
    c = np.bincount(t.ravel(), minlength=n)
    return s / np.maximum(c, 1)


def write_vtu(solution, path: str) -> None:
    import meshio

    from .qoi import cell_fields, surface_fields

    m = solution.model
    sc = m.scales
    x = solution.x
    f = solution.fields()
    nv = m.mesh.p.shape[1]
    pts = m.mesh.p.T * sc.length
    J, vm = cell_fields(m, x)
    gap, pc, pf = surface_fields(m, x)
    tri = m.ls.vertices
    ne, nf = m.mesh.t.shape[1], tri.shape[0]
    nan_t, nan_f = np.full(ne, np.nan), np.full(nf, np.nan)
    film_p = np.zeros(nf)
    if m.film is not None:
        on_film = np.isin(m.ls.facets, m.film_surface.facets)
        film_p[on_film] = pf.mean(axis=1)[on_film]
    mesh = meshio.Mesh(
        pts, [("tetra", m.mesh.t.T.astype(np.int64)), ("triangle", tri.astype(np.int64))],
        point_data={"u": f["u"][:nv], "p": f["p"]},
        cell_data={
            "J": [J.mean(axis=1), nan_f], "von_mises": [vm.mean(axis=1), nan_f],
            "gap": [nan_t, gap.mean(axis=1)], "film_pressure": [nan_t, film_p],
            "contact_pressure": [nan_t, pc.mean(axis=1)],
        },
    )
    atomic_write(path, lambda tmp: meshio.write(tmp, mesh, file_format="vtu"))


def _save(fig, path):
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))


def _backing_normal_stress(model, x):
    """Solid normal stress (P_s N).e_y [Pa] at BS facet centroids (mean over facet quadrature)."""
    from .qoi import _effective_piola, _facet_bases

    fb2, _ = _facet_bases(model)["backing"]
    u, _ = model.space.split(x)
    grads = np.stack([fb2.interpolate(u[:, i]).grad for i in range(3)])
    F = (np.eye(3)[:, :, None, None] + grads).transpose(2, 3, 0, 1)
    Ps, _, _ = _effective_piola(model, F)
    N = fb2.normals.transpose(1, 2, 0)
    sn = np.einsum("fqij,fqj->fqi", Ps, N)[..., 1]
    cent = model.mesh.p[:, model.mesh.facets[:, model.mesh.boundaries["backing"]]].mean(axis=1)
    return cent, sn.mean(axis=1) * model.scales.stress


def plot_solution(solution, path: str, window_mm: float = 12.0) -> None:
    """Centre-plane p and von Mises near the contact; backing-surface p and solid stress."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    from .qoi import cell_fields

    m = solution.model
    P = m.mesh.p
    p = solution.fields()["p"]
    _, vm = cell_fields(m, solution.x)
    vm_v = _vertex_average(m, vm.max(axis=1))
    th = np.arctan2(P[0], P[1])
    r = np.hypot(P[0], P[1])
    fig, ax = plt.subplots(2, 2, figsize=(12, 7))
    # centre plane z = 0
    sym = m.space.facet_vertices(m.mesh.boundaries["symmetry"])
    sel = sym[np.abs(P[0, sym]) < window_mm]
    tri = Triangulation(m.ro * th[sel], r[sel])  # Delaunay in (arc length, r): a rectangle, no hull artefacts
    tri = Triangulation(P[0, sel], P[1, sel], tri.triangles)
    for a, val, name in ((ax[0, 0], p[sel], "pore pressure p [Pa]"), (ax[0, 1], vm_v[sel], "von Mises [Pa]")):
        cs = a.tricontourf(tri, val, levels=24, cmap="viridis")
        fig.colorbar(cs, ax=a, shrink=0.85)
        a.set_title(f"centre plane: {name}")
        a.set_xlabel("x [mm]")
        a.set_ylabel("y [mm]")
        a.set_aspect("auto")
    # backing surface unfolded (arc length, z), mirrored to the full width
    bs = m.space.facet_vertices(m.mesh.boundaries["backing"])
    bs = bs[np.abs(P[0, bs]) < 2 * window_mm]
    s_arc = (m.ri * th[bs])
    zz = P[2, bs]
    S = np.concatenate([s_arc, s_arc])
    Z = np.concatenate([zz, -zz])
    V = np.concatenate([p[bs], p[bs]])
    keep = np.unique(np.column_stack([S.round(9), Z.round(9)]), axis=0, return_index=True)[1]
    t1 = Triangulation(S[keep], Z[keep])
    cs = ax[1, 0].tricontourf(t1, V[keep], levels=24, cmap="viridis")
    fig.colorbar(cs, ax=ax[1, 0], shrink=0.85)
    ax[1, 0].set_title("backing surface: pore pressure [Pa]")
    cent, sn = _backing_normal_stress(m, solution.x)
    cth = np.arctan2(cent[0], cent[1])
    ok = np.abs(cent[0]) < 2 * window_mm
    S2 = np.concatenate([m.ri * cth[ok], m.ri * cth[ok]])
    Z2 = np.concatenate([cent[2, ok], -cent[2, ok]])
    cs = ax[1, 1].tricontourf(Triangulation(S2, Z2), np.concatenate([sn[ok], sn[ok]]), levels=24, cmap="magma")
    fig.colorbar(cs, ax=ax[1, 1], shrink=0.85)
    ax[1, 1].set_title("backing surface: solid normal stress (P_s N).e_y [Pa]")
    for a in ax[1]:
        a.set_xlabel("arc length R_i theta [mm]")
        a.set_ylabel("z [mm]")
    q = solution.qoi
    g = solution.params
    fig.suptitle(f"kappa = {g['kappa']:.2e} m^2, w = {g['width'] * 1e3:.3g} mm, Omega = {g['speed']:g} rad/s; "
                 f"peak p = {q['peak_pressure'] / 1e3:.3g} kPa, fluid load fraction BS {q['fluid_load_fraction_bs']:.2f}, "
                 f"LS {q['fluid_load_fraction_ls']:.2f}")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_sweep(result: dict, path: str) -> None:
    """(a) loads vs kappa for the first width (Fig. 5); (b) fluid/solid ratio vs kappa per width (Fig. 7d)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.8))
    ch = result["chains"][0]
    k = np.array([r["kappa"] for r in ch["points"]])
    for key, style, label in (("fluid_load_bs", "b-o", "BS fluid"), ("solid_load_bs", "b--s", "BS solid"),
                              ("fluid_load_ls", "r-o", "LS fluid"), ("solid_load_ls", "r--s", "LS solid")):
        ax[0].semilogx(k, [r["qoi"][key] for r in ch["points"]], style, label=label)
    ax[0].set_xlabel("permeability kappa [m^2]")
    ax[0].set_ylabel("load [N] (full width)")
    ax[0].set_title(f"loads, w = {ch['width'] * 1e3:.3g} mm (cf. paper Fig. 5)")
    ax[0].legend()
    ax[0].grid(True, which="both", alpha=0.3)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, c in enumerate(result["chains"]):
        kk = [r["kappa"] for r in c["points"]]
        col = colors[i % len(colors)]
        ax[1].loglog(kk, [r["qoi"]["fluid_solid_ratio_bs"] for r in c["points"]], "-o", color=col,
                     label=f"BS, w = {c['width'] * 1e3:.3g} mm")
        ax[1].loglog(kk, [max(r["qoi"]["fluid_solid_ratio_ls"], 1e-12) for r in c["points"]], "--s", color=col,
                     label=f"LS, w = {c['width'] * 1e3:.3g} mm")
    ax[1].set_xlabel("permeability kappa [m^2]")
    ax[1].set_ylabel("fluid / solid load")
    ax[1].set_title("fluid/solid load ratio (cf. paper Fig. 7d)")
    ax[1].legend(fontsize=8)
    ax[1].grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
