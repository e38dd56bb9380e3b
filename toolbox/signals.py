"""Signals known before a run: theta rules, exogenous disturbances, references.

A :class:`Rule` is a kind plus its settings, validated against :data:`THETA_KINDS`,
:data:`DISTURBANCE_KINDS` or :data:`REFERENCE_KINDS`.  Rules are evaluated on
the sample grid ``t = k Ts`` as numpy arrays *before* the run and enter the rolled
loop as inputs of the sample function, so nothing inside the loop calls Python.

The one signal that cannot be precomputed is the paper's output-dependent torque
disturbance (43), ``d(k) = amplitude * cos(gain * y(k-1))``: it is evaluated inside
the plant block (:mod:`toolbox.plant`), and its exogenous part here is zero.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioFileNotFoundError, ScenarioKeyError, ScenarioTypeError, TableFileError, check_table_keys
from .schema import check_number, check_numbers

__all__ = [
    "REQUIRED",
    "Rule",
    "THETA_KINDS",
    "DISTURBANCE_KINDS",
    "REFERENCE_KINDS",
    "read_table",
    "theta_signal",
    "disturbance_signal",
    "reference_signal",
    "scurve_move",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Marks a setting without a default.
REQUIRED: Any = _Required()

# kind -> {setting: default}.  A default's type is the setting's type
# (float, list of floats, str); REQUIRED settings take floats unless listed in _LIST_KEYS / _STR_KEYS.
THETA_KINDS: dict[str, dict[str, Any]] = {
    "constant": {"value": REQUIRED},
    "line": {"offset": REQUIRED, "slope": REQUIRED},                      # eq. (40)
    "sine": {"offset": REQUIRED, "amplitude": REQUIRED, "omega": REQUIRED, "phase": 0.0},  # (41), (42)
    "step": {"before": REQUIRED, "after": REQUIRED, "at": REQUIRED},
    "table": {"file": REQUIRED},
}
DISTURBANCE_KINDS: dict[str, dict[str, Any]] = {
    "none": {},
    "constant": {"value": REQUIRED},
    "sine": {"amplitude": REQUIRED, "omega": REQUIRED, "phase": 0.0},
    "output_cosine": {"amplitude": REQUIRED, "gain": REQUIRED},           # eq. (43)
    "table": {"file": REQUIRED},
}
REFERENCE_KINDS: dict[str, dict[str, Any]] = {
    "sine": {"amplitude": REQUIRED, "omega": REQUIRED, "phase": 0.0},     # eq. (38)
    "multisine": {"amplitudes": REQUIRED, "omegas": REQUIRED, "phases": None},
    "scurve": {"distance": REQUIRED, "v_max": REQUIRED, "a_max": REQUIRED, "j_max": REQUIRED,
               "dwell": 0.0},
    "table": {"file": REQUIRED},
}
_LIST_KEYS = {"amplitudes", "omegas", "phases"}
_STR_KEYS = {"file"}
_POSITIVE_KEYS = {"distance", "v_max", "a_max", "j_max"}
_NONNEGATIVE_KEYS = {"dwell"}


#: A table file may hold at most this many bytes a row (a float with 17 significant digits, an exponent, a sign,
#: padding and the newline fit in 40; 64 leaves room for comments and blank lines) plus the slack for a header.
TABLE_BYTES_PER_ROW = 64
TABLE_SLACK_BYTES = 4096
#: Rows of a table file read without an expected count (the scenario's MAX_SAMPLES otherwise bounds them).
MAX_TABLE_ROWS = 10 ** 8


def read_table(path: Path, where: str, expected_rows: int | None = None, hint: str = "") -> np.ndarray:
    """Read a table file: one numeric column, an optional header line, blank lines ignored.

    Raises
    ------
    ScenarioFileNotFoundError
        The file does not exist.
    TableFileError
        Empty, more than one column, a non-numeric or non-finite entry, or not
        ``expected_rows`` rows.
    """
    if not path.is_file():
        raise ScenarioFileNotFoundError(f"{where}: table file {str(path)!r} not found")
    size = path.stat().st_size
    limit = TABLE_BYTES_PER_ROW * (expected_rows if expected_rows is not None else MAX_TABLE_ROWS) + TABLE_SLACK_BYTES
    if size > limit:   # refused before reading: a table is one number a row
        raise TableFileError(f"{where}: table file {path.name} is {size} bytes; expected at most {limit} "
                             f"({TABLE_BYTES_PER_ROW} bytes a row for "
                             f"{expected_rows if expected_rows is not None else MAX_TABLE_ROWS} rows, plus a header)")
    lines = [ln.strip() for ln in path.read_text().splitlines()]
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if ln and not ln.startswith("#")]
    values: list[float] = []
    for idx, (lineno, ln) in enumerate(rows):
        cells = [c for c in ln.replace(",", " ").split() if c]
        if len(cells) != 1:
            raise TableFileError(f"{where}: {path.name} line {lineno}: expected one column, found {len(cells)}")
        try:
            val = float(cells[0])
        except ValueError:
            if idx == 0:  # the optional header line
                continue
            raise TableFileError(f"{where}: {path.name} line {lineno}: {cells[0]!r} is not a number") from None
        if not math.isfinite(val):
            raise TableFileError(f"{where}: {path.name} line {lineno}: non-finite value {cells[0]!r}")
        values.append(val)
    if not values:
        raise TableFileError(f"{where}: table file {path.name} is empty (expected one number per sample)")
    if expected_rows is not None and len(values) != expected_rows:
        raise TableFileError(
            f"{where}: table file {path.name} has {len(values)} rows; expected {expected_rows}{hint}"
        )
    return np.asarray(values)


@dataclass(frozen=True)
class Rule:
    """A validated signal rule: ``kind`` and its settings (see the ``*_KINDS`` tables).

    Construct with :meth:`from_table`.  ``file`` settings are kept as written;
    ``base_dir`` resolves them (it is not part of equality).
    """

    family: str
    kind: str
    settings: tuple[tuple[str, Any], ...]
    base_dir: Path | None = field(default=None, compare=False, repr=False)

    @classmethod
    def from_table(cls, table: Any, where: str, family: str, kinds: Mapping[str, Mapping[str, Any]],
                   base_dir: Path | None = None) -> Rule:
        if not isinstance(table, Mapping):
            raise ScenarioTypeError(f"{where}: expected a table with a 'kind' key, got {table!r}")
        if "kind" not in table:
            raise ScenarioKeyError(f"{where}: missing required key 'kind' (one of {', '.join(kinds)})")
        kind = table["kind"]
        if not isinstance(kind, str) or kind not in kinds:   # a list or a table is no kind either (not a TypeError)
            raise ScenarioKeyError(f"{where}.kind = {kind!r}: unknown kind; expected one of {', '.join(kinds)}")
        schema = kinds[kind]
        check_table_keys(table, where, ("kind", *schema), context=f" for kind {kind!r}")
        settings = []
        for key, default in schema.items():
            w = f"{where}.{key}"
            if key not in table:
                if default is REQUIRED:
                    raise ScenarioKeyError(f"{where}: missing required key {key!r} for kind {kind!r}")
                if default is None:
                    continue
                val = default
            else:
                raw = table[key]
                if key in _STR_KEYS:
                    if not isinstance(raw, str) or not raw:
                        raise ScenarioTypeError(f"{w}: expected a file name (string), got {raw!r}")
                    val = raw
                elif key in _LIST_KEYS:
                    val = check_numbers(raw, w)
                else:
                    val = check_number(raw, w)
            if key in _POSITIVE_KEYS and val <= 0:
                raise ScenarioTypeError(f"{w} = {val!r}: expected a positive number")
            if key in _NONNEGATIVE_KEYS and val < 0:
                raise ScenarioTypeError(f"{w} = {val!r}: expected a number >= 0")
            settings.append((key, val))
        rule = cls(family=family, kind=kind, settings=tuple(settings), base_dir=base_dir)
        rule._check(where)
        return rule

    def _check(self, where: str) -> None:
        s = self.as_dict()
        if self.kind == "multisine":
            n = len(s["amplitudes"])
            if n == 0:
                raise ScenarioTypeError(f"{where}.amplitudes: expected at least one component")
            for key in ("omegas", "phases"):
                if key in s and len(s[key]) != n:
                    raise ScenarioTypeError(
                        f"{where}.{key}: {len(s[key])} values; expected {n} (one per entry of amplitudes)"
                    )

    def as_dict(self) -> dict[str, Any]:
        return dict(self.settings)

    def to_table(self) -> dict[str, Any]:
        """The TOML table of this rule (lists for tuples)."""
        out: dict[str, Any] = {"kind": self.kind}
        for k, v in self.settings:
            out[k] = list(v) if isinstance(v, tuple) else v
        return out

    def table_path(self) -> Path:
        base = self.base_dir if self.base_dir is not None else Path.cwd()
        return (base / self.as_dict()["file"]).resolve()


def _grid(N: int, Ts: float) -> np.ndarray:
    return np.arange(N, dtype=float) * Ts


def theta_signal(rule: Rule, N: int, Ts: float, where: str = "plant.theta") -> np.ndarray:
    """theta(k), k = 0..N-1, for rules (40)-(42) and the others of :data:`THETA_KINDS`."""
    s, t = rule.as_dict(), _grid(N, Ts)
    if rule.kind == "constant":
        return np.full(N, s["value"])
    if rule.kind == "line":
        return s["offset"] + s["slope"] * t
    if rule.kind == "sine":
        return s["offset"] + s["amplitude"] * np.sin(s["omega"] * t + s["phase"])
    if rule.kind == "step":
        return np.where(np.arange(N) >= round(s["at"] / Ts), s["after"], s["before"])
    if rule.kind == "table":
        return read_table(rule.table_path(), where, N, f" (one per sample, N = duration/Ts = {N})")
    raise AssertionError(rule.kind)  # unreachable: validated at construction


def disturbance_signal(rule: Rule, N: int, Ts: float, where: str = "disturbance") -> np.ndarray:
    """The exogenous part of the input disturbance d(k); zero for ``none`` and ``output_cosine``."""
    s, t = rule.as_dict(), _grid(N, Ts)
    if rule.kind in ("none", "output_cosine"):
        return np.zeros(N)
    if rule.kind == "constant":
        return np.full(N, s["value"])
    if rule.kind == "sine":
        return s["amplitude"] * np.sin(s["omega"] * t + s["phase"])
    if rule.kind == "table":
        return read_table(rule.table_path(), where, N, f" (one per sample, N = duration/Ts = {N})")
    raise AssertionError(rule.kind)


def reference_signal(rule: Rule, N: int, preview: int, Ts: float, where: str = "reference") -> np.ndarray:
    """r(k) for k = 0..N+preview-1: the run plus the preview window the inverse needs."""
    s, t = rule.as_dict(), _grid(N + preview, Ts)
    if rule.kind == "sine":
        return s["amplitude"] * np.sin(s["omega"] * t + s["phase"])
    if rule.kind == "multisine":
        amps, oms = np.asarray(s["amplitudes"]), np.asarray(s["omegas"])
        ph = np.asarray(s.get("phases", np.zeros(amps.size)))
        return np.sin(np.outer(t, oms) + ph) @ amps
    if rule.kind == "scurve":
        return scurve_move(t, s["distance"], s["v_max"], s["a_max"], s["j_max"], s["dwell"])
    if rule.kind == "table":
        return read_table(
            rule.table_path(), where, N + preview,
            f" (N + p with N = duration/Ts = {N} and p = {preview}, the preview the chosen inverse needs)",
        )
    raise AssertionError(rule.kind)


def _scurve_segments(distance: float, v_max: float, a_max: float, j_max: float) -> list[tuple[float, float]]:
    """(jerk, duration) of the 7-segment jerk-limited move over ``distance``.

    Peak acceleration and velocity are reduced where the move is too short to
    reach ``a_max`` or ``v_max``; the profile is symmetric.
    """
    tj = a_max / j_max
    if v_max < a_max * tj:        # a_max is not reached before v_max
        tj, ta = math.sqrt(v_max / j_max), 0.0
        v = v_max
    else:
        ta, v = v_max / a_max - tj, v_max
    d_acc = v * (2 * tj + ta) / 2
    if 2 * d_acc > distance:      # v_max is not reached: solve for the peak velocity
        A, J = a_max, j_max
        v = A / 2 * (-A / J + math.sqrt((A / J) ** 2 + 4 * distance / A))
        if v >= A * A / J:
            tj, ta = A / J, v / A - A / J
        else:
            tj, ta = (distance / (2 * J)) ** (1.0 / 3.0), 0.0
            v = J * tj * tj
        tc = 0.0
    else:
        tc = (distance - 2 * d_acc) / v
    J = j_max
    return [(J, tj), (0.0, ta), (-J, tj), (0.0, tc), (-J, tj), (0.0, ta), (J, tj)]


def scurve_move(t: np.ndarray, distance: float, v_max: float, a_max: float, j_max: float,
                dwell: float) -> np.ndarray:
    """Repeated point-to-point move: out by ``distance``, dwell, back to 0, dwell; from rest at t = 0.

    Each move is the jerk-limited 7-segment profile; the position is evaluated
    exactly (piecewise cubic), so r(0) = 0 and the profile is C^2.
    """
    segs = [(j, d) for j, d in _scurve_segments(distance, v_max, a_max, j_max) if d > 0]
    # forward move, dwell, backward move, dwell
    cycle = segs + [(0.0, dwell)] + [(-j, d) for j, d in segs] + [(0.0, dwell)]
    cycle = [(j, d) for j, d in cycle if d > 0]
    starts = np.concatenate([[0.0], np.cumsum([d for _, d in cycle])])
    period = starts[-1]
    # state (p, v, a) at each segment start
    p0, v0, a0 = [0.0], [0.0], [0.0]
    for j, d in cycle:
        p, v, a = p0[-1], v0[-1], a0[-1]
        p0.append(p + v * d + a * d * d / 2 + j * d ** 3 / 6)
        v0.append(v + a * d + j * d * d / 2)
        a0.append(a + j * d)
    tau = np.mod(t, period)
    idx = np.clip(np.searchsorted(starts, tau, side="right") - 1, 0, len(cycle) - 1)
    dt = tau - starts[idx]
    jerk = np.array([j for j, _ in cycle])[idx]
    P, V, A = np.array(p0)[idx], np.array(v0)[idx], np.array(a0)[idx]
    return P + V * dt + A * dt * dt / 2 + jerk * dt ** 3 / 6
