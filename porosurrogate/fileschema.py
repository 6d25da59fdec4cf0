"""The header check that every porosurrogate data file (dataset, surrogate, reduced model) shares."""

from __future__ import annotations

import numpy as np

from .params import ParameterError


def check_schema(path: str, attrs: dict, schema: str, version: int, what: str) -> None:
    """Raise a one-line ParameterError unless ``attrs`` has ``schema`` and the integral
    ``schema_version`` ``version`` (1 or 1.0 pass, 1.5 does not: int() would truncate it)."""
    if attrs.get("schema") != schema:
        raise ParameterError(f"{path} is not a porosurrogate {what}: global attribute schema = "
                             f"{attrs.get('schema')!r}, expected {schema!r}")
    raw = attrs.get("schema_version")
    try:
        found = int(raw) if float(raw) == int(raw) else None
    except (TypeError, ValueError, OverflowError):
        found = None
    if found != version:
        shown = raw.item() if isinstance(raw, np.generic) else raw
        raise ParameterError(f"{path} has schema_version = {shown!r}: this porosurrogate reads schema_version "
                             f"{version}")
