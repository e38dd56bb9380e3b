"""Derived axes: named shortcuts for scenario values, shared by sweeps (``[axes]``), design specs (``[outer]``)
and the studies.  ``bounds_width = w`` sets ``method.bounds = [1 - w/2, 1 + w/2]``; ``q_cutoff_hz`` and
``q_d_cutoff_hz`` set Q and Q_d as 2nd-order Butterworth designs (:func:`toolbox.core.filters.butterworth_table`).
Declared here, never guessed; :func:`scenario_values` turns a point of axis values into dotted scenario values.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

from .filters import butterworth_table
from .schema import check_number

__all__ = ["DERIVED", "Derived", "scenario_values"]


class Derived(NamedTuple):
    """A derived axis: ``values(v)`` gives the scenario values of the axis value ``v``; ``sets`` the dotted keys
    they set (two axes may not set one key); ``description`` for the docs."""

    values: Callable[[Any], dict[str, Any]]
    sets: tuple[str, ...]
    description: str


def _bounds_width(w: Any) -> dict[str, Any]:
    w = check_number(w, "bounds_width", positive=True)
    return {"method.bounds": [1.0 - w / 2.0, 1.0 + w / 2.0]}


def _butterworth(key: str, axis: str) -> Callable[[Any], dict[str, Any]]:
    def values(f: Any) -> dict[str, Any]:
        return {key: butterworth_table(check_number(f, axis, positive=True))}

    return values


#: Derived axes: name -> :class:`Derived` (the function giving scenario values, the keys it sets, a description).
DERIVED: dict[str, Derived] = {
    "bounds_width": Derived(_bounds_width, ("method.bounds",), "theta bounds [1 - w/2, 1 + w/2]"),
    "q_cutoff_hz": Derived(_butterworth("method.q_filter", "q_cutoff_hz"), ("method.q_filter",),
                           "Q of (22) as a 2nd-order Butterworth with this cutoff [Hz] (the paper's (44) is 62.5 Hz)"),
    "q_d_cutoff_hz": Derived(_butterworth("method.q_d_filter", "q_d_cutoff_hz"), ("method.q_d_filter",),
                             "Q_d of the DOB as a 2nd-order Butterworth with this cutoff [Hz]"),
}


def scenario_values(point: Mapping[str, Any]) -> dict[str, Any]:
    """The dotted scenario values of a point of axis values (derived axes expanded, the others as given)."""
    out: dict[str, Any] = {}
    for key, val in point.items():
        if key in DERIVED:
            out.update(DERIVED[key].values(val))
        else:
            out[key] = val
    return out
