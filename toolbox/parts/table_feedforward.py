"""A feedforward from a file: ``[method] feedforward = "table"`` with ``[feedforward] file`` (or ``values``).

A learned feedforward (:func:`toolbox.learn`) replayed in the toolbox's own simulation, and what the ``machine``
command applies.  The values are the *whole* feedforward added to C[e], one a sample.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.blocks import ExogenousInput
from ..core.schema import check_table
from ..core.sections import KeyRow, Section, register_section
from ..core.signals import REQUIRED, Rule, rule_table
from ..errors import ScenarioKeyError, ScenarioTypeError

__all__ = ["FEEDFORWARD_FILE_KINDS", "TableFeedforward", "feedforward_values"]


@dataclass(frozen=True)
class TableFeedforward(ExogenousInput):
    """u_ff(k) from a file, one value a sample (``[method] feedforward = "table"``, ``[feedforward] file``): a
    learned feedforward (``toolbox.learn``) replayed.  The values are the whole feedforward added to C[e]: with a
    two-degree-of-freedom controller no C_y[r] is added to them (the other kinds add it, toolbox.assembly)."""

    signal: str = "u_ff_table"
    output_name: str | None = "u_ff"
    name: str = "feedforward"
    preview: int = 0


#: ``[feedforward]``: its one kind, a table file of one value a sample (with the file's SHA-256, optional).
FEEDFORWARD_FILE_KINDS = {"table": {"file": REQUIRED, "sha256": None}}


def _read_feedforward(table: Any, ctx) -> Rule | tuple[float, ...] | None:
    """``[feedforward]``: ``file`` (a Rule of kind table: the trust rules and the hash of every table file) or
    ``values``, the samples inline (a list in TOML, an array in Python: what ``machine`` passes)."""
    if table is None:
        return None
    t = check_table(table, "feedforward", ("file", "sha256", "values"))
    if ("file" in t) == ("values" in t):
        raise ScenarioKeyError("feedforward: expected one of 'file' (a table file, one value of u_ff a sample) and "
                               f"'values' (the samples inline); got {', '.join(sorted(t)) or 'neither'}")
    if "values" in t:
        if "sha256" in t:
            raise ScenarioKeyError("feedforward.sha256: only valid with feedforward.file")
        try:
            vals = None if isinstance(t["values"], (str, bytes, Mapping)) else np.asarray(t["values"], dtype=float)
        except (TypeError, ValueError):
            vals = None
        if vals is None or vals.ndim != 1 or vals.size == 0 or not np.all(np.isfinite(vals)):
            raise ScenarioTypeError(f"feedforward.values: expected a list of finite numbers, one a sample; got "
                                    f"{type(t['values']).__name__}")
        return tuple(float(v) for v in vals)
    return Rule.from_table({"kind": "table", **t}, "feedforward", "feedforward", FEEDFORWARD_FILE_KINDS,
                           ctx.base_dir)


def _write_feedforward(ff: Rule | tuple[float, ...] | None, wctx) -> dict[str, Any] | None:
    if ff is None:
        return None
    if isinstance(ff, tuple):
        return {"values": list(ff)}
    return {k: v for k, v in rule_table(ff, "feedforward", wctx).items() if k != "kind"}


def feedforward_values(scenario) -> np.ndarray:
    """The ``[feedforward]`` table's N values (refused: no such table, a wrong count, a changed file hash)."""
    ff = scenario.feedforward
    hint = f" (one u_ff per sample, N = duration/Ts = {scenario.N})"
    if ff is None:
        raise ScenarioKeyError("method feedforward = 'table' replays [feedforward] file = ...; the scenario has no "
                               "[feedforward] table")
    if isinstance(ff, tuple):
        if len(ff) != scenario.N:
            raise ScenarioTypeError(f"feedforward.values: {len(ff)} values; expected {scenario.N}{hint}")
        return np.asarray(ff, float)
    return ff.read("feedforward", scenario.N, hint)


register_section(Section(
    "feedforward", _read_feedforward, _write_feedforward, "a feedforward u_ff from a file (method feedforward = "
    "'table'): the whole feedforward added to C[e], one value a sample", order=55,
    keys=lambda: [KeyRow("file", "str", "none", "the table file: one value of u_ff a sample (N rows; a header "
                                                "line allowed)"),
                  KeyRow("values", "list of float", "none", "instead of file: the N samples inline"),
                  KeyRow("sha256", "str", "none", "the file's SHA-256; a file that differs is refused")]))
