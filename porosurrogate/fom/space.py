"""Taylor-Hood P2/P1 mixed space on a tetrahedral mesh: DOF maps and quadrature data.

Global unknown vector x = [u (3 N2, interleaved: 3 g + i), p (N1)], where g is
the P2 node (vertex or edge) of scikit-fem's ``ElementTetP2`` numbering and the
P1 pressure DOFs are the mesh vertices.  Local element vector: 10 P2 nodes x 3
components (index 3 a + i), then 4 pressure DOFs (index 30 + c).

All quadrature data are precomputed once per mesh with scikit-fem's
``CellBasis`` so that the nonlinear kernels are pure array code.
"""

from __future__ import annotations

import numpy as np
from skfem import CellBasis, ElementTetP1, ElementTetP2, MeshTet

N_U_LOCAL = 30
N_P_LOCAL = 4
N_LOCAL = N_U_LOCAL + N_P_LOCAL


class MixedSpace:
    """P2 displacement / P1 pressure space on ``mesh`` (a scikit-fem ``MeshTet``).

    Attributes
    ----------
    n_u, n_p, n : numbers of displacement, pressure and all DOFs.
    cell_dofs : (E, 34) global DOFs of every element in local order.
    dN2 : (E, Q, 10, 3) P2 basis gradients at quadrature points.
    hess2 : (E, 10, 3, 3) P2 basis Hessians (constant on affine tets).
    N1, dN1 : (E, Q, 4), (E, Q, 4, 3) P1 values and gradients.
    dx : (E, Q) quadrature weights times |det J|.
    xq : (E, Q, 3) quadrature points.
    """

    def __init__(self, mesh: MeshTet, intorder: int = 4):
        self.mesh = mesh
        self.basis_u = CellBasis(mesh, ElementTetP2(), intorder=intorder)
        self.basis_p = CellBasis(mesh, ElementTetP1(), quadrature=self.basis_u.quadrature)
        b2, b1 = self.basis_u, self.basis_p
        self.n_nodes2 = b2.N
        self.n_u = 3 * b2.N
        self.n_p = b1.N
        self.n = self.n_u + self.n_p

        dofs2 = b2.element_dofs.T  # (E, 10)
        udofs = (3 * dofs2[:, :, None] + np.arange(3)[None, None, :]).reshape(-1, N_U_LOCAL)
        pdofs = self.n_u + b1.element_dofs.T
        self.cell_dofs = np.ascontiguousarray(np.hstack([udofs, pdofs]).astype(np.int64))

        self.dN2 = np.ascontiguousarray(np.stack([b2.basis[a][0].grad for a in range(10)]).transpose(2, 3, 0, 1))
        self.N1 = np.ascontiguousarray(np.stack([np.asarray(b1.basis[c][0]) for c in range(4)]).transpose(1, 2, 0))
        self.dN1 = np.ascontiguousarray(np.stack([b1.basis[c][0].grad for c in range(4)]).transpose(2, 3, 0, 1))
        self.dx = np.ascontiguousarray(b2.dx)
        self.xq = np.ascontiguousarray(np.asarray(b2.global_coordinates()).transpose(1, 2, 0))
        self.hess2 = _fit_hessians(self.xq, self.dN2)

    @property
    def n_elements(self) -> int:
        return self.cell_dofs.shape[0]

    # ---- DOF helpers -------------------------------------------------------
    def nodes2_coordinates(self) -> np.ndarray:
        """(N2, 3) coordinates of the P2 nodes (vertices, then edge midpoints)."""
        return self.basis_u.doflocs.T

    def u_dofs(self, nodes2: np.ndarray, component: int | None = None) -> np.ndarray:
        """Global displacement DOFs of P2 nodes (all components, or one)."""
        nodes2 = np.asarray(nodes2)
        if component is None:
            return (3 * nodes2[:, None] + np.arange(3)).ravel()
        return 3 * nodes2 + component

    def p_dofs(self, vertices: np.ndarray) -> np.ndarray:
        return self.n_u + np.asarray(vertices)

    def facet_nodes2(self, facets: np.ndarray) -> np.ndarray:
        """P2 nodes (vertices and edge midpoints) lying on the given facets."""
        return np.unique(self.basis_u.get_dofs(facets=facets).flatten())

    def facet_vertices(self, facets: np.ndarray) -> np.ndarray:
        return np.unique(self.mesh.facets[:, facets])

    def split(self, x: np.ndarray):
        """(u (N2, 3), p (N1,)) views of a global vector."""
        return x[: self.n_u].reshape(-1, 3), x[self.n_u :]


def _fit_hessians(xq: np.ndarray, grads: np.ndarray) -> np.ndarray:
    """Hessians of basis functions whose gradients are affine in x on each element.

    With centred points y_q = x_q - mean(x) and gradients g_q = g(x_q) - mean(g),
    g_q = H y_q exactly, so H = (sum_q g_q y_q^T)(sum_q y_q y_q^T)^-1.
    """
    y = xq - xq.mean(axis=1, keepdims=True)
    g = grads - grads.mean(axis=1, keepdims=True)
    yy = np.einsum("eqi,eqj->eij", y, y)
    gy = np.einsum("eqai,eqj->eaij", g, y)
    h = np.einsum("eaij,ejk->eaik", gy, np.linalg.inv(yy))
    return np.ascontiguousarray(0.5 * (h + h.transpose(0, 1, 3, 2)))
