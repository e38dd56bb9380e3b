"""Batch sweeps: a base scenario, axes over any scenario key, a list of methods; run on local processes or
a Dask cluster, streamed to one tidy, resumable table.

A sweep spec (TOML)::

    base = "fig5b"                         # a built-in name or a scenario .toml (relative to the spec)
    methods = ["fixed", "fixed+dob", "vpm+dob"]
    estimator = "seek"                     # optional: for the methods that estimate theta
    [axes]
    "plant.theta.amplitude" = [0.0, 0.1, 0.2, 0.3]                              # a grid
    "plant.theta.omega" = { random = "loguniform", low = 0.1, high = 10.0, n = 25, seed = 1 }

The runs are the Cartesian product of the axes (a random axis contributes its n seeded samples): point i is
the i-th combination, the last axis fastest (:class:`SweepPoints` makes it from the axes when asked).  A sweep
has at most :data:`MAX_RUNS` runs (points x methods), checked from the axes' lengths and each random axis's
``n`` before any value is made.  An axis is a dotted scenario key, or one of the *derived* axes of
:data:`DERIVED` (declared here, never guessed): ``bounds_width = w`` sets ``method.bounds = [1 - w/2, 1 + w/2]``.

Checked before the first run, so that a bad spec fails at once: the methods (parsed; none twice, none that
learns over trials), the estimator (registered), the axis keys (two axes may not set one key), and each axis
value once against the base scenario (a grid axis every value, a random axis its smallest and largest sample:
a value's range checks are monotone in it).  A value the base scenario refuses is a spec error naming the axis
and the value.  What depends on a combination of values (the models and the loop's stability: a
:class:`~toolbox.errors.ModelError` such as ``UnstableModelError``) is checked with each point instead: a point
that fails it is a failed row, and the sweep goes on.  Methods that do not estimate theta run without the
scenario's estimator (as in the paper study), so their rows carry no identification metrics.

Output, in ``--out DIR``: ``sweep.json`` (the spec, its hash, the axes, versions) and ``results.csv``, one
row per run and method: ``point``, ``method``, the axis values, the metrics the methods declare (the union of
their kinds' ``metrics``: :func:`toolbox.assembly.assemble.declared_metrics`), ``status`` and ``error``.  Rows are
appended and flushed as runs finish.  ``results.csv`` is never truncated in place: it is created, and repaired
by ``--resume``, as a new file that is fsynced and renamed over the old one (the folder fsynced too), so a
kill at any instant leaves every finished row.  ``--resume`` keeps a file only if its header is this
sweep's (else it refuses, naming the difference), checks every row (the point one of the grid, the method one
of the sweep's, the axis cells the point's, each metric a number or empty, the status ok or failed) and runs
again what is missing, failed or bad, with a warning naming each bad line and why.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import itertools
import json
import math
import operator
import os
import sys
import time
import tomllib
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import config
from ..assembly.assemble import declared_metrics
from ..assembly.methods import parse_method
from ..core import cache
from ..core.axes import DERIVED, scenario_values
from ..core.procs import die_with_parent
from ..core.registry import estimator_kind, estimator_names, load_plugins, loaded_plugins
from ..core.schema import check_int, check_number, check_string, check_table
from ..core.trust import apply as apply_trust
from ..core.trust import require_scenario
from ..core.trust import settings as trust_settings
from ..errors import (
    ModelError,
    ScenarioError,
    ScenarioFileNotFoundError,
    ScenarioKeyError,
    ScenarioTypeError,
    ToolboxError,
)
from ..scenario import Scenario, builtin_scenario_names, load_scenario, read_toml
from .output import manifest
from .simulate import Run, simulate_many
from .single import import_pandas

__all__ = ["DERIVED", "MAX_RUNS", "Sweep", "SweepPoints", "load_sweep", "run_sweep", "read_results", "read_sweep",
           "plot_sweep", "BUILTIN_SWEEPS"]


RANDOM_KINDS = ("uniform", "loguniform")
_SPEC_KEYS = ("base", "methods", "estimator", "axes", "name", "description")
#: Built-in sweeps shipped as package data (toolbox/sweeps/*.toml: copy one to start your own).
BUILTIN_SWEEPS = ("theta_map", "disturbance_bounds_map")
_COLUMNS_FIXED = ("point", "method")
#: The columns every row ends with: ``status`` ``ok`` | ``failed`` and the ``error`` of a failed run.
STATUS_COLUMNS = ("status", "error")
STATUSES = ("ok", "failed")
#: The most runs (points x methods, the rows of results.csv) one sweep may have.  Why: when the table is read
#: (the Parquet written at the end of the sweep, :func:`read_sweep`, :func:`plot_sweep`) a row costs about
#: 0.83 KB as :func:`read_results`' dict (measured on theta_map's 75 rows), so 2.5 GB at this bound, about what a
#: workstation holds beside its workers; and at 1.6 ms a run on 2 cores (README "Performance": fig5b, vpm+dob)
#: it is 80 minutes of runs.  A larger study is several sweeps (several --out folders).
MAX_RUNS = 3_000_000
_MAX_RUNS_REASON = ("~0.83 KB a row when the table is read, 2.5 GB at the bound; split the study into several "
                    "sweeps, each with its --out")


def _axis_size(key: Any, spec: Any) -> int:
    """The number of values of one axis, its key and spec checked, without making a value (the sweep's size is
    bounded before anything is allocated)."""
    if not isinstance(key, str) or not key or key != key.strip() or any(c in key for c in "\r\n"):
        raise ScenarioKeyError(f"sweep.axes: axis {key!r}: expected a dotted scenario key (plant.theta.amplitude) "
                               f"or a derived axis ({', '.join(DERIVED)})")
    where = f"sweep.axes[{key!r}]"
    if isinstance(spec, Mapping):
        allowed = ("random", "low", "high", "n", "seed")
        check_table(spec, where, allowed, required=allowed)
        kind = check_string(spec["random"], f"{where}.random", RANDOM_KINDS)
        lo, hi = check_number(spec["low"], f"{where}.low"), check_number(spec["high"], f"{where}.high")
        n = check_int(spec["n"], f"{where}.n", minimum=1)
        check_int(spec["seed"], f"{where}.seed", minimum=0)
        if not lo < hi:
            raise ScenarioError(f"{where}: low = {spec['low']!r} must be < high = {spec['high']!r}")
        if kind == "loguniform" and lo <= 0:
            raise ScenarioError(f"{where}: a loguniform axis needs low > 0, got {spec['low']!r}")
        return n
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise ScenarioTypeError(f"{where}: expected at least one value")
        for v in spec:   # one row is one line of results.csv: a cell may not break it
            if any(c in str(v) for c in "\r\n"):
                raise ScenarioTypeError(f"{where}: value {v!r} holds a line break; expected a value on one line")
        return len(spec)
    raise ScenarioTypeError(f"{where}: expected a list of values or a random table, got {spec!r}")


def _axis_values(key: str, spec: Any) -> list[Any]:
    """The values of an axis whose spec :func:`_axis_size` checked and whose size was bounded."""
    if isinstance(spec, Mapping):
        lo, hi, n = float(spec["low"]), float(spec["high"]), int(spec["n"])
        rng = np.random.default_rng(int(spec["seed"]))
        vals = rng.uniform(lo, hi, n) if spec["random"] == "uniform" else np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        return [float(v) for v in vals]
    return list(spec)


def _check_size(sizes: Mapping[str, int], random: Iterable[str], n_methods: int) -> None:
    """Each random axis's ``n`` and the product of the axes' lengths against :data:`MAX_RUNS` (integers: no
    overflow, nothing allocated)."""
    for key in random:
        n = sizes[key]
        if n * n_methods > MAX_RUNS:
            raise ScenarioError(f"sweep.axes[{key!r}]: n = {n:,} random points x {n_methods} method(s) = "
                                f"{n * n_methods:,} runs; expected at most MAX_RUNS = {MAX_RUNS:,} runs a sweep "
                                f"({_MAX_RUNS_REASON})")
    points = math.prod(sizes.values())
    if points * n_methods > MAX_RUNS:
        dims = " x ".join(f"{n:,}" for n in sizes.values())
        raise ScenarioError(f"sweep.axes: {dims} = {points:,} points x {n_methods} method(s) = {points * n_methods:,} "
                            f"runs; expected at most MAX_RUNS = {MAX_RUNS:,} runs a sweep ({_MAX_RUNS_REASON})")


def _targets(key: str) -> tuple[str, ...]:
    return DERIVED[key].sets if key in DERIVED else (key,)


def _check_overlaps(keys: Sequence[str]) -> None:
    """Two axes may not set one scenario key, nor one a table holding the other's key: the later would override
    the earlier (or be overridden), silently."""
    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            for x in _targets(a):
                for y in _targets(b):
                    if x == y or x.startswith(y + ".") or y.startswith(x + "."):
                        shorter = x if len(x) <= len(y) else y
                        raise ScenarioKeyError(f"sweep.axes: {a!r} and {b!r} both set {shorter}; expected each "
                                               "scenario key on one axis")


def _check_axis_values(base: Scenario, axes: Mapping[str, Sequence[Any]], random: Iterable[str]) -> None:
    """Each value of each axis once against the base scenario (a random axis at its smallest and largest sample).

    Raises the error the scenario gives, prefixed with the axis and the value.  A :class:`ModelError` (the
    models, the loop's stability) is let through: it may hold only with the base's other values, and is checked
    with each point (a failed row)."""
    random = set(random)
    for key, values in axes.items():
        probe = (min(values), max(values)) if key in random else values
        seen: set[str] = set()
        for v in probe:
            tag = json.dumps(v, sort_keys=True, default=repr)
            if tag in seen:
                continue
            seen.add(tag)
            try:
                base.with_values(scenario_values({key: v}))
            except ModelError:
                continue
            except ToolboxError as exc:
                raise type(exc)(f"sweep.axes[{key!r}] = {v!r}: {exc}") from None
            except Exception as exc:  # noqa: BLE001  (a value the schema did not foresee: still one clear error)
                raise ScenarioError(f"sweep.axes[{key!r}] = {v!r}: {type(exc).__name__}: {exc}; expected a value "
                                    "the base scenario accepts") from None


def _check_methods(methods: Any) -> tuple[str, ...]:
    if isinstance(methods, str) or not isinstance(methods, (list, tuple)) or not methods:
        raise ScenarioTypeError(f"sweep.methods: expected a non-empty list of method names, got {methods!r}")
    for m in methods:
        if parse_method(m).ilc is not None:
            raise ScenarioError(f"sweep.methods: {m!r} learns over trials; sweeps run single-run methods")
    dup = sorted({m for m in methods if methods.count(m) > 1})
    if dup:
        raise ScenarioError(f"sweep.methods: {dup[0]!r} is given twice; expected each method once (one row a point "
                            "and method)")
    return tuple(methods)


class SweepPoints(Sequence):
    """The points of a sweep, made from its axes when asked: point ``i`` is the ``i``-th combination of the
    Cartesian product (the last axis fastest, as :func:`itertools.product`), a dict axis -> value.

    Holds the axes only, so a million points cost nothing until read; indexing, slicing, ``len``, iteration
    and ``==`` (with another SweepPoints, or any sequence of dicts) behave as a tuple of the dicts would.
    """

    def __init__(self, axes: Mapping[str, Sequence[Any]]) -> None:
        self._keys = tuple(axes)
        self._values = tuple(tuple(v) for v in axes.values())
        self._shape = tuple(len(v) for v in self._values)
        self._n = math.prod(self._shape)

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self._n))]
        i = operator.index(i)
        k = i + self._n if i < 0 else i
        if not 0 <= k < self._n:
            raise IndexError(f"sweep point {i}: expected 0 <= point < {self._n}")
        idx = []
        for size in reversed(self._shape):   # C order, as itertools.product: the last axis fastest
            k, j = divmod(k, size)
            idx.append(j)
        return {key: vals[j] for key, vals, j in zip(self._keys, self._values, reversed(idx))}

    def __iter__(self) -> Iterator[dict]:
        for combo in itertools.product(*self._values):
            yield dict(zip(self._keys, combo))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, SweepPoints):
            return self._keys == other._keys and self._values == other._values
        if isinstance(other, Sequence) and not isinstance(other, (str, bytes)):
            return len(other) == self._n and all(a == b for a, b in zip(self, other))
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]  (a sequence of dicts: unhashable, as a tuple of dicts is)

    def __repr__(self) -> str:
        return f"SweepPoints({self._n} points: {' x '.join(f'{k} ({n})' for k, n in zip(self._keys, self._shape))})"


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scenario (as a dict), methods, axes, the points (made from the axes on
    demand: :class:`SweepPoints`), the spec, and ``metrics``, the metric columns of its table (the union of what
    its methods' kinds declare)."""

    name: str
    base: dict
    base_dir: str | None
    methods: tuple[str, ...]
    estimator: str | None
    axes: dict
    points: SweepPoints
    spec: dict
    metrics: tuple[str, ...] = ()

    @property
    def spec_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.spec, sort_keys=True, default=str).encode()).hexdigest()[:16]

    @property
    def columns(self) -> list[str]:
        """The header of results.csv: point, method, the axes, the metrics, status, error."""
        return [*_COLUMNS_FIXED, *self.axes, *self.metrics, *STATUS_COLUMNS]

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any], base_dir: str | Path | None = None, name: str = "sweep") -> Sweep:
        """Check a sweep spec (module docstring: everything that can be checked per axis, before any run).

        Raises
        ------
        ToolboxError
            A :class:`~toolbox.errors.ScenarioError` (or ``MethodError``) naming the bad key or value and what
            was expected: the CLI prints it as one ``error:`` line, exit 2.
        """
        check_table(spec, "sweep", _SPEC_KEYS, required=("base", "methods", "axes"))
        sweep_name = check_string(spec.get("name", name), "sweep.name")
        methods = _check_methods(spec["methods"])
        est = spec.get("estimator")
        if est is not None:
            estimator_kind(check_string(est, "sweep.estimator"), "sweep.estimator")
        axes_spec = spec["axes"]
        if not isinstance(axes_spec, Mapping) or not axes_spec:
            raise ScenarioTypeError("sweep.axes: expected a table with at least one axis")
        sizes = {k: _axis_size(k, v) for k, v in axes_spec.items()}
        random = [k for k, v in axes_spec.items() if isinstance(v, Mapping)]
        _check_size(sizes, random, len(methods))   # before any value is made
        _check_overlaps(list(axes_spec))
        base_ref = spec["base"]
        # a base file lies inside the spec's folder, and code it names is trusted, before any run (toolbox.core.trust)
        sc = load_scenario(base_ref, base_dir, "sweep.base")
        require_scenario(sc)
        builtin = isinstance(base_ref, str) and base_ref in builtin_scenario_names()
        # table files as written (relative to the base's folder) with their SHA-256: a table that changes while the
        # sweep runs, or before --resume, is refused by its hash
        base = sc.to_dict() if builtin else sc.to_dict(file_hashes=True)
        bdir = None if builtin else str(sc.base_dir) if sc.base_dir is not None else None
        axes = {k: _axis_values(k, v) for k, v in axes_spec.items()}
        base_sc = Scenario.from_dict(base, base_dir=bdir)
        _check_axis_values(base_sc, axes, random)
        estimators = _check_estimators(base_sc, methods, est, axes)
        plant_axis = [v for v in axes.get("plant.kind", ()) if isinstance(v, str)]
        plants = list(dict.fromkeys([base_sc.plant.kind, *plant_axis]))
        metrics: dict[str, None] = {}
        for m in methods:
            for e in (estimators if parse_method(m).kind.needs_estimator else [None]):
                for p in plants:
                    metrics.update(dict.fromkeys(declared_metrics(m, e, p)))
        return cls(name=sweep_name, base=base, base_dir=bdir, methods=methods, estimator=est, axes=axes,
                   points=SweepPoints(axes), spec=dict(spec), metrics=tuple(metrics))

    def scenario(self, point: Mapping[str, Any]):
        return Scenario.from_dict(self.base, base_dir=self.base_dir).with_values(scenario_values(point))


def _check_estimators(base: Scenario, methods: Sequence[str], estimator: str | None,
                      axes: Mapping[str, Sequence[Any]]) -> list[str]:
    """The estimators the sweep's estimating methods may run with (the sweep's, else the base scenario's and a
    ``method.estimator`` axis's); an estimating method without one, or an estimator without bounds, is refused."""
    estimating = [m for m in methods if parse_method(m).kind.needs_estimator]
    if not estimating:
        return []
    if estimator is not None:
        names = [estimator]
    else:
        names = list(dict.fromkeys([*([base.method.estimator] if base.method.estimator else []),
                                    *axes.get("method.estimator", ())]))
    if not names:
        raise ScenarioKeyError(f"sweep.methods: {estimating[0]!r} estimates theta and the sweep has no estimator; "
                               f"expected sweep.estimator = NAME (one of {', '.join(estimator_names())}), [method] "
                               "estimator in the base scenario, or a 'method.estimator' axis")
    sets_bounds = any(t == "method.bounds" or "method.bounds".startswith(t + ".") for k in axes for t in _targets(k))
    if estimator is not None and base.method.bounds is None and not sets_bounds:
        raise ScenarioKeyError(f"sweep.estimator {estimator!r}: the base scenario has no [method] bounds = [lo, hi] "
                               "and no axis sets them; expected bounds for the estimator (Assumption 1)")
    return names


def load_sweep(spec: str | Path) -> Sweep:
    """A built-in sweep name (:data:`BUILTIN_SWEEPS`) or a sweep .toml file."""
    text = str(spec)
    if text in BUILTIN_SWEEPS:
        from importlib.resources import files

        data = tomllib.loads(files("toolbox").joinpath("sweeps", f"{text}.toml").read_text())
        return Sweep.from_dict(data, None, text)
    path = Path(text)
    if not path.is_file():
        raise ScenarioFileNotFoundError(f"sweep {text!r} is neither a built-in sweep ({', '.join(BUILTIN_SWEEPS)}) "
                                        "nor a file")
    return Sweep.from_dict(read_toml(path, "sweep"), path.parent, path.stem)


# ---------------------------------------------------------------------------- the results file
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


def _replace_file(path: Path, chunks: Iterable[bytes]) -> None:
    """Write ``chunks`` to a new file beside ``path``, fsync it, rename it over ``path`` and fsync the folder.

    A rename within a folder is atomic: at every instant ``path`` is the old file or the whole new one, never a
    truncated one (a kill leaves at most a stale ``.NAME.partial``, overwritten by the next write)."""
    _commit(_write_partial(path, chunks), path)


def _write_partial(path: Path, chunks: Iterable[bytes]) -> Path:
    """The first half of :func:`_replace_file`: ``chunks`` in ``.NAME.partial`` beside ``path``, fsynced."""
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
    """The second half of :func:`_replace_file`: the rename, then the folder's fsync (so that it survives a power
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
        return frozenset(self.header) - {*_COLUMNS_FIXED, *STATUS_COLUMNS, *self.axes}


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
        elif k in ("method", "status", "error"):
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


def _check_header(path: Path, columns: Sequence[str]) -> None:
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


def _create(path: Path, columns: Sequence[str]) -> None:
    """A new results.csv holding the header (written anew and renamed: never a cut header)."""
    _replace_file(path, [_csv_line(columns)])


def _repair(path: Path, sweep: Sweep, columns: Sequence[str]) -> np.ndarray:
    """--resume: every valid finished row of ``path`` kept, byte for byte, in a new file renamed over the old one.

    Returns ``done``, (points, methods) booleans: the runs kept.  Failed rows are dropped (they run again); a bad
    row (:func:`_parse_row`), a second row of one run and a last line cut mid-write are dropped with a warning
    naming the line and why, and run again.  The old file is read as the new one is written, so neither is held
    in memory."""
    methods = sweep.methods
    done = np.zeros((len(sweep.points), len(methods)), dtype=bool)
    if not path.exists():
        _create(path, columns)
        return done
    _check_header(path, columns)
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
        elif col in ("method", "status", "error"):
            frame[col] = frame[col].astype("string")
        elif all(isinstance(v, float) or v == "" for v in frame[col]):   # read_results made numbers floats
            frame[col] = np.array([np.nan if v == "" else v for v in frame[col]], dtype=np.float64)
        else:   # an axis of names (method.estimator, say): kept, not coerced to NaN
            frame[col] = frame[col].astype("string")
    return frame


def _write_parquet(out: Path, rows: list[dict[str, Any]]) -> Path | None:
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


# ---------------------------------------------------------------------------- running
#: Times a task whose worker died is run again before its runs are recorded as failed.
MAX_RETRIES = 3
#: Points per task of a sweep: enough to batch the runs of one structure, few enough that every worker
#: gets several tasks and that a killed sweep loses little (at most this many points per worker).
POINTS_PER_TASK = 16
#: Seconds between fsync() of results.csv (every row is flushed to the OS when its task ends).
FSYNC_SECONDS = 1.0


def _columns(sweep: Sweep) -> list[str]:
    return sweep.columns


def _failed_rows(points: Sequence[tuple[int, dict]], methods: Sequence[str], error: str) -> list[dict[str, Any]]:
    one_line = " ".join(str(error).split())[:300]
    return [{"point": i, "method": m, **pt, "status": "failed", "error": one_line} for i, pt in points for m in methods]


def _init_worker(**settings: Any) -> None:
    """The initializer of a sweep's local worker processes: first the process ends with its parent (a SIGKILLed
    sweep leaves no worker running: :func:`toolbox.core.procs.die_with_parent`), then :func:`_worker_setup` of the
    sweep's settings (the keyword arguments of :func:`run_points`)."""
    die_with_parent()
    _worker_setup(**settings)


def _worker_setup(plugins: Sequence[str] = (), trust: Mapping[str, Sequence[str]] | None = None) -> None:
    """What a worker does before it runs (also at each :func:`run_points`, for Dask workers and the serial path;
    idempotent): import the plugins, which register their kinds, and trust what the sweep's process trusts
    (:func:`toolbox.core.trust.settings`: allowed imports and folders).  A new setting is a keyword here and an entry of
    ``settings`` in :func:`_run_sweep`: it then reaches run_points and the pool's initializer alike."""
    load_plugins(plugins)
    apply_trust(trust)


def run_point(base: dict, base_dir: str | None, point: dict, methods: Sequence[str], estimator: str | None,
              index: int, plugins: Sequence[str] = ()) -> list[dict[str, Any]]:
    """One sweep point, every method: the rows of results.csv (:func:`run_points` of one point)."""
    return run_points(base, base_dir, [(index, point)], methods, estimator, plugins=plugins)


def run_points(base: dict, base_dir: str | None, points: Sequence[tuple[int, dict]], methods: Sequence[str],
               estimator: str | None, **settings: Any) -> list[dict[str, Any]]:
    """Sweep points (index, values), every method: the rows of results.csv, point by point.

    A top-level function, so that local process pools and Dask workers can run it.  ``settings`` are the
    worker's keyword settings (:func:`_worker_setup`: ``plugins``, the plugin modules imported first, since a
    worker process starts with the built-in kinds only: :func:`toolbox.core.registry.load_plugins`).  The base
    scenario is validated once per call and the runs go through :func:`toolbox.simulate_many`, so the runs of
    one loop structure (every point of a method: the axes change data) share driver calls.  A point the scenario
    refuses (a combination of values: an unstable loop), a run that raises, and a run reporting a metric its kinds
    do not declare (:func:`toolbox.assembly.assemble.declared_metrics`) are failed rows saying why."""
    _worker_setup(**settings)
    sc0 = Scenario.from_dict(base, base_dir=base_dir)
    runs, keys, rows = [], [], []
    for index, point in points:
        try:   # a point the scenario refuses (an unstable loop, a bad value) is a failed row, and the sweep goes on
            sc = sc0.with_values(scenario_values(point))
            planned = []
            for name in methods:
                m = parse_method(name)
                estimates = m.kind.needs_estimator
                s = sc if estimates else sc.with_values({"method.estimator": None})
                est = (estimator if estimator is not None else s.method.estimator) if estimates else None
                planned.append((Run(s, m, estimator if estimates else None),
                                (index, name, point, declared_metrics(m, est, s.plant.kind))))
        except Exception as exc:  # noqa: BLE001  (recorded with its type and message)
            rows += _failed_rows([(index, point)], methods, f"{type(exc).__name__}: {exc}")
            continue
        runs += [r for r, _ in planned]
        keys += [k for _, k in planned]
    try:
        results = simulate_many(runs, reduce=_metrics)
    except Exception:  # noqa: BLE001  (one run broke the batch: run them one by one, each failure recorded)
        results = []
        for r in runs:
            try:
                results.append(simulate_many([r], reduce=_metrics)[0])
            except Exception as exc:  # noqa: BLE001
                results.append(exc)
    for (index, name, point, declared), metrics in zip(keys, results):
        if isinstance(metrics, Exception):
            rows += _failed_rows([(index, point)], [name], f"{type(metrics).__name__}: {metrics}")
        elif not set(metrics) <= set(declared):
            rows += _failed_rows([(index, point)], [name], _undeclared_error(sorted(set(metrics) - set(declared))))
        else:
            rows.append({"point": index, "method": name, **point, **metrics, "status": "ok", "error": ""})
    order = {m: j for j, m in enumerate(methods)}
    return sorted(rows, key=lambda r: (r["point"], order[r["method"]]))


def _metrics(res) -> dict[str, float]:
    return res.metrics


def _undeclared_error(names: Sequence[str]) -> str:
    return (f"the run reported metric(s) {', '.join(names)} that its kinds do not declare (FeedforwardKind.metrics, "
            "EstimatorKind.metrics, PlantKind.metrics: the columns of results.csv); expected every metric declared")


def _undeclared(row: dict[str, Any], known: set[str], axes: Sequence[str]) -> dict[str, Any]:
    """A row with cells the header has no column for (metrics no kind of the sweep declares) becomes a failed row
    saying so: a DictWriter would stop the sweep, and dropping them would lose them silently.  (run_points already
    fails a run whose metrics its own kinds do not declare; this is the writer's guard.)"""
    extra = sorted(k for k in row if k not in known)
    return {"point": row["point"], "method": row["method"], **{a: row[a] for a in axes if a in row},
            "status": "failed", "error": _undeclared_error(extra)}


def _tasks(points: Sequence[dict], methods: Sequence[str], todo: np.ndarray, done: np.ndarray,
           per_task: int) -> Iterator[tuple[list[tuple[int, dict]], tuple[str, ...]]]:
    """The tasks of the runs to do, made as they are asked for: up to ``per_task`` consecutive points that miss
    the same methods, with those methods (a point resumed half-way runs only the methods it misses)."""
    group: list[tuple[int, dict]] = []
    pattern: tuple[str, ...] = ()
    for i in todo:
        i = int(i)
        missing = tuple(m for m, d in zip(methods, done[i]) if not d)
        if group and (missing != pattern or len(group) >= per_task):
            yield group, pattern
            group = []
        pattern = missing
        group.append((i, points[i]))
    if group:
        yield group, pattern


def run_sweep(sweep: Sweep, out: str | Path, workers: int | None = None, dask: str | None = None,
              resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Run ``sweep`` into ``out``; returns counts and the runs per second of this call.

    ``workers``: local processes (default: all cores; 1 runs in this process); each ends with this process
    (:func:`toolbox.core.procs.die_with_parent`).  ``dask``: the address of a dask.distributed scheduler
    (``tcp://host:port``) instead (its workers are the scheduler's).  ``resume``: keep the valid finished rows of
    ``out/results.csv`` and run the rest (module docstring).
    """
    if dask is None and config.compiled_default():
        cache.ensure_dir()   # a cache folder others could write stops the sweep once, here, not every row
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _SweepLock(out):
        return _run_sweep(sweep, out, workers, dask, resume, progress)


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ScenarioError(f"--resume: {path} is not the JSON a sweep writes ({type(exc).__name__}: {exc}); "
                            "expected this sweep's sweep.json (move the folder's files away to start over)") from None
    if not isinstance(meta, dict):
        raise ScenarioError(f"--resume: {path} holds {type(meta).__name__}; expected the object a sweep writes")
    return meta


def _run_sweep(sweep: Sweep, out: Path, workers, dask, resume: bool, progress: bool) -> dict[str, Any]:
    meta_path, res_path = out / "sweep.json", out / RESULTS_FILE
    columns = _columns(sweep)
    if res_path.exists() and not resume:
        raise ScenarioError(f"{res_path} exists: pass --resume to continue it, or choose another --out")
    if resume and meta_path.exists():
        old = _read_meta(meta_path)
        if old.get("spec_hash") != sweep.spec_hash:
            raise ScenarioError(f"--resume: {meta_path} holds another sweep (spec hash {old.get('spec_hash')} != "
                                f"{sweep.spec_hash}); expected the same spec")
    if resume and res_path.exists():
        _check_header(res_path, columns)   # refused before anything is written
    try:
        first = [sweep.scenario(sweep.points[0])]
    except Exception:  # noqa: BLE001  (point 0 may fail a combination check: its rows will say so)
        first = [Scenario.from_dict(sweep.base, base_dir=sweep.base_dir)]
    meta = {"name": sweep.name, "spec": sweep.spec, "spec_hash": sweep.spec_hash, "axes": sweep.axes,
            "methods": list(sweep.methods), "n_points": len(sweep.points)}
    _replace_file(meta_path, [(json.dumps({**meta, "manifest": manifest(first)}, indent=2, default=str)
                               + "\n").encode("utf-8")])
    if resume:
        done = _repair(res_path, sweep, columns)
    else:
        _create(res_path, columns)
        done = np.zeros((len(sweep.points), len(sweep.methods)), dtype=bool)
    todo = np.flatnonzero(~done.all(axis=1))
    finished = len(sweep.points) - len(todo)
    bar = _Progress(len(sweep.points), finished) if progress else None
    t0 = time.perf_counter()
    # the workers' settings: keyword arguments of run_points and of the pool's initializer, so that a new one is
    # one entry here
    # the workers register the same kinds and trust the same modules and folders before they run
    settings = {"plugins": loaded_plugins(), "trust": trust_settings()}
    n_workers = 1 if dask is None and (workers or os.cpu_count() or 1) <= 1 else (workers or os.cpu_count() or 2)
    per_task = max(1, min(POINTS_PER_TASK, -(-len(todo) // (4 * n_workers))))
    tasks = _tasks(sweep.points, sweep.methods, todo, done, per_task)
    known = set(columns)
    with open(res_path, "a", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, restval="")
        synced = [time.perf_counter()]

        def emit(rows):
            rows = [r if known.issuperset(r) else _undeclared(r, known, sweep.axes) for r in rows]
            writer.writerows(rows)
            fh.flush()
            if time.perf_counter() - synced[0] >= FSYNC_SECONDS:
                os.fsync(fh.fileno())
                synced[0] = time.perf_counter()
            if bar:
                for _ in {r["point"] for r in rows}:
                    bar.update()

        def call(task):
            return (run_points, sweep.base, sweep.base_dir, task[0], task[1], sweep.estimator)

        if dask:
            _run_dask(dask, tasks, call, settings, emit)
        elif n_workers <= 1:
            for task in tasks:
                fn, *args = call(task)
                emit(fn(*args, **settings))
        else:
            _run_pool(tasks, n_workers, emit, call, settings)
        fh.flush()
        os.fsync(fh.fileno())
    if bar:
        bar.close()
    elapsed = time.perf_counter() - t0
    rows = read_results(out)
    _write_parquet(out, rows)
    failed = sum(1 for r in rows if r.get("status") == "failed")
    return {"points": len(sweep.points), "ran": len(todo), "kept": finished, "seconds": elapsed,
            "runs_per_second": len(todo) / elapsed if elapsed > 0 and len(todo) else float("nan"), "failed": failed}


def _run_dask(address: str, tasks: Iterator, call: Callable, settings: Mapping[str, Any],
              emit: Callable[[list], None]) -> None:
    """The tasks on a Dask cluster, at most twice its threads in flight (the tasks are made as they are sent).
    A lost worker's tasks the scheduler runs again by itself (up to its allowed failures); a task that fails
    anyway (KilledWorker and the like) has its runs recorded as failed rows, and the sweep goes on."""
    from dask.distributed import Client
    from dask.distributed import as_completed as dask_completed

    with Client(address) as client:
        limit = max(8, 2 * sum(client.nthreads().values()))
        futures: dict[Any, tuple] = {}

        def submit():
            task = next(tasks, None)
            if task is None:
                return None
            fn, *args = call(task)
            fut = client.submit(fn, *args, **settings, pure=False)
            futures[fut] = task
            return fut

        first = [f for f in (submit() for _ in range(limit)) if f is not None]
        queue = dask_completed(first)
        for fut in queue:
            task = futures.pop(fut)
            try:
                rows = fut.result()
            except Exception as exc:  # noqa: BLE001  (recorded, the sweep goes on)
                rows = _failed_rows(task[0], task[1], f"{type(exc).__name__}: {exc}")
            emit(rows)
            nxt = submit()
            if nxt is not None:
                queue.add(nxt)


def _run_pool(tasks: Iterator, n_workers: int, emit: Callable[[list], None], call: Callable,
              settings: Mapping[str, Any]) -> None:
    """The tasks on a local process pool that survives dead workers, and whose workers end with this process.

    Each worker's initializer (:func:`_init_worker`) first asks the kernel to end it when its parent ends
    (``PR_SET_PDEATHSIG``: the pools are made here, in the thread that runs the sweep, which lives as long as they
    do), then does the setup of ``settings``.  A worker killed (SIGKILL, out of memory) breaks the whole pool:
    every pending future fails.  So at most 2 x ``n_workers`` tasks are in flight (the tasks are made as they
    are sent); when the pool breaks, each of them is charged one retry and submitted again to a new pool, and a
    task charged more than :data:`MAX_RETRIES` times has its runs recorded as failed rows (a run that kills its
    worker every time stops being retried; the sweep goes on)."""
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    initializer = functools.partial(_init_worker, **settings)
    held: dict[int, tuple] = {}   # task id -> task, until its rows are emitted
    pending: deque[int] = deque()
    retries: dict[int, int] = {}
    ids = itertools.count()
    in_flight: dict[Any, int] = {}
    pool = ProcessPoolExecutor(max_workers=n_workers, initializer=initializer)

    def charge(tid: int) -> None:
        retries[tid] = retries.get(tid, 0) + 1
        if retries[tid] > MAX_RETRIES:
            task = held.pop(tid)
            emit(_failed_rows(task[0], task[1], f"the worker died {retries[tid]} times running these points "
                                                "(killed or out of memory)"))
        else:
            pending.appendleft(tid)

    def restart() -> ProcessPoolExecutor:
        for fut in list(in_flight):   # the others in flight fail too: charge them, then start a new pool
            charge(in_flight.pop(fut))
        print("sweep: a worker process died (killed or out of memory); its tasks run again on a new pool "
              f"(at most {MAX_RETRIES} times each)", file=sys.stderr)
        pool.shutdown(wait=False, cancel_futures=True)
        return ProcessPoolExecutor(max_workers=n_workers, initializer=initializer)

    try:
        while True:
            while len(in_flight) < 2 * n_workers:
                if pending:
                    tid = pending.popleft()
                else:
                    task = next(tasks, None)
                    if task is None:
                        break
                    tid = next(ids)
                    held[tid] = task
                fn, *args = call(held[tid])
                try:
                    in_flight[pool.submit(fn, *args, **settings)] = tid
                except BrokenProcessPool:   # broke since the last wait: this task did not run, the others pay
                    pending.appendleft(tid)
                    pool = restart()
            if not in_flight:
                break
            finished, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            broken = False
            for fut in finished:
                tid = in_flight.pop(fut)
                try:
                    rows = fut.result()
                except BrokenProcessPool:
                    broken = True
                    charge(tid)
                    continue
                except Exception as exc:  # noqa: BLE001  (a task that raised outside its runs: recorded)
                    task = held[tid]
                    rows = _failed_rows(task[0], task[1], f"{type(exc).__name__}: {exc}")
                held.pop(tid)
                emit(rows)
            if broken:
                pool = restart()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class _Progress:
    """tqdm on a terminal, plain log lines (every 10 % or 10 s) otherwise."""

    def __init__(self, total: int, done: int, stream=sys.stderr):
        self.total, self.done, self.stream = total, done, stream
        self.t0, self.last_log, self.started = time.perf_counter(), 0.0, done
        self.bar = None
        if getattr(stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", file=stream, smoothing=0.1)

    def update(self) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
            return
        now = time.perf_counter() - self.t0
        step = max(1, self.total // 10)
        if self.done == self.total or (self.done - self.started) % step == 0 or now - self.last_log > 10:
            rate = (self.done - self.started) / now if now > 0 else float("nan")
            eta = (self.total - self.done) / rate if rate > 0 else float("nan")
            print(f"sweep: {self.done}/{self.total} runs, {rate:.2f} runs/s, ETA {eta:.0f} s", file=self.stream)
            self.last_log = now

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _SweepLock:
    """``OUT/.sweep.lock`` (pid and host) while a sweep writes OUT: a second sweep on the same folder is refused
    with a clear error; a stale lock from this host (its pid is gone) is taken over with a warning; a lock from
    another host is refused, naming the host (its process cannot be checked from here)."""

    def __init__(self, out: Path) -> None:
        self.path = out / ".sweep.lock"

    def __enter__(self):
        import socket
        import warnings

        me = {"pid": os.getpid(), "host": socket.gethostname()}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    held = json.loads(self.path.read_text())
                except (OSError, ValueError):
                    held = {}
                if held.get("host") not in (None, me["host"]):
                    raise ScenarioError(f"{self.path.parent}: a sweep on host {held['host']!r} (pid {held.get('pid')}) "
                                        f"holds {self.path.name}; expected no other sweep on this folder (remove the "
                                        "lock if that sweep is gone)") from None
                pid = held.get("pid")
                if isinstance(pid, int) and pid != me["pid"] and _alive(pid):
                    raise ScenarioError(f"{self.path.parent}: another sweep (pid {pid}) is writing this folder; "
                                        "expected one sweep per output folder (wait for it, or choose another --out)"
                                        ) from None
                warnings.warn(f"{self.path}: a stale lock (pid {pid} is gone) taken over", RuntimeWarning,
                              stacklevel=3)
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as fh:
                json.dump(me, fh)
            return self
        raise ScenarioError(f"{self.path}: could not take the lock")

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # another user's live process
        return True
    return True


def plot_sweep(out: str | Path, metric: str = "rms_e", x: str | None = None, y: str | None = None,
               path: str | Path | None = None) -> Path:
    """Heatmap of ``metric`` over two axes (mean over the others), one panel per method."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    out = Path(out)
    meta = json.loads((out / "sweep.json").read_text())
    axes = list(meta["axes"])
    if len(axes) < 2 and (x is None or y is None):
        raise ScenarioError(f"plot-sweep: the sweep has {len(axes)} axis; a heatmap needs two")
    x, y = x or axes[0], y or axes[1]
    for a in (x, y):
        if a not in axes:
            raise ScenarioKeyError(f"plot-sweep: unknown axis {a!r}; expected one of {', '.join(axes)}")
    rows = read_results(out)
    if not rows:
        raise ScenarioError(f"plot-sweep: {out / 'results.csv'} has no finished rows")
    if metric not in rows[0]:
        raise ScenarioKeyError(f"plot-sweep: unknown metric {metric!r}")
    methods = meta["methods"]
    xs, ys = sorted({r[x] for r in rows}), sorted({r[y] for r in rows})
    fig = Figure(figsize=(4.2 * len(methods), 3.6), layout="constrained")
    axs = np.atleast_1d(fig.subplots(1, len(methods)))
    grids = []
    for m in methods:
        g = np.full((len(ys), len(xs)), np.nan)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                vals = [r[metric] for r in rows if r["method"] == m and r[x] == xv and r[y] == yv
                        and isinstance(r[metric], float)]
                if vals:
                    g[i, j] = float(np.mean(vals))
        grids.append(g)
    finite = np.concatenate([g[np.isfinite(g) & (g > 0)] for g in grids])
    norm = LogNorm(vmin=finite.min(), vmax=finite.max()) if finite.size else None
    for ax, m, g in zip(axs, methods, grids):
        im = ax.pcolormesh(np.arange(len(xs) + 1), np.arange(len(ys) + 1), g, norm=norm, shading="flat")
        ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:.3g}" for v in xs], rotation=90, fontsize="x-small")
        ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:.3g}" for v in ys], fontsize="x-small")
        ax.set_xlabel(x)
        ax.set_title(m, fontsize="small")
    axs[0].set_ylabel(y)
    fig.colorbar(im, ax=list(axs), label=metric)
    target = Path(path) if path else out / f"heatmap_{metric}.png"
    fig.savefig(target, dpi=110)
    return target
