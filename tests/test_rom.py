"""The POD-Galerkin reduced model (porosurrogate.rom): projection, ECSW, reduced Newton, files."""

import os
import subprocess
import sys

import numpy as np
import pytest

from porosurrogate.params import BearingGeometry, ParameterError

HERE = os.path.dirname(os.path.abspath(__file__))
TRAIN = os.path.join(HERE, "..", "datasets", "bearing_train.nc")


@pytest.fixture(scope="module")
def train_ds():
    from porosurrogate.snapshots.store import open_dataset

    if not os.path.isfile(TRAIN):
        pytest.skip("datasets/bearing_train.nc is missing")
    return open_dataset(TRAIN)


@pytest.fixture(scope="module")
def few(train_ds):
    """Five converged training samples (positions in the dataset)."""
    return np.flatnonzero(train_ds["status"].values == 0)[:5]


@pytest.fixture(scope="module")
def rom(train_ds, few):
    from porosurrogate.rom import train_rom

    return train_rom(train_ds, tol=1e-6, hyper=True, progress=False, allow_stale=True, indices=few,
                     ecsw_tol=1e-3)


@pytest.fixture(scope="module")
def rom_file(rom, tmp_path_factory):
    """The ``rom`` fixture saved once, for the commands' tests (which only read it)."""
    path = str(tmp_path_factory.mktemp("rom") / "rom.nc")
    rom.save(path)
    return path


def _full_model(rom, kappa, width, speed):
    return rom.full_model(width, speed, kappa)


def test_fields_that_break_the_dirichlet_conditions_are_refused(rom, train_ds, few):
    from porosurrogate.fom.bearing import BearingModel
    from porosurrogate.rom import train_rom

    fm = BearingModel(rom.material, BearingGeometry(width=3e-3, speed=1.0, interference=rom.interference), "coarse")
    node, comp = divmod(int(fm.fixed[fm.fixed < fm.space.n_u][0]), 3)
    bad = train_ds.isel(sample=few[:2]).copy(deep=True)
    bad["u"].values[0, node, comp] = 1e-6  # [m]: a displacement where the bearing is held
    with pytest.raises(ParameterError, match="do not vanish on the constrained DOFs"):
        train_rom(bad, size=2, hyper=False, progress=False, allow_stale=True)


def test_basis_vanishes_on_dirichlet_dofs(rom):
    from porosurrogate.fom.bearing import BearingModel

    assert rom.meta["dirichlet_max"] < 1e-10  # the SVD's round-off there, before it is set to zero
    fm = BearingModel(rom.material, BearingGeometry(width=3e-3, speed=1.0, interference=rom.interference), "coarse")
    assert np.abs(rom.V[fm.fixed]).max() == 0.0
    # orthonormal blocks
    np.testing.assert_allclose(rom.V.T @ rom.V, np.eye(rom.reduced_dimension), atol=1e-10)


def test_projection_of_full_residual_equals_unreduced_reduced_residual(rom):
    """V^T r(V q) and V^T K V of the full model at a width other than the reference equal the
    reduced operator on every element with weight 1 (the sampled geometry mapped to the width)."""
    from porosurrogate.rom.reduced import ReducedOperator
    from porosurrogate.rom.sampled import SampledBearing, extract

    kappa, width, speed = 3e-15, 5.3e-3, 0.7
    fm = _full_model(rom, kappa, width, speed)
    ref = rom.full_model(2e-3, 1.0, 1e-14)
    band = np.flatnonzero(np.isin(ref.ls.facets, ref.film_surface.facets))
    data = extract(ref, np.arange(ref.space.n_elements), np.arange(ref.film_surface.n_facets), band)
    sb = SampledBearing(data, rom.material.replace(kappa=kappa),
                        BearingGeometry(width=width, speed=speed, interference=rom.interference), rom.options, width)
    g = sb.space.global_dofs(fm.space.n_u)
    op = ReducedOperator(sb, rom.V[g], {"cells": np.ones(ref.space.n_elements), "film": np.ones(band.size),
                                        "contact": np.ones(band.size)})
    q = rom.arrays["train_q"][1] * 1.01 + 1e-3 * np.linspace(-1, 1, rom.reduced_dimension)
    r_hat, K_hat = op.evaluate(q)
    x = rom.V @ q
    r, K = fm.problem.evaluate(x)
    # the contact is evaluated on the film-zone band only: off it the penalty pressure is ~1e-270
    Vf = rom.V[fm.problem.free]
    np.testing.assert_allclose(r_hat, rom.V.T @ r, rtol=0, atol=1e-11 * np.abs(rom.V.T @ r).max())
    np.testing.assert_allclose(K_hat, Vf.T @ (K @ Vf), rtol=0, atol=1e-11 * np.abs(K_hat).max())
    # the block-diagonal contraction (what the online solve uses) is the same
    opb = ReducedOperator(sb, rom.V[g], op.weights, r_u=rom.r_u)
    rb, Kb = opb.evaluate(q)
    np.testing.assert_allclose(rb, r_hat, rtol=0, atol=1e-13 * np.abs(r_hat).max())
    np.testing.assert_allclose(Kb, K_hat, rtol=0, atol=1e-13 * np.abs(K_hat).max())


def test_ecsw_weights_reproduce_training_reduced_residuals(rom, train_ds, few):
    """The sampled cells with their weights reproduce the exact projected cell residual of the
    training states (normalised per state and block as in the fit) to the fit tolerance."""
    ru = rom.r_u
    num = den = 0.0
    for j, i in enumerate(few):
        k, w, om = (float(train_ds[c].values[i]) for c in ("kappa", "width", "speed"))
        sb, op = rom.operator(k, w, om)
        q = rom.arrays["train_q"][j]
        x = op.state(q)
        Gs = op.element_contributions("cells", x)  # sampled cells only (weight 1 each)
        hyper = (rom.sample_data["cell_weight"][:, None] * Gs).sum(axis=0)
        # exact: every cell, from an unreduced operator over the same (training) state
        exact = _exact_cells(rom, k, w, om, q)
        for blk in (slice(0, ru), slice(ru, None)):
            nb = np.linalg.norm(exact[blk])
            num += (np.linalg.norm(hyper[blk] - exact[blk]) / nb) ** 2
            den += 1.0
    assert rom.meta["ecsw"]["residual"] <= 1e-3
    # the loads' rows: 4 at each converged state and 4 at its midpoint with its nearest neighbour
    assert rom.meta["ecsw"]["output_rows"] == 2 * 4 * len(few) and rom.meta["ecsw"]["output_midpoints"]
    # they share the fit's budget tol ||b_residual||, with ||b_residual||^2 = 2 blocks a state
    e = rom.meta["ecsw"]
    assert max(e["output_error"]["max"]) * e["output_weight"] <= e["tolerance"] * np.sqrt(2 * e["states"])
    # the fit also had the perturbed states: on the converged ones alone the error is of the same order
    assert np.sqrt(num) <= 3e-3 * np.sqrt(den)


def _exact_cells(rom, k, w, om, q):
    """The projected cell residual of every cell (weight 1) at q."""
    from porosurrogate.rom.reduced import element_contributions

    sb, V = _all_cells_operator(rom, k, w, om)
    return element_contributions(sb, V, "cells", V @ q).sum(axis=0)


def _all_cells_operator(rom, k, w, om):
    """(SampledBearing over every cell, the film zone and the contact band, its local basis) at a
    parameter point (the extraction is cached on the model)."""
    from porosurrogate.rom.sampled import SampledBearing, extract

    cache = rom.__dict__.setdefault("_test_all_cells", {})
    if "data" not in cache:
        ref = rom.full_model(2e-3, 1.0, 1e-14)
        band = np.flatnonzero(np.isin(ref.ls.facets, ref.film_surface.facets))
        cache["data"] = extract(ref, np.arange(ref.space.n_elements), np.arange(ref.film_surface.n_facets), band)
    sb = SampledBearing(cache["data"], rom.material.replace(kappa=k), BearingGeometry(width=w, speed=om,
                                                                                     interference=rom.interference),
                        rom.options, w)
    return sb, rom.V[sb.space.global_dofs(rom.n_u)]


def test_load_gradients_match_central_differences_of_the_reduced_loads(rom, train_ds, few):
    """rom.goal's forward-difference gradients of the four loads against central differences
    of rom.qoi.reduced_loads on the whole local state, and the backing fluid load's gradient
    against its exact coefficients (it is linear in the pressure coordinates)."""
    from porosurrogate.rom.goal import load_gradients
    from porosurrogate.rom.qoi import reduced_loads

    k, w, om = (float(train_ds[c].values[few[1]]) for c in ("kappa", "width", "speed"))
    sb, V = _all_cells_operator(rom, k, w, om)
    q = rom.arrays["train_q"][1]
    rows = np.unique(np.concatenate([sb.local_dofs(n).ravel() for n in ("film", "contact")]))
    Q, grad = load_gradients(rom.arrays, rom.r_u, sb, V, rows, q)
    np.testing.assert_allclose(Q, reduced_loads(rom.arrays, rom.r_u, sb, q, V @ q), rtol=1e-14)
    h = 1e-7 * np.linalg.norm(q)  # the contact load is stiff: larger central steps are off by 1e-4
    central = np.stack([(reduced_loads(rom.arrays, rom.r_u, sb, q + h * e, V @ (q + h * e))
                         - reduced_loads(rom.arrays, rom.r_u, sb, q - h * e, V @ (q - h * e))) / (2 * h)
                        for e in np.eye(q.size)])
    scale = np.abs(central).max(axis=0)
    assert np.all(np.abs(grad - central).max(axis=0) <= 1e-4 * scale)  # the contact load's: ~1e-5
    a = rom.arrays
    exact = (a["qoi_backing_p"] * (-a["qoi_backing_normal"][..., 1]) * a["qoi_backing_dx"] * sb.stretch).sum(axis=(1, 2))
    np.testing.assert_allclose(grad[rom.r_u:, 0], exact, rtol=1e-6, atol=1e-9 * np.abs(exact).max())
    assert np.all(grad[:rom.r_u, 0] == 0.0) and np.all(grad[rom.r_u:, 1] == 0.0)


def test_output_rows_predict_the_loads_change_of_other_weights(rom, train_ds, few):
    """The loads' rows (rom.goal) are the linearised relative load errors of a weighting: cell
    weights 1 + 5 % sin(e) move the reduced solution at a training point, and the loads move by
    -(a . xi - t) max(|Q|, floor) to first order (second-order terms: ~5 % of the change)."""
    from porosurrogate.rom.goal import FLOOR, state_output_rows
    from porosurrogate.rom.qoi import LOADS, reduced_loads
    from porosurrogate.rom.reduced import element_contributions
    from porosurrogate.rom.train import unreduced, with_cell_weights

    j = 2
    k, w, om = (float(train_ds[c].values[few[j]]) for c in ("kappa", "width", "speed"))
    full = unreduced(rom)
    base = full.solve(k, w, om, start=j)
    sb, V = _all_cells_operator(rom, k, w, om)
    q = base.q
    G = element_contributions(sb, V, "cells", V @ q)
    a, t, _ = state_output_rows(sb, V, rom.r_u, rom.arrays, q, G)
    xi = 1.0 + 0.05 * np.sin(np.arange(G.shape[0]))
    moved = with_cell_weights(full, xi).solve(k, w, om, start=j)
    Q = reduced_loads(rom.arrays, rom.r_u, sb, q, V @ q)
    predicted = -(a @ xi - t) * np.maximum(np.abs(Q), FLOOR * abs(Q[2] + Q[3]))  # nondimensional, half width
    actual = np.array([moved.qoi[n] - base.qoi[n] for n in LOADS]) / (2.0 * sb.scales.force)
    assert np.all(np.abs(actual) > 1e-9 * np.abs(Q))  # the weights do move every load
    np.testing.assert_allclose(actual, predicted, rtol=0.1)


def test_all_snapshots_in_basis_reproduce_a_training_sample(train_ds, few):
    """Every snapshot in the basis, no hyper-reduction: the reduced solve at a training point,
    started from another training sample, lands on the stored solution."""
    from porosurrogate.rom import train_rom

    rom = train_rom(train_ds, size=len(few), hyper=False, progress=False, allow_stale=True, indices=few,
                    indicator_vertices=5)
    i = few[2]
    k, w, om = (float(train_ds[c].values[i]) for c in ("kappa", "width", "speed"))
    sol = rom.solve(k, w, om, start=0)
    assert sol.newton["history"][-1] <= rom.meta["atol"] * 1e3
    f = sol.fields()
    p, u = train_ds["p"].values[i], train_ds["u"].values[i]
    assert np.linalg.norm(f["p"] - p) / np.linalg.norm(p) < 1e-6
    assert np.linalg.norm(f["u"] - u) / np.linalg.norm(u) < 1e-6
    for name in ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure"):
        ref = float(train_ds[name].values[i])
        assert abs(sol.qoi[name] - ref) <= 1e-5 * abs(ref) + 1e-9, name


def test_reduced_qois_match_full_qois_of_the_reconstructed_state(rom, train_ds):
    """The mesh-free QoIs equal fom.qoi.compute_qoi of the reconstructed state."""
    from porosurrogate.fom.qoi import compute_qoi

    k, w, om = 2e-15, 4.1e-3, 1.3
    sol = rom.solve(k, w, om)
    fm = _full_model(rom, k, w, om)
    q = compute_qoi(fm, sol.state())
    for name in ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure",
                 "min_pressure", "min_gap", "backing_reaction", "peak_pressure_z"):
        assert sol.qoi[name] == pytest.approx(q[name], rel=1e-9, abs=1e-14), name
    assert sol.qoi["peak_von_mises"] <= q["peak_von_mises"] * (1 + 1e-12)
    assert sol.qoi["peak_von_mises"] >= 0.9 * q["peak_von_mises"]
    assert sol.indicators["force_balance_defect"] == sol.qoi["force_balance_residual"]
    assert sol.indicators["reduced_residual"] <= 1e3 * rom.meta["atol"]


def test_error_indicator_is_the_half_basis_pressure_change(rom):
    """The indicator is ||p - p_h|| / ||p|| with p_h one Newton step of the leading-half
    sub-model (built here independently by truncation) from the truncated coordinates, its
    cells tangent the leading-half block of the solve's lagged one (the leading-half block of the
    full model's cells tangent is the sub-model's own at the same state)."""
    from porosurrogate.rom.train import truncated

    k, w, om = 2e-15, 4.1e-3, 1.3
    sol = rom.solve(k, w, om)
    assert sol.error_indicator == sol.indicators["hierarchical_p"]
    half = truncated(rom, rom.r_u // 2, rom.r_p // 2)
    cols = np.concatenate([np.arange(half.r_u), rom.r_u + np.arange(half.r_p)])
    _, op = half.operator(k, w, om)
    _, op_full = rom.operator(k, w, om)
    q_pad = np.zeros_like(sol.q)
    q_pad[cols] = sol.q[cols]  # the truncated state, in the full coordinates
    K_cells_full = op_full.evaluate_terms(q_pad, ["cells"])["cells"][1]
    K_cells_half = op.evaluate_terms(sol.q[cols], ["cells"])["cells"][1]
    np.testing.assert_allclose(K_cells_full[np.ix_(cols, cols)], K_cells_half, rtol=0,
                               atol=1e-12 * np.abs(K_cells_half).max())
    qh = sol.q[cols]
    r, K = op.evaluate(qh)
    K = K - op.evaluate_terms(qh, ["cells"])["cells"][1] + sol.newton["lagged_tangent"][np.ix_(cols, cols)]
    qh = qh - np.linalg.solve(K, r)
    p = rom.V[rom.n_u:] @ sol.q
    p_h = half.V[rom.n_u:] @ qh
    est = np.linalg.norm(p - p_h) / np.linalg.norm(p)
    assert np.isfinite(est) and est > 0
    assert sol.error_indicator == pytest.approx(est, rel=1e-8)


def test_lagged_cells_tangent_reaches_the_plain_newton_root(rom):
    """The terms' reduced residuals and tangents sum to the operator's; reduced Newton with the
    cells' tangent lagged lands on the root of plain Newton (the residual is always exact) and
    evaluates the cells' tangent less often."""
    from porosurrogate.rom.reduced import ReducedOperator
    from porosurrogate.rom.solve import reduced_newton

    k, w, om = 2e-15, 4.1e-3, 1.3
    _, op = rom.operator(k, w, om)
    q0 = rom.arrays["train_q"][rom.nearest(k, w, om)]
    r, K = op.evaluate(q0)
    parts = op.evaluate_terms(q0, list(op.weights))
    np.testing.assert_allclose(sum(p[0] for p in parts.values()), r, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(sum(p[1] for p in parts.values()), K, rtol=1e-12, atol=1e-14)
    assert op.lagged_terms == ("cells",)
    # the single-precision projection of the lagged tangent: ~1e-7 off, the residual untouched
    single = op.evaluate_terms(q0, ["cells"], lagged_single=True)["cells"]
    K_cells = parts["cells"][1]
    np.testing.assert_array_equal(single[0], parts["cells"][0])
    assert 0 < np.abs(single[1] - K_cells).max() <= 1e-5 * np.abs(K_cells).max()
    dense = ReducedOperator(op.sampled, op.V, op.weights)  # V treated as dense: the same in single
    np.testing.assert_allclose(dense.evaluate_terms(q0, ["cells"], lagged_single=True)["cells"][1], single[1],
                               rtol=0, atol=1e-5 * np.abs(K_cells).max())
    # the state V q is reused only for the same coordinates, also after an in-place change of q
    q = q0.copy()
    op.evaluate(q, want_matrix=False)
    q[rom.r_u] += 1e-3
    np.testing.assert_allclose(op.evaluate(q, want_matrix=False)[0], rom.operator(k, w, om)[1].evaluate(
        q, want_matrix=False)[0], rtol=0, atol=1e-14 * np.abs(r).max())
    q_plain, plain = reduced_newton(op, q0, atol=rom.meta["atol"], refresh=0.0)
    q_lag, lag = reduced_newton(op, q0, atol=rom.meta["atol"], refresh=0.8)
    assert plain["surface_tangents"] == 0 and plain["history"][-1] <= 1e3 * rom.meta["atol"]
    assert lag["history"][-1] <= 1e3 * rom.meta["atol"]
    assert lag["tangents"] < plain["tangents"]
    assert np.linalg.norm(q_lag - q_plain) <= 1e-6 * np.linalg.norm(q_plain)


def test_split_newton_reaches_the_plain_newton_root_in_fewer_outer_steps(rom):
    """The surface terms' evaluation on their own DOFs equals their part of the full evaluation;
    split Newton (inner iterations on the surface terms, the cells linearised) lands on plain
    Newton's root with fewer outer steps, each one exact cells residual."""
    from porosurrogate.rom.solve import reduced_newton, split_newton

    k, w, om = 2e-15, 4.1e-3, 1.3
    _, op = rom.operator(k, w, om)
    q0 = rom.arrays["train_q"][rom.nearest(k, w, om)]
    parts = op.evaluate_terms(q0, list(op.weights))
    r_surf, K_surf = op.evaluate_surface(q0)
    scale = np.abs(parts["cells"][0]).max()
    np.testing.assert_allclose(r_surf, parts["film"][0] + parts["contact"][0], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(K_surf, parts["film"][1] + parts["contact"][1], rtol=0,
                               atol=1e-12 * np.abs(K_surf).max())
    q_plain, plain = reduced_newton(op, q0, atol=rom.meta["atol"], refresh=0.0)
    q_split, split = split_newton(op, q0, atol=rom.meta["atol"])
    assert split["history"][-1] <= rom.meta["atol"]
    assert split["iterations"] < plain["iterations"] and split["tangents"] <= plain["tangents"]
    assert split["inner_iterations"] >= split["iterations"]
    assert np.linalg.norm(q_split - q_plain) <= 1e-6 * np.linalg.norm(q_plain)


def test_continuation_fallback_lands_on_the_direct_root_and_fails_fast_at_its_start(rom, train_ds, few):
    """The continuation (the fallback after Newton fails) starts from the reduced solution at the
    training sample's own parameters and ends on the root that direct Newton finds; when Newton
    fails already there, it stops with a message naming the sample."""
    from porosurrogate.fom.newton import ConvergenceError

    k, w, om = 2e-15, 4.1e-3, 1.3
    sb, op = rom.operator(k, w, om)
    i0 = rom.nearest(k, w, om)
    direct = rom.solve(k, w, om, start=i0)
    q, info, steps = rom._continuation(op, sb, i0, k, w, om, "test", ConvergenceError("direct failed", [1.0]))
    assert steps >= 2 and info["history"][-1] <= 1e3 * rom.meta["atol"]
    assert np.linalg.norm(q - direct.q) <= 1e-6 * np.linalg.norm(direct.q)
    broken = rom.arrays["train_q"].copy()
    rom.arrays["train_q"][i0] = np.nan  # no reduced solution from a NaN start
    try:
        with pytest.raises(ConvergenceError, match=f"training sample {int(rom.arrays['train_sample'][i0])}'s own"):
            rom._continuation(op, sb, i0, k, w, om, "test", ConvergenceError("direct failed", [1.0]))
    finally:
        rom.arrays["train_q"][:] = broken


def test_failed_start_falls_back_to_the_next_nearest_training_states(rom):
    """Where every Newton variant fails from the nearest training state (here a NaN start), split
    Newton tries the next nearest states' coordinates before the continuation, and the answer names
    the sample it started from; with those gone too, the solve fails at the continuation's start."""
    from porosurrogate.fom.newton import ConvergenceError

    k, w, om = 2e-15, 4.1e-3, 1.3
    order = rom.nearest_order(k, w, om)
    second = rom.solve(k, w, om, start=int(order[1]))
    saved = rom.arrays["train_q"].copy()
    try:
        rom.arrays["train_q"][order[0]] = np.nan
        sol = rom.solve(k, w, om)
        assert sol.start_sample == int(rom.arrays["train_sample"][order[1]])
        np.testing.assert_allclose(sol.q, second.q, rtol=0, atol=1e-6 * np.linalg.norm(second.q))
        rom.arrays["train_q"][order[: 1 + rom.EXTRA_STARTS]] = np.nan
        with pytest.raises(ConvergenceError, match="own parameters"):
            rom.solve(k, w, om)
    finally:
        rom.arrays["train_q"][:] = saved


def test_save_load_roundtrip_and_refusals(rom, tmp_path):
    from porosurrogate.rom import load_rom

    path = str(tmp_path / "rom.nc")
    rom.save(path)
    back = load_rom(path)
    a = rom.solve(1e-14, 3e-3, 1.0)
    b = back.solve(1e-14, 3e-3, 1.0)
    assert a.qoi == b.qoi
    np.testing.assert_array_equal(a.q, b.q)
    # truncated
    raw = open(path, "rb").read()
    bad = tmp_path / "trunc.nc"
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ParameterError):
        load_rom(str(bad))
    # edited array content (same shapes): refused by the content hash
    import netCDF4

    edited = tmp_path / "edited.nc"
    edited.write_bytes(raw)
    with netCDF4.Dataset(str(edited), "a") as nc:
        nc.variables["s_cell_weight"][0] = 123.0
    with pytest.raises(ParameterError, match="content"):
        load_rom(str(edited))
    # another FOM version
    other = type(rom)(dict(rom.meta, fom_source_sha256="0" * 64), dict(rom.arrays))
    op = str(tmp_path / "other.nc")
    other.save(op)
    with pytest.raises(ParameterError, match="FOM version"):
        load_rom(op)
    # a snapshot dataset is not a reduced model
    with pytest.raises(ParameterError, match="not a porosurrogate reduced model"):
        load_rom(TRAIN)
    with pytest.raises(ParameterError, match="does not exist"):
        load_rom(str(tmp_path / "missing.nc"))


@pytest.mark.parametrize("kappa,width,speed", [(-1e-14, 3e-3, 1.0), (float("nan"), 3e-3, 1.0),
                                               (1e-14, 20e-3, 1.0), (1e-14, 3e-3, 0.0)])
def test_bad_input(rom, kappa, width, speed):
    with pytest.raises(ParameterError):
        rom.solve(kappa, width, speed)


def test_cli_errors_are_one_line_exit_2(tmp_path):
    env = dict(os.environ)
    cmd = [sys.executable, "-m", "porosurrogate.cli", "rom", "--model", str(tmp_path / "none.nc"),
           "--kappa", "1e-14", "--width", "3e-3", "--speed", "1"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "does not exist" in p.stderr
    cmd = [sys.executable, "-m", "porosurrogate.cli", "train-rom", "--dataset", TRAIN, "--tol", "2",
           "--out", str(tmp_path / "r.nc")]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert p.returncode == 2 and "--tol" in p.stderr
    assert not (tmp_path / "r.nc").exists()


def test_rom_and_validate_commands_on_training_samples(rom_file, train_ds, few, tmp_path, capsys):
    """`rom` and `validate --model ROM.nc` end to end: at samples the basis was built from, the
    reduced answers are the dataset's, and the report has the reduced model's keys."""
    import json

    from porosurrogate.cli import main

    i = int(few[1])
    k, w, s = (float(train_ds[p].values[i]) for p in ("kappa", "width", "speed"))
    vtu = tmp_path / "r.vtu"
    assert main(["rom", "--model", rom_file, "--kappa", repr(k), "--width", repr(w), "--speed", repr(s),
                 "--json", "-", "--quiet", "--check", "--vtu", str(vtu)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("online_time", "reduced_dimension", "sampled_elements", "error_indicator", "full_residual"):
        assert key in out, key
    import meshio

    mesh = meshio.read(vtu)
    assert {"u", "p"} <= set(mesh.point_data), list(mesh.point_data)
    assert out["total_load"] == pytest.approx(float(train_ds["total_load"].values[i]), rel=1e-3)
    subset = tmp_path / "subset.nc"
    train_ds.isel(sample=few[:3]).to_netcdf(subset, engine="netcdf4")
    assert main(["validate", "--model", rom_file, "--dataset", str(subset), "--json", "-", "--quiet"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["model"] == "rom" and rep["n_test"] == 3
    assert rep["qoi"]["total_load"]["max_rel_error"] < 1e-2
    for key in ("online_time", "fom_time", "speedup"):
        assert rep[key] > 0, key


def test_validate_refuses_a_dataset_without_fields_or_of_another_mesh(rom_file, train_ds, few, tmp_path, capsys):
    """The reduced model's field errors need u and p of the test set's own mesh level: a dataset
    without fields, or of another level, is one line and exit 2."""
    from porosurrogate.cli import main

    one = train_ds.isel(sample=[int(few[0])])
    other = one.copy()
    other.attrs["mesh_level"] = "default"
    cases = ((one.drop_vars(["u", "p"]), "has no fields"), (other, "the dataset's mesh level is 'default'"))
    for i, (ds, msg) in enumerate(cases):
        ds.to_netcdf(tmp_path / f"bad{i}.nc", engine="netcdf4")
        assert main(["validate", "--model", rom_file, "--dataset", str(tmp_path / f"bad{i}.nc"), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], err


def test_validate_fom_resolves_the_full_model_cold_and_seeded(rom_file, train_ds, few, tmp_path, capsys):
    """``validate --fom`` at one training sample (a cold coarse start-up, 30-75 s, kept in the
    default suite so that CI covers ``fom_resolve``): the full model solved cold and from the
    nearest training state, both converging; the seeded solve, which starts at (nearly) its own
    root, is the faster; the speed-ups are the medians' ratios."""
    import json

    from porosurrogate.cli import main

    subset = tmp_path / "one.nc"
    train_ds.isel(sample=[int(few[1])]).to_netcdf(subset, engine="netcdf4")
    assert main(["validate", "--model", rom_file, "--dataset", str(subset), "--fom", "--json", "-", "--quiet"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["fom_failures"] == [] and len(rep["fom_cold_times"]) == len(rep["fom_seeded_times"]) == 1
    assert 0 < rep["fom_seeded_time"] < rep["fom_cold_time"]
    assert rep["speedup_cold"] == pytest.approx(rep["fom_cold_time"] / rep["online_time"])
    assert rep["speedup_seeded"] == pytest.approx(rep["fom_seeded_time"] / rep["online_time"])
    assert rep["fom_seed"] in ("training dataset state", "training state reconstructed from the basis")


def test_train_rom_command_writes_model_and_figure(train_ds, few, tmp_path, capsys):
    """`train-rom` on five samples in two campaign files (2 + 3) without hyper-reduction: the
    files are concatenated, the model file loads, the singular-value figure is written, and the
    JSON states the sizes asked for."""
    import json

    from porosurrogate.cli import main
    from porosurrogate.rom import load_rom

    parts = [str(tmp_path / "two.nc"), str(tmp_path / "three.nc")]
    train_ds.isel(sample=few[:2]).to_netcdf(parts[0], engine="netcdf4")
    train_ds.isel(sample=few[2:]).to_netcdf(parts[1], engine="netcdf4")
    out, png = tmp_path / "r.nc", tmp_path / "sv.png"
    assert main(["train-rom", "--dataset", *parts, "--size", "4", "--no-hyper", "--out", str(out),
                 "--plot", str(png), "--json", "-", "--quiet"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["model"] == "rom" and rep["basis"] == {"u": 4, "p": 4} and rep["reduced_dimension"] == 8
    assert rep["n_train"] == 5
    assert rep["sampled_elements"]["cells"] == rep["sampled_elements"]["cells_total"]  # no hyper-reduction
    assert png.stat().st_size > 10_000
    model = load_rom(str(out))
    assert model.kind == "rom" and model.meta["dataset"] == parts
    np.testing.assert_allclose(model.arrays["train_kappa"], train_ds["kappa"].values[few])


def test_train_rom_help_states_the_model_defaults(capsys):
    """The parser is built without importing the reduced model (every command builds it), so its
    help text states the defaults as literals: they must be the ones ``train_rom`` uses."""
    from porosurrogate.cli import main
    from porosurrogate.rom.model import (DEFAULT_BAND_WEIGHT, DEFAULT_ECSW_TOL, DEFAULT_EXACT_FILM_CELLS,
                                         DEFAULT_OUTPUT_MIDPOINTS, DEFAULT_OUTPUT_WEIGHT, DEFAULT_SIZE)

    with pytest.raises(SystemExit):
        main(["train-rom", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default {DEFAULT_SIZE[0]},{DEFAULT_SIZE[1]}," in text
    assert f"(default {DEFAULT_BAND_WEIGHT:g};" in text
    assert f"ECSW fit tolerance (default {DEFAULT_ECSW_TOL:.0e},".replace("e-0", "e-") in text
    assert f"others (default: {'on' if DEFAULT_EXACT_FILM_CELLS else 'off'})" in text
    assert f"training states (default {DEFAULT_OUTPUT_WEIGHT:g};" in text
    assert f"nearest neighbour (default: {'on' if DEFAULT_OUTPUT_MIDPOINTS else 'off'})" in text
    from porosurrogate.rom.clustered import DEFAULT_CLUSTER_ECSW_TOL, DEFAULT_CLUSTER_SIZE

    assert DEFAULT_CLUSTER_ECSW_TOL == DEFAULT_ECSW_TOL  # the help states one default for both
    assert f"(default {DEFAULT_CLUSTER_SIZE})" in text
