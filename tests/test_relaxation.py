"""Acceptance checks of the confined-compression relaxation tests (issue 2)."""

import numpy as np
import pytest

from porosurrogate.fom import newton as newton_module
from porosurrogate.fom.analytic import consolidation_coefficient, mow_ramp_stress, terzaghi
from porosurrogate.fom.relaxation import (
    RelaxationConfig, relaxation_sweep, run_relaxation,
)
from porosurrogate.params import ParameterError, preset

CART = preset("cartilage")
H = 1e-3


def consolidation_time(m):
    return H**2 / consolidation_coefficient(m.mobility, m.aggregate_modulus, m.alpha, m.storage)


def test_small_strain_load_test_matches_biot_consolidation():
    """Acceptance 1: settlement and bottom pressure within 1 % at every output time (default resolution)."""
    q = 10.0
    cfg = RelaxationConfig(CART, test="load", load=q, t_end=3 * consolidation_time(CART))
    h = run_relaxation(cfg, progress=False).history
    w, p = terzaghi(h["time"], q, H, CART.mobility, CART.aggregate_modulus, CART.alpha, CART.storage)
    assert np.abs(h["top_displacement"] - w).max() <= 0.01 * w[-1]
    assert np.abs(h["bottom_pressure"] - p).max() <= 0.01 * p[0]
    # the undrained pressure is not the applied load: p0 = alpha q / (alpha^2 + S M)
    assert h["bottom_pressure"][0] == pytest.approx(p[0], rel=2e-3) and p[0] / q > 1.05


def test_ramp_relaxation_matches_mow_1980():
    """Acceptance 2: alpha = 1, S = 0, small-strain ramp; reaction within 2 % (of its peak) at every time."""
    m = CART.replace(alpha=1.0, chi=0.0)
    strain, rate = 1e-4, 0.25e-9  # 400 s ramp, like the paper's test
    cfg = RelaxationConfig(m, test="displacement", strain=strain, rate=rate, t_end=4000.0)
    h = run_relaxation(cfg, progress=False).history
    sigma = mow_ramp_stress(h["time"], strain, cfg.ramp_time, H, m.mobility, m.aggregate_modulus, n_terms=2000)
    reaction_stress = h["top_reaction"] / H**2
    assert np.abs(reaction_stress - sigma).max() <= 0.02 * sigma.max()
    # and the test is discriminating: the peak exceeds the equilibrium stress by far
    assert sigma.max() > 2 * m.aggregate_modulus * strain


def test_ten_percent_compression_equilibrium_is_exact():
    """Acceptance 3: solid stress = exact uniaxial stress of the energy (1e-6); pressure < 0.1 % of peak."""
    cfg = RelaxationConfig(CART, test="displacement", strain=0.1, t_end=60000.0, steps=160)
    res = run_relaxation(cfg, progress=False)
    h = res.history
    exact = CART.uniaxial_stress(0.9)
    assert exact == pytest.approx(59.0e3, abs=60.0)
    for key in ("top_solid_stress", "bottom_solid_stress"):
        assert abs(h[key][-1] - exact) <= 1e-6 * exact
    assert abs(h["bottom_pressure"][-1]) < 1e-3 * h["bottom_pressure"].max()
    # the paper's Fig. 3a: backing-surface solid stress ~13 kPa at the end of the 400 s ramp
    i = np.argmin(np.abs(h["time"] - 400.0))
    assert 10e3 < h["bottom_solid_stress"][i] < 18e3


def _observed_order(values, ref):
    e = np.abs(np.asarray(values) - ref)
    return np.log2(e[:-1] / e[1:])


@pytest.mark.parametrize("scheme,order", [("euler", 1.0), ("bdf2", 2.0)])
def test_time_step_convergence_order(scheme, order):
    """Acceptance 4 (time): refinement at fixed mesh, against a 16x finer step."""
    t_end = 0.2 * consolidation_time(CART)

    def final(steps):
        cfg = RelaxationConfig(CART, test="load", load=10.0, t_end=t_end, steps=steps, mesh="coarse",
                               scheme=scheme)
        return run_relaxation(cfg, progress=False).history["top_displacement"][-1]

    ref = final(320)
    orders = _observed_order([final(n) for n in (10, 20, 40)], ref)
    assert np.all(np.abs(orders - order) < 0.35), orders


def test_mesh_convergence_order():
    """Acceptance 4 (space): uniform meshes n_z = 4, 8, 16 against n_z = 64; P2/P1 gives order 2."""
    t_end = 0.2 * consolidation_time(CART)

    def final(nz):
        cfg = RelaxationConfig(CART, test="load", load=10.0, t_end=t_end, steps=30, mesh=(1, nz, 1.0))
        h = run_relaxation(cfg, progress=False).history
        return np.array([h["top_displacement"][-1], h["bottom_pressure"][-1]])

    ref = final(64)
    orders = _observed_order([final(n) for n in (4, 8, 16)], ref)
    assert np.all((orders > 1.7) & (orders < 2.5)), orders


def test_relaxation_time_scales_with_eta_over_kappa():
    """Acceptance 5: t90 * kappa / eta constant within 3 % over 1e-19 ... 1e-13, and equal to the
    small-strain analysis (a 10 Pa load: at 10 kPa finite strain shortens t90 by ~3.5 %)."""
    kappas = np.logspace(-19, -13, 4)
    sweep = relaxation_sweep(CART, kappas, test="load", load=10.0, mesh="coarse", steps=80, progress=False)
    scaled = sweep.t90 * kappas / CART.viscosity
    assert np.ptp(scaled) <= 0.03 * scaled.mean()
    # analytical t90 of the bottom pressure (small strain): solve p_bottom(t) = 0.1 p0
    m = CART.replace(kappa=kappas[0])
    t = np.geomspace(1e-3, 3, 4000) * consolidation_time(m)
    _, p = terzaghi(t, 10.0, H, m.mobility, m.aggregate_modulus, m.alpha, m.storage)
    t90_exact = t[np.argmax(p <= 0.1 * p[0])]
    assert sweep.t90[0] == pytest.approx(t90_exact, rel=0.03)


def test_newton_converges_quadratically(monkeypatch):
    """A large-strain ramp step: e_{k+1} / e_k^2 stays bounded while e falls by many decades."""
    histories = []
    original = newton_module.newton

    def spy(*args, **kwargs):
        x, st = original(*args, **kwargs)
        histories.append(st.history)
        return x, st

    import porosurrogate.fom.relaxation as relax

    monkeypatch.setattr(relax, "newton", spy)
    run_relaxation(RelaxationConfig(CART, test="displacement", t_end=800.0, steps=8, mesh="coarse"), progress=False)
    h = np.array(max(histories, key=lambda h: h[0]))  # the hardest step
    e = h / h[0]
    assert len(e) >= 3 and e[-1] < 1e-8
    rates = e[1:] / e[:-1] ** 2
    assert np.all(rates[: len(e) - 2] < 1e3), e


def test_bad_configuration_values():
    with pytest.raises(ParameterError, match="t_end"):
        RelaxationConfig(CART, test="displacement", t_end=100.0)  # shorter than the 400 s ramp
    with pytest.raises(ParameterError, match="test = 'creep'"):
        RelaxationConfig(CART, test="creep")
    with pytest.raises(ParameterError, match="steps"):
        RelaxationConfig(CART, steps=2)
