"""Gaussian-process surrogates of the bearing QoIs: one level (``Surrogate``) and two levels
(``MultiFidelitySurrogate``, co-kriging), their features and transforms, files and maps.

``DEFAULT_MODEL`` is the shipped model that ``query``, ``map`` and ``validate`` use without
``--model``: the multi-fidelity model of ``datasets/bearing_train.nc`` (coarse) and
``datasets/bearing_default_train.nc`` (default), calibrated to the default mesh.
``COARSE_MODEL`` is the shipped single-fidelity model of the coarse level alone (the first 768
points of the Sobol' sequence: ``bearing_train.nc``, ``bearing_train_ext.nc``,
``bearing_train_ext2.nc`` and ``bearing_train_ext3.nc``).
Both are written by ``porosurrogate train-gp`` (datasets/README.md)."""

import os

from .gp import DERIVED, REGRESSED, ExtrapolationWarning, Surrogate
from .multifidelity import MultiFidelitySurrogate

_DATA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
DEFAULT_MODEL = os.path.join(_DATA, "bearing_gp_mf.nc")
COARSE_MODEL = os.path.join(_DATA, "bearing_gp.nc")

__all__ = ["Surrogate", "MultiFidelitySurrogate", "ExtrapolationWarning", "REGRESSED", "DERIVED", "DEFAULT_MODEL",
           "COARSE_MODEL"]
