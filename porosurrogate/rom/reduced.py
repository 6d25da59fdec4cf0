"""Galerkin projection of the sampled terms' element residuals and tangents.

For a term with sampled elements e (weights xi_e) and the reduced basis restricted to each
element's local DOFs, V_e (n_loc, r), the reduced residual and tangent are

    r^(q) = sum_e xi_e V_e^T r_e(V_e q),      K^(q) = sum_e xi_e V_e^T K_e(V_e q) V_e,

with r_e, K_e the full model's own element kernels (``local()`` with the weights, so
xi_e enters exactly as it does in the full model's quadrature).  Nothing is assembled
into a global vector or sparse matrix: the local state x_loc = V_loc q lives on the DOFs
of the sampled elements only; the element products are scattered onto the distinct DOFs
of the sampled elements and contracted by one GEMM per block pair (:class:`BlockBases`).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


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
                    bases[1][name] = BlockBases(self.V, dofs, self.N_U_LOCAL[name], r_u)
        self.bases = bases
        self.active, self.Ve = bases  # active element positions; element bases V_e per term
        self._Ve_single = {}  # float32 copies of the dense element bases, made on first use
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

    def evaluate(self, q: np.ndarray, want_matrix: bool = True, lagged_single: bool = False):
        """(r^, K^ or None) at the reduced coordinates q (``lagged_single``: as in
        :meth:`evaluate_terms`)."""
        return self._summed(self.evaluate_terms(q, list(self.weights), want_matrix, lagged_single), want_matrix)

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
        return self._terms_at(x, names, want_matrix, self.lagged_terms if lagged_single else (), t0)

    def evaluate_surface(self, q: np.ndarray, want_matrix: bool = True, single: bool = False):
        """(Σ r^, Σ K^ or None) of the terms that are not lagged (the film and the contact) at q,
        with V q formed on their DOFs only (~600 of the ~14 000 local rows: the split Newton's
        inner iterations, ``rom.solve.split_newton``, cost the surface kernels and no more).
        ``single``: their tangents projected in single precision (the residuals stay exact)."""
        t0 = time.perf_counter()
        if self._surface is None:
            names = [n for n in self.weights if n not in self.lagged_terms and self.active[n].size]
            rows = np.unique(np.concatenate([self.sampled.local_dofs(n)[self.active[n]].ravel() for n in names]))
            self._surface = (names, rows, np.ascontiguousarray(self.V[rows]))
        names, rows, V_rows = self._surface
        x = np.zeros(self.V.shape[0])
        x[rows] = V_rows @ q
        return self._summed(self._terms_at(x, names, want_matrix, names if single else (), t0), want_matrix)

    def _terms_at(self, x: np.ndarray, names, want_matrix: bool, single, t0: float) -> dict:
        """``evaluate_terms`` at the local state x (the tangents of the terms in ``single``
        projected in float32); the time since t0 is added to ``timing`` (kernels, with the
        forming of x) and the projections' to its projection."""
        local = {name: self._local(name, x, want_matrix) for name in names if self.active[name].size}
        t1 = time.perf_counter()
        parts = {name: self._project(name, Re, Ke if want_matrix else None,
                                     single=name in single)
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
            self._Ve_single[name] = self.Ve[name].astype(np.float32)
        return self._Ve_single[name]

    def _project(self, name, Re, Ke, single: bool = False):
        """(V_e^T r_e summed, V_e^T K_e V_e summed or None) of one term's element arrays.
        ``single``: the tangent's products in float32 (the residual's stay in float64; measured
        on the cells of the default coarse model: relative difference 6e-7).  With the block
        bases (``r_u`` given) the work is :meth:`BlockBases.project`'s; V treated as dense: a
        stacked matmul K_e V_e, then one GEMM over all elements."""
        if self.r_u is not None:
            return self.Ve[name].project(Re, Ke, self.r, single)
        Ve = self.Ve[name]
        n, m, rr = Ve.shape
        r = Ve.reshape(n * m, rr).T @ Re.reshape(n * m)
        if Ke is None:
            return r, None
        if single:
            Ve, Ke = self._single_bases(name), Ke.astype(np.float32)
        K = Ve.reshape(n * m, rr).T @ np.matmul(Ke, Ve).reshape(n * m, rr)
        return r, K.astype(float, copy=False)

    def element_contributions(self, name: str, x_loc: np.ndarray) -> np.ndarray:
        """:func:`element_contributions` of this operator's sample and basis."""
        return element_contributions(self.sampled, self.V, name, x_loc)


def element_contributions(sampled, V_loc: np.ndarray, name: str, x_loc: np.ndarray) -> np.ndarray:
    """(n_el, r) projected element residuals V_e^T r_e(x) of every element of a term of a
    ``SampledBearing`` (weight 1 each), V_loc its local basis: the columns of the ECSW system."""
    dofs = sampled.local_dofs(name)
    Re, _ = sampled.terms[name].local(x_loc, None, np.ones(dofs.shape[0]), False)
    return np.einsum("emr,em->er", V_loc[dofs], Re, optimize=True)


@njit(cache=True)
def _scatter_rows(index, X, n_rows):
    """out[index[k]] += X[k] for every row k of X: (n_rows, X.shape[1]), X's dtype."""
    out = np.zeros((n_rows, X.shape[1]), X.dtype)
    for k in range(X.shape[0]):
        i = index[k]
        for j in range(X.shape[1]):
            out[i, j] += X[k, j]
    return out


class BlockBases:
    """One term's element bases for V = blockdiag(V_u, V_p), and the distinct local rows they touch.

    Block b (0: displacement, its ``n_u_local`` first local DOFs per element and the first
    ``r_u`` columns; 1: pressure, the rest) holds the element bases V_e^b (n_el, m_b, r_b), V at
    the distinct local DOFs of its elements, ``V_rows[b]``, and each element DOF's position among
    those, ``inverse[b]`` (n_el, m_b).  A sum over elements
    sum_e V_e^T A_e is then scattered first and contracted once: V_rows^T (sum_e P_e^T A_e),
    P_e the element's gather.  The sampled cells share their DOFs ~5 times (3421 cells, 30
    displacement DOFs each, touch 22 374 distinct ones in the default 128 + 128 model), so the
    GEMM is ~5x smaller than over the stacked element rows.  An off-diagonal block (30 x 4 per
    cell) is contracted on its narrow side first.  Measured on those cells, one thread
    (``bench/rom_projection_results.txt``): tangent in float32 185 -> 67 ms, residual 11.9 ->
    2.8 ms against the stacked GEMMs."""

    def __init__(self, V: np.ndarray, dofs: np.ndarray, n_u_local: int, r_u: int):
        self.local = (slice(0, n_u_local), slice(n_u_local, dofs.shape[1]))
        self.cols = (slice(0, r_u), slice(r_u, V.shape[1]))
        self.Ve, self.inverse, self.V_rows = [], [], []
        for loc, cols in zip(self.local, self.cols):
            d = dofs[:, loc]
            rows, inverse = np.unique(d, return_inverse=True)
            self.Ve.append(np.ascontiguousarray(V[d, cols]))
            self.inverse.append(inverse.reshape(d.shape).astype(np.int64))
            self.V_rows.append(np.ascontiguousarray(V[rows, cols]))
        # float32 copies for the tangents projected in single precision, made here (with the model's
        # first operator, at load) rather than in a timed solve
        self._single = ([v.astype(np.float32) for v in self.Ve], [v.astype(np.float32) for v in self.V_rows])

    def _bases(self, single: bool):
        return self._single if single else (self.Ve, self.V_rows)

    def project(self, Re: np.ndarray, Ke, r: int, single: bool = False):
        """(sum_e V_e^T r_e, sum_e V_e^T K_e V_e or None) of element residuals Re (n_el, n_loc)
        and tangents Ke (n_el, n_loc, n_loc); the tangent's products in float32 if ``single``."""
        rhat = np.zeros(r)
        for b, (loc, cols) in enumerate(zip(self.local, self.cols)):
            if self.inverse[b].size:
                assembled = np.bincount(self.inverse[b].ravel(), Re[:, loc].ravel(), self.V_rows[b].shape[0])
                rhat[cols] = self.V_rows[b].T @ assembled
        if Ke is None:
            return rhat, None
        Ve, V_rows = self._bases(single)
        Kd = Ke.astype(np.float32) if single else Ke
        K = np.zeros((r, r))
        for i, (loc_i, cols_i) in enumerate(zip(self.local, self.cols)):
            for j, (loc_j, cols_j) in enumerate(zip(self.local, self.cols)):
                if not (self.inverse[i].size and self.inverse[j].size):
                    continue
                Kij = Kd[:, loc_i, loc_j]
                if Kij.shape[1] <= Kij.shape[2]:  # K_e V_e (n_el, m_i, r_j), scattered by the rows' DOFs
                    KV = np.matmul(Kij, Ve[j])
                    A = _scatter_rows(self.inverse[i].ravel(), KV.reshape(-1, KV.shape[2]), V_rows[i].shape[0])
                    K[cols_i, cols_j] = V_rows[i].T @ A
                else:  # the narrower side first: K_e^T V_e (n_el, m_j, r_i), scattered by the columns' DOFs
                    KtV = np.matmul(Kij.transpose(0, 2, 1), Ve[i])
                    A = _scatter_rows(self.inverse[j].ravel(), KtV.reshape(-1, KtV.shape[2]), V_rows[j].shape[0])
                    K[cols_i, cols_j] = A.T @ V_rows[j]
        return rhat, K
