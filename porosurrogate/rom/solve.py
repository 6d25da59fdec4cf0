"""Reduced Newton: dense r x r solves with a backtracking line search on ||r^(q)||.

Convergence: ||r^|| <= atol, or a full Newton correction below xtol (1 + ||q||) (the
residual is then at round-off level).  The reduced residual is V^T r of the bearing's
nondimensional residual (nodal forces in G L^2, fluxes in L^3 / T), so ``atol`` reads
like the full model's absolute tolerance (``BearingOptions.atol`` = 1e-8; with an
orthonormal V, ||V^T r|| <= ||r||).
"""

from __future__ import annotations

import time

import numpy as np

from ..fom.newton import ConvergenceError


def reduced_newton(operator, q0: np.ndarray, atol: float = 1e-9, xtol: float = 1e-10, max_iter: int = 30,
                   max_halvings: int = 12, label: str = ""):
    """Solve r^(q) = 0 from q0.  Returns (q, info) with info = {"iterations", "history",
    "solve_seconds"}; raises ``ConvergenceError`` naming ``label`` and the residual history."""
    q = np.array(q0, float)
    r, K = operator.evaluate(q)
    hist = [float(np.linalg.norm(r))]
    t_solve = 0.0
    it = 0
    while True:
        if not np.isfinite(hist[-1]):
            raise ConvergenceError(f"{label}: the reduced residual is not finite", hist)
        if hist[-1] <= atol:
            break
        if it >= max_iter:
            raise ConvergenceError(f"{label}: reduced Newton did not converge in {max_iter} iterations "
                                   f"(residual {hist[-1]:.3e})", hist)
        t0 = time.perf_counter()
        try:
            dq = -np.linalg.solve(K, r)
        except np.linalg.LinAlgError:
            dq = -np.linalg.lstsq(K, r, rcond=None)[0]
        t_solve += time.perf_counter() - t0
        it += 1
        if np.linalg.norm(dq) <= xtol * (1.0 + np.linalg.norm(q)):
            q = q + dq
            r, K = operator.evaluate(q)
            hist.append(float(np.linalg.norm(r)))
            break
        step = 1.0
        for _ in range(max_halvings + 1):
            qn = q + step * dq
            rn, Kn = operator.evaluate(qn)
            nn = float(np.linalg.norm(rn))
            if np.isfinite(nn) and nn < hist[-1]:
                break
            step *= 0.5
        else:
            if hist[-1] <= 1e3 * atol:  # a round-off floor just above the tolerance
                break
            raise ConvergenceError(f"{label}: the line search found no decrease of the reduced residual "
                                   f"({hist[-1]:.3e}) after {max_halvings} halvings", hist)
        q, r, K = qn, rn, Kn
        hist.append(nn)
    return q, {"iterations": it, "history": hist, "solve_seconds": t_solve}
