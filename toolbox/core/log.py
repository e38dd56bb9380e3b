"""The one log format of an experiment on a machine (simulated by :mod:`toolbox.sysid.experiment`, or recorded on
a real drive), read by ``identify`` and the learning from logs.

``log.csv``: a header, then one row per sample on a uniform grid ``t``::

    t, r, y, u, u_ff, w

* ``t`` [s], uniform (to :data:`T_RTOL` of Ts);
* ``r`` the reference; ``y`` the measured output, as the sensor gives it (quantised, noisy);
* ``u`` the plant input: everything applied (feedback, feedforward and the injection);
* ``u_ff`` the feedforward part of u; ``w`` the injection (0 where there is none).

``identify`` needs ``t``, ``u`` and ``y`` only; ``w`` is used where present (the indirect closed-loop estimate).
A sidecar ``log.json`` holds ``Ts``, the signal, its band or lines, the period, the injection point and the seed;
readers use it where present and need none of it.  Every value must be finite; a bad log is a
:class:`~toolbox.errors.TableFileError` naming the file, the column and the row.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioFileNotFoundError, TableFileError
from . import jsonio
from .trust import fragment

__all__ = ["COLUMNS", "MIN_SAMPLES", "REQUIRED", "T_RTOL", "Log", "read_log", "write_log"]

#: The columns of a log, in the order they are written.
COLUMNS = ("t", "r", "y", "u", "u_ff", "w")
#: The columns every reader needs.
REQUIRED = ("t", "u", "y")
#: t is uniform when every step is within this relative tolerance of Ts (a CSV's 17 digits keep it to 1e-15).
T_RTOL = 1e-6
#: Samples a log must hold at least (a period of an experiment is longer).
MIN_SAMPLES = 16


@dataclass(frozen=True)
class Log:
    """One experiment's log: the columns as float arrays (those absent are None), its Ts, and its metadata."""

    t: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    r: np.ndarray | None = field(default=None, repr=False)
    u_ff: np.ndarray | None = field(default=None, repr=False)
    w: np.ndarray | None = field(default=None, repr=False)
    Ts: float = 0.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def N(self) -> int:
        return len(self.t)

    def column(self, name: str) -> np.ndarray | None:
        return getattr(self, name)

    def as_dict(self) -> dict[str, np.ndarray]:
        return {c: self.column(c) for c in COLUMNS if self.column(c) is not None}


def _check(values: Mapping[str, Any], where: str, meta: Mapping[str, Any]) -> Log:
    missing = [c for c in REQUIRED if c not in values]
    if missing:
        raise TableFileError(f"{where}: missing column {missing[0]!r}; a log needs {', '.join(REQUIRED)} "
                             f"(and may have {', '.join(c for c in COLUMNS if c not in REQUIRED)})")
    cols: dict[str, np.ndarray] = {}
    for name in COLUMNS:
        if name not in values:
            continue
        a = np.asarray(values[name], dtype=float).ravel()
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise TableFileError(f"{where}: column {name!r} row {int(bad[0]) + 1}: non-finite value {a[bad[0]]!r}")
        cols[name] = a
    n = {len(a) for a in cols.values()}
    if len(n) != 1:
        raise TableFileError(f"{where}: the columns have {sorted(n)} rows; expected one length")
    N = n.pop()
    if N < MIN_SAMPLES:
        raise TableFileError(f"{where}: {N} rows; expected at least {MIN_SAMPLES} samples")
    dt = np.diff(cols["t"])
    Ts = float(np.median(dt))
    if not Ts > 0:
        raise TableFileError(f"{where}: column 't' does not increase (median step {Ts!r}); expected a uniform grid")
    off = np.flatnonzero(np.abs(dt - Ts) > T_RTOL * Ts)
    if off.size:
        k = int(off[0])
        raise TableFileError(f"{where}: column 't' is not uniform: step {dt[k]!r} at row {k + 2} against Ts = "
                             f"{Ts!r}; expected a uniform grid (to {T_RTOL} of Ts)")
    Ts = _sample_time(cols["t"])
    meta_Ts = meta.get("Ts")
    if meta_Ts is not None and not math.isclose(float(meta_Ts), Ts, rel_tol=T_RTOL):
        raise TableFileError(f"{where}: log.json says Ts = {meta_Ts!r}, column 't' steps by {Ts!r}")
    return Log(t=cols["t"], y=cols["y"], u=cols["u"], r=cols.get("r"), u_ff=cols.get("u_ff"), w=cols.get("w"),
               Ts=float(meta_Ts) if meta_Ts is not None else Ts, meta=dict(meta))


def _sample_time(t: np.ndarray) -> float:
    """Ts of a uniform ``t``: its span over N - 1 steps (a median step of ``k * 1e-3`` reads 1.0000000000000009e-3),
    written with 12 significant digits when that moves it by at most 1e-12 of itself: a clock's Ts has no more,
    and the toolbox compares a log's Ts with a scenario's."""
    Ts = float((t[-1] - t[0]) / (len(t) - 1))
    short = float(f"{Ts:.12g}")
    return short if abs(short - Ts) <= 1e-12 * Ts else Ts


def read_log(source: str | Path | Mapping[str, Any] | Any, meta: Mapping[str, Any] | None = None) -> Log:
    """A log from a path (``log.csv``, with ``log.json`` beside it read where present), a pandas DataFrame or a
    dict of arrays; checked (module docstring).

    Raises
    ------
    ScenarioFileNotFoundError
        The file does not exist.
    TableFileError
        A missing column, a non-finite value, a non-uniform or decreasing t, too few rows, a cell that is not a
        number: named by file (or "log"), column and row.
    """
    if isinstance(source, Log):
        return source
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise ScenarioFileNotFoundError(f"log {str(path)!r} not found")
        side = path.with_suffix(".json")
        meta = dict(meta or {})
        if side.is_file():
            try:
                meta = {**json.loads(side.read_text()), **meta}
            except (ValueError, UnicodeDecodeError) as exc:
                raise TableFileError(f"{side.name}: not JSON ({fragment(str(exc), 60)})") from None
        return _check(_read_csv(path), path.name, meta)
    if hasattr(source, "columns") and hasattr(source, "to_numpy"):   # a pandas DataFrame
        return _check({c: source[c].to_numpy() for c in source.columns}, "log", meta or {})
    if isinstance(source, Mapping):
        return _check(source, "log", meta or {})
    raise TableFileError(f"log: expected a path, a DataFrame or a dict of arrays, got {type(source).__name__}")


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise TableFileError(f"{path.name}: bytes that are not UTF-8 at offset {exc.start}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise TableFileError(f"{path.name}: empty; expected a header and one row per sample")
    header = [h.strip() for h in rows[0]]
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        raise TableFileError(f"{path.name}: unknown column {fragment(unknown[0], 24)}; expected some of "
                             f"{', '.join(COLUMNS)}")
    out = {h: np.empty(len(rows) - 1) for h in header}
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise TableFileError(f"{path.name} line {i}: {len(row)} cells; expected {len(header)}")
        for h, cell in zip(header, row):
            try:
                out[h][i - 2] = float(cell)
            except ValueError:
                raise TableFileError(f"{path.name} line {i}, column {h!r}: {fragment(cell, 24)} is not a "
                                     "number") from None
    return out


def write_log(directory: str | Path, log: Log | Mapping[str, Any], meta: Mapping[str, Any] | None = None
              ) -> tuple[Path, Path]:
    """``directory/log.csv`` (17 significant digits: it reads back bit for bit) and ``directory/log.json``; a
    ``directory`` ending in ``.csv`` is the CSV's own path (``OUT.csv`` and ``OUT.json`` beside it)."""
    lg = read_log(log, meta) if not isinstance(log, Log) else log
    out = Path(directory)
    if out.suffix == ".csv":
        csv_path, json_path = out, out.with_suffix(".json")
        out = out.parent
    else:
        csv_path, json_path = out / "log.csv", out / "log.json"
    out.mkdir(parents=True, exist_ok=True)
    cols = [c for c in COLUMNS if lg.column(c) is not None]
    np.savetxt(csv_path, np.column_stack([lg.column(c) for c in cols]), delimiter=",", header=",".join(cols),
               comments="", fmt="%.17g")
    json_path.write_text(jsonio.dumps({"Ts": lg.Ts, **{k: v for k, v in lg.meta.items() if k != "Ts"}}, indent=2,
                                    default=str) + "\n")
    return csv_path, json_path
