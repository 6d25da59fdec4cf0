"""The reduced model: training (POD, ECSW) and the online solve.

``train_rom(dataset)`` builds a :class:`ReducedModel` from a snapshot dataset with fields;
``ReducedModel.solve(kappa, width, speed)`` runs reduced Newton from the nearest training
sample and returns a :class:`ReducedSolution`.  See docs/rom.md for the equations and
the choices.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
import numpy as np

from ..params import WIDTH_RANGE, BearingGeometry, Material, ParameterError, _check
from .reduced import ReducedOperator
from .sampled import W_REF, SampledBearing
from .solve import reduced_newton, split_newton

KIND = "rom"
DEFAULT_TOL = None  # POD truncation by energy: off by default (the default is DEFAULT_SIZE)
DEFAULT_SIZE = (128, 128)  # modes (u, p), capped at the number of snapshots: every snapshot of the 128
# coarse training samples.  Against 60 + 62 modes the test medians fall 2-6x (p 3.45 -> 1.64 %, docs/rom.md, 7)
DEFAULT_ECSW_TOL = 1e-3  # relative residual of the ECSW fit: at 128 + 128 modes 1e-2 / 3e-3 / 1e-3 give
# 1976 / 2721 / 3398 cells and p errors 2.80 / 1.82 / 1.58 % (median, coarse test set, residual rows only;
# with the loads' rows 3468 cells at 1e-3; docs/rom.md, 7)
DEFAULT_EXACT_FILM_CELLS = True  # the cells under the film zone keep weight 1 (docs/rom.md, 3)
DEFAULT_OUTPUT_WEIGHT = 1.0  # weight of the loads' rows in the ECSW fit (rom.goal; docs/rom.md, 3): at 128 + 128
# modes the hyper-reduction increments of the loads' medians halve (docs/experiments.md, session 45)
DEFAULT_OUTPUT_MIDPOINTS = True  # and at the midpoints of neighbouring samples: they halve again (same section)
DEFAULT_BAND_WEIGHT = 30.0  # weight of the contact band's displacement in the POD inner product
PARAMS = ("kappa", "width", "speed")
QOI_MAIN = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure")


def scaled_parameters(kappa, width, speed, bounds) -> np.ndarray:
    """Points in the unit cube of (log10(kappa/speed), width, log10 speed) over the training bounds:
    the pressure equation's mobility is k^ ~ kappa / Omega (DESIGN.md section 8)."""
    lk = np.log10(np.asarray(kappa, float) / np.asarray(speed, float))
    z = np.column_stack([lk, np.asarray(width, float), np.log10(np.asarray(speed, float))])
    lo, hi = bounds
    return (z - lo) / np.where(hi > lo, hi - lo, 1.0)


class ValidationInterface:
    """``predict`` and ``validation_extras`` of every reduced model (single or clustered): the
    shared validation path (porosurrogate.validate) calls these.  The model supplies ``solve``
    and ``failed_solution``."""

    def predict(self, kappa, width, speed) -> dict:
        """{qoi: {"mean": (n,)}} at points (vectorised over arrays); per-point solutions in
        ``last_solutions_``."""
        k, w, s = np.broadcast_arrays(np.atleast_1d(np.asarray(kappa, float)), np.atleast_1d(np.asarray(width, float)),
                                      np.atleast_1d(np.asarray(speed, float)))
        from ..fom.newton import ConvergenceError

        sols = []
        for a, b, c in zip(k, w, s, strict=True):
            try:
                sols.append(self.solve(float(a), float(b), float(c)))
            except ConvergenceError as exc:  # a failed point: NaN QoIs, infinite indicator
                sols.append(self.failed_solution(float(a), float(b), float(c), exc))
        self.last_solutions_ = sols
        names = list(next((so.qoi for so in sols if so.failed is None), sols[0].qoi)) if sols else []
        return {n: {"mean": np.array([so.qoi[n] for so in sols])} for n in names}

    def validation_extras(self, dataset, indices, rel_errors: dict, fom: bool = False) -> dict:
        from .validation import validation_extras

        return validation_extras(self, dataset, indices, rel_errors, fom=fom)


@dataclass
class ReducedSolution:
    """A reduced solve: reduced coordinates ``q``, QoIs (SI), timing and diagnostics."""

    q: np.ndarray
    qoi: dict
    params: dict
    online_time: float
    timing: dict
    error_indicator: float
    newton: dict
    start_sample: int
    full_residual: float | None = None
    model: "ReducedModel" = field(repr=False, default=None)
    failed: str | None = None  # the error message of a failed solve (QoIs NaN)
    indicators: dict = field(default_factory=dict)  # every indicator computed (error_indicator is one)
    cluster: int | None = None  # the member of a clustered model that answered

    def state(self) -> np.ndarray:
        """Nondimensional full state x = V q (u/L, p/G)."""
        return self.model.V @ self.q

    def fields(self) -> dict:
        """SI nodal fields: "u" (N2, 3) [m] on the P2 nodes, "p" (N1,) [Pa] on the vertices."""
        x = self.state()
        nu = self.model.n_u
        return {"u": x[:nu].reshape(-1, 3) * self.model.length, "p": x[nu:] * self.model.stress}

    def to_json(self) -> dict:
        out = {"qoi": dict(self.qoi), "params": dict(self.params), "online_time": self.online_time,
               "online_time_split": dict(self.timing), "reduced_dimension": self.model.reduced_dimension,
               "sampled_elements": self.model.sampled_elements, "error_indicator": self.error_indicator,
               "indicators": dict(self.indicators),
               "newton": {"iterations": self.newton["iterations"], "history": list(self.newton["history"]),
                          "continuation_steps": self.newton.get("continuation_steps", 1)},
               "start_sample": self.start_sample}
        if self.full_residual is not None:
            out["full_residual"] = self.full_residual
        if self.cluster is not None:
            out["cluster"] = self.cluster
        return out


class ReducedModel(ValidationInterface):
    """POD-Galerkin reduced bearing with ECSW hyper-reduction (``kind = "rom"``).

    Built by :func:`train_rom` or :func:`porosurrogate.rom.io.load_rom`; ``meta`` (JSON-able)
    and ``arrays`` (numpy) are everything it holds, and everything ``save`` writes."""

    kind = KIND
    EXTRA_STARTS = 3  # training states split Newton also tries where it fails from the nearest (section 5)

    def __init__(self, meta: dict, arrays: dict):
        self.meta = meta
        self.arrays = arrays
        self._setup()

    # ---- construction from the stored data ----------------------------------
    def _setup(self):
        m, a = self.meta, self.arrays
        self.material = Material(**m["material"])
        self.interference = float(m["interference"])
        self.length, self.stress = 1e-3, self.material.shear_modulus
        self.V = a["V"]
        self.r_u, self.r_p = int(m["r_u"]), int(m["r_p"])
        self.n_u = int(m["n_u"])
        from ..fom.bearing import BearingOptions
        from ..params import Contact

        opt = dict(m["options"])
        opt["contact"] = Contact(**opt["contact"])
        self.options = BearingOptions(**opt)
        self.sample_data = {k[len("s_"):]: v for k, v in a.items() if k.startswith("s_")}
        self.bounds = (a["param_lo"], a["param_hi"])
        self.train_scaled = scaled_parameters(a["train_kappa"], a["train_width"], a["train_speed"], self.bounds)
        # local numbering of the sampled sub-problem (width independent): built once
        probe = SampledBearing.at(self.sample_data, self.material, self.interference, self.options, 1e-14, W_REF, 1.0)
        self.local_global = probe.space.global_dofs(self.n_u)  # sorted: nodes then vertices
        self.V_loc = np.ascontiguousarray(self.V[self.local_global])
        self.arrays["Vp_vertices"] = np.ascontiguousarray(self.V[self.n_u:, self.r_u:])
        self.vm_cells_local = np.flatnonzero(self.sample_data["cell_vm"] > 0)
        w = self.sample_data
        self.term_weights = {"cells": w["cell_weight"], "film": w["film_weight"], "contact": w["contact_weight"]}
        self._bases = None  # the element bases of reduced_operator, gathered on first use
        # one evaluation now (tangents in double and in single precision), so the kernels' and the
        # projection's compiled code is loaded before any timed solve
        _, op = self.operator(a["train_kappa"][0], a["train_width"][0], a["train_speed"][0])
        op.evaluate(a["train_q"][0])
        op.evaluate_terms(a["train_q"][0], list(op.weights), lagged_single=True)
        self._half = None
        self.indicator_rows = np.searchsorted(self.local_global, a["indicator_dofs"])
        if not np.array_equal(self.local_global[self.indicator_rows], a["indicator_dofs"]):
            raise ParameterError("reduced model: indicator DOFs outside the sampled elements (inconsistent file)")

    @property
    def reduced_dimension(self) -> int:
        return self.r_u + self.r_p

    @property
    def sampled_elements(self) -> dict:
        w = self.sample_data
        return {"cells": int((w["cell_weight"] > 0).sum()), "film_facets": int((w["film_weight"] > 0).sum()),
                "contact_facets": int((w["contact_weight"] > 0).sum()),
                "cells_total": int(self.meta["n_cells"]), "film_facets_total": int(self.meta["n_film_facets"]),
                "lubricating_facets_total": int(self.meta["n_ls_facets"]),
                "qoi_cells": int(self.vm_cells_local.size), "indicator_cells": int((w["cell_indicator"] > 0).sum())}

    # ---- online -----------------------------------------------------------------
    def _check_point(self, kappa, width, speed):
        for name, v in (("kappa", kappa), ("width", width), ("speed", speed)):
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(float(v)):
                raise ParameterError(f"{name} = {v!r} is not a finite number")
        _check("kappa", float(kappa), 0.0, None, unit="m^2")
        _check("width", float(width), WIDTH_RANGE[0], WIDTH_RANGE[1], low_open=False, unit="m")
        _check("speed", float(speed), 0.0, None, unit="rad/s")

    def operator(self, kappa, width, speed):
        """(SampledBearing, ReducedOperator) at one parameter point."""
        sb = SampledBearing.at(self.sample_data, self.material, self.interference, self.options, kappa, width, speed)
        return sb, self.reduced_operator(sb)

    def reduced_operator(self, sb) -> ReducedOperator:
        """This model's ReducedOperator on a SampledBearing of its sample (any width; the element
        bases are gathered once per model)."""
        op = ReducedOperator(sb, self.V_loc, self.term_weights, r_u=self.r_u, bases=self._bases)
        self._bases = op.bases
        return op

    def answering_model(self, kappa, width, speed) -> "ReducedModel":
        """The single reduced model that answers at this point: this one (a clustered model picks a member)."""
        return self

    def nearest(self, kappa, width, speed) -> int:
        return int(self.nearest_order(kappa, width, speed)[0])

    def nearest_order(self, kappa, width, speed) -> np.ndarray:
        """Training positions by distance from the point in the scaled parameter space."""
        z = scaled_parameters([kappa], [width], [speed], self.bounds)[0]
        return np.argsort(np.linalg.norm(self.train_scaled - z, axis=1), kind="stable")

    def blended_start(self, kappa, width, speed, k: int = 4) -> np.ndarray:
        """Inverse-distance (squared) blend of the k nearest training states' coordinates."""
        z = scaled_parameters([kappa], [width], [speed], self.bounds)[0]
        d = np.linalg.norm(self.train_scaled - z, axis=1)
        near = np.argsort(d)[:k]
        w = 1.0 / np.maximum(d[near], 1e-12) ** 2
        return (w[:, None] * self.arrays["train_q"][near]).sum(axis=0) / w.sum()

    def start_coordinates(self, op, kappa, width, speed, start=None):
        """(training position i0, q0, r^(q0) or None): Newton's start.  ``start`` given: that
        sample's coordinates; else the nearest sample's, or the inverse-distance blend of the
        nearest states (``blended_start``) when its reduced residual under ``op`` is smaller."""
        i0 = self.nearest(kappa, width, speed) if start is None else int(start)
        q0 = self.arrays["train_q"][i0]
        if start is not None:
            return i0, q0, None
        qb = self.blended_start(kappa, width, speed)
        r0 = op.evaluate(q0, want_matrix=False)[0]
        rb = op.evaluate(qb, want_matrix=False)[0]
        if np.isfinite(np.linalg.norm(rb)) and np.linalg.norm(rb) < np.linalg.norm(r0):
            return i0, qb, rb
        return i0, q0, r0

    def indicator(self, sb, x_loc) -> float:
        """Norm of the full model's residual on the indicator DOFs (their element patches are
        sampled with weight 1): a sampled a-posteriori estimate of ||r(V q)||."""
        w = self.sample_data
        from ..fom.assembly import assemble_vector

        n = self.local_global.size
        r = np.zeros(n)
        act = np.flatnonzero(w["cell_indicator"] > 0)
        Re, _ = sb.cells.local(x_loc, act, np.ones(act.size), False)
        r += assemble_vector(n, sb.space.cell_dofs[act], Re)
        for name in ("film", "contact"):
            t = sb.terms[name]
            Re, _ = t.local(x_loc, None, None, False)
            r += assemble_vector(n, t.dofs, Re)
        return float(np.linalg.norm(r[self.indicator_rows]))

    def half_model(self) -> "ReducedModel":
        """The sub-model on the leading half of each block's modes (same sampled elements and
        weights: an ECSW fit on a basis also fits its leading sub-basis): the error indicator's
        coarser reduced model.  Built on first use."""
        if self._half is None:
            from .train import truncated

            self._half = truncated(self, max(1, self.r_u // 2), max(1, self.r_p // 2))
        return self._half

    def _half_columns(self) -> np.ndarray:
        """Positions of the half model's coordinates among this model's."""
        h = self.half_model()
        return np.concatenate([np.arange(h.r_u), self.r_u + np.arange(h.r_p)])

    def hierarchical_indicator(self, sb, q, lagged_tangent=None) -> float:
        """Hierarchical error estimate of the pressure field (as hierarchical a-posteriori FE
        estimators, under the saturation assumption that the reduced error falls with the basis
        size): ||p - p_h|| / ||p|| at the vertices, p = V_p q_p and p_h that of x_h, the
        leading-half sub-model's state on the same sampled elements, approximated by one Newton
        step of the sub-model from the truncated q.  The step's tangent is the sub-model's own at
        the truncated state, except that with ``lagged_tangent`` (the solve's lagged cells
        tangent, r x r) the cells' part is its leading-half sub-block, as in the solve (the
        surface terms' tangents are fresh).  Measured: it ranks the test points' QoI and p errors
        (docs/rom.md, section 7); the QoIs of that one-step state do not (the contact penalty
        amplifies its gap error)."""
        h = self.half_model()
        op = h.reduced_operator(sb)
        cols = self._half_columns()
        qh = q[cols]
        if lagged_tangent is None:
            r, K = op.evaluate(qh, want_matrix=True)
        else:
            fresh = [n for n in op.weights if n not in op.lagged_terms]
            parts = op.evaluate_terms(qh, fresh)
            parts.update(op.evaluate_terms(qh, op.lagged_terms, want_matrix=False))
            r = sum(p[0] for p in parts.values())
            K = lagged_tangent[np.ix_(cols, cols)] + sum(parts[n][1] for n in fresh if n in parts)
        try:
            qh = qh - np.linalg.solve(K, r)
        except np.linalg.LinAlgError:
            qh = qh - np.linalg.lstsq(K, r, rcond=None)[0]
        p = self.arrays["Vp_vertices"] @ q[self.r_u:]
        p_h = h.arrays["Vp_vertices"] @ qh[h.r_u:]
        est = float(np.linalg.norm(p - p_h) / max(np.linalg.norm(p), 1e-300))
        return est if np.isfinite(est) else float("inf")

    def solve(self, kappa, width, speed, check: bool = False, start=None) -> ReducedSolution:
        """Reduced solve at (kappa [m^2], width [m], speed [rad/s]); ``check``: also the full
        model's residual norm at the reconstructed state (builds the full model: slow).
        ``start``: position of the training sample to start from (default: the nearest)."""
        import numba
        from threadpoolctl import threadpool_limits

        # the reduced problem is small: one thread for numba's element kernels and for BLAS
        # (measured on the 2-core machine under load: kernels 6x, GEMMs 3-10x faster than with
        # two threads, whose parallel regions wait for a descheduled thread; idle, model E's
        # solves take 1.38x as long with two threads as with one, docs/experiments.md)
        threads = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            with threadpool_limits(limits=1, user_api="blas"):
                return self._solve(kappa, width, speed, check, start)
        finally:
            numba.set_num_threads(threads)

    def _solve(self, kappa, width, speed, check, start) -> ReducedSolution:
        from ..fom.newton import ConvergenceError
        from .qoi import reduced_qoi

        self._check_point(kappa, width, speed)
        self.half_model()  # the error indicator's sub-model: built once per model, before the clock
        t0 = time.perf_counter()
        sb, op = self.operator(kappa, width, speed)
        i0, q0, r0 = self.start_coordinates(op, kappa, width, speed, start)
        label = f"reduced solve kappa={kappa:.3e} m^2 width={width:.4g} m speed={speed:.4g} rad/s"
        steps, q, first_failure = 1, None, None
        # split Newton; where it fails, Newton with the lagged cells tangent, then plain Newton (the
        # lagged tangent can lead where Newton stalls), then split Newton from the next nearest
        # training states, then the continuation (docs/rom.md, section 5)
        tries = [(split_newton, i0, q0, r0), (reduced_newton, i0, q0, r0),
                 (functools.partial(reduced_newton, refresh=0.0), i0, q0, r0)]
        if start is None:
            tries += [(split_newton, int(j), self.arrays["train_q"][j], None)
                      for j in self.nearest_order(kappa, width, speed)[1:1 + self.EXTRA_STARTS]]
        for solver, i, qs, rs in tries:
            try:
                q, info = solver(op, qs, atol=self.meta["atol"], label=label, r0=rs)
                i0 = i
                break
            except ConvergenceError as exc:
                first_failure = first_failure or exc
        if q is None:
            q, info, steps = self._continuation(op, sb, i0, kappa, width, speed, label, first_failure)
        t1 = time.perf_counter()
        x_loc = op.state(q)
        qoi = reduced_qoi(self, sb, q, x_loc)
        t2 = time.perf_counter()
        ind_res = self.indicator(sb, x_loc)
        # the error indicator: the hierarchical estimate of the pressure error; it ranked the test
        # errors better than the force-balance defect and the sampled residual (docs/rom.md, 7)
        ind = self.hierarchical_indicator(sb, q, info.get("lagged_tangent"))
        t3 = time.perf_counter()
        timing = {"kernels": op.timing["kernels"], "projection": op.timing["projection"],
                  "reduced_solve": (t1 - t0) - op.timing["kernels"] - op.timing["projection"],
                  "qoi": t2 - t1, "indicator": t3 - t2}
        info["continuation_steps"] = steps
        sol = ReducedSolution(q=q, qoi=qoi, params={"kappa": float(kappa), "width": float(width),
                                                    "speed": float(speed), "interference": self.interference},
                              online_time=t3 - t0, timing=timing, error_indicator=ind, newton=info,
                              indicators={"hierarchical_p": ind,
                                          "force_balance_defect": qoi["force_balance_residual"],
                                          "sampled_residual": ind_res,
                                          "reduced_residual": float(info["history"][-1])},
                              start_sample=int(self.arrays["train_sample"][i0]), model=self)
        if check:
            sol.full_residual = self.full_residual(sol)
        return sol

    def _continuation(self, op, sb, i0, kappa, width, speed, label, first_exc):
        """Fallback: homotopy from the start sample's parameters to the target (log kappa,
        width, log speed linearly in t), step halving on failure.  It starts from the reduced
        model's own solution at the sample's parameters (t = 0, from the sample's projected
        state); where reduced Newton fails already there, it stops."""
        from ..fom.newton import ConvergenceError

        a = self.arrays
        p0 = np.array([math.log10(a["train_kappa"][i0]), a["train_width"][i0], math.log10(a["train_speed"][i0])])
        p1 = np.array([math.log10(kappa), width, math.log10(speed)])
        hist = list(first_exc.history)
        _, op0 = self.operator(a["train_kappa"][i0], a["train_width"][i0], a["train_speed"][i0])
        try:
            q, info = reduced_newton(op0, a["train_q"][i0], atol=self.meta["atol"], label=label)
        except ConvergenceError as exc:
            raise ConvergenceError(f"{first_exc} -- and reduced Newton does not converge at training sample "
                                   f"{int(a['train_sample'][i0])}'s own parameters from its projected state, "
                                   "where the continuation would start", hist + exc.history) from None
        for k in op.timing:
            op.timing[k] += op0.timing[k]
        t, dt, steps, its = 0.0, 0.25, 0, info["iterations"]
        hist += info["history"]
        while t < 1.0:
            tn = min(1.0, t + dt)
            pk = p0 + tn * (p1 - p0)
            _, opn = self.operator(10 ** pk[0], pk[1], 10 ** pk[2])
            try:
                q, info = reduced_newton(opn, q, atol=self.meta["atol"], label=label)
            except ConvergenceError as exc:
                hist += exc.history
                dt *= 0.5
                if dt < 1e-3:
                    raise ConvergenceError(f"{first_exc} -- and the continuation from training sample "
                                           f"{int(a['train_sample'][i0])} stalled at t = {t:.3f}", hist) from None
                continue
            for k in op.timing:
                op.timing[k] += opn.timing[k]
            t = tn
            steps += 1
            its += info["iterations"]
            hist += info["history"]
            dt = min(2 * dt, 0.5)
        return q, {"iterations": its, "history": hist, "solve_seconds": 0.0}, steps

    def failed_solution(self, kappa, width, speed, exc) -> ReducedSolution:
        names = ["fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "fluid_load_fraction_bs",
                 "fluid_load_fraction_ls", "fluid_solid_ratio_bs", "fluid_solid_ratio_ls", "peak_pressure",
                 "peak_pressure_theta", "peak_pressure_r", "peak_pressure_z", "min_pressure", "min_pressure_theta",
                 "min_pressure_r", "min_pressure_z", "peak_von_mises", "min_gap", "total_load", "backing_reaction",
                 "force_balance_residual"]
        return ReducedSolution(q=np.full(self.reduced_dimension, np.nan), qoi={n: float("nan") for n in names},
                               params={"kappa": kappa, "width": width, "speed": speed,
                                       "interference": self.interference},
                               online_time=float("nan"), timing={}, error_indicator=float("inf"),
                               newton={"iterations": 0, "history": list(getattr(exc, "history", []))},
                               start_sample=-1, model=self, failed=str(exc))

    def full_model(self, width, speed, kappa):
        from ..fom.bearing import BearingModel

        return BearingModel(self.material.replace(kappa=float(kappa)),
                            BearingGeometry(width=float(width), speed=float(speed), interference=self.interference),
                            self.meta["mesh_level"], self.options)

    def full_residual(self, sol: ReducedSolution, model=None) -> float:
        """||r_free(V q)|| of the full model (nondimensional, as the full Newton's merit)."""
        p = sol.params
        fm = model or self.full_model(p["width"], p["speed"], p["kappa"])
        r = fm.problem.residual(sol.state())
        return float(np.linalg.norm(r[fm.problem.free]))

    def save(self, path: str) -> None:
        from .io import save_rom

        save_rom(self, path)
