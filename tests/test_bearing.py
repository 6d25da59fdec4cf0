"""The steady rotating bearing: mesh map, consistent tangent, SUPG limit, continuation,
force balance, drained limit and the permeability / width trends (coarse mesh)."""

import math

import numpy as np
import pytest

from porosurrogate.fom.bearing import BearingModel, BearingOptions, reference_mesh, solve_bearing
from porosurrogate.fom.bearing_mesh import bearing_mesh, theta_points
from porosurrogate.fom.newton import ConvergenceError
from porosurrogate.params import BearingGeometry, ParameterError, preset


@pytest.fixture(scope="module")
def chain():
    """kappa = 1e-15 from the start-up, then a neighbour at 2e-15 seeded by it (w = 3.5 mm)."""
    g = BearingGeometry(width=3.5e-3)
    s1 = solve_bearing(preset("bearing", kappa=1e-15), g, "coarse")
    s2 = solve_bearing(preset("bearing", kappa=2e-15), g, "coarse", initial=s1)
    return s1, s2


def test_mesh_same_topology_for_every_width():
    a = bearing_mesh("coarse", BearingGeometry(width=1.75e-3))
    b = bearing_mesh("coarse", BearingGeometry(width=7e-3))
    assert np.array_equal(a.t, b.t)
    assert np.allclose(a.p[:2], b.p[:2]) and np.allclose(4.0 * a.p[2], b.p[2])
    for name in ("backing", "lubricating", "symmetry", "side", "inflow", "outflow"):
        assert np.array_equal(a.boundaries[name], b.boundaries[name]) and a.boundaries[name].size > 0
    r = np.hypot(a.p[0], a.p[1])
    assert np.isclose(r.min(), 98.0) and np.isclose(r.max(), 100.0)
    pts, tets = reference_mesh("coarse")
    assert pts.shape == (a.p.shape[1], 3) and tets.shape == (a.t.shape[1], 4)
    assert np.isclose(pts[:, 2].max(), 1.0) and np.isclose(np.hypot(pts[:, 0], pts[:, 1]).max(), 0.1)
    # graded in theta: smallest cells at the contact edges (|theta| ~ 2.6 deg), at most 0.8 deg
    # inside the contact, growing away from it and back to about a degree at the outflow cut
    th = np.unique(np.round(np.arctan2(a.p[0], a.p[1]), 12))
    d = np.rad2deg(np.diff(th))
    mid = np.rad2deg(np.abs(th[:-1] + th[1:]) / 2)
    assert 2.3 < mid[np.argmin(d)] < 3.0 and d.max() > 20 * d.min()
    assert np.all(d[mid < 2.5] < 0.85)
    assert d[0] < 1.5 and d[0] < 0.2 * d.max()  # d[0]: at the outflow cut (theta = -40 deg)
    assert np.any(th == 0.0)
    # graded in r toward both surfaces: backing_cell at r = R_i, growing smoothly (no jump from a thin
    # cell to the largest one, which biased the backing-surface load split), smallest at r = R_o
    rr = np.unique(np.round(r, 9))
    dr = np.diff(rr)
    assert np.isclose(dr[0], 0.1, rtol=0.1) and dr[-1] < dr[0] and dr.max() > 5 * dr[-1]
    assert np.all(dr[1:] / dr[:-1] < 1.7) and np.argmax(dr) not in (0, dr.size - 1)
    # default grows more slowly downstream (theta < 0, the backing-surface tail) than upstream
    th = np.rad2deg(theta_points("default"))
    d, down = np.diff(th), th[1:] <= 0.0
    assert down.sum() > (~down).sum() and d[down].max() < 0.6 * d[~down].max()


def test_assembled_tangent_matches_finite_differences():
    """Cells + film + contact, in contact, with pressure: the global Jacobian is consistent."""
    m = BearingModel(preset("bearing", kappa=1e-15), BearingGeometry(), "coarse")
    s = m.space
    rng = np.random.default_rng(3)
    X = s.nodes2_coordinates()
    # a smooth compressive state near the contact plus random pressure, zero on fixed DOFs
    x = np.zeros(s.n)
    shape = np.exp(-(X[:, 0] / 4.0) ** 2) * (X[:, 1] - 98.0) / 2.0 * np.cos(np.arctan2(X[:, 0], X[:, 1]))
    x[1: s.n_u: 3] = -0.1 * shape
    x[s.n_u:] = 0.2 * rng.standard_normal(s.n_p)
    x[m.fixed] = 0.0
    m.set_wall(m.delta_target)
    h = m.contact.gap(x)
    assert (h < m.law.h_min).any()  # contact is active somewhere
    r0, A = m.problem.evaluate(x)
    dx = np.zeros(s.n)
    dx[m.problem.free] = rng.standard_normal(m.problem.free.size) * 1e-3
    eps = 1e-6
    rp = m.problem.residual(x + eps * dx)
    rm = m.problem.residual(x - eps * dx)
    fd = ((rp - rm) / (2 * eps))[m.problem.free]
    an = A @ dx[m.problem.free]
    assert np.linalg.norm(fd - an) < 1e-5 * np.linalg.norm(an)


def test_models_of_one_level_share_pattern_and_solver():
    """The scatter map and the solver's symbolic analysis are reused across widths; the
    shared pattern assembles exactly what a freshly built one does."""
    from porosurrogate.fom import bearing
    from porosurrogate.fom.assembly import SparsePattern

    a = BearingModel(preset("bearing", kappa=1e-15), BearingGeometry(width=3.5e-3), "coarse")
    b = BearingModel(preset("bearing", kappa=1e-14), BearingGeometry(width=7e-3), "coarse")
    assert b.problem.pattern is a.problem.pattern
    assert b.linear_solver() is a.linear_solver()
    fresh = SparsePattern(b.problem.n, [t.dofs for t in b.problem.terms], b.problem.pattern.free)
    x = np.zeros(b.n_dofs)
    x[b.problem.free] = np.random.default_rng(0).standard_normal(b.problem.free.size) * 1e-3
    _, A = b.problem.evaluate(x)
    b.problem.pattern = fresh
    _, A2 = b.problem.evaluate(x)
    assert abs(A - A2).max() <= 1e-12 * abs(A).max()
    e = BearingModel(preset("bearing", kappa=1e-15), BearingGeometry(width=3.5e-3), "coarse", elastic=True)
    assert e.problem.pattern is not a.problem.pattern  # other constraints, other pattern
    assert len(bearing._PATTERNS) <= bearing._PATTERNS_KEPT


def test_supg_vanishes_in_the_drained_limit():
    m = BearingModel(preset("bearing", kappa=1e-11), BearingGeometry(), "coarse")
    # tau relative to its convective limit h/(2|v|): -> Pe/3 -> 0 for large kappa
    rel_drained = (m.cells.tau * 2 * m.vnorm / m.h_stream).max()
    m.set_kappa(1e-17)
    rel_undrained = (m.cells.tau * 2 * m.vnorm / m.h_stream).min()
    assert rel_drained < 0.1 and rel_undrained > 0.5


def test_continuation_force_balance_and_neighbour(chain):
    s1, s2 = chain
    for s in chain:
        q = s.qoi
        assert q["force_balance_residual"] < 0.01, q["force_balance_residual"]
        assert q["total_load"] > 0 and q["solid_load_ls"] > 0 and q["solid_load_bs"] > 0
        assert 0 < q["fluid_load_fraction_bs"] < 1 and 0 < q["fluid_load_fraction_ls"] < 1
        # the penalty keeps the surfaces apart: the gap sits between the cap and h_min
        assert 0.5e-6 < q["min_gap"] < 1e-6
        assert q["peak_pressure"] > 0 > q["min_pressure"]
        # discrete equilibrium: the nodal reactions at the constrained displacement DOFs (from the
        # assembled residual) carry the wall load to Newton's tolerance, and the facet-quadrature
        # backing reaction is a consistent approximation of them
        m = s.model
        r = m.problem.residual(s.x)
        uy = np.arange(1, m.space.n_u, 3)
        held = uy[np.isin(uy, m.fixed)]
        reaction = r[held].sum() * 2.0 * m.scales.force
        assert reaction == pytest.approx(q["total_load"], rel=1e-6)
        assert abs(q["backing_reaction"] - reaction) < 0.01 * reaction
    assert s1.stats["continuation_steps"] >= 3  # wall-in, log kappa 1e-14 and 1e-15
    assert s2.stats["continuation_steps"] == 1  # a neighbour converges directly
    assert s2.stats["newton_iterations"] < s1.stats["newton_iterations"] / 3
    f = s1.fields()
    assert f["u"].shape == (s1.model.space.n_nodes2, 3) and f["p"].shape == (s1.model.space.n_p,)
    # higher permeability: less fluid load on the backing surface
    assert s2.qoi["fluid_load_fraction_bs"] < s1.qoi["fluid_load_fraction_bs"]
    js = s1.to_json()
    assert set(js) == {"qoi", "params", "mesh", "solver"} and js["mesh"]["level"] == "coarse"
    assert {"newton_iterations", "continuation_steps", "wall_time"} <= set(js["solver"])


def test_qoi_of_homogeneous_states_by_hand():
    """Homogeneous deformations (u = (F - I) X, exact in P2) and a pore pressure linear in z:
    the von Mises stress, J and the pressure extremes with their positions against closed forms
    (Cauchy stress of the model's law sigma = [mu (B - I) + lam (J - 1) J I] / J, mu = alpha G)."""
    from porosurrogate.fom.qoi import cell_fields, compute_qoi

    mat = preset("bearing", kappa=1e-15)
    m = BearingModel(mat, BearingGeometry(width=3.5e-3), "coarse")
    s, G, mu = m.space, mat.shear_modulus, mat.alpha * mat.shear_modulus
    X = s.nodes2_coordinates()  # [mm]
    z = m.mesh.p[2]  # vertex z [mm], 0 .. 1.75

    def state(F, dpdz):
        x = np.zeros(s.n)
        x[: s.n_u] = (X @ (np.asarray(F) - np.eye(3)).T).ravel()
        x[s.n_u:] = dpdz * z / G  # pressure in units of G, dpdz in Pa/mm
        return x

    gamma = 0.05  # simple shear F = I + gamma e_x (x) e_y: J = 1, von Mises mu gamma sqrt(3 + gamma^2)
    x = state([[1, gamma, 0], [0, 1, 0], [0, 0, 1]], 1000.0)
    np.testing.assert_allclose(s.split(x)[0][:, 0], gamma * X[:, 1])
    J, vm = cell_fields(m, x)
    np.testing.assert_allclose(J, 1.0, rtol=1e-12)
    np.testing.assert_allclose(vm, mu * gamma * math.sqrt(3 + gamma**2), rtol=1e-10)
    q = compute_qoi(m, x)
    assert q["peak_von_mises"] == pytest.approx(mu * gamma * math.sqrt(3 + gamma**2), rel=1e-10)
    assert q["peak_pressure"] == pytest.approx(1000.0 * 1.75, rel=1e-12)  # 1 kPa/mm at the side wall
    assert q["peak_pressure_z"] == pytest.approx(1.75e-3, rel=1e-12)
    assert q["min_pressure"] == pytest.approx(0.0, abs=1e-9) and q["min_pressure_z"] == pytest.approx(0.0, abs=1e-15)
    r = q["peak_pressure_r"]
    assert 98e-3 - 1e-12 <= r <= 100e-3 + 1e-12 and abs(q["peak_pressure_theta"]) <= math.radians(40) + 1e-12
    lam1 = 0.9  # uniaxial compression along y: J = lam1, von Mises mu |lam1^2 - 1| / lam1
    J, vm = cell_fields(m, state([[1, 0, 0], [0, lam1, 0], [0, 0, 1]], -500.0))
    np.testing.assert_allclose(J, lam1, rtol=1e-12)
    np.testing.assert_allclose(vm, mu * abs(lam1**2 - 1) / lam1, rtol=1e-10)
    q = compute_qoi(m, state([[1, 0, 0], [0, lam1, 0], [0, 0, 1]], -500.0))
    assert q["min_pressure"] == pytest.approx(-500.0 * 1.75, rel=1e-12) and q["peak_pressure"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.slow
def test_drained_limit_matches_elastic_contact():
    """kappa = 1e-11: fluid load fraction < 5% on both surfaces, solid load within 2% of a
    purely elastic contact solve (p = 0, no film) on the same mesh (acceptance 3).  ~1-2 min:
    slow (the default suite's coupled solves are the chain fixture's)."""
    g = BearingGeometry(width=3.5e-3)
    d = solve_bearing(preset("bearing", kappa=1e-11), g, "coarse")
    e = solve_bearing(preset("bearing", kappa=1e-11), g, "coarse", elastic=True)
    assert d.qoi["fluid_load_fraction_bs"] < 0.05 and d.qoi["fluid_load_fraction_ls"] < 0.05
    for k in ("solid_load_bs", "solid_load_ls"):
        assert abs(d.qoi[k] - e.qoi[k]) < 0.02 * e.qoi[k], (k, d.qoi[k], e.qoi[k])
    assert e.qoi["fluid_load_ls"] == 0.0 and e.qoi["force_balance_residual"] < 0.01


def test_bad_input():
    g = BearingGeometry()
    with pytest.raises(ParameterError):
        solve_bearing(preset("bearing"), g, "medium")
    with pytest.raises(ParameterError):
        BearingGeometry(width=20e-3)
    with pytest.raises(ParameterError):
        preset("bearing", kappa=-1.0)
    with pytest.raises(ParameterError):
        solve_bearing(preset("bearing"), g, "coarse", initial=np.zeros(10))
    with pytest.raises(ParameterError, match="reuse = 1 is out of range"):
        solve_bearing(preset("bearing"), g, "coarse", options=BearingOptions(reuse=1.0))


@pytest.mark.slow
def test_kappa_trend_to_1e_16():
    """w = 3.5 mm: the fluid load fraction on both surfaces rises monotonically as kappa falls
    from 1e-13 to 1e-16 in half decades, each solve seeded by the last, and the force balance
    holds to 1 % at every point (acceptance 2 and 4; measured on coarse: BS 0.174, 0.289,
    0.481, 0.637, 0.743, 0.837, 0.945; force balance <= 0.83 %)."""
    g = BearingGeometry(width=3.5e-3)
    prev, bs, ls = None, [], []
    for k in 10.0 ** np.arange(-13.0, -16.01, -0.5):
        prev = solve_bearing(preset("bearing", kappa=k), g, "coarse", initial=prev)
        bs.append(prev.qoi["fluid_load_fraction_bs"])
        ls.append(prev.qoi["fluid_load_fraction_ls"])
        assert prev.qoi["force_balance_residual"] < 0.01, k
    assert np.all(np.diff(bs) > 0) and np.all(np.diff(ls) > 0), (bs, ls)
    assert bs[0] < 0.2 < 0.9 < bs[-1]
    # Fig. 5: the steepest half decade is in the transition (between 1e-13 and 3.2e-15)
    assert np.argmax(np.diff(bs)) <= 2, bs


@pytest.fixture(scope="module")
def width_ratios():
    """Fluid/solid load ratios (BS, LS) at kappa = 1e-15 for w = 1.75, 3.5 and 7 mm (coarse)."""
    out = []
    for w in (1.75e-3, 3.5e-3, 7e-3):
        s = solve_bearing(preset("bearing", kappa=1e-15), BearingGeometry(width=w), "coarse")
        assert s.qoi["force_balance_residual"] < 0.01
        out.append((s.qoi["fluid_solid_ratio_bs"], s.qoi["fluid_solid_ratio_ls"]))
    return np.array(out)


@pytest.mark.slow
def test_width_trend_backing_surface(width_ratios):
    """Fig. 7d: the BS fluid/solid ratio rises with width (measured on coarse: 1.87, 2.94, 4.87)."""
    assert np.all(np.diff(width_ratios[:, 0]) > 0), width_ratios


@pytest.fixture(scope="module")
def width_ratios_default():
    """The same ratios on `default` (nested solves from coarse), where the LS trend holds."""
    out = []
    for w in (1.75e-3, 3.5e-3, 7e-3):
        s = solve_bearing(preset("bearing", kappa=1e-15), BearingGeometry(width=w), "default")
        assert s.qoi["force_balance_residual"] < 0.01
        out.append((s.qoi["fluid_solid_ratio_bs"], s.qoi["fluid_solid_ratio_ls"]))
    return np.array(out)


@pytest.mark.slow
def test_width_trend_on_default(width_ratios_default):
    """Fig. 7d on `default`: both fluid/solid ratios rise with width (measured: BS 1.40, 2.11, 3.26;
    LS 6.58, 7.97, 8.71 for 1.75, 3.5, 7 mm, docs/theory.md).  On coarse the LS ratio is not
    monotone (4.85, 5.52, 5.11): the coarse mesh resolves the BS trend only, so only that is
    asserted there."""
    assert np.all(np.diff(width_ratios_default[:, 0]) > 0), width_ratios_default
    assert np.all(np.diff(width_ratios_default[:, 1]) > 0), width_ratios_default


# ---- command line -------------------------------------------------------------------
def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "porosurrogate.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize("args,fragment", [
    (["bearing", "--kappa", "-1"], "kappa = -1"),
    (["bearing", "--kappa", "0"], "kappa = 0"),
    (["bearing", "--kappa", "nan"], "kappa = nan"),
    (["bearing", "--kappa", "1e-15", "--width", "0.02"], "width = 0.02"),
    (["bearing", "--kappa", "1e-15", "--speed", "0"], "speed = 0"),
    (["bearing", "--kappa", "1e-15", "--interference=-1e-4"], "interference = -0.0001"),
    (["bearing", "--kappa", "1e-15", "--mesh", "huge"], "mesh = 'huge'"),
    (["bearing", "--kappa", "1e-15", "--param", "alpha=2"], "alpha = 2"),
    (["sweep", "--kappa-min=-1e-16"], "kappa-min = -1e-16"),
    (["sweep", "--width", "1e-3,0.5"], "width = 0.5"),
    (["sweep", "--mesh", "huge"], "mesh = 'huge'"),
])
def test_cli_bad_input_is_one_line_and_exit_status_2(args, fragment, tmp_path):
    target = tmp_path / "out.json"
    target.write_text("keep")
    out = _cli(*args, "--json", str(target))
    assert out.returncode == 2, out.stderr
    assert fragment in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert target.read_text() == "keep"  # existing files untouched


@pytest.mark.slow
def test_cli_bearing_json_vtu_plot_and_sweep(tmp_path):
    import json

    import meshio

    j, v, p = tmp_path / "b.json", tmp_path / "b.vtu", tmp_path / "b.png"
    out = _cli("bearing", "--kappa", "1e-13", "--width", "3.5e-3", "--speed", "1", "--json", str(j),
               "--vtu", str(v), "--plot", str(p), "--quiet")
    assert out.returncode == 0, out.stderr
    data = json.loads(j.read_text())
    assert set(data) == {"qoi", "params", "mesh", "solver"} and data["qoi"]["force_balance_residual"] < 0.01
    mesh = meshio.read(v)
    assert {"u", "p"} <= set(mesh.point_data) and {"J", "von_mises", "gap", "film_pressure"} <= set(mesh.cell_data)
    assert p.stat().st_size > 10_000
    s = tmp_path / "s.json"
    out = _cli("sweep", "--kappa-min", "1e-15", "--kappa-max", "1e-13", "--n", "5", "--width", "3.5e-3",
               "--json", str(s), "--plot", str(tmp_path / "s.png"), "--quiet")
    assert out.returncode == 0, out.stderr
    sw = json.loads(s.read_text())
    assert len(sw["chains"]) == 1 and len(sw["chains"][0]["points"]) == 5 and not sw["chains"][0]["failures"]


LOADS = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load")


def test_corrupt_neighbour_state_fails_at_the_initial_guess_of_the_continuation(chain):
    """A neighbour state with a kappa that Newton cannot start from (NaN): the continuation in
    log kappa from it is tried, fails at once, and says so (the default suite's check of the
    fallback; the converging fallbacks are the slow test below)."""
    from types import SimpleNamespace

    s1, _ = chain
    bad = np.full_like(s1.x, np.nan)
    with pytest.raises(ConvergenceError, match=r"\(log kappa kappa=.*\): residual is not finite at the initial guess"):
        solve_bearing(preset("bearing", kappa=1e-15), BearingGeometry(width=3.5e-3), "coarse",
                      initial=SimpleNamespace(x=bad, kappa=1e-14))


@pytest.mark.slow
def test_neighbour_fallbacks_continuation_and_start_up(chain):
    """solve_bearing from a neighbour tries Newton straight to the target (the fixture's s2 converges
    so); if that fails it continues in log kappa from the neighbour's kappa; a neighbour state
    without a kappa falls back to the start-up.  Each path for real on coarse (w = 3.5 mm);
    ~4 min (slow: the default suite checks the failing fallback above)."""
    from types import SimpleNamespace

    s1, _ = chain
    g = BearingGeometry(width=3.5e-3)
    # 15 Newton iterations are too few for the jump 1e-15 -> 1e-13 (Newton straight there takes
    # 32) but enough for half-decade steps: the continuation from the neighbour's kappa converges
    seed = SimpleNamespace(x=s1.x, kappa=1e-15)
    cont = solve_bearing(preset("bearing", kappa=1e-13), g, "coarse", initial=seed,
                         options=BearingOptions(max_iter=15))
    assert cont.stats["continuation_steps"] >= 3  # two decades in steps of at most one
    # a corrupt neighbour state (NaN): Newton from it fails at once; without a kappa to continue
    # from, the start-up runs (no Newton converges from NaN, so a solution can only come from it)
    # and gives the solution the continuation reached.  At kappa = kappa_start the start-up is the
    # wall-in alone, about half a cold solve at 1e-15 (the whole start-up is the fixture's s1)
    assert BearingOptions().kappa_start == 1e-13
    bad = np.full_like(s1.x, np.nan)
    cold = solve_bearing(preset("bearing", kappa=1e-13), g, "coarse", initial=bad)
    for k in LOADS:
        assert cold.qoi[k] == pytest.approx(cont.qoi[k], rel=1e-5), k


def test_campaign_model_solves_what_solve_bearing_solves(chain):
    """snapshots.models.BearingModel (what a campaign runs) seeded like the runner seeds it, with a
    campaign.Seed of the neighbour, gives the fixture's neighbour solve s2 (solve_bearing seeded
    with s1 directly); its fields and reference mesh are the solver's."""
    from porosurrogate.snapshots.campaign import Seed
    from porosurrogate.snapshots.models import BearingModel as CampaignBearing

    s1, s2 = chain
    model = CampaignBearing(mesh="coarse")
    seed = Seed(x=s1.x, kappa=1e-15, width=3.5e-3, speed=1.0, interference=1e-4, index=0)
    res = model.solve({"kappa": 2e-15, "width": 3.5e-3, "speed": 1.0, "interference": 1e-4}, seed)
    assert set(res.qoi) == set(model.qoi_metadata()) | {f"{q}_{c}" for q in ("peak_pressure", "min_pressure")
                                                        for c in ("theta", "r", "z")}
    for k in ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure"):
        assert res.qoi[k] == pytest.approx(s2.qoi[k], rel=1e-6), k
    assert res.stats["continuation_steps"] == 1
    ref = model.reference_mesh()
    np.testing.assert_allclose(model.physical_nodes(ref["nodes"], 3.5e-3), s2.model.space.nodes2_coordinates() * 1e-3,
                               rtol=0, atol=1e-15)
    assert res.fields()["u"].shape == ref["nodes"].shape and res.fields()["p"].shape == (ref["n_vertices"],)
    attrs = model.attrs()
    assert attrs["model"] == "bearing" and attrs["material_alpha"] == 0.9 and "material_kappa" not in attrs
    with pytest.raises(ParameterError, match="unknown parameter 'color'"):
        CampaignBearing(material={"color": 1.0})


def test_cli_bearing_writes_json_vtu_and_figure_of_the_solution(chain, tmp_path, monkeypatch, capsys):
    """``porosurrogate bearing`` in this process, its solve replaced by the fixture's real solution:
    the JSON is the solution's, the VTU holds its fields on the physical mesh, the PNG is written."""
    import json

    import meshio

    from porosurrogate import cli
    from porosurrogate.fom import bearing

    s1, _ = chain
    calls = []

    def solved(material, geometry, mesh="coarse", **kw):
        calls.append((material.kappa, geometry.width, mesh))
        return s1

    monkeypatch.setattr(bearing, "solve_bearing", solved)
    j, v, png = tmp_path / "b.json", tmp_path / "b.vtu", tmp_path / "b.png"
    assert cli.main(["bearing", "--kappa", "1e-15", "--width", "3.5e-3", "--json", str(j), "--vtu", str(v),
                     "--plot", str(png)]) == 0
    assert calls == [(1e-15, 3.5e-3, "coarse")]
    assert "fluid load fraction BS" in capsys.readouterr().out
    data = json.loads(j.read_text())
    assert data["qoi"] == pytest.approx(s1.qoi) and data["mesh"] == s1.mesh_info
    m = meshio.read(v)
    model = s1.model
    np.testing.assert_allclose(m.points, model.mesh.p.T * 1e-3, rtol=1e-15)  # mm -> m
    nv = model.mesh.p.shape[1]
    np.testing.assert_allclose(m.point_data["u"], s1.fields()["u"][:nv], rtol=1e-15)
    np.testing.assert_allclose(m.point_data["p"], s1.fields()["p"], rtol=1e-15)
    tets = m.cells_dict["tetra"]
    J = m.cell_data_dict["J"]["tetra"]
    assert tets.shape[0] == model.mesh.t.shape[1] and np.isfinite(J).all() and (J > 0.8).all() and (J < 1.2).all()
    gap = m.cell_data_dict["gap"]["triangle"]
    assert s1.qoi["min_gap"] <= gap.min() < 2 * s1.qoi["min_gap"]  # facet means >= the quadrature-point minimum
    assert m.cell_data_dict["von_mises"]["tetra"].max() <= s1.qoi["peak_von_mises"] * (1 + 1e-12)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.json", "b.png", "b.vtu"]


def test_cli_sweep_plot_of_real_solutions(chain, tmp_path, monkeypatch):
    """``porosurrogate sweep --plot`` on the fixture's two real solutions (kappa 2e-15 then 1e-15),
    each seeded by the previous one."""
    import json

    from porosurrogate import cli
    from porosurrogate.fom import bearing

    s1, s2 = chain
    seeds = []

    def solved(material, geometry, mesh="coarse", initial=None, **kw):
        seeds.append(None if initial is None else initial.kappa)
        return s2 if material.kappa > 1.5e-15 else s1

    monkeypatch.setattr(bearing, "solve_bearing", solved)
    out, png = tmp_path / "s.json", tmp_path / "s.png"
    assert cli.main(["sweep", "--kappa-min", "1e-15", "--kappa-max", "2e-15", "--n", "2", "--width", "3.5e-3",
                     "--json", str(out), "--plot", str(png), "--quiet"]) == 0
    assert seeds == [None, pytest.approx(2e-15)]
    sw = json.loads(out.read_text())
    pts = sw["chains"][0]["points"]
    assert [p["kappa"] for p in pts] == pytest.approx([2e-15, 1e-15])
    assert pts[1]["qoi"] == pytest.approx(s1.qoi)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_sweep_keeps_the_converged_points_of_a_chain_that_stops(tmp_path, monkeypatch, capsys):
    """A point that does not converge is recorded and its chain goes on from the last converged
    state; the converged points are written and the command reports a solver failure (status 1)."""
    import json
    from types import SimpleNamespace

    from porosurrogate import cli
    from porosurrogate.fom import bearing

    seeds = []

    def fake_solve(material, geometry, mesh="coarse", initial=None, **kw):
        seeds.append(None if initial is None else initial.qoi["force_balance_residual"])
        if 5e-16 < material.kappa < 5e-15:
            raise ConvergenceError("continuation step 1 (log kappa kappa=1e-15): line search failed", [1.0])
        q = dict.fromkeys(("fluid_load_fraction_bs", "fluid_load_fraction_ls", "fluid_solid_ratio_bs",
                           "fluid_solid_ratio_ls", "force_balance_residual"), material.kappa * 1e13)
        return SimpleNamespace(qoi=q, stats={"newton_iterations": 3}, model=None,
                               mesh_info={"level": mesh, "dofs": 1})

    monkeypatch.setattr(bearing, "solve_bearing", fake_solve)
    path = tmp_path / "s.json"
    code = cli.main(["sweep", "--kappa-min", "1e-16", "--kappa-max", "1e-13", "--n", "4", "--width", "2e-3,3e-3",
                     "--json", str(path), "--quiet"])
    assert code == 1
    err = capsys.readouterr().err
    assert "2 of 8 points did not converge" in err and "kappa = 1e-15" in err and len(err.strip().splitlines()) == 1
    sw = json.loads(path.read_text())
    for ch in sw["chains"]:
        assert [p["kappa"] for p in ch["points"]] == pytest.approx([1e-13, 1e-14, 1e-16])
        assert [f["kappa"] for f in ch["failures"]] == pytest.approx([1e-15])
        assert "line search" in ch["failures"][0]["error"]
    # 1e-16 was seeded by the last converged point, 1e-14 (its fake residual is 0.1)
    assert seeds[:4] == [None, pytest.approx(1.0), pytest.approx(0.1), pytest.approx(0.1)]


def test_continuation_jumps_past_a_stall_or_names_the_limit_point():
    """_continue: steps that keep failing near a limit point end in one jump to the target from
    the last converged state; if the jump fails too, the error names the limit point."""
    from porosurrogate.fom.bearing import _continue
    from porosurrogate.fom.newton import NewtonStats

    class Fold:
        """Branches s > -15.4 and s < -15.6; Newton crosses the gap only in a jump of >= 0.5."""

        options = BearingOptions()

        def __init__(self):
            self.param, self.labels, self.finals = None, [], []

        def newton(self, x, solver, label, stats, final=True):
            self.labels.append(label)
            self.finals.append(final)
            s0, s1 = float(x[0]), self.param
            same = (s0 > -15.4) == (s1 > -15.4)
            if -15.6 <= s1 <= -15.4 or not (same or abs(s1 - s0) >= 0.5):
                raise ConvergenceError(f"{label}: line search failed", [1.0])
            stats.iterations += 3
            return np.array([s1])

    def run(target):
        m = Fold()
        x = _continue(m, np.array([-15.0]), -15.0, target, lambda v: setattr(m, "param", v), None, NewtonStats(),
                      [0], "log kappa", 0.5, 1.0, 0.01, lambda v: f"{v:.3f}")
        return m, x

    m, x = run(-16.0)
    assert x[0] == -16.0 and "jump to log kappa -16.000" in m.labels[-1]
    assert m.finals[-1] and not any(m.finals[:-1])  # only the step to the target converges to rtol
    assert sum("jump" in lab for lab in m.labels) == 1
    with pytest.raises(ConvergenceError, match="limit point") as err:
        run(-15.5)  # the target itself lies in the gap
    assert "nor one jump to -15.500" in str(err.value)


# ---- transfer between levels (nested iteration) -----------------------------------------
def test_prolongate_is_exact_for_the_source_fields():
    """coarse -> default reproduces a displacement quadratic and a pore pressure linear in the
    physical coordinates exactly (the source's P2 / P1 spaces contain them), also at target
    points on the curved surfaces outside the source's faceted ones; coarse -> coarse is the
    identity."""
    from porosurrogate.fom.transfer import prolongate

    g = BearingGeometry(width=3.5e-3)
    mc = BearingModel(preset("bearing"), g, "coarse")
    md = BearingModel(preset("bearing"), g, "default")

    def field(model):
        X, Y, Z = model.space.nodes2_coordinates().T
        u = np.stack([X * (Y - 98.0), (Y - 98.0) ** 2, Z * X], axis=1)
        x, y, z = model.mesh.p
        return np.concatenate([u.ravel(), 3.0 * x - 0.5 * (y - 98.0) + 2.0 * z])

    xc = field(mc)
    np.testing.assert_allclose(prolongate(xc, mc, mc), xc, atol=1e-10)
    np.testing.assert_allclose(prolongate(xc, mc, md), field(md), atol=1e-10)


@pytest.mark.slow
def test_default_nested_start_matches_the_continuation_on_default():
    """A cold `default` solve started from the coarse solution (nested iteration) converges to
    the solution of the whole continuation on `default` in far fewer `default` iterations
    (measured at kappa = 1e-15: 17 against 76, QoIs equal to 5 digits)."""
    from dataclasses import replace

    mat, g = preset("bearing", kappa=1e-15), BearingGeometry(width=3.5e-3)
    nested = solve_bearing(mat, g, "default")
    plain = solve_bearing(mat, g, "default", options=replace(BearingOptions(), start_level=None))
    start = nested.stats["start_level"]
    assert start["level"] == "coarse" and "start_level" not in plain.stats
    assert nested.stats["newton_iterations"] - start["newton_iterations"] < 0.5 * plain.stats["newton_iterations"]
    for k in ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load"):
        assert nested.qoi[k] == pytest.approx(plain.qoi[k], rel=1e-4), k
    assert nested.qoi["force_balance_residual"] < 0.01
