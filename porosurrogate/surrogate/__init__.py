"""Gaussian-process surrogate of the bearing QoIs (``gp``), its features and transforms, and its files."""

from .gp import DERIVED, REGRESSED, ExtrapolationWarning, Surrogate

__all__ = ["Surrogate", "ExtrapolationWarning", "REGRESSED", "DERIVED"]
