"""Sparse assembly by precomputed scatter maps (built once per mesh).

A *term* is a table of element DOFs (n_el, n_loc) -- cells for volume terms,
facets for surface terms.  ``SparsePattern`` builds the union CSR pattern of all
terms restricted to the free (unconstrained) DOFs and, for each term, the
position of every local entry in the CSR data array.  Assembling a matrix is
then one ``np.bincount`` per term; assembling over an element subset with
per-element weights (hyper-reduction) only indexes the map.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class SparsePattern:
    """CSR pattern over free DOFs for a list of DOF tables.

    Parameters
    ----------
    n : total number of DOFs.
    tables : list of (n_el, n_loc) int arrays of global DOFs.
    free : boolean mask (n,) of unconstrained DOFs.
    """

    def __init__(self, n: int, tables: list[np.ndarray], free: np.ndarray):
        self.n = n
        self.free = np.asarray(free, bool)
        self.free_index = np.full(n, -1, np.int64)
        self.free_dofs = np.flatnonzero(self.free)
        self.free_index[self.free_dofs] = np.arange(self.free_dofs.size)
        self.n_free = self.free_dofs.size
        # one sort of all (row, col) keys gives the pattern and every entry's position
        keys = []
        for t in tables:
            r = self.free_index[t]
            rr = np.repeat(r, t.shape[1], axis=1)
            cc = np.tile(r, (1, t.shape[1]))
            k = rr * self.n_free + cc
            k[(rr < 0) | (cc < 0)] = -1  # constrained row or column: dropped
            keys.append(k.ravel())
        allkeys = np.concatenate(keys) if keys else np.zeros(0, np.int64)
        order = np.argsort(allkeys, kind="stable")
        ks = allkeys[order]
        valid = ks >= 0
        new = np.ones(ks.size, bool)
        new[1:] = ks[1:] != ks[:-1]
        new &= valid
        ukeys = ks[new]
        self.nnz = ukeys.size
        ids = np.cumsum(new) - 1
        ids[~valid] = self.nnz
        pos = np.empty_like(ids)
        pos[order] = ids
        rows = ukeys // max(self.n_free, 1)
        self.indices = (ukeys % max(self.n_free, 1)).astype(np.int32)
        self.indptr = np.searchsorted(rows, np.arange(self.n_free + 1)).astype(np.int32)
        self.maps = []
        offset = 0
        for t in tables:
            size = t.shape[0] * t.shape[1] ** 2
            self.maps.append(pos[offset : offset + size].reshape(t.shape[0], -1))
            offset += size

    def matrix(self, contributions) -> sp.csr_matrix:
        """Assemble sum of ``(term_index, elements_or_None, local_matrices)``.

        local_matrices has shape (n_sel, n_loc, n_loc); elements selects rows
        of the term's map (None = all elements, in order).
        """
        data = np.zeros(self.nnz + 1)
        for term, elements, ke in contributions:
            m = self.maps[term] if elements is None else self.maps[term][elements]
            data += np.bincount(m.ravel(), ke.ravel(), minlength=self.nnz + 1)
        return sp.csr_matrix((data[: self.nnz], self.indices, self.indptr), shape=(self.n_free, self.n_free))


def assemble_vector(n: int, dofs: np.ndarray, re: np.ndarray) -> np.ndarray:
    """Scatter element vectors re (n_el, n_loc) at global dofs (n_el, n_loc)."""
    return np.bincount(dofs.ravel(), re.ravel(), minlength=n)
