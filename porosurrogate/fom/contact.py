"""Frictionless exponential penalty contact with a rigid plane wall (DESIGN.md sections 2 and 7).

Penalty pressure per reference area (the paper's beta1 = 1 N read as p0 = 1 Pa,
so the law does not depend on the mesh):

    p_c(h) = p0 10^(beta2 (h_min - h))                  for p_c <= cap,
    p_c(h) = cap [1 + ln(10) beta2 (h_cap - h)]          below h_cap = h_min - log10(cap/p0)/beta2,

i.e. capped at ``cap`` and continued linearly with the slope it has there (C1),
so trial iterates with h << h_min do not overflow.  It acts on the body along
-d (d the wall normal pointing from the body to the wall), giving the momentum
residual

    R_u[v] = int_LS p_c(h) d . v dA,     h = h0 - d . u,

with the consistent tangent  dR/du = int (-dp_c/dh) (d . du)(d . v) dA  (>= 0).
All values nondimensional (pressures in G, lengths in L).
"""

from __future__ import annotations

import numpy as np

from ..params import Contact
from .film import SurfaceQuadrature

LN10 = np.log(10.0)


class PenaltyLaw:
    """Nondimensional capped exponential penalty built from a ``params.Contact`` (SI) and scales."""

    def __init__(self, contact: Contact, length: float, stress: float):
        self.p0 = contact.p0 / stress
        self.beta = contact.beta2 * length
        self.h_min = contact.h_min / length
        self.cap = contact.cap / stress
        self.h_cap = self.h_min - np.log10(self.cap / self.p0) / self.beta

    def __call__(self, h: np.ndarray):
        """p_c(h) and dp_c/dh (arrays like h)."""
        h = np.asarray(h, float)
        lin = h < self.h_cap
        e = self.beta * (self.h_min - np.maximum(h, self.h_cap))
        pc = self.p0 * np.power(10.0, e)
        dpc = -LN10 * self.beta * pc
        pc = np.where(lin, self.cap * (1.0 + LN10 * self.beta * (self.h_cap - h)), pc)
        dpc = np.where(lin, -LN10 * self.beta * self.cap, dpc)
        return pc, dpc

    def decades(self, h: np.ndarray, floor: float = -3.0) -> np.ndarray:
        """log10(p_c/p0) clipped below at ``floor`` (used to limit Newton steps)."""
        return np.maximum(self.beta * (self.h_min - h), floor)


class ContactTerm:
    """Penalty contact on a set of surface facets; local DOFs: 18 displacements (6 P2 nodes)."""

    name = "contact"

    def __init__(self, surface: SurfaceQuadrature, law: PenaltyLaw, direction, h0: np.ndarray):
        self.surface = surface
        self.dofs = np.ascontiguousarray(surface.udofs)
        self.law = law
        self.direction = np.asarray(direction, float)
        self.h0 = np.asarray(h0, float)

    def gap(self, x, sel=slice(None)):
        return self.surface.gap(x, self.h0, self.direction, sel)

    def pressure(self, x, sel=slice(None)):
        return self.law(self.gap(x, sel))[0]

    def local(self, x, elements=None, weights=None, want_matrix=True):
        S = self.surface
        sel = S.subset(elements)
        h = self.gap(x, sel)
        nF = h.shape[0]
        wf = np.ones(nF) if weights is None else np.asarray(weights, float)
        dA = S.dA[sel] * wf[:, None]
        pc, dpc = self.law(h)
        d = self.direction
        R = np.einsum("fq,qa,i->fai", dA * pc, S.N2, d).reshape(nF, 18)
        if not want_matrix:
            return R, None
        K = np.einsum("fq,qa,qb,i,k->faibk", -dA * dpc, S.N2, S.N2, d, d).reshape(nF, 18, 18)
        return R, K
