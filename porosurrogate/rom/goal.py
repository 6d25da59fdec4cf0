"""Output rows of the ECSW fit: the loads' hyper-reduction error at the training states.

ECSW fits the cells' weights xi to the reduced residual (``rom.ecsw``); the loads are what
users read.  At a training state q_s with the unreduced reduced tangent K_s = dr^/dq (every
cell, weight 1, and the surface terms), weights xi change the reduced residual by

    dr = sum_e (xi_e - 1) g_e,       g_e = V_e^T r_e(V_e q_s)   (the ECSW system's columns),

the reduced solution by dq ~ -K_s^-1 dr, and a load Q_k by dQ_k ~ -z_k . dr, with the adjoint
z_k = K_s^-T dQ_k/dq.  So a row a_k with entries a_{k,e} = z_k . g_e / max(|Q_k|, floor) and the
target sum_e a_{k,e} has the residual a_k . xi - sum_e a_{k,e} = the linearised relative error of
Q_k that the weights cause (the floor, 1 % of the lubricating surface's load, keeps a load near
zero from dominating).  Appended to the residual rows (with a weight beta), they make the
NNLS fit the four loads of :data:`rom.qoi.LOADS` at every training state as well as the
residual: the goal-oriented reading of ECSW (Yano & Patera's empirical quadrature with output
constraints imposes the same functionals as constraints; docs/rom.md, section 3).

The loads' gradients dQ_k/dq are forward differences of :func:`rom.qoi.reduced_loads`: the
backing surface's loads from the precomputed per-mode surface tensors (batched), the lubricating
surface's from V q on the film and contact DOFs.  A state costs one unreduced tangent (~0.6 s
at r = 256 on the coarse mesh's 7440 cells) and the differences (~0.2 s).
"""

from __future__ import annotations

import numpy as np

from .qoi import _lubricated_loads, _surface_loads, reduced_loads
from .reduced import ReducedOperator

FLOOR = 0.01  # a load's row is scaled by 1 / max(|Q_k|, FLOOR |Q_LS,fluid + Q_LS,solid|)


def load_gradients(arrays, r_u: int, sampled, V_loc: np.ndarray, surface_rows: np.ndarray, q: np.ndarray,
                   step: float = 1e-8):
    """(Q (4,), dQ/dq (r, 4)): the loads of :func:`rom.qoi.reduced_loads` and their gradients
    by forward differences of step h = ``step`` max(|q|, 1) (relative error ~1e-5 for the stiff
    penalty contact's load, less for the others: the rows weight the fit, a few digits do).
    The backing surface's loads are differenced in one batched evaluation per block; the
    lubricating surface's one direction at a time.  Only the rows ``surface_rows`` of V_loc q
    (the film and contact DOFs, all that the lubricating loads read) are formed."""
    V_rows = V_loc[surface_rows]
    x = np.zeros(V_loc.shape[0])
    x0 = V_rows @ q
    x[surface_rows] = x0
    Q = reduced_loads(arrays, r_u, sampled, q, x)
    h = step * max(float(np.linalg.norm(q)), 1.0)
    grad = np.zeros((q.size, Q.size))
    qu, qp = q[:r_u], q[r_u:]
    for blk, base in ((slice(0, r_u), qu), (slice(r_u, q.size), qp)):
        pert = base + h * np.eye(base.size)
        bu, bp = (pert, qp) if blk.start == 0 else (qu, pert)
        solid, fluid, _ = _surface_loads(arrays, "backing", bu, bp, sampled)
        grad[blk, :2] = (np.stack(np.broadcast_arrays(fluid, solid), axis=1) - Q[:2]) / h
    for i in range(q.size):
        x[surface_rows] = x0 + h * V_rows[:, i]
        grad[i, 2:] = (np.array(_lubricated_loads(sampled, x)[:2]) - Q[2:]) / h
    return Q, grad


def output_rows(K: np.ndarray, G: np.ndarray, Q: np.ndarray, grad: np.ndarray, floor: float):
    """(rows (4, n_el), targets (4,)) of the ECSW system for the loads at one training state:
    K the unreduced reduced tangent (r, r), G the cells' projected element residuals (n_el, r),
    Q and grad from :func:`load_gradients`.  Each row is scaled by 1 / max(|Q_k|, floor), so
    its residual is a relative load error (``floor`` keeps a load near zero from dominating)."""
    Z = np.linalg.solve(K.T, grad)  # adjoints (r, 4)
    rows = (G @ Z).T / np.maximum(np.abs(Q), floor)[:, None]
    return rows, rows.sum(axis=1)


def state_output_rows(sampled, V_loc: np.ndarray, r_u: int, tensors: dict, q: np.ndarray, G: np.ndarray,
                      bases=None):
    """(rows (4, n_el), targets (4,), bases) of the loads at the state q of a ``SampledBearing``
    over every cell (``rom.sampled.extract`` of all cells, the film zone and the contact band):
    V_loc its local basis, ``tensors`` the surface tensors (``rom.qoi.surface_tensors``), G the
    cells' projected element residuals at q (the ECSW columns).  ``bases``: the returned
    ``bases`` of an earlier call on the same sample (they are gathered once)."""
    op = ReducedOperator(sampled, V_loc, {name: np.ones(sampled.local_dofs(name).shape[0]) for name in sampled.terms},
                         r_u=r_u, bases=bases)
    _, K = op.evaluate(q, lagged_single=True)  # the cells' tangent in float32: enough for the adjoints
    rows = np.unique(np.concatenate([sampled.local_dofs(name).ravel() for name in ("film", "contact")]))
    Q, grad = load_gradients(tensors, r_u, sampled, V_loc, rows, q)
    a, t = output_rows(K, G, Q, grad, floor=FLOOR * abs(Q[2] + Q[3]))
    return a, t, op.bases
