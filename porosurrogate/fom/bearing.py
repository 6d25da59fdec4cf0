"""The steady rotating poroelastic bearing in lubricated contact with a rigid wall.

Paper sections "Procedure for the Bio-Inspired Bearing Simulation" ... "Bearing
Width"; formulation decisions DESIGN.md sections 2 and 7; equations, weak forms
and every interpretation choice in docs/theory.md (section "Bearing").

Model (nondimensional: lengths in L = 1 mm, stresses in G, times in T = 1/Omega)
--------------------------------------------------------------------------------
Domain: the undeformed 80 deg ring sector R_i <= r <= R_o, half the width
(``bearing_mesh``), fixed in space; material moves through it by the rigid
rotation v = Omega e_z x X, so in steady state D(.)/Dt = v . grad(.) for p and J.

* Volume (``BiotCellTerm``): finite-strain Biot with c_p = c_J = 0,
  s_adv = S^ (storage), a_adv = alpha, SUPG on the pressure equation with
  tau = h_e/(2|v|) (coth Pe - 1/Pe), Pe = S^|v| h_e/(2 k^), h_e the streamline
  element length (the kernel's SUPG weight is tau v . grad q, i.e. the classic
  tau of the advective velocity S v times S).
* Lubricating surface r = R_o: Reynolds film on the film zone (``film.FilmTerm``:
  film pressure = pore pressure trace, Couette flux U h/2 with U = Omega R_o
  along the surface motion) and penalty contact on the whole surface
  (``contact.ContactTerm``); p = 0 where the surface is open to the bath.
  Gap h = (R_o - delta) - (X* + u) . e_y with X* the projection of the facet
  quadrature point onto the exact circle r = R_o.
* Film zone: LS vertices whose rigid gap (R_o - delta) - R_o cos(theta) is
  below ``h_open`` for the *target* interference delta; fixed for the whole
  solve (a zone switching with the current gap makes the residual
  discontinuous, DESIGN.md section 7).
* Backing surface r = R_i: u = 0, impermeable.  Side wall zeta = 1:
  traction-free, p = 0.  Symmetry plane zeta = 0: u_z = 0, impermeable.
  Sector cuts: u = 0; p = 0 on the inflow cut theta = +40 deg (material enters
  there for Omega > 0 about +z), natural outflow on theta = -40 deg.

Continuation (the paper's start-up procedure)
---------------------------------------------
kappa = 1e-13, the undeformed ring (u = p = 0), the wall ``start_gap`` away; the wall moves in
by adaptive steps to delta; then log10 kappa is stepped to the target.  Every
step starts from the last converged state: Newton with backtracking line search
(optionally a step limiter bounding the change of the penalty pressure to
``max_decades`` decades per iteration; the exponential law stiffens tenfold every
1/beta2 ~ 33 nm); a failed step is halved.  ``initial`` (a neighbouring solution)
skips the wall-in and goes to the target kappa directly, falling back to a log kappa chain from the neighbour's
kappa (or to the full start-up) if that fails.  A cold solve on a finer level runs this
continuation on ``options.start_level`` (coarse) and starts the finer level from that
solution, interpolated (nested iteration, ``transfer``).
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..params import MESH_LEVELS, BearingGeometry, Contact, Material, ParameterError, _check, check_mesh_level
from . import kernels
from .bearing_mesh import bearing_mesh
from .bearing_mesh import reference_mesh as _reference_mesh
from .contact import ContactTerm, PenaltyLaw
from .film import FilmTerm, SurfaceQuadrature
from .linsolve import RefinedSolver, check_precision, make_solver
from .newton import ConvergenceError, NewtonStats, newton
from .problem import BiotCellTerm, Problem
from .scaling import Scales

LENGTH = 1e-3  # the bearing's length scale [m]
E_Y = np.array([0.0, 1.0, 0.0])

# Sparsity patterns (scatter maps) depend on the mesh topology, the film zone and the
# constrained DOFs only -- not on the width, speed or kappa -- so the models of one mesh
# level share them: building one costs 3.3 s at `default` (a campaign pays it per sample
# otherwise).  Each pattern also keeps, per thread, the linear solvers whose symbolic
# analysis was done for it (1.2 s at `default`).
_PATTERNS: dict = {}
_PATTERNS_KEPT = 2
_SOLVERS = threading.local()


@dataclass(frozen=True)
class BearingOptions:
    """Numerical settings of the bearing solve (SI where dimensional)."""

    h_open: float = 10e-6  # film zone: rigid gap below h_open [m]
    film_eps: float = 0.05e-6  # smoothing thickness of the film conductance [m]
    start_gap: float = 2e-6  # wall offset out of contact where the wall-in path starts (from u = p = 0) [m]
    kappa_start: float = 1e-13  # permeability of the wall-in [m^2]
    kappa_step: float = 1.0  # largest log10 kappa step [decades]
    wall_first: float = 1.0  # first wall step, fraction of delta (halved on failure)
    wall_max: float = 1.0  # largest wall step, fraction of delta
    max_decades: float | None = None  # limit of the penalty-pressure change per Newton iteration
    # [decades]; None = off: the cap already bounds the overshoot and every limit tried (2, 4, 8)
    # cost iterations (docs/theory.md (section "Bearing"))
    rtol: float = 1e-7  # relative to r_ref (measured at `default`: the load QoIs are within 20 ||r|| of their fully
    # converged values, i.e. 2e-6 here; 1e-8 cost one more Newton iteration in a neighbour step for 3e-7)
    rtol_path: float = 1e-3  # the same for the continuation steps before the last one (their states are only
    # starting points: measured on coarse at kappa = 1e-15, 61 instead of 70 Newton iterations from the start and
    # the QoIs unchanged to 6 digits; 1e-2 cost more in the last step)
    atol: float = 1e-8  # nondimensional residual norm (a nodal force of 3e-10 N)
    stagnation: float = 1e-4  # accept a floor the line search cannot get below, if under stagnation * r_ref
    # (3e-6 N on loads of ~0.1 N; reached at kappa <= 3e-16 where the solve loses digits)
    r_ref: float = 1.0  # reference residual norm: a nodal force G L^2 / a flux L^3/T
    max_iter: int = 60
    grow_below: int = 15  # a step converged in fewer iterations lets the next grow 1.5x
    max_halvings: int = 6  # of a continuation step
    min_kappa_step: float = 0.01  # a log10 kappa step that must be smaller to converge ends the solve [decades]
    min_wall_step: float = 1e-3  # likewise for the wall-in, fraction of delta
    reuse: float | None = 0.6  # modified Newton (newton.newton(reuse=...)): chord steps on the last factorisation
    # while each lowers the residual to 0.6x or less (measured at `default`, 5 neighbour steps over kappa and width:
    # 74 s against 92 s in all, 2-7 instead of 4-10 factorisations each, bench/newton_reuse.py; cold solves unchanged);
    # None = off
    precision: str = "mixed"  # of the PARDISO factorisations: "mixed" = single-precision factors, every solve
    # refined to double-precision accuracy (linsolve.PardisoSolver; measured at `default`: 1.3 s against 2.2 s per
    # factorisation, the same Newton histories); "double"
    start_level: str | None = "coarse"  # a cold solve on a finer level starts from this level's solution,
    # interpolated (nested iteration; measured at `default`, kappa = 1e-15: 17 Newton iterations from it
    # against 76 for the whole continuation on `default`, 75 s against 166 s, the same QoIs); None: the
    # continuation on the level
    contact: Contact = field(default_factory=Contact)


class BearingModel:
    """The discrete bearing problem on one mesh level for one material and geometry."""

    def __init__(self, material: Material, geometry: BearingGeometry, mesh: str = "coarse",
                 options: BearingOptions | None = None, elastic: bool = False):
        check_mesh_level(mesh)
        self.material, self.geometry, self.level = material, geometry, mesh
        self.options = opt = options or BearingOptions()
        if opt.start_level is not None:
            check_mesh_level(opt.start_level)
        check_precision(opt.precision)
        if opt.reuse is not None:
            _check("reuse", opt.reuse, 0.0, 1.0, high_open=True)
        self.elastic = bool(elastic)
        self.scales = sc = Scales(length=LENGTH, stress=material.shear_modulus, time=1.0 / geometry.speed)
        self.mesh = m = bearing_mesh(mesh, geometry, LENGTH)
        from .space import MixedSpace

        self.space = s = MixedSpace(m, intorder=4)
        self.ro = geometry.outer_radius / LENGTH
        self.ri = geometry.inner_radius / LENGTH
        mu, lam = sc.moduli(material)
        self.storage = sc.storage(material)
        self.cells = BiotCellTerm(s, mu, lam, material.alpha, sc.mobility(material))
        c = self.cells
        c.prm[kernels.C_P] = 0.0
        c.prm[kernels.C_J] = 0.0
        c.prm[kernels.S_ADV] = self.storage
        c.prm[kernels.A_ADV] = material.alpha
        c.prm[kernels.FS] = 1.0
        xq = s.xq
        c.vel = np.ascontiguousarray(np.stack([-xq[..., 1], xq[..., 0], np.zeros_like(xq[..., 0])], -1))
        # streamline element length from the element-mean velocity and the P1 gradients
        vbar = c.vel.mean(axis=1)
        vn = np.linalg.norm(vbar, axis=1)
        proj = np.abs(np.einsum("ei,eci->ec", vbar, s.dN1[:, 0])).sum(axis=1)
        self.h_stream = 2.0 * vn / proj
        self.vnorm = vn
        # lubricating surface
        b = m.boundaries
        radial = lambda X: np.column_stack([X[:, 0], X[:, 1], np.zeros(len(X))])  # noqa: E731
        ls_all = SurfaceQuadrature(s, b["lubricating"], radial)
        xs = ls_all.xq
        rq = np.hypot(xs[..., 0], xs[..., 1])
        self._ls_proj_y = self.ro * xs[..., 1] / rq  # Y* on the exact circle
        self.delta_target = geometry.interference / LENGTH
        P = m.p
        th_v = np.arctan2(P[0], P[1])
        ls_v = s.facet_vertices(b["lubricating"])
        rigid_gap = (self.ro - self.delta_target) - self.ro * np.cos(th_v[ls_v])
        film_v = ls_v[rigid_gap < opt.h_open / LENGTH]
        self.film_vertices = film_v
        is_film = np.zeros(P.shape[1], bool)
        is_film[film_v] = True
        film_f = is_film[ls_all.vertices].any(axis=1)
        self.ls = ls_all
        self.law = PenaltyLaw(opt.contact, LENGTH, sc.stress)
        self.contact = ContactTerm(ls_all, self.law, E_Y, np.zeros_like(rq))
        terms = [self.cells, self.contact]
        self.film = None
        if not self.elastic and film_f.any():
            self.film_surface = SurfaceQuadrature(s, b["lubricating"][film_f], radial)
            fx = self.film_surface.xq
            frq = np.hypot(fx[..., 0], fx[..., 1])
            self._film_proj_y = self.ro * fx[..., 1] / frq
            fvel = np.stack([-self.ro * fx[..., 1] / frq, self.ro * fx[..., 0] / frq, np.zeros_like(frq)], -1)
            cond = sc.stress * sc.time / (12.0 * material.viscosity)
            self.film = FilmTerm(self.film_surface, cond, fvel, E_Y, np.zeros_like(frq),
                                 opt.film_eps / LENGTH, fs=1.0)
            terms.append(self.film)
        # Dirichlet conditions
        fixed = [s.u_dofs(s.facet_nodes2(b[k])) for k in ("backing", "inflow", "outflow")]
        fixed.append(s.u_dofs(s.facet_nodes2(b["symmetry"]), 2))
        if self.elastic:
            fixed.append(s.p_dofs(np.arange(s.n_p)))
        else:
            open_v = np.setdiff1d(ls_v, film_v)
            for k in ("side", "inflow"):
                fixed.append(s.p_dofs(s.facet_vertices(b[k])))
            fixed.append(s.p_dofs(open_v))
        self.fixed = np.unique(np.concatenate(fixed))
        self.pattern_key = (mesh, self.elastic, hashlib.sha1(self.fixed.tobytes()).hexdigest(),
                            hashlib.sha1(film_f.tobytes()).hexdigest())
        self.problem = Problem(s, terms, self.fixed, pattern=_PATTERNS.get(self.pattern_key))
        if self.pattern_key not in _PATTERNS:
            while len(_PATTERNS) >= _PATTERNS_KEPT:
                _PATTERNS.pop(next(iter(_PATTERNS)))
            _PATTERNS[self.pattern_key] = self.problem.pattern
        self.kappa = None
        self.delta = None
        self.set_kappa(material.kappa)
        self.set_wall(self.delta_target)

    # ---- state of the continuation ------------------------------------------
    @property
    def n_dofs(self) -> int:
        return self.space.n

    def set_kappa(self, kappa: float):
        """Permeability [m^2]: mobility and SUPG parameter."""
        self.kappa = float(kappa)
        k = self.scales.mobility(self.material.replace(kappa=kappa))
        self.cells.prm[kernels.K_MOB] = k
        he, vn, S = self.h_stream, self.vnorm, self.storage
        pe = S * vn * he / (2.0 * k)
        small = pe < 1e-3
        xi = np.where(small, pe / 3.0, 1.0 / np.tanh(np.maximum(pe, 1e-3)) - 1.0 / np.maximum(pe, 1e-3))
        self.cells.tau = np.ascontiguousarray(he / (2.0 * vn) * xi)

    def set_wall(self, delta: float):
        """Wall position: interference delta (nondimensional; negative = out of contact)."""
        self.delta = float(delta)
        self.contact.h0 = (self.ro - delta) - self._ls_proj_y
        if self.film is not None:
            self.film.h0 = (self.ro - delta) - self._film_proj_y

    def linear_solver(self, name: str = "auto") -> RefinedSolver:
        """The direct solver ``name`` for this model's pattern (shared, per thread, by
        every model of the same pattern, so its symbolic analysis is reused)."""
        cache = getattr(_SOLVERS, "by_key", None)
        if cache is None:
            cache = _SOLVERS.by_key = {}
        key = (self.pattern_key, name, self.options.precision)
        if key not in cache:
            for stale in [k for k in cache if k[0] != self.pattern_key and k[0] not in _PATTERNS]:
                del cache[stale]  # its pattern was evicted: free the factorisation
            cache[key] = RefinedSolver(make_solver(name, self.options.precision))
        return cache[key]

    # ---- Newton ---------------------------------------------------------------
    def step_limit(self, x, dx):
        """Largest step factor <= 1 keeping the penalty-pressure change within max_decades
        at every LS quadrature point whose gap path crosses the active band of the law."""
        law, opt = self.law, self.options
        h = self.contact.gap(x)
        dh = -np.einsum("fqi,i->fq", self.ls.displacement_at(dx), E_Y)
        lo = law.h_min + 3.0 / law.beta  # below: more than 1e-3 p0
        hi = law.h_cap
        hn = h + dh
        active = (np.minimum(h, hn) < lo) & (np.maximum(h, hn) > hi) | ((h < lo) & (h > hi)) | ((hn < lo) & (hn > hi))
        active &= dh < 0  # limit closing moves only: Newton on the convex law undershoots when opening
        if not active.any():
            return 1.0
        d = law.beta * np.abs(dh[active]).max()
        return float(min(1.0, opt.max_decades / d))

    def newton(self, x0, solver, label, stats: NewtonStats, final: bool = True):
        """Newton from x0 to options.rtol (``final``) or to options.rtol_path (a continuation step
        whose state is only the start of the next)."""
        opt = self.options
        rtol = opt.rtol if final else max(opt.rtol, opt.rtol_path)
        x, st = newton(self.problem, x0, solver, rtol=rtol, atol=opt.atol, max_iter=opt.max_iter, r_ref=opt.r_ref,
                       step_limit=None if opt.max_decades is None else self.step_limit, max_halvings=10, reuse=opt.reuse,
                       stagnation=opt.stagnation,
                       label=label)
        stats.add(st)
        return x


@dataclass
class BearingSolution:
    """A converged bearing solve.  ``x`` is the nondimensional state (u in mm, p in G)."""

    qoi: dict
    x: np.ndarray
    mesh_info: dict
    stats: dict
    params: dict
    model: BearingModel = field(repr=False, default=None)
    kappa: float = 0.0

    def fields(self) -> dict:
        """SI nodal fields: "u" (N2, 3) [m] on the P2 nodes, "p" (N1,) [Pa] on the vertices."""
        u, p = self.model.space.split(self.x)
        sc = self.model.scales
        return {"u": u * sc.length, "p": p * sc.stress}

    def to_json(self) -> dict:
        return {
            "qoi": dict(self.qoi),
            "params": dict(self.params),
            "mesh": dict(self.mesh_info),
            "solver": dict(self.stats),
        }


def _validate(material: Material, geometry: BearingGeometry):
    _check("kappa", material.kappa, 0.0, None, unit="m^2")
    if not isinstance(geometry, BearingGeometry):
        raise ParameterError("geometry must be a BearingGeometry")


def _continue(model: BearingModel, x, path_from, path_to, set_param, solver, stats, counter, kind,
              first_step, max_step, min_step, fmt, progress_bar=None, final=True):
    """Adaptive continuation of one parameter from path_from to path_to (same units).

    Returns the converged state at path_to.  Steps short of path_to (and the step to it unless
    ``final``: another path follows) converge to options.rtol_path only.  Every step starts from the last
    converged state (a secant extrapolation of the last two was measured worse:
    26 against 9 Newton iterations for the log kappa step 1e-14 -> 1e-15 on coarse,
    docs/theory.md).  A failed step is halved (up to options.max_halvings times
    in a row); a step that converged in few iterations lets the next one grow by
    1.5 (up to max_step).  A step that fails although it is below min_step means the
    continuation is creeping toward a limit point (turning point) of the steady branch,
    where no step converges (measured near kappa = 3.8e-16 on the old coarse mesh with a thin
    backing cell, and below 1e-16 at widths over 7 mm on the current one: successes at ever
    smaller steps, never six failures in a row).  Newton then tries one jump from the last
    converged state straight to path_to; if that fails too, the solve ends."""
    opt = model.options
    s = path_from
    sign = 1.0 if path_to >= path_from else -1.0
    step = min(first_step, abs(path_to - path_from))
    failures = 0
    stall = None  # (size, error) of the failed step below min_step, once the jump to path_to is tried
    while sign * (path_to - s) > 1e-12 * max(1.0, abs(path_to)):
        s_new = s + sign * min(step, abs(path_to - s)) if stall is None else path_to
        if abs(path_to - s_new) < 0.25 * step:
            s_new = path_to
        set_param(s_new)
        jump = "jump to " if stall is not None else ""
        label = f"continuation step {counter[0] + 1} ({jump}{kind} {fmt(s_new)})"
        try:
            st = NewtonStats()
            xn = model.newton(x, solver, label, st, final=final and s_new == path_to)
            stats.add(st)
        except ConvergenceError as exc:
            failures += 1
            set_param(s)
            small = abs(s_new - s) < min_step
            if stall is None and small and s_new != path_to:
                stall = (abs(s_new - s), exc)
                continue
            if stall is not None or small:
                size, first = stall or (abs(s_new - s), exc)
                raise ConvergenceError(
                    f"{first} -- the continuation stalled at {kind} {fmt(s)}: a step of {size:.2g} (below "
                    f"{min_step:.2g}) did not converge, nor one jump to {fmt(path_to)}; a limit point of the steady "
                    "solution branch is likely near (docs/theory.md, section Bearing)", first.history) from None
            if failures > opt.max_halvings:
                raise ConvergenceError(f"{exc} -- gave up after {failures - 1} step halvings from {kind} {fmt(s)}",
                                       exc.history) from None
            step *= 0.5
            continue
        failures = 0
        counter[0] += 1
        if progress_bar is not None:
            progress_bar.set_postfix_str(f"{kind} {fmt(s_new)}, {st.iterations} it")
            progress_bar.update()
        s, x = s_new, xn
        if st.iterations <= opt.grow_below:
            step = min(step * 1.5, max_step)
    return x


def solve_bearing(material: Material, geometry: BearingGeometry, mesh: str = "coarse", initial=None,
                  solver: str = "auto", progress: bool = False, *, options: BearingOptions | None = None,
                  elastic: bool = False, model: BearingModel | None = None) -> BearingSolution:
    """Solve the steady bearing at ``material.kappa`` (see module docstring).

    ``initial``: a neighbouring ``BearingSolution`` (same mesh level) or its
    ``x``.  Without it (a cold solve) on a level finer than ``options.start_level``, the
    start level is solved first and its solution, interpolated (``transfer.prolongate``),
    starts Newton at the target kappa; if either fails, the whole continuation runs on this
    level.  ``elastic``: p = 0 everywhere and no film (the purely elastic
    contact reference of the drained limit).  ``model``: reuse an assembled
    ``BearingModel`` of the same material/geometry/level (sweeps).
    Raises ``ConvergenceError`` naming the continuation step and residual history.
    """
    t_start = time.perf_counter()
    _validate(material, geometry)
    check_mesh_level(mesh)
    if model is None:
        model = BearingModel(material, geometry, mesh, options, elastic)
    opt = model.options
    sol = model.linear_solver(solver)
    cold = initial is None
    start = None
    if cold and opt.start_level is not None and MESH_LEVELS.index(opt.start_level) < MESH_LEVELS.index(mesh):
        from .transfer import prolongate

        try:
            start = solve_bearing(material, geometry, opt.start_level, solver=solver, progress=progress,
                                  options=opt, elastic=elastic)
            initial = prolongate(start.x, start.model, model)  # if Newton fails from it: the full start-up
        except ConvergenceError:
            pass  # the whole continuation on this level instead
    if cold:
        # a cold start analyses its own first matrix: reusing the analysis (value-dependent scaling
        # and matching) of another model's matrix segfaulted in PARDISO's numeric factorisation
        # (slow test suite: a coarse kappa chain, then a campaign at other widths, one process)
        sol.forget_analysis()
    stats = NewtonStats()
    counter = [0]
    target_lk = math.log10(material.kappa)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(desc=f"bearing {mesh} kappa={material.kappa:.2e}", unit="step", leave=False)
    fmt_lk = lambda v: f"kappa={10 ** v:.3e}"  # noqa: E731
    fmt_d = lambda v: f"delta={v * LENGTH * 1e6:.2f} um"  # noqa: E731
    set_lk = lambda v: model.set_kappa(10.0 ** v)  # noqa: E731
    delta = model.delta_target

    def startup():
        x = np.zeros(model.n_dofs)
        lk0 = math.log10(opt.kappa_start)
        model.set_kappa(opt.kappa_start)
        # the undeformed state is the start-up condition (the exact solution with the wall far
        # away); the wall path starts start_gap out of contact.  Solving that first costs 6 Newton
        # iterations (15 s at `default`) and leaves the wall-in's iteration count unchanged.
        d0 = -opt.start_gap / LENGTH
        model.set_wall(d0)
        x = _continue(model, x, d0, delta, model.set_wall, sol, stats, counter, "wall-in",
                      opt.wall_first * delta, opt.wall_max * delta, opt.min_wall_step * delta, fmt_d, bar,
                      final=lk0 == target_lk)
        x = _continue(model, x, lk0, target_lk, set_lk, sol, stats, counter, "log kappa",
                      opt.kappa_step, opt.kappa_step, opt.min_kappa_step, fmt_lk, bar)
        return x

    try:
        if initial is None:
            x = startup()
        else:
            x_init = np.asarray(getattr(initial, "x", initial), float)
            if x_init.shape != (model.n_dofs,):
                raise ParameterError(
                    f"initial state has {x_init.size} values: allowed {model.n_dofs} (mesh level {mesh!r})")
            model.set_wall(delta)
            x_init = x_init.copy()
            x_init[model.fixed] = 0.0
            lk_init = math.log10(getattr(initial, "kappa", 0.0)) if getattr(initial, "kappa", 0.0) > 0 else None
            try:
                model.set_kappa(material.kappa)
                st = NewtonStats()
                origin = "the neighbour" if start is None else f"the {opt.start_level} solution"
                x = model.newton(x_init, sol, f"continuation step 1 (from {origin}, {fmt_lk(target_lk)})", st)
                stats.add(st)
                counter[0] += 1
            except ConvergenceError:
                if lk_init is not None and lk_init != target_lk:
                    set_lk(lk_init)
                    x = _continue(model, x_init, lk_init, target_lk, set_lk, sol, stats, counter, "log kappa",
                                  0.5 * opt.kappa_step, opt.kappa_step, opt.min_kappa_step, fmt_lk, bar)
                else:
                    x = startup()
    finally:
        if bar is not None:
            bar.close()
    model.set_kappa(material.kappa)
    model.set_wall(delta)
    from .qoi import compute_qoi

    qoi = compute_qoi(model, x)
    wall = time.perf_counter() - t_start
    stats_d = {
        "newton_iterations": stats.iterations, "factorizations": stats.factorizations,
        "continuation_steps": counter[0], "wall_time": wall, "assembly_seconds": stats.assembly_seconds,
        "solve_seconds": stats.solve_seconds, "solver": sol.name, "precision": opt.precision,
    }
    if start is not None:  # totals include the start level's solve; its own figures are kept beside
        for k in ("newton_iterations", "factorizations", "continuation_steps", "assembly_seconds", "solve_seconds"):
            stats_d[k] += start.stats[k]
        stats_d["start_level"] = {"level": opt.start_level, **{k: start.stats[k] for k in (
            "newton_iterations", "factorizations", "continuation_steps", "wall_time", "assembly_seconds",
            "solve_seconds")}}
    params = {**material.to_dict(), **{k: v for k, v in geometry.to_dict().items()}, "elastic": model.elastic}
    return BearingSolution(qoi, x, {"level": mesh, "dofs": int(model.n_dofs)}, stats_d, params, model,
                           material.kappa)


def reference_mesh(level: str):
    """Width-independent reference mesh of ``level``: (points (N, 3), tets (E, 4)).

    points[:, :2] are X, Y [m]; points[:, 2] is zeta in [0, 1] (Z = (w/2) zeta)."""
    check_mesh_level(level)
    return _reference_mesh(level)


def physical_coordinates(nodes: np.ndarray, width: float) -> np.ndarray:
    """Reference nodes (N, 3) [X m, Y m, zeta] -> physical coordinates [m] for the full width ``width``."""
    out = np.array(nodes, float)
    out[:, 2] *= width / 2.0
    return out
