"""Newton's method with backtracking line search on the free DOFs of a ``Problem``.

Convergence: ||r_free||_2 <= max(rtol * ||r_ref||_2, atol), where r_ref is
the residual of the first iterate (or a user-given reference, e.g. the
external load), or a full Newton correction below xtol * ||x||_inf (the
residual is then at round-off level), or a line search that cannot reduce a
residual already below ``stagnation * ||r_ref||`` (round-off floor).  The merit function of the line search is ||r_free||_2; the
step is halved until the merit decreases (at most ``max_halvings`` times).
An optional ``step_limit(x, dx) -> factor in (0, 1]`` caps the full step
(the bearing uses it to limit gap changes near contact).

``increment`` (full length, non-zero only on fixed DOFs) is a change of the
prescribed values applied by the consistent linear predictor
x <- x + d, x_f <- x_f - K_ff^-1 (r_f(x) + K_fd d), with K_fd d from a
directional difference of the residual: large prescribed steps then do not
distort the elements next to the constrained boundary.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


class ConvergenceError(RuntimeError):
    """Newton did not converge; ``history`` holds the residual norms."""

    def __init__(self, message: str, history: list[float]):
        super().__init__(message)
        self.history = history


@dataclass
class NewtonStats:
    iterations: int = 0
    factorizations: int = 0
    history: list = field(default_factory=list)
    assembly_seconds: float = 0.0
    solve_seconds: float = 0.0

    def add(self, other: "NewtonStats"):
        self.iterations += other.iterations
        self.factorizations += other.factorizations
        self.assembly_seconds += other.assembly_seconds
        self.solve_seconds += other.solve_seconds


def newton(problem, x0: np.ndarray, solver, rtol: float = 1e-9, atol: float = 1e-14, max_iter: int = 25,
           r_ref: float | None = None, xtol: float = 1e-11, stagnation: float = 1e-6, increment=None, step_limit=None, max_halvings: int = 8, label: str = "",
           reuse: float | None = None) -> tuple:
    """Solve problem.evaluate(x) = 0 on free DOFs from x0 (fixed DOFs kept).

    ``reuse`` (modified Newton, off by default): after a step that reduced the
    residual norm by at least this factor, the next correction reuses the last
    factorisation (no tangent assembly, no factorisation: one back-substitution
    and one residual).  A chord step is kept if it lowers the norm at all, and is
    followed by another while each reduces the norm by ``reuse``; otherwise the
    tangent is assembled at the current iterate and a full Newton step taken.

    Returns (x, NewtonStats).  Raises ConvergenceError naming ``label``.
    """
    stats = NewtonStats()
    free = problem.free

    def evaluate(xt, want_matrix=True):
        """(residual, tangent or None, free residual norm) at xt, timed as assembly."""
        t0 = time.perf_counter()
        rt, At = problem.evaluate(xt, want_matrix=want_matrix)
        stats.assembly_seconds += time.perf_counter() - t0
        return rt, At, float(np.linalg.norm(rt[free]))

    def correction(rhs, A=None):
        """(free part, full-length vector) of the solve for rhs, after factorising A if given; timed."""
        t0 = time.perf_counter()
        if A is not None:
            solver.factorize(A)
            stats.factorizations += 1
        dx_free = solver.solve(rhs)
        stats.solve_seconds += time.perf_counter() - t0
        dx = np.zeros(len(x0))
        dx[free] = dx_free
        return dx_free, dx

    x = x0.copy()
    ref_predictor = 0.0
    if increment is not None:
        eps = 1e-7
        r, A, _ = evaluate(x)
        r_eps, _, _ = evaluate(x + eps * increment, want_matrix=False)
        rhs = -(r + (r_eps - r) / eps)[free]
        ref_predictor = float(np.linalg.norm(rhs))
        _, dx = correction(rhs, A)
        x = x + increment + dx
    r, A, norm = evaluate(x)
    if not np.isfinite(norm):
        raise ConvergenceError(f"{label}: residual is not finite at the initial guess", [norm])
    ref = max(norm, ref_predictor) if r_ref is None else r_ref
    tol = max(rtol * ref, atol)
    stats.history.append(norm)
    chord = False  # next correction from the last factorisation (modified Newton)
    while norm > tol:
        if stats.iterations >= max_iter:
            raise ConvergenceError(
                f"{label}: Newton did not converge in {max_iter} iterations "
                f"(residual {norm:.3e}, tolerance {tol:.3e}; history "
                + ", ".join(f"{h:.2e}" for h in stats.history) + ")",
                stats.history,
            )
        if chord:
            dx_free, dx = correction(-r[free])
            step = 1.0 if step_limit is None else float(step_limit(x, dx))
            rt, _, nt = evaluate(x + step * dx, want_matrix=False)
            if np.all(np.isfinite(dx_free)) and np.isfinite(nt) and nt < norm:
                # a chord step that lowers the residual is kept; the next one only if it was a good one
                stats.iterations += 1
                chord = nt <= reuse * norm
                x, r, norm = x + step * dx, rt, nt
                stats.history.append(norm)
                if chord or norm <= tol:
                    continue
            chord = False
            r, A, _ = evaluate(x)
        dx_free, dx = correction(-r[free], A)
        if not np.all(np.isfinite(dx_free)):
            raise ConvergenceError(f"{label}: linear solve produced non-finite values", stats.history)
        small_step = np.abs(dx_free).max() <= xtol * max(np.abs(x).max(), 1e-300)
        step = 1.0 if step_limit is None else float(step_limit(x, dx))
        for k in range(max_halvings + 1):
            xt = x + step * dx
            # trials are checked on the residual alone; the tangent is assembled once one is accepted
            # and Newton goes on (none at rejected trials or at the converged iterate)
            rt, _, nt = evaluate(xt, want_matrix=False)
            if np.isfinite(nt) and (nt < norm or nt <= tol or small_step):
                break
            if norm <= stagnation * ref:
                break  # round-off floor reached: keep x
            step *= 0.5
        else:
            raise ConvergenceError(
                f"{label}: line search failed after {max_halvings} halvings (residual {norm:.3e}; history "
                + ", ".join(f"{h:.2e}" for h in stats.history) + ")",
                stats.history,
            )
        stats.iterations += 1
        if not (nt < norm or nt <= tol or small_step):
            break  # stagnated at the round-off floor
        At = None
        if reuse is not None and nt <= reuse * norm and not small_step:
            chord = True  # good progress: try the same factorisation next
        elif not small_step and nt > tol:
            rt, At, _ = evaluate(xt)
        x, r, A, norm = xt, rt, At, nt
        stats.history.append(norm)
        if small_step:
            break
    return x, stats
