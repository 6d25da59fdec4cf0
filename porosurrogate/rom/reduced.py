"""Galerkin projection of the sampled terms' element residuals and tangents.

For a term with sampled elements e (weights xi_e) and the reduced basis restricted to each
element's local DOFs, V_e (n_loc, r), the reduced residual and tangent are

    r^(q) = sum_e xi_e V_e^T r_e(V_e q),      K^(q) = sum_e xi_e V_e^T K_e(V_e q) V_e,

with r_e, K_e the full model's own element kernels (``local()`` with the weights, so
xi_e enters exactly as it does in the full model's quadrature).  Nothing is assembled
into a global vector or sparse matrix: the local state x_loc = V_loc q lives on the DOFs
of the sampled elements only, and the contraction is one GEMM per term.
"""

from __future__ import annotations

import time

import numpy as np


class ReducedOperator:
    """Reduced residual / tangent of a ``SampledBearing`` in the basis ``V_loc`` (n_local, r).

    ``weights``: {term name: (n_el,) weights} (a zero weight skips the element).  ``r_u``:
    the number of displacement modes (V = blockdiag(V_u, V_p): the element bases are
    block-diagonal too, and the contraction uses the blocks; None = treat V as dense)."""

    N_U_LOCAL = {"cells": 30, "film": 18, "contact": 18}
    lagged_terms = ("cells",)  # the term whose tangent reduced Newton may keep (rom.solve)

    def __init__(self, sampled, V_loc: np.ndarray, weights: dict, r_u: int | None = None, bases=None):
        """``bases``: the ``bases`` of an operator with the same V_loc, weights and sample (they
        do not depend on the width or the coefficients), instead of gathering them again."""
        self.sampled = sampled
        self.V = np.ascontiguousarray(V_loc)
        self.r = V_loc.shape[1]
        self.r_u = r_u
        self.weights = {k: np.asarray(w, float) for k, w in weights.items()}
        if bases is None:
            bases = ({}, {})
            for name, w in self.weights.items():
                act = np.flatnonzero(w != 0.0)
                bases[0][name] = act
                dofs = sampled.local_dofs(name)[act]
                if r_u is None:
                    bases[1][name] = np.ascontiguousarray(self.V[dofs])  # (n_act, n_loc, r)
                else:
                    m = self.N_U_LOCAL[name]
                    bases[1][name] = (np.ascontiguousarray(self.V[dofs[:, :m], :r_u]),
                                      np.ascontiguousarray(self.V[dofs[:, m:], r_u:]))
        self.bases = bases
        self.active, self.Ve = bases  # active element positions; element bases V_e per term
        self._Ve_single = {}  # float32 copies of the element bases, made on first use
        self._surface = None  # (surface terms, local rows of their DOFs, V at them): evaluate_surface
        self._last = (None, None)  # (q, V q) of the last evaluation: the line search's accepted
        # trial point is the next iterate, where the solver evaluates the surface tangents
        self.timing = {"kernels": 0.0, "projection": 0.0}

    def state(self, q: np.ndarray) -> np.ndarray:
        return self.V @ q

    def _local(self, name, x, want_matrix):
        t = self.sampled.terms[name]
        act = self.active[name]
        w = self.weights[name][act]
        if act.size == self.weights[name].size:
            return t.local(x, None, w, want_matrix)
        return t.local(x, act, w, want_matrix)

    def evaluate(self, q: np.ndarray, want_matrix: bool = True):
        """(r^, K^ or None) at the reduced coordinates q."""
        return self._summed(self.evaluate_terms(q, list(self.weights), want_matrix), want_matrix)

    def evaluate_terms(self, q: np.ndarray, names, want_matrix: bool = True, lagged_single: bool = False) -> dict:
        """{term: (r^_term, K^_term or None)} of the named terms at q (the reduced solver
        refreshes the terms' tangents separately).  ``lagged_single``: the tangents of the
        ``lagged_terms`` are projected in single precision (relative error ~1e-7; for a Newton
        matrix that is lagged anyway: the residuals stay exact, and so does the root)."""
        t0 = time.perf_counter()
        q_last, x = self._last
        if q_last is None or not np.array_equal(q_last, q):
            x = self.V @ q
            self._last = (np.array(q, float), x)
        return self._terms_at(x, names, want_matrix, lagged_single, t0)

    def evaluate_surface(self, q: np.ndarray, want_matrix: bool = True):
        """(Σ r^, Σ K^ or None) of the terms that are not lagged (the film and the contact) at q,
        with V q formed on their DOFs only (~600 of the ~14 000 local rows: the split Newton's
        inner iterations, ``rom.solve.split_newton``, cost the surface kernels and no more)."""
        t0 = time.perf_counter()
        if self._surface is None:
            names = [n for n in self.weights if n not in self.lagged_terms and self.active[n].size]
            rows = np.unique(np.concatenate([self.sampled.local_dofs(n)[self.active[n]].ravel() for n in names]))
            self._surface = (names, rows, np.ascontiguousarray(self.V[rows]))
        names, rows, V_rows = self._surface
        x = np.zeros(self.V.shape[0])
        x[rows] = V_rows @ q
        return self._summed(self._terms_at(x, names, want_matrix, False, t0), want_matrix)

    def _terms_at(self, x: np.ndarray, names, want_matrix: bool, lagged_single: bool, t0: float) -> dict:
        """``evaluate_terms`` at the local state x; the time since t0 is added to ``timing``
        (kernels, with the forming of x) and the projections' to its projection."""
        local = {name: self._local(name, x, want_matrix) for name in names if self.active[name].size}
        t1 = time.perf_counter()
        parts = {name: self._project(name, Re, Ke if want_matrix else None,
                                     single=lagged_single and name in self.lagged_terms)
                 for name, (Re, Ke) in local.items()}
        self.timing["kernels"] += t1 - t0
        self.timing["projection"] += time.perf_counter() - t1
        return parts

    def _summed(self, parts: dict, want_matrix: bool):
        """(Σ r^, Σ K^ or None) of the terms' parts."""
        r = sum((p[0] for p in parts.values()), np.zeros(self.r))
        K = sum((p[1] for p in parts.values()), np.zeros((self.r, self.r))) if want_matrix else None
        return r, K

    def _single_bases(self, name):
        if name not in self._Ve_single:
            Ve = self.Ve[name]
            self._Ve_single[name] = (Ve.astype(np.float32) if self.r_u is None
                                     else tuple(v.astype(np.float32) for v in Ve))
        return self._Ve_single[name]

    def _project(self, name, Re, Ke, single: bool = False):
        """(V_e^T r_e summed, V_e^T K_e V_e summed or None) of one term's element arrays: a
        stacked matmul K_e V_e, then one GEMM over all elements (np.matmul measured 1.6x faster
        than einsum's batched path here, which returns a non-contiguous product).  ``single``:
        the tangent's products in float32 (the residual's stay in float64); measured on the
        cells of the default coarse model: 65 -> 24 ms, relative difference 2e-7."""
        r = np.zeros(self.r)
        K = np.zeros((self.r, self.r)) if Ke is not None else None
        if self.r_u is None:
            Ve = self.Ve[name]
            n, m, rr = Ve.shape
            V2 = Ve.reshape(n * m, rr)
            r += V2.T @ Re.reshape(n * m)
            if Ke is not None and single:
                Ve, Ke = self._single_bases(name), Ke.astype(np.float32)
                V2 = Ve.reshape(n * m, rr)
            if Ke is not None:
                K += V2.T @ np.matmul(Ke, Ve).reshape(n * m, rr)
            return r, K
        Vu, Vp = self.Ve[name]
        n, mu, ru = Vu.shape
        mp, rp = Vp.shape[1], Vp.shape[2]
        cu, cp = slice(0, ru), slice(ru, self.r)
        Vu2 = Vu.reshape(n * mu, ru)
        r[cu] += Vu2.T @ Re[:, :mu].reshape(n * mu)
        if mp:
            Vp2 = Vp.reshape(n * mp, rp)
            r[cp] += Vp2.T @ Re[:, mu:].reshape(n * mp)
        if Ke is not None and single:
            Vu, Vp = self._single_bases(name)
            Vu2, Vp2, Ke = Vu.reshape(n * mu, ru), Vp.reshape(n * mp, rp), Ke.astype(np.float32)
        if Ke is not None:
            K[cu, cu] += Vu2.T @ np.matmul(Ke[:, :mu, :mu], Vu).reshape(n * mu, ru)
            if mp:
                K[cu, cp] += Vu2.T @ np.matmul(Ke[:, :mu, mu:], Vp).reshape(n * mu, rp)
                K[cp, cu] += Vp2.T @ np.matmul(Ke[:, mu:, :mu], Vu).reshape(n * mp, ru)
                K[cp, cp] += Vp2.T @ np.matmul(Ke[:, mu:, mu:], Vp).reshape(n * mp, rp)
        return r, K

    def element_contributions(self, name: str, x_loc: np.ndarray) -> np.ndarray:
        """(n_el, r) projected element residuals V_e^T r_e(x) of every element of a term
        (weight 1 each): the columns of the ECSW system."""
        t = self.sampled.terms[name]
        n_el = self.sampled.local_dofs(name).shape[0]
        Re, _ = t.local(x_loc, None, np.ones(n_el), False)
        Vall = self.V[self.sampled.local_dofs(name)]  # (n_el, n_loc, r)
        return np.einsum("emr,em->er", Vall, Re, optimize=True)
