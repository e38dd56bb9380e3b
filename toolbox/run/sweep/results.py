"""The results file of a sweep, ``OUT/results.csv``: created, repaired by ``--resume``, read and checked row by row;
its typed table (:func:`~toolbox.run.sweep.results.read_sweep`, ``results.parquet``); and ``OUT/sweep.json`` read back.

``results.csv`` is never truncated in place: it is created, and repaired by ``--resume``, as a new file that is
fsynced and renamed over the old one (the folder fsynced too), so a kill at any instant leaves every finished row.
A row is checked as it is read (the point one of the grid, the method one of the sweep's, the axis cells the
point's, each metric a number or empty, the status ok or failed); a bad one is dropped with a warning naming its
line and why.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import os
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import ScenarioError
from ..single import import_pandas
from .spec import KEY_COLUMNS, STATUS_COLUMNS, STATUSES, Sweep, SweepPoints

__all__ = ["RESULTS_FILE", "CHUNK_BYTES", "MAX_ROW_WARNINGS", "check_header", "create_results", "read_meta",
           "read_results", "read_sweep", "repair_results", "replace_file", "write_parquet"]

#: The file of a sweep's rows, in its --out folder.
RESULTS_FILE = "results.csv"
#: Bytes per write() when results.csv is written anew (a repair streams the kept rows in pieces of this size).
CHUNK_BYTES = 1 << 16
#: Bad rows named one by one in the warnings of one read (then one warning counts the rest).
MAX_ROW_WARNINGS = 20


def _fsync_dir(path: Path) -> None:
    """fsync a folder, so that a rename in it survives a power loss (where the OS cannot open a folder, as on
    Windows, the rename is as durable as the OS makes it)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def replace_file(path: Path, chunks: Iterable[bytes]) -> None:
    """Write ``chunks`` to a new file beside ``path``, fsync it, rename it over ``path`` and fsync the folder.

    A rename within a folder is atomic: at every instant ``path`` is the old file or the whole new one, never a
    truncated one (a kill leaves at most a stale ``.NAME.partial``, overwritten by the next write)."""
    _commit(_write_partial(path, chunks), path)


def _write_partial(path: Path, chunks: Iterable[bytes]) -> Path:
    """The first half of :func:`replace_file`: ``chunks`` in ``.NAME.partial`` beside ``path``, fsynced."""
    tmp = path.with_name(f".{path.name}.partial")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_BINARY", 0), 0o644)
    try:
        for chunk in chunks:
            view = memoryview(chunk)
            while view:
                view = view[os.write(fd, view):]
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    os.close(fd)
    return tmp


def _commit(tmp: Path, path: Path) -> None:
    """The second half of :func:`replace_file`: the rename, then the folder's fsync (so that it survives a power
    loss).  Called with ``path`` closed: Windows renames over no open file."""
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _csv_line(cells: Sequence[Any]) -> bytes:
    """One line as csv.DictWriter writes it (the excel dialect: CRLF)."""
    buf = io.StringIO()
    csv.writer(buf).writerow(cells)
    return buf.getvalue().encode("utf-8")


def _decode_line(raw: bytes) -> tuple[list[str] | None, str]:
    """The cells of one line of results.csv, or None and why not (bytes that are not UTF-8, not one CSV row)."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, f"not UTF-8 (byte 0x{raw[exc.start]:02x} at column {exc.start + 1})"
    try:
        cells = next(csv.reader([text.rstrip("\r\n")]), [])
    except csv.Error as exc:
        return None, f"not one CSV row ({exc})"
    return cells, ""


@dataclass(frozen=True)
class _Layout:
    """What a row of results.csv must be: the header's columns, and where known (the sweep, or its sweep.json)
    the grid's size, the methods, the axes and the points (a row's axis cells are its point's values)."""

    header: tuple[str, ...]
    n_points: int | None = None
    methods: tuple[str, ...] | None = None
    axes: tuple[str, ...] | None = None
    points: Sequence[dict] | None = None

    @functools.cached_property
    def metrics(self) -> frozenset[str] | None:
        if self.axes is None:
            return None
        return frozenset(self.header) - {*KEY_COLUMNS, *STATUS_COLUMNS, *self.axes}


def _cell_text(value: Any) -> str:
    """A value's cell as csv.writer writes it (str(); the repr of a float, which reads back exactly)."""
    return value if isinstance(value, str) else str(value)


def _parse_row(raw: bytes, layout: _Layout) -> tuple[dict[str, Any] | None, str]:
    """One complete line of results.csv as a typed row (``point`` int, metrics float or ``""``, axis values float
    where they read as numbers), or None and why it is not a valid row."""
    cells, why = _decode_line(raw)
    if cells is None:
        return None, why
    header = layout.header
    if len(cells) != len(header):
        return None, f"{len(cells)} cells; expected {len(header)} (the header's)"
    row = dict(zip(header, cells))
    text = row["point"]
    if not (text.isascii() and text.isdigit()):
        return None, f"point = {text!r}: expected an integer"
    point = int(text)
    if layout.n_points is not None and not point < layout.n_points:
        return None, f"point = {point}: expected 0 <= point < {layout.n_points} (the points of the grid)"
    if layout.methods is not None and row["method"] not in layout.methods:
        return None, f"method = {row['method']!r}: expected one of the sweep's methods ({', '.join(layout.methods)})"
    if "status" in row and row["status"] not in STATUSES:
        return None, f"status = {row['status']!r}: expected one of {', '.join(STATUSES)}"
    metrics = layout.metrics
    out: dict[str, Any] = {}
    for k, v in row.items():
        if k == "point":
            out[k] = point
        elif k in ("method", *STATUS_COLUMNS):
            out[k] = v
        elif metrics is not None and k in metrics:
            if v == "":
                out[k] = ""
                continue
            try:
                out[k] = float(v)
            except ValueError:
                return None, f"{k} = {v!r}: expected a number (nan where it does not apply) or an empty cell"
        else:   # an axis (or, without sweep.json, any column): a number where it reads as one
            try:
                out[k] = float(v)
            except ValueError:
                out[k] = v
    if layout.points is not None and layout.axes is not None:
        values = layout.points[point]
        for a in layout.axes:
            if a in row and row[a] != _cell_text(values[a]):
                return None, f"{a} = {row[a]!r}: expected point {point}'s value {_cell_text(values[a])!r}"
    return out, ""


def _parse_header(raw: bytes) -> tuple[tuple[str, ...] | None, str]:
    cells, why = _decode_line(raw)
    if cells is None:
        return None, why
    if "point" not in cells or "method" not in cells:
        return None, f"{','.join(cells)[:200]!r}: expected a header with the columns point and method"
    if len(set(cells)) != len(cells):
        return None, "a column named twice"
    return tuple(cells), ""


def _warn_rows(path: Path, problems: Sequence[tuple[int, str]], action: str) -> None:
    """One RuntimeWarning per bad line (its number, the row's number after the header, and why), at most
    :data:`MAX_ROW_WARNINGS`, then one for the rest."""
    for lineno, why in problems[:MAX_ROW_WARNINGS]:
        warnings.warn(f"{path}: line {lineno} (row {lineno - 1}): {why}; {action}", RuntimeWarning, stacklevel=3)
    rest = problems[MAX_ROW_WARNINGS:]
    if rest:
        lines = ", ".join(str(n) for n, _ in rest[:10]) + (", ..." if len(rest) > 10 else "")
        warnings.warn(f"{path}: {len(rest)} more bad rows (lines {lines}); {action}", RuntimeWarning, stacklevel=3)


def _meta_layout(out: Path) -> _Layout | None:
    """The grid, methods and axes of ``out/sweep.json`` (None where it is missing or not a sweep's)."""
    path = out / "sweep.json"
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_bytes().decode("utf-8"))
        axes, methods, n = meta["axes"], meta["methods"], meta["n_points"]
        points = SweepPoints(axes)
        if not (isinstance(n, int) and len(points) == n and all(isinstance(m, str) for m in methods)):
            raise ValueError("the axes, methods and n_points disagree")
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError) as exc:
        warnings.warn(f"{path}: not a sweep's sweep.json ({type(exc).__name__}: {exc}); the rows of results.csv are "
                      "checked without the grid", RuntimeWarning, stacklevel=3)
        return None
    return _Layout((), n, tuple(methods), tuple(axes), points)


def check_header(path: Path, columns: Sequence[str]) -> None:
    """--resume keeps ``path`` only if its header is ``columns``; else it refuses, naming the difference.  A file
    without a complete header (cut while it was created: it holds no row) is started again."""
    with open(path, "rb") as fh:
        first = fh.readline()
    if not first.endswith(b"\n"):
        return
    cells, why = _decode_line(first)
    if cells is None:
        raise ScenarioError(f"--resume: {path}: its header (line 1) is {why}; expected this sweep's header (move the "
                            "file away, or choose another --out)")
    if list(cells) == list(columns):
        return
    missing = [c for c in columns if c not in cells]
    extra = [c for c in cells if c not in columns]
    diff = "; ".join(part for part in (
        f"missing column(s) {', '.join(missing)}" if missing else "",
        f"column(s) {', '.join(extra)} not in this sweep" if extra else "",
        "the same columns in another order" if not missing and not extra else "") if part)
    raise ScenarioError(f"--resume: {path} has another header than this sweep's ({diff}); expected the columns "
                        f"{', '.join(columns)} (the file was written by another sweep or toolbox version: move it "
                        "away, or choose another --out)")


def create_results(path: Path, columns: Sequence[str]) -> None:
    """A new results.csv holding the header (written anew and renamed: never a cut header)."""
    replace_file(path, [_csv_line(columns)])


def repair_results(path: Path, sweep: Sweep, columns: Sequence[str]) -> np.ndarray:
    """--resume: every valid finished row of ``path`` kept, byte for byte, in a new file renamed over the old one.

    Returns ``done``, (points, methods) booleans: the runs kept.  Failed rows are dropped (they run again); a bad
    row (``_parse_row``), a second row of one run and a last line cut mid-write are dropped with a warning
    naming the line and why, and run again.  The old file is read as the new one is written, so neither is held
    in memory."""
    methods = sweep.methods
    done = np.zeros((len(sweep.points), len(methods)), dtype=bool)
    if not path.exists():
        create_results(path, columns)
        return done
    check_header(path, columns)
    layout = _Layout(tuple(columns), len(sweep.points), methods, tuple(sweep.axes), sweep.points)
    index = {m: j for j, m in enumerate(methods)}
    problems: list[tuple[int, str]] = []
    with open(path, "rb") as fh:
        first = fh.readline()

        def kept() -> Iterator[bytes]:
            yield first if first.endswith(b"\n") else _csv_line(columns)
            buf: list[bytes] = []
            size = 0
            for lineno, raw in enumerate(fh, start=2):
                if not raw.endswith(b"\n"):
                    problems.append((lineno, "cut mid-write (no newline at its end)"))
                    continue
                row, why = _parse_row(raw, layout)
                if row is None:
                    problems.append((lineno, why))
                    continue
                if row["status"] != "ok":
                    continue
                p, j = row["point"], index[row["method"]]
                if done[p, j]:
                    problems.append((lineno, f"a second row of point {p}, method {row['method']!r}"))
                    continue
                done[p, j] = True
                buf.append(raw)
                size += len(raw)
                if size >= CHUNK_BYTES:
                    yield b"".join(buf)
                    buf, size = [], 0
            if buf:
                yield b"".join(buf)

        tmp = _write_partial(path, kept())
    _commit(tmp, path)
    _warn_rows(path, problems, "dropped, and its run computed again")
    return done


def read_results(out: str | Path) -> list[dict[str, Any]]:
    """The finished rows of ``OUT/results.csv``, each checked, as dicts (``point`` int, metrics float or ``""``).

    A row is kept if it decodes as UTF-8 into the header's number of cells, its point is an integer of the grid
    and its method one of the sweep's (from ``OUT/sweep.json``), its axis cells are its point's, each metric a
    number or empty and its status ok or failed; a second row of one point and method is not.  A row that fails
    is dropped with a RuntimeWarning naming its line and why (never an exception).  A last line without its
    newline (cut by a kill, a power loss or a full disk, even inside its last number; or the row being written
    now) is not a finished row and is dropped silently."""
    out = Path(out)
    path = out / RESULTS_FILE
    if not path.is_file():
        return []
    meta = _meta_layout(out)
    rows: list[dict[str, Any]] = []
    problems: list[tuple[int, str]] = []
    seen: dict[tuple[int, str], int] = {}
    with open(path, "rb") as fh:
        first = fh.readline()
        if not first.endswith(b"\n"):
            return []
        header, why = _parse_header(first)
        if header is None:
            _warn_rows(path, [(1, f"the header: {why}")], "no rows read")
            return []
        layout = _Layout(header, meta.n_points, meta.methods, meta.axes, meta.points) if meta else _Layout(header)
        for lineno, raw in enumerate(fh, start=2):
            if not raw.endswith(b"\n"):
                break
            row, why = _parse_row(raw, layout)
            if row is None:
                problems.append((lineno, why))
                continue
            key = (row["point"], row["method"])
            if key in seen:
                problems.append((lineno, f"a second row of point {key[0]}, method {key[1]!r} (the first: line "
                                         f"{seen[key]})"))
                continue
            seen[key] = lineno
            rows.append(row)
    _warn_rows(path, problems, "dropped")
    return rows


def read_sweep(out: str | Path):
    """A sweep's finished rows as a typed ``pandas.DataFrame``: ``point`` int64, ``method`` string, the metrics
    and the numeric axes float64 (NaN where a metric does not apply; an axis of names stays a string).  Reads
    ``results.parquet`` when the sweep wrote it (pyarrow installed) after the CSV's last row, else ``results.csv``
    through :func:`read_results` (its rows checked, a cut last line dropped).  Needs pandas (``pip install
    'vpmff-toolbox[data]'``)."""
    pd = import_pandas()
    out = Path(out)
    parquet, csv_path = out / "results.parquet", out / RESULTS_FILE
    if parquet.is_file() and (not csv_path.is_file() or parquet.stat().st_mtime >= csv_path.stat().st_mtime):
        return pd.read_parquet(parquet)   # written after the CSV's last row: the same table, typed
    return _typed_frame(pd, read_results(out))


def _typed_frame(pd, rows: list[dict[str, Any]]):
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    for col in frame.columns:
        if col == "point":
            frame[col] = frame[col].astype("int64")
        elif col in ("method", *STATUS_COLUMNS):
            frame[col] = frame[col].astype("string")
        elif all(isinstance(v, float) or v == "" for v in frame[col]):   # read_results made numbers floats
            frame[col] = np.array([np.nan if v == "" else v for v in frame[col]], dtype=np.float64)
        else:   # an axis of names (method.estimator, say): kept, not coerced to NaN
            frame[col] = frame[col].astype("string")
    return frame


def write_parquet(out: Path, rows: list[dict[str, Any]]) -> Path | None:
    """``results.parquet`` beside ``results.csv`` (the typed table of :func:`read_sweep`), where pandas and pyarrow
    are installed; the CSV stays the streamed, resumable record."""
    try:
        import pandas as pd
        import pyarrow  # noqa: F401
    except ImportError:
        return None
    path = out / "results.parquet"
    partial = path.with_suffix(".parquet.tmp")
    _typed_frame(pd, rows).to_parquet(partial, index=False)
    os.replace(partial, path)
    return path


def read_meta(path: Path) -> dict[str, Any]:
    """``OUT/sweep.json`` as --resume reads it, to compare its spec hash with the sweep's.

    Raises
    ------
    ScenarioError
        The file is not the JSON object a sweep writes.
    """
    try:
        meta = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ScenarioError(f"--resume: {path} is not the JSON a sweep writes ({type(exc).__name__}: {exc}); "
                            "expected this sweep's sweep.json (move the folder's files away to start over)") from None
    if not isinstance(meta, dict):
        raise ScenarioError(f"--resume: {path} holds {type(meta).__name__}; expected the object a sweep writes")
    return meta
