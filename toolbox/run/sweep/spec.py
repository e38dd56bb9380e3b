"""A sweep's spec and its points: the base scenario, the methods, the axes (:class:`~toolbox.run.sweep.spec.Sweep`),
the Cartesian product of the axes made on demand (:class:`~toolbox.run.sweep.spec.SweepPoints`), and every check
that can be made before a run.

Checked before the first run, so that a bad spec fails at once: the methods (parsed; none twice, none that
learns over trials), the estimator (registered), the axis keys (two axes may not set one key), the sweep's size
(at most :data:`MAX_RUNS` runs, from the axes' lengths and each random axis's ``n`` before any value is made), and
each axis value once against the base scenario (a grid axis every value, a random axis its smallest and largest
sample: a value's range checks are monotone in it).  A value the base scenario refuses is a spec error naming
the axis and the value; what depends on a combination of values is checked with each point
(:mod:`toolbox.run.sweep.running`: a failed row).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import operator
import tomllib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...assembly.assemble import declared_metrics
from ...assembly.methods import parse_method
from ...assembly.validate import load_scenario, validate
from ...core.axes import DERIVED, scenario_values
from ...core.registry import estimator_kind, estimator_names
from ...core.schema import check_int, check_number, check_string, check_table
from ...core.trust import require_scenario
from ...errors import (
    ModelError,
    ScenarioError,
    ScenarioFileNotFoundError,
    ScenarioKeyError,
    ScenarioTypeError,
    ToolboxError,
)
from ...scenario import Scenario, builtin_scenario_names, read_toml

__all__ = ["BUILTIN_SWEEPS", "KEY_COLUMNS", "MAX_RUNS", "RANDOM_KINDS", "STATUSES", "STATUS_COLUMNS", "Sweep",
           "SweepPoints", "load_sweep"]


#: The distributions of a random axis (``{ random = KIND, low, high, n, seed }``).
RANDOM_KINDS = ("uniform", "loguniform")
_SPEC_KEYS = ("base", "methods", "estimator", "axes", "name", "description")
#: Built-in sweeps shipped as package data (``toolbox/sweeps/*.toml``: copy one to start your own).
BUILTIN_SWEEPS = ("theta_map", "disturbance_bounds_map")
#: The columns every row starts with: a run is one point and one method.
KEY_COLUMNS = ("point", "method")
#: The columns every row ends with: ``status`` ``ok`` | ``failed``, the ``error`` of a failed run, and the
#: ``warnings`` of a finished one (codes of :mod:`toolbox.run.diagnostics`, space-separated; '' for none).
STATUS_COLUMNS = ("status", "error", "warnings")
#: The values of a row's ``status``.
STATUSES = ("ok", "failed")
#: The most runs (points x methods, the rows of results.csv) one sweep may have.  Why: when the table is read
#: (the Parquet written at the end of the sweep, :func:`~toolbox.run.sweep.read_sweep`,
#: :func:`~toolbox.run.sweep.plot_sweep`) a row costs about 0.83 KB as :func:`~toolbox.run.sweep.read_results`'
#: dict (measured on theta_map's 75 rows), so 2.5 GB at this bound, about what a workstation holds beside its
#: workers; and at 1.6 ms a run on 2 cores (README "Performance": fig5b, vpm+dob) it is 80 minutes of runs.  A
#: larger study is several sweeps (several --out folders).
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
                validate(base.with_values(scenario_values({key: v})))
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
        return [*KEY_COLUMNS, *self.axes, *self.metrics, *STATUS_COLUMNS]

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
