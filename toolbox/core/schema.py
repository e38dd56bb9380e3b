"""Named-argument validators for every settings table and scenario key (python-control's ``_check_*(...,
name=)`` is the model): each takes the value and the dotted name of the key, returns the clean value, and
raises an error of :mod:`toolbox.errors` that names the key, the value and what was expected.

    check_number(v, "method.zero_radius", interval=(0, 1, "(]"))   -> float
    check_int(v, "estimator.seek.n_max", minimum=1)                 -> int
    check_numbers(v, "plant.num")                                   -> tuple of floats
    check_string(v, "method.q_on", ("theta", "u_ff"))              -> str
    check_bool(v, "method.dob")                                     -> bool
    check_table(v, "estimator.qp", known=("rho", "window"))         -> Mapping

Messages: ``NAME: expected a number, got V`` (wrong type), ``NAME: expected a finite number, got V``
(NaN, inf), ``NAME = V: expected a number > 0`` (out of range), ``NAME = V: expected one of A, B``
(unknown choice), ``NAME: unknown key K; expected one of ...`` and ``NAME: missing required key K``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import ScenarioKeyError, ScenarioTypeError, check_table_keys

__all__ = ["check_number", "check_int", "check_numbers", "check_string", "check_bool", "check_table"]

_REAL = (int, float, np.integer, np.floating)


def check_number(value: Any, name: str, *, positive: bool = False, nonnegative: bool = False,
                 interval: tuple[float, float, str] | None = None) -> float:
    """A finite real number (not a bool); ``positive`` > 0, ``nonnegative`` >= 0, or within ``interval`` =
    (lo, hi, brackets) with brackets one of ``"()"``, ``"(]"``, ``"[)"``, ``"[]"``."""
    if isinstance(value, bool) or not isinstance(value, _REAL):
        raise ScenarioTypeError(f"{name}: expected a number, got {value!r}")
    val = float(value)
    if not math.isfinite(val):
        raise ScenarioTypeError(f"{name}: expected a finite number, got {value!r}")
    if positive and val <= 0:
        raise ScenarioTypeError(f"{name} = {value!r}: expected a number > 0")
    if nonnegative and val < 0:
        raise ScenarioTypeError(f"{name} = {value!r}: expected a number >= 0")
    if interval is not None:
        lo, hi, br = interval
        ok_lo = val > lo if br[0] == "(" else val >= lo
        ok_hi = val < hi if br[1] == ")" else val <= hi
        if not (ok_lo and ok_hi):
            raise ScenarioTypeError(f"{name} = {value!r}: expected a number in {br[0]}{lo:g}, {hi:g}{br[1]}")
    return val


def check_int(value: Any, name: str, minimum: int | None = None) -> int:
    """An integer (not a bool, not a float with an integral value), at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or (minimum is not None and
                                                                               value < minimum):
        expected = "an integer" + (f" >= {minimum}" if minimum is not None else "")
        raise ScenarioTypeError(f"{name} = {value!r}: expected {expected}")
    return int(value)


def check_numbers(value: Any, name: str, *, min_length: int = 0) -> tuple[float, ...]:
    """A list of finite numbers (``NAME[i]`` names a bad entry)."""
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
        raise ScenarioTypeError(f"{name}: expected a list of numbers, got {value!r}")
    out = tuple(check_number(v, f"{name}[{i}]") for i, v in enumerate(value))
    if len(out) < min_length:
        raise ScenarioTypeError(f"{name}: expected at least {min_length} numbers, got {len(out)}")
    return out


def check_string(value: Any, name: str, choices: Sequence[str] | None = None) -> str:
    """A string, one of ``choices`` if given (ScenarioKeyError naming them)."""
    if not isinstance(value, str):
        raise ScenarioTypeError(f"{name}: expected a string, got {value!r}")
    if choices is not None and value not in choices:
        raise ScenarioKeyError(f"{name} = {value!r}: expected one of {', '.join(choices)}")
    return value


def check_bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioTypeError(f"{name}: expected true or false, got {value!r}")
    return value


def check_table(value: Any, name: str, known: Sequence[str] | None = None, required: Sequence[str] = ()
                ) -> Mapping[str, Any]:
    """A table (mapping); with ``known``, only those keys (:func:`toolbox.errors.check_table_keys`); every
    key of ``required`` present."""
    if known is not None:
        check_table_keys(value, name, tuple(known), tuple(required))
    elif not isinstance(value, Mapping):
        raise ScenarioTypeError(f"{name}: expected a table, got {value!r}")
    else:
        check_table_keys(value, name, tuple(value), tuple(required))
    return value
