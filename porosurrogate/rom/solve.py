"""Reduced Newton: dense r x r solves with a backtracking line search on ||r^(q)||.

Convergence: ||r^|| <= atol, or a full Newton correction below xtol (1 + ||q||) (the
residual is then at round-off level).  The reduced residual is V^T r of the bearing's
nondimensional residual (nodal forces in G L^2, fluxes in L^3 / T), so ``atol`` reads
like the full model's absolute tolerance (``BearingOptions.atol`` = 1e-8; with an
orthonormal V, ||V^T r|| <= ||r||).

Lagged bulk tangent.  The reduced tangent is the sum of the terms' tangents,
K^ = K^_cells + K^_film + K^_contact.  The cells' part costs ~85 % of a tangent (~1000 cells
against 100 + 100 facets on `coarse`) and changes slowly (neo-Hookean solid, Darcy flow); the
film and the exponential contact penalty are where the nonlinearity is, and they are cheap.  So
the surface terms' tangents are evaluated at every iterate, and the cells'
(``operator.lagged_terms``) only when the last step left ||r^|| above ``refresh`` times its
previous value or when a line search along the lagged tangent found no decrease (``refresh`` =
0: plain Newton); the fixed point is the same (the residual is always exact).  Measured on the
32 coarse test points (``bench/rom_newton.py``): median Newton 0.72 s -> 0.23 s with
``refresh`` = 0.9 (1 full + 10 surface tangents), the same roots to 3e-9.  Being lagged, the
cells' tangent is also projected in single precision (``evaluate_terms(..., lagged_single=True)``
when ``refresh`` > 0; plain Newton stays in double).

Split Newton (``split_newton``, the reduced model's first solver).  Most of the iterations above
are spent on the exponential contact penalty, where Newton's full step overshoots and the
line search halves it 2-5 times (each trial a cells residual, ~8 ms).  The cells' residual is
nearly linear over one step (the linearised cells residual predicted the halving's accepted
step at every iterate of the 31 converging coarse test points).  So each outer step solves

    F(d) = r^_cells(q) + K^_cells d + r^_surf(q + d) = 0

(K^_cells lagged as above, the surface terms exact) by an inner Newton with a halving line
search on ||F||, whose evaluations cost the surface kernels only
(``ReducedOperator.evaluate_surface``), to ||F|| <= ``eta`` ||r^(q)||; then q + d is checked
against the exact residual (halving line search on ||r^||, as above).  The outer iteration is a
chord iteration on the mildly nonlinear cells part: 4-6 outer steps (~11 inner) against
~10 Newton steps, one cells tangent, the same roots to ~1e-9 (``bench/rom_newton.py``).
"""

from __future__ import annotations

import time

import numpy as np

from ..fom.newton import ConvergenceError


def _converged(hist: list, it: int, atol: float, max_iter: int, label: str, solver: str) -> bool:
    """True once ||r^|| <= atol; raises ``ConvergenceError`` when it is not finite or after
    ``max_iter`` iterations."""
    if not np.isfinite(hist[-1]):
        raise ConvergenceError(f"{label}: the reduced residual is not finite", hist)
    if hist[-1] <= atol:
        return True
    if it >= max_iter:
        raise ConvergenceError(f"{label}: {solver} did not converge in {max_iter} iterations "
                               f"(residual {hist[-1]:.3e})", hist)
    return False


def _halving_search(residual, x: np.ndarray, dx: np.ndarray, norm0: float, max_halvings: int):
    """The first of x + dx, x + dx/2, ... (at most ``max_halvings`` halvings) whose residual norm
    is finite and below ``norm0``: (point, ``residual(point)``, its norm), or None.  ``residual``
    returns a tuple whose last item is the residual vector."""
    step = 1.0
    for _ in range(max_halvings + 1):
        xn = x + step * dx
        out = residual(xn)
        norm = float(np.linalg.norm(out[-1]))
        if np.isfinite(norm) and norm < norm0:
            return xn, out, norm
        step *= 0.5
    return None


def _check_floor(hist: list, atol: float, max_halvings: int, label: str) -> None:
    """After a line search that found no decrease along a fresh tangent: return if ||r^|| is at a
    round-off floor just above ``atol`` (the solve stops there), else raise ``ConvergenceError``."""
    if hist[-1] > 1e3 * atol:
        raise ConvergenceError(f"{label}: the line search found no decrease of the reduced residual "
                               f"({hist[-1]:.3e}) after {max_halvings} halvings", hist)


def _newton_step(K: np.ndarray, r: np.ndarray) -> np.ndarray:
    """−K⁻¹ r (least squares where K is singular)."""
    try:
        return -np.linalg.solve(K, r)
    except np.linalg.LinAlgError:
        return -np.linalg.lstsq(K, r, rcond=None)[0]


def reduced_newton(operator, q0: np.ndarray, atol: float = 1e-9, xtol: float = 1e-10, max_iter: int = 60,
                   max_halvings: int = 12, label: str = "", refresh: float = 0.9, r0=None, lagged_single: bool = True):
    """Solve r^(q) = 0 from q0 (``r0``: r^(q0), if already known).  ``operator``:
    ``evaluate(q, want_matrix)`` -> (r^, K^) and ``evaluate_terms(q, names, lagged_single=...)`` ->
    {name: (r^_name, K^_name)}, with ``lagged_terms`` (names whose tangent may be kept from an
    earlier iterate; () = plain Newton; ``lagged_single``: their tangents projected in single
    precision when ``refresh`` > 0).  Returns (q, info) with info = {"iterations" (linear
    solves), "tangents" (of all terms), "surface_tangents" (of the other terms only), "history",
    "solve_seconds", "lagged_tangent" (the lagged terms' last tangent, or None)}; raises
    ``ConvergenceError`` naming ``label`` and the residual history."""
    lagged = tuple(getattr(operator, "lagged_terms", ()))
    names = list(operator.weights)
    fresh = [n for n in names if n not in lagged]
    q = np.array(q0, float)
    r = operator.evaluate(q, want_matrix=False)[0] if r0 is None else np.asarray(r0, float)
    hist = [float(np.linalg.norm(r))]
    K_lag = None  # sum of the lagged terms' tangents, at an earlier (or this) iterate
    t_solve = 0.0
    it = tangents = surface = 0
    while not _converged(hist, it, atol, max_iter, label, "reduced Newton"):
        current = K_lag is None or (len(hist) > 1 and hist[-1] > refresh * hist[-2])
        parts = operator.evaluate_terms(q, names if current else fresh, lagged_single=lagged_single and refresh > 0)
        if current:
            K_lag = sum((parts[n][1] for n in lagged if n in parts), np.zeros((q.size, q.size)))
            tangents += 1
        else:
            surface += 1
        K = K_lag + sum((parts[n][1] for n in fresh if n in parts), np.zeros((q.size, q.size)))
        t0 = time.perf_counter()
        dq = _newton_step(K, r)
        t_solve += time.perf_counter() - t0
        it += 1
        if current and np.linalg.norm(dq) <= xtol * (1.0 + np.linalg.norm(q)):
            q = q + dq
            r, _ = operator.evaluate(q, want_matrix=False)
            hist.append(float(np.linalg.norm(r)))
            break
        found = _halving_search(lambda qq: operator.evaluate(qq, want_matrix=False)[:1], q, dq, hist[-1], max_halvings)
        if found is None:
            if not current:  # the lagged tangent led nowhere: all tangents fresh at the same iterate
                K_lag = None
                continue
            _check_floor(hist, atol, max_halvings, label)
            break
        q, (r,), norm = found
        hist.append(norm)
    return q, {"iterations": it, "tangents": tangents, "surface_tangents": surface, "history": hist,
               "solve_seconds": t_solve, "lagged_tangent": K_lag}


def split_newton(operator, q0: np.ndarray, atol: float = 1e-9, xtol: float = 1e-10, max_iter: int = 60,
                 max_halvings: int = 12, label: str = "", refresh: float = 0.9, r0=None, lagged_single: bool = True,
                 eta: float = 0.01, max_inner: int = 30):
    """Solve r^(q) = 0 from q0 by split Newton (module docstring): outer steps on the exact residual,
    each the root of the residual with the lagged terms linearised, found by an inner Newton on the
    surface terms.  ``r0``: r^(q0), if already known (the lagged terms' part of it comes with
    their first tangent, at q0).  ``lagged_single``: the lagged tangent and the inner Newton's
    surface tangents projected in single precision (the inner problem is solved to ``eta`` only;
    every residual stays exact).  Returns (q, info) as ``reduced_newton`` (``iterations``: outer
    steps; ``surface_tangents``: inner tangents; also ``inner_iterations``); raises
    ``ConvergenceError`` naming ``label`` and the residual history."""
    lagged = tuple(operator.lagged_terms)
    names = list(operator.weights)
    q = np.array(q0, float)

    def exact(qq):
        parts = operator.evaluate_terms(qq, names, want_matrix=False)
        r_lag = sum((parts[n][0] for n in lagged if n in parts), np.zeros(q.size))
        return r_lag, r_lag + sum((parts[n][0] for n in names if n not in lagged and n in parts), np.zeros(q.size))

    r = operator.evaluate(q, want_matrix=False)[0] if r0 is None else np.asarray(r0, float)
    hist = [float(np.linalg.norm(r))]
    K_lag = r_lag = None  # r_lag: the lagged terms' residual at q
    t_solve = 0.0
    it = tangents = surface = inner = 0
    while not _converged(hist, it, atol, max_iter, label, "split Newton"):
        current = K_lag is None or (len(hist) > 1 and hist[-1] > refresh * hist[-2])
        if current:
            parts = operator.evaluate_terms(q, lagged, lagged_single=lagged_single)
            K_lag = sum((parts[n][1] for n in lagged if n in parts), np.zeros((q.size, q.size)))
            r_lag = sum((parts[n][0] for n in lagged if n in parts), np.zeros(q.size))
            tangents += 1
        # inner Newton on F(d) = r_lag + K_lag d + r_surf(q + d), F(0) = r
        d, F, nF = np.zeros(q.size), r, hist[-1]
        target = max(eta * hist[-1], 0.1 * atol)

        def linearised(dn, r_lag=r_lag, K_lag=K_lag, q=q):
            return (r_lag + K_lag @ dn + operator.evaluate_surface(q + dn, want_matrix=False)[0],)

        for k in range(max_inner):
            K_surf = operator.evaluate_surface(q + d, single=lagged_single)[1]
            surface += 1
            t0 = time.perf_counter()
            dd = _newton_step(K_lag + K_surf, F)
            t_solve += time.perf_counter() - t0
            if k == 0:
                first_step = dd  # the step reduced_newton would take from q
            found = _halving_search(linearised, d, dd, nF, max_halvings)
            if found is None:
                break  # the inner problem makes no progress: keep the d reached
            d, (F,), nF = found
            inner += 1
            if nF <= target:
                break
        if not d.any():
            d = first_step
        it += 1
        if current and np.linalg.norm(d) <= xtol * (1.0 + np.linalg.norm(q)):
            q = q + d
            r_lag, r = exact(q)
            hist.append(float(np.linalg.norm(r)))
            break
        found = _halving_search(exact, q, d, hist[-1], max_halvings)
        if found is None:
            if not current:  # the lagged tangent led nowhere: refresh it at the same iterate
                K_lag = None
                continue
            _check_floor(hist, atol, max_halvings, label)
            break
        q, (r_lag, r), norm = found
        hist.append(norm)
    return q, {"iterations": it, "tangents": tangents, "surface_tangents": surface, "inner_iterations": inner,
               "history": hist, "solve_seconds": t_solve, "lagged_tangent": K_lag}
