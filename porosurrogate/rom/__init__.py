"""Projection-based reduced model of the bearing: POD-Galerkin with ECSW hyper-reduction.

``train_rom(dataset)`` -> ``ReducedModel``; ``ReducedModel.solve(kappa, width, speed)`` ->
``ReducedSolution``; ``ReducedModel.save(path)`` / ``load_rom(path)`` (netCDF, no pickle).
The manual is docs/rom.md.
"""

from .io import load_rom
from .model import KIND, ReducedModel, ReducedSolution
from .train import train_rom

__all__ = ["KIND", "ReducedModel", "ReducedSolution", "load_rom", "train_rom"]
