"""Reynolds film and penalty contact terms: analytical slider bearing and consistent tangents."""

import numpy as np
import pytest
from skfem import MeshTet

from porosurrogate.fom.contact import ContactTerm, PenaltyLaw
from porosurrogate.fom.film import (FilmTerm, SurfaceQuadrature, plane_slider_load,
                                    plane_slider_pressure)
from porosurrogate.fom.linsolve import make_solver
from porosurrogate.fom.newton import newton
from porosurrogate.fom.problem import Problem
from porosurrogate.fom.space import MixedSpace
from porosurrogate.params import Contact


def _box(nx=40, ny=2, nz=1, lx=1.0, ly=0.5, lz=0.1):
    m = MeshTet.init_tensor(np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1), np.linspace(0, lz, nz + 1))
    return m.with_boundaries({"top": lambda x: np.abs(x[2] - lz) < 1e-12})


def _top_surface(space):
    return SurfaceQuadrature(space, space.mesh.boundaries["top"], lambda c: np.tile([0.0, 0.0, 1.0], (len(c), 1)))


@pytest.mark.parametrize("h_in,h_out", [(2.0, 1.0), (3.0, 1.0)])
def test_plane_slider_profile_and_load(h_in, h_out):
    """Rigid flat surface, linear gap, sliding along +x, p = 0 at inlet and outlet, no side
    leakage (natural BC on y = 0, y = ly): the infinitely-wide slider (acceptance 1)."""
    lx, ly, eta, U = 1.0, 0.5, 1.0 / 12.0, 1.0
    space = MixedSpace(_box(lx=lx, ly=ly), intorder=2)
    surf = _top_surface(space)
    h0 = h_in + (h_out - h_in) * surf.xq[..., 0] / lx
    vel = np.zeros(surf.xq.shape)
    vel[..., 0] = U
    film = FilmTerm(surf, 1.0 / (12.0 * eta), vel, [0.0, 0.0, 1.0], h0, eps=1e-8, traction=False)
    top_v = space.facet_vertices(space.mesh.boundaries["top"])
    X = space.mesh.p
    open_v = top_v[(np.abs(X[0, top_v]) < 1e-12) | (np.abs(X[0, top_v] - lx) < 1e-12)]
    free_p = np.setdiff1d(top_v, open_v)
    fixed = np.setdiff1d(np.arange(space.n), space.p_dofs(free_p))
    prob = Problem(space, [film], fixed)
    x, stats = newton(prob, np.zeros(space.n), make_solver("auto"), rtol=1e-12, atol=1e-13, label="slider")
    assert stats.iterations <= 2  # linear in p on a rigid surface
    _, p = space.split(x)
    exact = plane_slider_pressure(X[0, top_v], lx, h_in, h_out, eta, U)
    err = np.abs(p[top_v] - exact).max() / exact.max()
    assert err < 0.01, err
    load = (surf.pressure_at(x) * surf.dA).sum() / ly
    w_exact = plane_slider_load(lx, h_in, h_out, eta, U)
    assert abs(load - w_exact) / w_exact < 0.01
    assert exact.max() > 0 and load > 0  # converging wedge along the motion carries load


def test_slider_reverse_motion_gives_suction():
    """Sliding toward the opening gap gives the mirror (sub-ambient) pressure: the sign of the Couette term."""
    space = MixedSpace(_box(nx=20), intorder=2)
    surf = _top_surface(space)
    h0 = 2.0 - surf.xq[..., 0]
    vel = np.zeros(surf.xq.shape)
    vel[..., 0] = -1.0
    film = FilmTerm(surf, 1.0, vel, [0, 0, 1.0], h0, eps=1e-8, traction=False)
    top_v = space.facet_vertices(space.mesh.boundaries["top"])
    X = space.mesh.p
    free_p = top_v[(X[0, top_v] > 1e-12) & (X[0, top_v] < 1 - 1e-12)]
    prob = Problem(space, [film], np.setdiff1d(np.arange(space.n), space.p_dofs(free_p)))
    x, _ = newton(prob, np.zeros(space.n), make_solver("auto"), rtol=1e-12, atol=1e-13)
    assert space.split(x)[1][top_v].max() < 1e-12 < -space.split(x)[1][top_v].min()


def _fd_check(term, x, dofs_mask=None, eps=1e-7, rng=None):
    R, K = term.local(x)
    rng = rng or np.random.default_rng(0)
    dx = rng.standard_normal(x.size) * 1e-3
    Rp, _ = term.local(x + eps * dx, want_matrix=False)
    Rm, _ = term.local(x - eps * dx, want_matrix=False)
    fd = (Rp - Rm) / (2 * eps)
    an = np.einsum("fij,fj->fi", K, dx[term.dofs])
    return np.abs(fd - an).max() / max(np.abs(an).max(), 1e-30)


def test_film_tangent_matches_finite_differences():
    space = MixedSpace(_box(nx=6, ny=2), intorder=2)
    surf = _top_surface(space)
    rng = np.random.default_rng(1)
    h0 = 0.5 + 0.3 * surf.xq[..., 0]
    vel = np.zeros(surf.xq.shape)
    vel[..., 0] = 2.0
    vel[..., 1] = 0.3
    film = FilmTerm(surf, 0.7, vel, [0.0, 0.1, 0.995], h0, eps=0.05, traction=True)
    x = rng.standard_normal(space.n) * 0.05
    assert _fd_check(film, x) < 1e-6


def test_contact_tangent_and_cap():
    space = MixedSpace(_box(nx=4, ny=2), intorder=2)
    surf = _top_surface(space)
    law = PenaltyLaw(Contact(), length=1e-3, stress=3e4)
    # gaps straddling the exponential and the linear (capped) branches, in units of mm
    h0 = 1e-3 * (0.8 + 0.1 * surf.xq[..., 0])
    term = ContactTerm(surf, law, [0.0, 0.0, 1.0], h0)
    x = np.zeros(space.n)
    x[2: space.n_u: 3] = 1e-6 * np.random.default_rng(2).standard_normal(space.n_u // 3)
    assert _fd_check(term, x, eps=1e-9) < 1e-5
    # the law: p0 at h_min, cap reached continuously with matching slope, finite below
    pc, dpc = law(np.array([law.h_min, law.h_cap - 1e-12, law.h_cap + 1e-12, -1.0]))
    assert np.isclose(pc[0], law.p0)
    assert np.isclose(pc[1], pc[2], rtol=1e-6) and np.isclose(dpc[1], dpc[2], rtol=1e-6)
    assert np.isclose(pc[1], law.cap, rtol=1e-6) and np.isfinite(pc[3])
