"""Nondimensionalisation of the Biot equations.

Lengths are measured in ``length`` [m], stresses and pressures in ``stress``
[Pa], times in ``time`` [s].  Raw SI mixes k ~ 1e-12 m^4/(N s) with G ~ 1e4 Pa,
which costs direct solvers digits and makes tolerances meaningless
(DESIGN.md sections 5 and 7).  Nondimensional coefficients:

    mu^ = alpha G / stress,  lam^ = (1 - alpha) K / stress,  S^ = S stress,
    k^ = (kappa/eta) stress time / length^2,  v^ = v time / length.

A nondimensional force (momentum residual) times stress * length^2 is in N.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..params import Material


@dataclass(frozen=True)
class Scales:
    length: float
    stress: float
    time: float = 1.0

    @property
    def force(self) -> float:
        """Force unit [N]."""
        return self.stress * self.length**2

    def mobility(self, material: Material) -> float:
        return material.mobility * self.stress * self.time / self.length**2

    def storage(self, material: Material) -> float:
        return material.storage * self.stress

    def moduli(self, material: Material) -> tuple[float, float]:
        return material.lame_mu / self.stress, material.lame_lambda / self.stress
