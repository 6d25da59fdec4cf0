"""Confined-compression relaxation tests of a poroelastic cube (paper Fig. 3 and 4).

Cube of side H (1 mm): bottom fixed and sealed, sides on rollers and sealed,
top drained (p = 0).  ``displacement`` test: the top is displaced by
``strain * H`` at ``rate`` [m/s], then held.  ``load`` test: a step traction
``load`` [Pa] on the top at t = 0 (dead load), held.  Backward Euler in time on
a graded time grid; the load test starts from the undrained (t = 0+) state.

Histories (SI, compression and settlement positive): time, top displacement,
mean fluid pressure on the bottom, mean solid (effective) normal stress
-P_s,zz on top and bottom, total reaction force on the top.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from skfem import ElementTetP1, ElementTetP2, FacetBasis, LinearForm, asm
from tqdm.auto import tqdm

from ..params import Material, ParameterError, _check, check_mesh_level
from .analytic import consolidation_coefficient
from .linsolve import make_solver
from .mesh import cube_mesh
from .newton import ConvergenceError, NewtonStats, newton
from .problem import BiotCellTerm, Problem
from .scaling import Scales
from .space import MixedSpace

TESTS = ("displacement", "load")
SCHEMES = ("bdf2", "euler")


@dataclass
class RelaxationConfig:
    """Settings of one relaxation test (SI).  ``steps`` is the total number of time steps."""

    material: Material
    test: str = "displacement"
    load: float = 10e3
    strain: float = 0.1
    rate: float = 0.25e-6
    t_end: float = 7000.0
    steps: int = 120
    mesh: str | tuple = "default"  # a level name, or (n_xy, n_z, grading ratio)
    height: float = 1e-3
    solver: str = "auto"
    scheme: str = "bdf2"

    def __post_init__(self):
        if self.scheme not in SCHEMES:
            raise ParameterError(f"scheme = {self.scheme!r} is unknown: allowed {', '.join(SCHEMES)}")
        if self.test not in TESTS:
            raise ParameterError(f"test = {self.test!r} is unknown: allowed {', '.join(TESTS)}")
        _check("load", self.load, 0.0, None, unit="Pa")
        _check("strain", self.strain, 0.0, 0.5, unit="(fraction of the height)")
        _check("rate", self.rate, 0.0, None, unit="m/s")
        _check("height", self.height, 0.0, None, unit="m")
        if int(self.steps) != self.steps or self.steps < 4:
            raise ParameterError(f"steps = {self.steps} is out of range: allowed integers >= 4")
        if isinstance(self.mesh, str):
            check_mesh_level(self.mesh)
        if self.test == "displacement":
            _check("t_end", self.t_end, self.ramp_time, None, unit=f"s (must exceed the ramp time {self.ramp_time:g} s)")
        else:
            _check("t_end", self.t_end, 0.0, None, unit="s")

    @property
    def ramp_time(self) -> float:
        return self.strain * self.height / self.rate


@dataclass
class RelaxationResult:
    config: RelaxationConfig
    history: dict
    dofs: int
    wall_time: float
    stats: NewtonStats
    solver: str
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        out = {k: [float(v) for v in vals] for k, vals in self.history.items()}
        out.update(
            dofs=int(self.dofs), wall_time=self.wall_time, solver=self.solver,
            steps=len(self.history["time"]) - 1, newton_iterations=self.stats.iterations,
            test=self.config.test, mesh=self.config.mesh, params=self.config.material.to_dict(),
        )
        return out


def geometric_steps(duration: float, n: int, ratio: float) -> np.ndarray:
    """n step sizes summing to ``duration``, growing geometrically by ``ratio`` overall."""
    if n == 1:
        return np.array([duration])
    q = ratio ** (1.0 / (n - 1))
    h = q ** np.arange(n)
    return duration * h / h.sum()


def time_grid(cfg: RelaxationConfig) -> np.ndarray:
    """Output/step times from 0 to t_end, refined after every change of loading."""
    if cfg.test == "load":
        return np.concatenate([[0.0], np.cumsum(geometric_steps(cfg.t_end, cfg.steps, 2000.0))])
    n_ramp = max(cfg.steps // 3, 2)
    ramp = np.cumsum(geometric_steps(cfg.ramp_time, n_ramp, 20.0))
    hold = cfg.ramp_time + np.cumsum(geometric_steps(cfg.t_end - cfg.ramp_time, cfg.steps - n_ramp, 300.0))
    return np.concatenate([[0.0], ramp, hold])


class ConfinedCompression:
    """The discrete confined-compression problem and its surface post-processing."""

    def __init__(self, material: Material, mesh: str = "default", height: float = 1e-3):
        self.material = material
        self.scales = Scales(length=height, stress=material.aggregate_modulus)
        m = cube_mesh(mesh)
        self.space = s = MixedSpace(m, intorder=4)
        mu, lam = self.scales.moduli(material)
        self.cells = BiotCellTerm(s, mu, lam, material.alpha, self.scales.mobility(material))
        b = m.boundaries
        fixed = [s.u_dofs(s.facet_nodes2(b["bottom"]))]
        for name, comp in (("xmin", 0), ("xmax", 0), ("ymin", 1), ("ymax", 1)):
            fixed.append(s.u_dofs(s.facet_nodes2(b[name]), comp))
        self.top_nodes = s.facet_nodes2(b["top"])
        self.top_uz = s.u_dofs(self.top_nodes, 2)
        self.top_p = s.p_dofs(s.facet_vertices(b["top"]))
        self.fixed_base = np.unique(np.concatenate(fixed + [self.top_p]))
        self._fb2 = {k: FacetBasis(m, ElementTetP2(), facets=b[k], intorder=4) for k in ("top", "bottom")}
        self._fb1_bottom = FacetBasis(m, ElementTetP1(), facets=b["bottom"], intorder=4)

    def problem(self, displacement_controlled: bool) -> Problem:
        fixed = np.union1d(self.fixed_base, self.top_uz) if displacement_controlled else self.fixed_base
        return Problem(self.space, [self.cells], fixed)

    def traction_vector(self, pressure: float) -> np.ndarray:
        """Nondimensional nodal forces of a compressive dead traction ``pressure`` [Pa] on the top."""
        fb = self._fb2["top"]
        nodal = asm(LinearForm(lambda v, w: v), fb)
        f = np.zeros(self.space.n)
        f[2 : self.space.n_u : 3] = -(pressure / self.scales.stress) * nodal
        return f

    # ---- post-processing (SI) ----------------------------------------------
    def _solid_stress_zz(self, x: np.ndarray, face: str) -> float:
        """Mean -P_s,zz [Pa] over a face (compression positive)."""
        fb = self._fb2[face]
        u, _ = self.space.split(x)
        grads = np.stack([fb.interpolate(u[:, i]).grad for i in range(3)])  # (i, J, F, Q)
        F = np.eye(3)[:, :, None, None] + grads
        F = F.transpose(2, 3, 0, 1)
        J = np.linalg.det(F)
        FinvT = np.linalg.inv(F).transpose(0, 1, 3, 2)
        mat = self.material
        Ps = mat.lame_mu * (F - FinvT) + mat.lame_lambda * ((J - 1.0) * J)[..., None, None] * FinvT
        return float(-(Ps[..., 2, 2] * fb.dx).sum() / fb.dx.sum())

    def measure(self, x: np.ndarray, residual: np.ndarray, external: np.ndarray) -> dict:
        sc = self.scales
        u, p = self.space.split(x)
        fb = self._fb2["top"]
        settle = -(np.asarray(fb.interpolate(u[:, 2])) * fb.dx).sum() / fb.dx.sum()
        fb1 = self._fb1_bottom
        pb = (np.asarray(fb1.interpolate(p)) * fb1.dx).sum() / fb1.dx.sum()
        internal = residual + external
        return {
            "top_displacement": settle * sc.length,
            "bottom_pressure": pb * sc.stress,
            "top_solid_stress": self._solid_stress_zz(x, "top"),
            "bottom_solid_stress": self._solid_stress_zz(x, "bottom"),
            "top_reaction": -internal[self.top_uz].sum() * sc.force,
        }


def run_relaxation(cfg: RelaxationConfig, progress: bool = True) -> RelaxationResult:
    """Run one relaxation test; returns histories at every time step (SI)."""
    t_start = time.perf_counter()
    cc = ConfinedCompression(cfg.material, cfg.mesh, cfg.height)
    sc, mat = cc.scales, cfg.material
    displacement = cfg.test == "displacement"
    prob = cc.problem(displacement_controlled=displacement)
    solver = make_solver(cfg.solver)
    times = time_grid(cfg)
    storage = sc.storage(mat)
    x = np.zeros(prob.n)
    stats = NewtonStats()
    if displacement:
        stress_scale = cfg.strain * mat.aggregate_modulus / sc.stress
    else:
        stress_scale = cfg.load / sc.stress
        prob.external = cc.traction_vector(cfg.load)
    atol = 1e-9 * stress_scale  # nodal force residual far below any measurable stress
    hist = {k: [] for k in ("time", "top_displacement", "bottom_pressure", "top_solid_stress",
                            "bottom_solid_stress", "top_reaction")}

    def record(t, x):
        r = prob.residual(x)
        hist["time"].append(t)
        for k, v in cc.measure(x, r, prob.external).items():
            hist[k].append(v)

    if displacement:
        record(0.0, x)
    else:
        # undrained response at t = 0+: backward Euler over a vanishing step
        cc.cells.set_time_step(storage, 1e-12 * times[1] / sc.time, x)
        x, st = newton(prob, x, solver, rtol=1e-9, atol=atol, label="undrained step at t = 0")
        stats.add(st)
        record(0.0, x)
    x_prev = None  # the state one step back (BDF2)
    bar = tqdm(total=len(times) - 1, desc=f"{cfg.test}-relaxation", disable=not progress, leave=False)
    for n in range(1, len(times)):
        t, dt = times[n], times[n] - times[n - 1]
        # BDF2 after the first step of a loading phase (a kink in the load restarts it)
        restart = n == 1 or (displacement and np.isclose(times[n - 1], cfg.ramp_time))
        if cfg.scheme == "bdf2" and not restart:
            cc.cells.set_time_step(storage, dt / sc.time, x, x_prev, (times[n - 1] - times[n - 2]) / sc.time)
        else:
            cc.cells.set_time_step(storage, dt / sc.time, x)
        x_prev = x
        increment = None
        if displacement:
            increment = np.zeros_like(x)
            increment[cc.top_uz] = -min(cfg.rate * t, cfg.strain * cfg.height) / sc.length - x[cc.top_uz]
        try:
            x, st = newton(prob, x, solver, rtol=1e-9, atol=atol, increment=increment,
                           label=f"time step {n} (t = {t:.4g} s)")
        except ConvergenceError:
            bar.close()
            raise
        stats.add(st)
        record(t, x)
        bar.update()
    bar.close()
    return RelaxationResult(
        cfg, {k: np.asarray(v) for k, v in hist.items()}, prob.n, time.perf_counter() - t_start, stats,
        solver.name, extra={"consolidation_time": cfg.height**2 / consolidation_coefficient(
            mat.mobility, mat.aggregate_modulus, mat.alpha, mat.storage)},
    )


def relaxation_time(result: RelaxationResult, fraction: float = 0.9) -> float:
    """Time [s] to ``fraction`` relaxation.

    Load test: the bottom pressure has fallen to (1 - fraction) of its
    undrained value.  Displacement test: after the ramp, the top reaction has
    relaxed by ``fraction`` of its drop from the peak to the final value.
    Linear interpolation in log time between output times.
    """
    h = result.history
    t = h["time"]
    if result.config.test == "load":
        y = h["bottom_pressure"] / h["bottom_pressure"][0]
        target, start = 1.0 - fraction, 0
    else:
        r = h["top_reaction"]
        start = int(np.argmax(r))
        y = (r - r[-1]) / (r[start] - r[-1])
        target = 1.0 - fraction
    idx = np.flatnonzero(y[start:] <= target)
    if idx.size == 0:
        raise ParameterError(
            f"t_end = {t[-1]:g} s is too short to reach {100 * fraction:g}% relaxation: allowed a longer t_end"
        )
    i = start + idx[0]
    if i == 0:
        return float(t[0])
    t0, t1 = max(t[i - 1], 1e-300), t[i]
    s = (y[i - 1] - target) / (y[i - 1] - y[i])
    return float(np.exp(np.log(t0) + s * (np.log(t1) - np.log(t0))))


@dataclass
class RelaxationSweep:
    kappas: np.ndarray
    results: list
    t90: np.ndarray

    def to_json(self) -> dict:
        return {
            "kappa": self.kappas.tolist(),
            "t90": self.t90.tolist(),
            "runs": [r.to_json() for r in self.results],
        }


def relaxation_sweep(material: Material, kappas, t_end_factor: float = 3.0, progress: bool = True,
                     **config) -> RelaxationSweep:
    """Run the same test for each permeability; t_end = t_end_factor * H^2/c (+ ramp)."""
    results = []
    for kappa in tqdm(list(kappas), desc="permeability sweep", disable=not progress):
        mat = material.replace(kappa=float(kappa))
        height = config.get("height", 1e-3)
        t_c = height**2 / consolidation_coefficient(mat.mobility, mat.aggregate_modulus, mat.alpha, mat.storage)
        probe = RelaxationConfig(mat, t_end=1e300, **config)
        t_end = t_end_factor * t_c + (probe.ramp_time if probe.test == "displacement" else 0.0)
        results.append(run_relaxation(RelaxationConfig(mat, t_end=t_end, **config), progress=False))
    return RelaxationSweep(np.asarray(kappas, float), results, np.array([relaxation_time(r) for r in results]))
