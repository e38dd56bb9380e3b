"""Signals known before a run: theta rules, exogenous disturbances, references.

A :class:`Rule` is a kind plus its settings, validated against :data:`THETA_KINDS`,
:data:`DISTURBANCE_KINDS` or :data:`REFERENCE_KINDS`.  Rules are evaluated on
the sample grid ``t = k Ts`` as numpy arrays *before* the run and enter the rolled
loop as inputs of the sample function, so nothing inside the loop calls Python.

The one signal that cannot be precomputed is the paper's output-dependent torque
disturbance (43), ``d(k) = amplitude * cos(gain * y(k-1))``: it is evaluated inside
the plant block (:mod:`toolbox.parts.plant`), and its exogenous part here is zero.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioFileNotFoundError, ScenarioKeyError, ScenarioTypeError, TableFileError, check_table_keys
from .schema import check_number, check_numbers
from .sections import KeyRow, Section, WriteContext, register_section
from .trust import check_path, fragment

__all__ = [
    "REQUIRED",
    "Rule",
    "THETA_KINDS",
    "DISTURBANCE_KINDS",
    "REFERENCE_KINDS",
    "KIND_SUMMARIES",
    "KEY_DOCS",
    "file_sha256",
    "kind_rows",
    "rule_table",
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
#: The ``[plant.theta]`` kinds: kind -> {setting: default} (:data:`REQUIRED` where the setting must be given).
THETA_KINDS: dict[str, dict[str, Any]] = {
    "constant": {"value": REQUIRED},
    "line": {"offset": REQUIRED, "slope": REQUIRED},                      # eq. (40)
    "sine": {"offset": REQUIRED, "amplitude": REQUIRED, "omega": REQUIRED, "phase": 0.0},  # (41), (42)
    "step": {"before": REQUIRED, "after": REQUIRED, "at": REQUIRED},
    "table": {"file": REQUIRED, "sha256": None},
}
#: The ``[disturbance]`` kinds: kind -> {setting: default}.
DISTURBANCE_KINDS: dict[str, dict[str, Any]] = {
    "none": {},
    "constant": {"value": REQUIRED},
    "sine": {"amplitude": REQUIRED, "omega": REQUIRED, "phase": 0.0},
    "output_cosine": {"amplitude": REQUIRED, "gain": REQUIRED},           # eq. (43)
    "table": {"file": REQUIRED, "sha256": None},
}
#: The ``[reference]`` kinds: kind -> {setting: default}.
REFERENCE_KINDS: dict[str, dict[str, Any]] = {
    "sine": {"amplitude": REQUIRED, "omega": REQUIRED, "phase": 0.0},     # eq. (38)
    "multisine": {"amplitudes": REQUIRED, "omegas": REQUIRED, "phases": None},
    "scurve": {"distance": REQUIRED, "v_max": REQUIRED, "a_max": REQUIRED, "j_max": REQUIRED,
               "dwell": 0.0},
    "ramp": {"velocity": REQUIRED, "offset": 0.0},                        # a constant-velocity move
    "table": {"file": REQUIRED, "sha256": None},
}
#: One line per kind, for the schema reference.
KIND_SUMMARIES: dict[str, dict[str, str]] = {
    "theta": {"constant": "theta = value", "line": "theta = offset + slope t, eq. (40)",
              "sine": "theta = offset + amplitude sin(omega t + phase), eqs. (41), (42)",
              "step": "theta = before, then after from t = at",
              "table": "one value a sample from a file: exactly N = duration/Ts rows"},
    "disturbance": {"none": "no input disturbance", "constant": "d = value",
                    "sine": "d = amplitude sin(omega t + phase)",
                    "output_cosine": "d(k) = amplitude cos(gain y(k-1)), eq. (43) (evaluated inside the loop)",
                    "table": "one value a sample from a file: exactly N = duration/Ts rows"},
    "reference": {"sine": "r = amplitude sin(omega t + phase), eq. (38)",
                  "multisine": "r = sum of amplitudes_i sin(omegas_i t + phases_i)",
                  "scurve": "a repeating out-and-back move from rest at 0: out by distance (the jerk-limited "
                            "7-segment profile within v_max, a_max, j_max), rest dwell seconds, back to 0, rest "
                            "dwell, and again until the run ends",
                  "ramp": "r = offset + velocity t: a constant-velocity move (an identification rides on it)",
                  "table": "one value a sample from a file: at least N + p rows, p the preview of the method's "
                           "inverse; rows past N + p are ignored, so one file of N + the largest p serves every "
                           "method of a run"},
}
#: One line per key, for the schema reference.
KEY_DOCS: dict[str, str] = {
    "value": "the constant", "offset": "offset", "slope": "slope [1/s]", "amplitude": "amplitude",
    "omega": "angular frequency [rad/s]", "phase": "phase [rad]", "before": "value before the step",
    "after": "value from the step on", "at": "time of the step [s]", "gain": "gain on y(k-1) inside the cosine",
    "amplitudes": "amplitudes, one per component", "omegas": "angular frequencies [rad/s], one per component",
    "phases": "phases [rad], one per component (default 0)", "distance": "length of a move, > 0",
    "v_max": "speed limit, > 0", "a_max": "acceleration limit, > 0", "j_max": "jerk limit, > 0",
    "dwell": "rest between moves [s], >= 0", "velocity": "speed of the move [units/s]",
    "file": "a one-column file (optional header, # comments), relative to the scenario's folder",
    "sha256": "the file's SHA-256, checked when read (outputs record it)",
}
_LIST_KEYS = {"amplitudes", "omegas", "phases"}
_STR_KEYS = {"file", "sha256"}
_POSITIVE_KEYS = {"distance", "v_max", "a_max", "j_max"}
_NONNEGATIVE_KEYS = {"dwell"}


#: A table file may hold at most this many bytes a row (a float with 17 significant digits, an exponent, a sign,
#: padding and the newline fit in 40; 64 leaves room for comments and blank lines) plus the slack for a header.
TABLE_BYTES_PER_ROW = 64
#: The slack for a table file's header, in bytes, added to :data:`TABLE_BYTES_PER_ROW` a row.
TABLE_SLACK_BYTES = 4096
#: Rows of a table file read without an expected count (the scenario's MAX_SAMPLES otherwise bounds them).
MAX_TABLE_ROWS = 10 ** 8
#: Bytes of one line of a table file at most (a number, a comment or a header line fits many times over).
MAX_LINE_BYTES = 4096
#: Characters of a bad cell a message quotes (escaped): enough to recognise it, never a whole line of the file.
QUOTE_CHARS = 24
_SHA256 = re.compile(r"[0-9a-f]{64}")
# (resolved path, size, mtime_ns) -> SHA-256 of the bytes read_table parsed, so that recording a table's hash in
# an output costs no second read of the file
_DIGESTS: dict[tuple[str, int, int], str] = {}


def _bad(where: str, path: Path, lineno: int, column: int, what: str) -> TableFileError:
    return TableFileError(f"{where}: {path.name} line {lineno}, column {column}: {what}")


def _table_cell(raw: bytes, lineno: int, where: str, path: Path) -> tuple[str | None, int]:
    """The one cell of line ``lineno`` of a table file and its column (1-based), or (None, 0) for a blank or
    ``#`` comment line.  Raises :class:`TableFileError` for a line longer than :data:`MAX_LINE_BYTES` (``raw`` is
    read at most one byte past it), bytes that are not UTF-8, or more than one column."""
    if len(raw) > MAX_LINE_BYTES:
        raise _bad(where, path, lineno, 1, f"a line longer than {MAX_LINE_BYTES} bytes (MAX_LINE_BYTES); "
                   "expected one number a line")
    try:
        line = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _bad(where, path, lineno, exc.start + 1, f"bytes that are not UTF-8 "
                   f"({fragment(raw[exc.start:exc.start + 8], QUOTE_CHARS)})") from None
    text = line.strip()
    if not text or text.startswith("#"):
        return None, 0
    cells = [c for c in text.replace(",", " ").split() if c]
    column = len(line) - len(line.lstrip()) + 1
    if len(cells) != 1:
        raise _bad(where, path, lineno, column, f"expected one column, found {len(cells)}")
    return cells[0], column


def read_table(path: Path, where: str, expected_rows: int | None = None, hint: str = "",
               sha256: str | None = None, at_least: bool = False) -> np.ndarray:
    """Read a table file: one numeric column, an optional header line, blank lines and ``#`` comments ignored.

    With ``at_least`` the file needs at least ``expected_rows`` rows and the rows past them are ignored (a
    reference table: one file of N + max(p) rows serves every method of a run, whatever preview p its inverse
    reads); otherwise exactly ``expected_rows`` (theta, disturbance and feedforward tables: one per sample).

    The file is parsed streamed, line by line, into one preallocated float64 array, after its size (at most
    :data:`TABLE_BYTES_PER_ROW` a row) and that array's memory (:mod:`toolbox.core.memory`) are checked, so a file
    too big for either is refused before it is read.  Its SHA-256 is computed on the way (and compared with
    ``sha256`` where the scenario records one).  Messages name the file, line and column and quote at most
    :data:`QUOTE_CHARS` characters of a cell, escaped.

    Raises
    ------
    ScenarioFileNotFoundError
        The file does not exist.
    TableFileError
        Too big, empty, more than one column, not UTF-8, a non-numeric or non-finite entry, not ``expected_rows``
        rows (fewer, with ``at_least``), or a SHA-256 other than ``sha256``.
    RunTooLargeError
        Its values would not fit in the memory bound.
    """
    from . import memory

    if not path.is_file():
        raise ScenarioFileNotFoundError(f"{where}: table file {str(path)!r} not found")
    stat = path.stat()
    size = stat.st_size
    rows_max = expected_rows if expected_rows is not None and not at_least else MAX_TABLE_ROWS
    limit = TABLE_BYTES_PER_ROW * rows_max + TABLE_SLACK_BYTES
    if size > limit:   # refused before reading: a table is one number a row
        raise TableFileError(f"{where}: table file {path.name} is {size} bytes; expected at most {limit} "
                             f"({TABLE_BYTES_PER_ROW} bytes a row for {rows_max} rows, plus a header)")
    capacity = expected_rows if expected_rows is not None else min(rows_max, size // 2 + 1)
    need, detail = memory.table_bytes(capacity)
    memory.check(need, f"{where}: table file {path.name}", detail)
    values = np.empty(capacity)
    n = 0
    digest = hashlib.sha256()
    header_seen = False
    with open(path, "rb") as fh:
        # lines read at most MAX_LINE_BYTES at a time: one huge line (a file of zeros, no newline) is never held
        for lineno, raw in enumerate(iter(lambda: fh.readline(MAX_LINE_BYTES + 1), b""), start=1):
            cell, column = _table_cell(raw, lineno, where, path)
            digest.update(raw)
            if cell is None:
                continue
            try:
                val = float(cell)
            except ValueError:
                if n == 0 and not header_seen:  # the optional header line
                    header_seen = True
                    continue
                raise _bad(where, path, lineno, column, f"{fragment(cell, QUOTE_CHARS)} is not a number") from None
            if not math.isfinite(val):
                raise _bad(where, path, lineno, column, f"non-finite value {fragment(cell, QUOTE_CHARS)}")
            if n < capacity:
                values[n] = val
            n += 1   # rows past the capacity are counted, not kept (the size rule bounds how many there can be)
            header_seen = True
    if n == 0:
        raise TableFileError(f"{where}: table file {path.name} is empty (expected one number per sample)")
    if at_least and expected_rows is not None:
        if n < expected_rows:
            raise TableFileError(f"{where}: table file {path.name} has {n} rows; expected at least "
                                 f"{expected_rows}{hint}")
    elif expected_rows is not None and n != expected_rows:
        raise TableFileError(f"{where}: table file {path.name} has {n} rows; expected {expected_rows}{hint}")
    elif n > capacity:
        raise TableFileError(f"{where}: table file {path.name} has {n} rows; expected at most {capacity}")
    hexdigest = digest.hexdigest()
    if sha256 is not None and hexdigest != sha256:
        raise TableFileError(f"{where}: table file {path.name} has SHA-256 {hexdigest}; the scenario records "
                             f"{sha256} (the file changed since that scenario was written)")
    _DIGESTS[(str(path.resolve()), size, stat.st_mtime_ns)] = hexdigest
    return values[:n] if n < capacity else values


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file (the one :func:`read_table` computed, when it read this version of the file)."""
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in _DIGESTS:
        digest = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(2 ** 20), b""):
                digest.update(block)
        _DIGESTS[key] = digest.hexdigest()
    return _DIGESTS[key]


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
                if key == "sha256":
                    if not isinstance(raw, str) or not _SHA256.fullmatch(raw):
                        raise ScenarioTypeError(f"{w} = {fragment(raw)}: expected 64 lowercase hex digits (the "
                                                "file's SHA-256)")
                    val = raw
                elif key in _STR_KEYS:
                    if not isinstance(raw, str) or not raw:
                        raise ScenarioTypeError(f"{w}: expected a file name (string), got {fragment(raw)}")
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

    def table_path(self, where: str | None = None) -> Path:
        """The table file, resolved against the folder of the data file that named it (``base_dir``) and refused
        if it leaves that folder (:func:`toolbox.core.trust.check_path`); a rule built in Python without a folder
        resolves against the current folder, unchecked (the caller wrote it)."""
        name = self.as_dict()["file"]
        if self.base_dir is None:
            return (Path.cwd() / name).resolve()
        return check_path(name, self.base_dir, f"{where or self.family}.file")

    def read(self, where: str, expected_rows: int, hint: str = "", at_least: bool = False) -> np.ndarray:
        """The table's values (:func:`read_table`, checking the recorded ``sha256`` where there is one)."""
        return read_table(self.table_path(where), where, expected_rows, hint, self.as_dict().get("sha256"),
                          at_least)

    def file_record(self, where: str | None = None) -> dict[str, str] | None:
        """What an output records of this rule's file: its path relative to the data file's folder (as written)
        and its SHA-256; None for a rule without a file."""
        if self.kind != "table":
            return None
        return {"file": str(self.as_dict()["file"]), "sha256": file_sha256(self.table_path(where))}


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
        return rule.read(where, N, f" (one per sample, N = duration/Ts = {N})")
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
        return rule.read(where, N, f" (one per sample, N = duration/Ts = {N})")
    raise AssertionError(rule.kind)


def reference_signal(rule: Rule, N: int, preview: int, Ts: float, where: str = "reference") -> np.ndarray:
    """r(k) for k = 0..N+preview-1: the run plus the preview window the inverse needs.

    A table reference needs at least N + preview rows; the rows past them are ignored, so one file of
    N + max(p) rows serves every method of a run (the preview p differs with the method's inverse)."""
    s, t = rule.as_dict(), _grid(N + preview, Ts)
    if rule.kind == "sine":
        return s["amplitude"] * np.sin(s["omega"] * t + s["phase"])
    if rule.kind == "multisine":
        amps, oms = np.asarray(s["amplitudes"]), np.asarray(s["omegas"])
        ph = np.asarray(s.get("phases", np.zeros(amps.size)))
        return np.sin(np.outer(t, oms) + ph) @ amps
    if rule.kind == "scurve":
        return scurve_move(t, s["distance"], s["v_max"], s["a_max"], s["j_max"], s["dwell"])
    if rule.kind == "ramp":
        return s["offset"] + s["velocity"] * t
    if rule.kind == "table":
        return rule.read(where, N + preview,
                         f" (N + p with N = duration/Ts = {N} and p = {preview}, the preview the chosen inverse "
                         f"needs; rows past N + p are ignored, so one file of N + the largest p serves every method)",
                         at_least=True)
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


# ---------------------------------------------------------------------------- the tables of a scenario
def rule_table(rule: Rule, where: str, wctx: WriteContext) -> dict[str, Any]:
    """A rule's table; with ``file_hashes``, a table file as written with its SHA-256 (:meth:`Rule.file_record`)."""
    tab = rule.to_table()
    if wctx.file_hashes and rule.kind == "table":
        tab.update(rule.file_record(where))
    return tab


def kind_rows(family: str, kinds: Mapping[str, Mapping[str, Any]]) -> dict[str, tuple[str, list[KeyRow]]]:
    """The documented keys of each kind of a signal family (the schema reference)."""
    out = {}
    for kind, schema in kinds.items():
        rows = [KeyRow(k, "list of float" if k in _LIST_KEYS else "str" if k in _STR_KEYS else "float",
                       "required" if d is REQUIRED else "none" if d is None else repr(d), KEY_DOCS.get(k, ""))
                for k, d in schema.items()]
        out[kind] = (KIND_SUMMARIES[family][kind], rows)
    return out


register_section(Section(
    "disturbance", lambda t, ctx: Rule.from_table({"kind": "none"} if t is None else t, "disturbance", "disturbance",
                                                  DISTURBANCE_KINDS, ctx.base_dir),
    lambda r, wctx: rule_table(r, "disturbance", wctx), "the input disturbance d(k) of Fig. 1, chosen by kind",
    order=30, kinds=lambda: kind_rows("disturbance", DISTURBANCE_KINDS)))
register_section(Section(
    "reference", lambda t, ctx: Rule.from_table(t, "reference", "reference", REFERENCE_KINDS, ctx.base_dir),
    lambda r, wctx: rule_table(r, "reference", wctx), "the reference r(k), chosen by kind", order=40, required=True,
    kinds=lambda: kind_rows("reference", REFERENCE_KINDS)))
