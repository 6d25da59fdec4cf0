"""Reduced Newton: dense r x r solves with a backtracking line search on ||r^(q)||.

Convergence: ||r^|| <= atol, or a full Newton correction below xtol (1 + ||q||) (the
residual is then at round-off level).  The reduced residual is V^T r of the bearing's
nondimensional residual (nodal forces in G L^2, fluxes in L^3 / T), so ``atol`` reads
like the full model's absolute tolerance (``BearingOptions.atol`` = 1e-8; with an
orthonormal V, ||V^T r|| <= ||r||).

Chord steps (``reuse``, as the full model's modified Newton): after a step that lowered the
residual norm to ``reuse`` times its previous value or less, the next correction reuses the
last reduced tangent (trial points need residuals only: the element kernels without their
matrices and no tangent contraction); a chord step that does not lower the residual is
retried with a fresh tangent.
"""

from __future__ import annotations

import time

import numpy as np

from ..fom.newton import ConvergenceError


def reduced_newton(operator, q0: np.ndarray, atol: float = 1e-9, xtol: float = 1e-10, max_iter: int = 40,
                   max_halvings: int = 12, label: str = "", reuse: float | None = 0.3):
    """Solve r^(q) = 0 from q0.  Returns (q, info) with info = {"iterations" (linear solves),
    "tangents", "history", "solve_seconds"}; raises ``ConvergenceError`` naming ``label`` and
    the residual history."""
    q = np.array(q0, float)
    r, _ = operator.evaluate(q, want_matrix=False)
    hist = [float(np.linalg.norm(r))]
    K = None
    stale = False  # K was computed at an earlier iterate
    t_solve = 0.0
    it = tangents = 0
    while True:
        if not np.isfinite(hist[-1]):
            raise ConvergenceError(f"{label}: the reduced residual is not finite", hist)
        if hist[-1] <= atol:
            break
        if it >= max_iter:
            raise ConvergenceError(f"{label}: reduced Newton did not converge in {max_iter} iterations "
                                   f"(residual {hist[-1]:.3e})", hist)
        if K is None or stale and not (reuse is not None and len(hist) > 1 and hist[-1] <= reuse * hist[-2]):
            r, K = operator.evaluate(q, want_matrix=True)
            tangents += 1
            stale = False
        t0 = time.perf_counter()
        try:
            dq = -np.linalg.solve(K, r)
        except np.linalg.LinAlgError:
            dq = -np.linalg.lstsq(K, r, rcond=None)[0]
        t_solve += time.perf_counter() - t0
        it += 1
        if not stale and np.linalg.norm(dq) <= xtol * (1.0 + np.linalg.norm(q)):
            q = q + dq
            r, _ = operator.evaluate(q, want_matrix=False)
            hist.append(float(np.linalg.norm(r)))
            break
        step = 1.0
        accepted = False
        for _ in range(max_halvings + 1 if not stale else 1):
            qn = q + step * dq
            rn, _ = operator.evaluate(qn, want_matrix=False)
            nn = float(np.linalg.norm(rn))
            if np.isfinite(nn) and nn < hist[-1]:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            if stale:  # the chord step failed: a fresh tangent at the same iterate
                K = None
                continue
            if hist[-1] <= 1e3 * atol:  # a round-off floor just above the tolerance
                break
            raise ConvergenceError(f"{label}: the line search found no decrease of the reduced residual "
                                   f"({hist[-1]:.3e}) after {max_halvings} halvings", hist)
        q, r = qn, rn
        hist.append(nn)
        stale = True
    return q, {"iterations": it, "tangents": tangents, "history": hist, "solve_seconds": t_solve}
