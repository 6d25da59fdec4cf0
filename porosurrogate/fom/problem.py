"""The discrete nonlinear problem: terms, Dirichlet constraints, residual and tangent.

A *term* owns a DOF table ``dofs`` (n_el, n_loc) and a method
``local(x, elements, weights, want_matrix) -> (Re, Ke)`` giving element
residuals and tangents on a subset of its elements with per-element weights.
``Problem`` sums the terms: the full model is every element with weight 1;
a hyper-reduced model passes a ``sample`` {term name: (elements, weights)}
and gets exactly the same kernels on fewer elements.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .assembly import SparsePattern, assemble_vector
from .space import MixedSpace


class BiotCellTerm:
    """Volume term of the finite-strain Biot equations (see ``kernels``).

    Parameters are nondimensional (``scaling.Scales``).  Mutable state:
    ``p_ref`` (n_p,) and ``J_ref`` (E, Q) for backward Euler, ``prm`` the
    coefficient vector, ``vel`` (E, Q, 3) and ``tau`` (E,) for the steady
    rotating frame.
    """

    name = "cells"

    def __init__(self, space: MixedSpace, mu: float, lam: float, alpha: float, mobility: float):
        self.space = space
        self.dofs = space.cell_dofs
        E, Q = space.dx.shape
        self.prm = np.zeros(kernels.N_PARAMS)
        self.prm[kernels.MU], self.prm[kernels.LAM], self.prm[kernels.ALPHA] = mu, lam, alpha
        self.prm[kernels.K_MOB] = mobility
        self.prm[kernels.FS] = 1.0
        self.p_ref = np.zeros(space.n_p)
        self.J_ref = np.ones((E, Q))
        self.vel = np.zeros((E, Q, 3))
        self.tau = np.zeros(E)

    def set_time_step(self, storage: float, dt: float, x_prev: np.ndarray, x_prev2=None, dt_prev=None):
        """Time discretisation of the rates over the step dt (nondimensional).

        Backward Euler (x_prev2 None): y' ~ (y - y_n)/dt.  Variable-step BDF2
        with r = dt/dt_prev: y' ~ a0 (y - y*), a0 = (1 + 2r)/((1 + r) dt),
        y* = [(1 + r) y_n - r^2/(1 + r) y_{n-1}] (1 + r)/(1 + 2r).
        Sets c_p = S a0, c_J = alpha a0, p_ref = p*, J_ref = J*, and scales
        the fluid rows by 1/a0.
        """
        _, p1 = self.space.split(x_prev)
        J1 = self.jacobian_determinant(x_prev)
        if x_prev2 is None:
            a0, p_ref, J_ref = 1.0 / dt, p1.copy(), J1
        else:
            r = dt / dt_prev
            a0 = (1.0 + 2.0 * r) / ((1.0 + r) * dt)
            c1, c2 = (1.0 + r) ** 2 / (1.0 + 2.0 * r), r**2 / (1.0 + 2.0 * r)
            _, p2 = self.space.split(x_prev2)
            p_ref = c1 * p1 - c2 * p2
            J_ref = c1 * J1 - c2 * self.jacobian_determinant(x_prev2)
        self.p_ref, self.J_ref = p_ref, J_ref
        self.prm[kernels.C_P] = storage * a0
        self.prm[kernels.C_J] = self.prm[kernels.ALPHA] * a0
        self.prm[kernels.FS] = 1.0 / a0

    def jacobian_determinant(self, x: np.ndarray, elements=None) -> np.ndarray:
        u, _ = self.space.split(x)
        sel = slice(None) if elements is None else elements
        ue = u[self.space.basis_u.element_dofs.T[sel]]
        return kernels.cell_jacobian_determinant(self.space.dN2[sel], ue)

    def local(self, x, elements=None, weights=None, want_matrix=True):
        s = self.space
        sel = slice(None) if elements is None else elements
        u, p = s.split(x)
        e2 = s.basis_u.element_dofs.T[sel]
        e1 = s.basis_p.element_dofs.T[sel]
        ne = e2.shape[0]
        w = np.ones(ne) if weights is None else np.asarray(weights, float)
        return kernels.biot_cell_kernel(
            s.dN2[sel], s.hess2[sel], s.N1[sel], s.dN1[sel], s.dx[sel],
            np.ascontiguousarray(u[e2]), np.ascontiguousarray(p[e1]), np.ascontiguousarray(self.p_ref[e1]),
            self.J_ref[sel], self.vel[sel], self.tau[sel], w, self.prm, want_matrix,
        )


class Problem:
    """Sum of terms with Dirichlet constraints on ``fixed`` DOFs.

    ``residual(x)`` is the full-length residual (reactions on fixed DOFs are
    its entries there); ``tangent(x)`` is the CSR matrix over free DOFs.
    ``external`` is a constant load vector subtracted from the residual.
    ``pattern``: a ``SparsePattern`` already built for the same DOF tables and
    constraints (it depends on the topology only, so models that differ in
    coordinates or coefficients can share one); built here when None.
    """

    def __init__(self, space: MixedSpace, terms: list, fixed: np.ndarray, pattern: SparsePattern | None = None):
        self.space = space
        self.terms = list(terms)
        self.n = space.n
        free = np.ones(self.n, bool)
        free[np.asarray(fixed, np.int64)] = False
        if pattern is None:
            pattern = SparsePattern(self.n, [t.dofs for t in self.terms], free)
        elif not np.array_equal(pattern.free, free):
            raise ValueError("the given sparsity pattern was built for other constrained DOFs")
        self.pattern = pattern
        self.free = self.pattern.free_dofs
        self.external = np.zeros(self.n)

    def term(self, name: str):
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(name)

    def evaluate(self, x: np.ndarray, want_matrix: bool = True, sample: dict | None = None):
        """Residual (full length) and tangent (free x free CSR, or None)."""
        r = -self.external.copy()
        contributions = []
        for i, t in enumerate(self.terms):
            elements, weights = (None, None) if sample is None else sample.get(t.name, (None, None))
            if sample is not None and t.name not in sample:
                continue
            re, ke = t.local(x, elements, weights, want_matrix)
            dofs = t.dofs if elements is None else t.dofs[elements]
            r += assemble_vector(self.n, dofs, re)
            if want_matrix:
                contributions.append((i, elements, ke))
        return r, (self.pattern.matrix(contributions) if want_matrix else None)

    def residual(self, x: np.ndarray, sample: dict | None = None) -> np.ndarray:
        return self.evaluate(x, want_matrix=False, sample=sample)[0]
