"""Gaussian-process surrogate of the bearing QoIs (``gp``), its features and transforms, and its files.

``DEFAULT_MODEL`` is the shipped model file (trained on ``datasets/bearing_train.nc`` by
``porosurrogate train-gp``, datasets/README.md) that ``query``, ``map`` and ``validate``
use without ``--model``."""

import os

from .gp import DERIVED, REGRESSED, ExtrapolationWarning, Surrogate

DEFAULT_MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data", "bearing_gp.nc")

__all__ = ["Surrogate", "ExtrapolationWarning", "REGRESSED", "DERIVED", "DEFAULT_MODEL"]
