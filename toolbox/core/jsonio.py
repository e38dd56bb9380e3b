"""Strict JSON for every file the toolbox writes: NaN and infinity as null.

A bare ``NaN`` or ``Infinity`` is not JSON (RFC 8259): Python writes and reads it, a strict parser (JavaScript's
``JSON.parse``, ``json.loads(..., parse_constant=...)`` that rejects it) does not.  A value without samples (a
metric of an empty window) or without a bound (``u_max = inf``) is therefore written as null.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["strict_json", "dumps"]


def strict_json(x: Any) -> Any:
    """``x`` with every NaN and infinity as None (mappings, lists, tuples and numpy scalars and arrays walked), so
    that ``json.dumps(..., allow_nan=False)`` writes strict JSON."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Mapping):
        return {k: strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    if isinstance(x, np.ndarray):
        return strict_json(x.tolist())
    if isinstance(x, np.generic):
        return strict_json(x.item())
    return x


def dumps(x: Any, **kw: Any) -> str:
    """``json.dumps`` of :func:`strict_json` of ``x`` with ``allow_nan=False`` (keywords as json.dumps'; a
    ``default`` applies to what is neither JSON nor numpy, and its result is made strict too)."""
    default = kw.pop("default", None)
    if default is not None:
        inner = default
        kw["default"] = lambda o: strict_json(inner(o))
    return json.dumps(strict_json(x), allow_nan=False, **kw)
