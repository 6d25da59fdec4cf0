"""Gaussian-process surrogates of the bearing QoIs: one level (``Surrogate``) and two levels
(``MultiFidelitySurrogate``, co-kriging), their features and transforms, files and maps.

``DEFAULT_MODEL`` is the shipped model file (trained on ``datasets/bearing_train.nc`` by
``porosurrogate train-gp``, datasets/README.md) that ``query``, ``map`` and ``validate``
use without ``--model``."""

import os

from .gp import DERIVED, REGRESSED, ExtrapolationWarning, Surrogate
from .multifidelity import MultiFidelitySurrogate

DEFAULT_MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data", "bearing_gp.nc")

__all__ = ["Surrogate", "MultiFidelitySurrogate", "ExtrapolationWarning", "REGRESSED", "DERIVED", "DEFAULT_MODEL"]
