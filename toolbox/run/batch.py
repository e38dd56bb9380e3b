"""Runs that differ only in numbers: one scenario and loop per distinct model, one driver call for a batch.

A sweep point, or a Monte Carlo draw, is a base scenario with some dotted keys set.  Built the plain way, every
point is a new :class:`~toolbox.scenario.Scenario` (``with_values``: ``to_dict`` and ``from_dict``), validated, its
loop assembled, its inputs packed, one Result made and its metrics reduced: about 3 ms of Python a point against
0.4 ms of loop.  :func:`batch_metrics` does the same work once per distinct *value* instead:

1. A point's values split into **signal values**, the keys under a declared signal table
   (:data:`SIGNAL_TABLES`: ``[plant.theta]`` makes the exogenous input ``theta_true``, ``[noise]`` makes
   ``noise``), and **model values**, every other key (gains, ``num``/``den``, filters, bounds, Ts ...).
2. Per distinct model values (and method): the scenario is built and validated once (the models, the loop's
   stability and the DOB's: the checks that depend on a combination run once per combination), the loop
   built once, and its numbers packed once: the parameters ``p``, the initial state and the exogenous inputs.
3. Per distinct signal table (and N, Ts): the table is read by the reader the scenario uses
   (:meth:`toolbox.core.signals.Rule.from_table`, :func:`toolbox.parts.plant.read_noise`, so a bad value gets the
   same message) and its signal made by the same function (:func:`~toolbox.core.signals.theta_signal`,
   ``NoiseSpec.sample``), checked as the scenario checks it (theta > 0), once.
4. A run's inputs are its model's with the signal's column replaced; the runs of one structure and length go
   to the compiled driver in one call (:func:`toolbox.core.loop.run_packed`), or run one by one on the VM.
5. The tracking metrics are reduced over the batch (:func:`toolbox.core.metrics.tracking_metrics_batch`), each
   block's own metrics per run, as ``Result.metrics`` gathers them; a run that is not finite gets the
   :class:`~toolbox.errors.SimulationError` :func:`toolbox.run.single.check_finite` names.

Every metric equals what ``simulate(base.with_values(point), method).metrics`` gives, bit for bit
(tests/test_batch.py: VM and compiled, one and two sweep workers, Dask).

**The guard.**  Step 4 holds only if a block packs the signal table's column as the declared function makes
it (the plant kinds do: ``theta_true`` is theta(k) and ``noise`` the seeded noise, as given).  So the declared
signal of each model combination's own table is compared, bit for bit, with the column its blocks packed; where
they differ (a plugin plant that filters theta, say) that combination's points run the plain way, each as its
own scenario.  A model value that reaches under a signal table (a whole ``plant`` table as one value) makes
the point's values all model values.

Prepared models are kept per process (:data:`PREPARED_CACHE` of them, least recently used out), keyed by the
base scenario's content, the model values, the method, the estimator, the plugins and what is trusted, so the
tasks of a sweep that one worker runs share them.
"""

from __future__ import annotations

import copy
import functools
import json
import threading
import warnings as _warnings
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..assembly.assemble import resolve_method
from ..assembly.validate import validate
from ..core import progress
from ..core.blocks import Block
from ..core.loop import BATCH_BYTES, Loop, run_packed
from ..core.metrics import tracking_metrics_batch
from ..core.registry import loaded_plugins
from ..core.signals import THETA_KINDS, Rule, theta_signal
from ..core.trust import settings as trust_settings
from ..errors import MethodError, RunWarning, SimulationError
from ..parts.plant import read_noise
from ..scenario import Scenario, check_theta, set_dotted
from .diagnostics import codes_text, diagnose, run_context, startup_peaks
from .single import check_finite, prepare_run

__all__ = ["POINTS_PER_BATCH", "PREPARED_CACHE", "SIGNAL_TABLES", "SignalTable", "batch_metrics", "split_values"]

#: Points prepared and run together by :func:`batch_metrics` (their signals are held until their runs end).
POINTS_PER_BATCH = 256
#: Prepared model combinations kept per process (each holds its scenario, loop and packed inputs: about
#: 1 MB at N = 10,000, so 64 MB at most a worker; a Monte Carlo whose every draw is a new model reuses none).
PREPARED_CACHE = 64


@dataclass(frozen=True)
class SignalTable:
    """A scenario table that makes one exogenous input of the loop and nothing else.

    Parameters
    ----------
    prefix : str
        The table's dotted key (``plant.theta``).
    exogenous : str
        The loop's exogenous input it makes (``theta_true``).
    make : callable
        ``make(table, scenario) -> (N,) array, or None for zeros``: ``table`` the table as written (None where
        absent), ``scenario`` the run's scenario without it (its N, Ts and folder); raises the error the
        scenario's own reader raises for a bad value.
    """

    prefix: str
    exogenous: str
    make: Callable[[Any, Scenario], np.ndarray | None]


def _theta(table: Any, sc: Scenario) -> np.ndarray:
    rule = Rule.from_table(table if table is not None else {"kind": "constant", "value": 1.0}, "plant.theta",
                           "theta", THETA_KINDS, sc.base_dir)
    theta = theta_signal(rule, sc.N, sc.Ts)
    check_theta(theta, sc.Ts)
    return theta


def _noise(table: Any, sc: Scenario) -> np.ndarray | None:
    spec = read_noise(table, None)
    return spec.sample(sc.N) if spec is not None and spec.sigma > 0 else None


#: The declared signal tables (module docstring, step 1): prefix -> :class:`SignalTable`.
SIGNAL_TABLES: dict[str, SignalTable] = {
    "plant.theta": SignalTable("plant.theta", "theta_true", _theta),
    "noise": SignalTable("noise", "noise", _noise),
}


def _under(key: str, prefix: str) -> bool:
    return key == prefix or key.startswith(prefix + ".")


def split_values(values: Mapping[str, Any]) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """A point's dotted values as (signal values by table prefix, model values) (module docstring, step 1).

    A model value that sets a table holding a signal table (``plant`` as a whole), or a signal table's key that a
    model value also reaches, makes every value a model value: nothing is split that could overlap."""
    model = {k: v for k, v in values.items() if not any(_under(k, p) for p in SIGNAL_TABLES)}
    if any(_under(p, k) and p != k for k in model for p in SIGNAL_TABLES):
        return {}, dict(values)
    signals: dict[str, dict[str, Any]] = {}
    for k, v in values.items():
        for p in SIGNAL_TABLES:
            if _under(k, p):
                signals.setdefault(p, {})[k] = v
    return signals, model


def _table(d: Mapping[str, Any], dotted: str) -> Any:
    node: Any = d
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _signal_table(base_table: Any, prefix: str, values: Mapping[str, Any]) -> Any:
    """The table ``prefix`` of a point: the base's with the point's keys set (as ``with_values`` sets them)."""
    if prefix in values:
        table = copy.deepcopy(dict(values[prefix])) if isinstance(values[prefix], Mapping) else values[prefix]
    else:
        table = copy.deepcopy(dict(base_table)) if isinstance(base_table, Mapping) else {}
    for k, v in values.items():
        if k != prefix:
            set_dotted(table, k[len(prefix) + 1:].split("."), v, k)
    return table


@dataclass(frozen=True)
class _Model:
    """One model combination and method, prepared: what each of its runs shares."""

    sc: Scenario
    est: str | None
    loop: Loop
    p: np.ndarray
    x0: np.ndarray
    W: np.ndarray                      # (N, nw)
    columns: Mapping[str, slice] | None  # signal prefix -> its column of W; None: the guard failed
    key: tuple = ()                    # the loop's structure key (Loop.key builds it at every call)
    method: Any = None                 # the parsed Method

    @functools.cached_property
    def context(self):
        """What the warnings of its runs read (:func:`toolbox.run.diagnostics.run_context`), once per model."""
        return run_context(self.sc, self.method, self.loop)


_CACHE: OrderedDict[tuple, _Model | Exception] = OrderedDict()
_LOCK = threading.Lock()


def _remember(store: OrderedDict, key: tuple, value: Any) -> Any:
    with _LOCK:
        store[key] = value
        store.move_to_end(key)
        while len(store) > PREPARED_CACHE:
            store.popitem(last=False)
    return value


def _recall(store: OrderedDict, key: tuple) -> Any:
    with _LOCK:
        if key in store:
            store.move_to_end(key)
            return store[key]
    return None


def _prepare_model(base: Scenario, base_key: tuple, base_dict: Mapping[str, Any], model: Mapping[str, Any],
                   method: str, estimator: str | None, check_dob: bool) -> _Model | Exception:
    key = (base_key, json.dumps(sorted(model.items()), default=repr), method, estimator, check_dob)
    got = _recall(_CACHE, key)
    if got is not None:
        return got
    try:
        m = resolve_method(base, method)
        if m.ilc is not None:
            raise MethodError(f"method {m.name!r} learns over trials; a batch runs single-run methods")
        estimates = m.kind.needs_estimator
        values = dict(model) if estimates else {**model, "method.estimator": None}
        sc = validate(base.with_values(values) if values else base, [m])
        sc, m, est, loop = prepare_run(sc, m, estimator if estimates else None, check_dob=check_dob)
        W = np.ascontiguousarray(loop.pack_signals(sc.N).T)
        exo = loop.exo_index
        columns: dict[str, slice] | None = {}
        for prefix, sig in SIGNAL_TABLES.items():
            if sig.exogenous not in exo:
                continue
            own = sig.make(_table(base_dict, prefix), sc)
            own = np.zeros(sc.N) if own is None else own
            col = W[:, exo[sig.exogenous]]
            if col.shape != (sc.N, 1) or not np.array_equal(col[:, 0], own):
                columns = None   # the guard (module docstring): these points run the plain way
                break
            columns[prefix] = exo[sig.exogenous]
        out: _Model | Exception = _Model(sc, est, loop, loop.pack_params(), loop.pack_x0(), W, columns, loop.key, m)
    except Exception as exc:  # noqa: BLE001  (the point's failure: recorded by the caller with its type)
        out = exc
    return _remember(_CACHE, key, out)


def _base_key(base: Scenario) -> tuple:
    text = json.dumps(base.to_dict(file_hashes=base.base_dir is not None), sort_keys=True, default=repr)
    return (text, str(base.base_dir), tuple(loaded_plugins()), json.dumps(trust_settings(), sort_keys=True))


def batch_metrics(base: Scenario, points: Sequence[Mapping[str, Any]], methods: Sequence[str],
                  estimator: str | None = None, *, compiled: bool | None = None, check_dob: bool = True,
                  warnings: bool = False) -> list[list[Any]]:
    """The metrics of every point and method, computed once per distinct value (module docstring).

    Parameters
    ----------
    base : Scenario
        The scenario every point starts from (validated).
    points : sequence of mapping
        Dotted scenario values per point (derived axes already expanded:
        :func:`toolbox.core.axes.scenario_values`).
    methods : sequence of str
        Single-run methods.  A method that does not estimate theta runs without the scenario's estimator (as in
        the paper study and a sweep).
    estimator : str, optional
        The estimator of the methods that estimate theta; default the scenario's ``[method] estimator``.
    compiled : bool, optional
        As :func:`toolbox.simulate`.
    check_dob : bool
        The DOB's frozen-point stability warning, once per model (:func:`toolbox.run.single.prepare_run`).
    warnings : bool
        Also the run's warning codes (:mod:`toolbox.run.diagnostics`, as ``Result.warnings`` finds them), under
        the key ``"warnings"`` of each metrics dict: space-separated, '' for none.  Nothing is issued.

    Returns
    -------
    list of list
        Per point, per method: the metrics dict (``Result.metrics``, bit for bit), or the exception the point
        raised (a value the scenario refuses, an unstable loop, a run that diverged).
    """
    base_key = _base_key(base)
    base_dict = base.to_dict()   # the tables a point's signal values are set in, as with_values sets them
    out: list[list[Any]] = [[None] * len(methods) for _ in points]
    for start in range(0, len(points), POINTS_PER_BATCH):   # the signals made are held for one batch only
        _batch(base, base_key, base_dict, points, range(start, min(len(points), start + POINTS_PER_BATCH)),
               methods, estimator, compiled, check_dob, out, warnings)
    return out


def _batch(base: Scenario, base_key: tuple, base_dict: Mapping[str, Any], points: Sequence[Mapping[str, Any]],
           indices: range, methods: Sequence[str], estimator: str | None, compiled: bool | None, check_dob: bool,
           out: list[list[Any]], warn: bool = False) -> None:
    """:func:`batch_metrics` of the points ``indices``, into ``out``."""
    groups: dict[tuple, list[tuple[int, int, _Model, dict]]] = {}
    plain: list[tuple[int, int, _Model, dict]] = []
    made_signals: dict[tuple, Any] = {}
    for i in indices:
        signals, model = split_values(points[i])
        for j, name in enumerate(methods):
            prep = _prepare_model(base, base_key, base_dict, model, name, estimator, check_dob)
            if isinstance(prep, Exception):
                out[i][j] = prep
                continue
            if prep.columns is None or any(p not in prep.columns for p in signals):
                plain.append((i, j, prep, {k: v for s in signals.values() for k, v in s.items()}))
                continue
            made = {}
            for prefix, vals in signals.items():
                key = (prefix, json.dumps(sorted(vals.items()), default=repr), prep.sc.N, prep.sc.Ts,
                       str(prep.sc.base_dir))
                if key not in made_signals:
                    try:
                        sig = SIGNAL_TABLES[prefix].make(_signal_table(_table(base_dict, prefix), prefix, vals),
                                                         prep.sc)
                        made_signals[key] = np.zeros(prep.sc.N) if sig is None else sig
                    except Exception as exc:  # noqa: BLE001  (the point's failure, as the scenario raises it)
                        made_signals[key] = exc
                made[prefix] = made_signals[key]
            bad = [v for v in made.values() if isinstance(v, Exception)]
            if bad:
                out[i][j] = bad[0]
                continue
            groups.setdefault((prep.key, prep.sc.N), []).append((i, j, prep, made))
    for runs in groups.values():
        try:
            _run_group(runs, out, compiled, warn)
        except Exception:  # noqa: BLE001  (one run broke the batch: each alone, its own failure recorded)
            for run in runs:
                try:
                    _run_group([run], out, compiled, warn)
                except Exception as exc:  # noqa: BLE001
                    out[run[0]][run[1]] = exc
    for i, j, prep, vals in plain:
        out[i][j] = _plain(prep, vals, methods[j], compiled, warn)


def _plain(prep: _Model, values: Mapping[str, Any], method: str, compiled: bool | None, warn: bool) -> Any:
    """One point the plain way: its own scenario (the guard failed for its model)."""
    from .simulate import simulate  # (simulate sits above this module)

    try:
        sc = prep.sc.with_values(dict(values)) if values else prep.sc
        with _warnings.catch_warnings():   # recorded as codes (``warn``), not issued from a batch
            _warnings.simplefilter("ignore", RunWarning)
            res = simulate(sc, method, estimator=prep.est, compiled=compiled)
        return {**res.metrics, **({"warnings": codes_text(res.warnings)} if warn else {})}
    except Exception as exc:  # noqa: BLE001
        return exc


_SCRATCH = threading.local()


def _scratch(name: str, shape: tuple[int, ...]) -> np.ndarray:
    """A float64 buffer of ``shape`` kept per thread and name (fresh memory for every batch costs page faults of
    about a quarter of the loop's time: no result keeps a view of these)."""
    need = int(np.prod(shape))
    buf = getattr(_SCRATCH, name, None)
    if buf is None or buf.size < need:
        buf = np.empty(max(need, 1))
        setattr(_SCRATCH, name, buf)
    return buf[:need].reshape(shape)


class _Columns(Mapping):
    """The recorded signals of some runs of a batch, name -> (runs, N), each copied out of the batch's
    (R, N, nrec) output when first read: contiguous, so numpy reduces it at full speed (the same numbers)."""

    def __init__(self, OUT: np.ndarray, rec: Mapping[str, int], rows: np.ndarray, slot: str) -> None:
        self._out, self._rec, self._rows, self._got, self._slot = OUT, rec, rows, {}, slot

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._got:   # into a scratch array of its own (a fresh one per task: core.metrics._work)
            col = self._out[:, :, self._rec[name]]
            buf = _scratch(f"{self._slot}_{len(self._got)}", (self._rows.size, col.shape[1]))
            if self._rows.size == col.shape[0]:
                np.copyto(buf, col)
            else:
                np.take(col, self._rows, axis=0, out=buf)
            self._got[name] = buf
        return self._got[name]

    def __iter__(self):
        return iter(self._rec)

    def __len__(self) -> int:
        return len(self._rec)


def _own_metrics(block: Any) -> bool:
    cls = type(block)
    return cls.metrics is not Block.metrics or cls.metrics_batch is not Block.metrics_batch


def _run_group(runs: Sequence[tuple[int, int, _Model, dict]], out: list[list[Any]], compiled: bool | None,
               warn: bool = False) -> None:
    """The runs of one structure and length: packed, rolled in as few driver calls as memory allows, reduced."""
    first = runs[0][2]
    loop, N = first.loop, first.sc.N
    nw, nrec = first.W.shape[1], len(loop.record)
    per = max(1, BATCH_BYTES // max(1, 8 * N * (nw + loop.nx + nrec)))
    rec = {name: k for k, name in enumerate(loop.record)}
    for start in range(0, len(runs), per):
        part = runs[start:start + per]
        R = len(part)
        W, p = _scratch("W", (R, N, nw)), _scratch("p", (R, first.p.size))
        x0 = _scratch("x0", (R, loop.nx))
        for r, (_, _, prep, made) in enumerate(part):
            W[r] = prep.W
            for prefix, sig in made.items():
                W[r, :, prep.columns[prefix]] = sig[:, None]
            p[r], x0[r] = prep.p, prep.x0
        X, OUT = run_packed(loop, W, p, x0, compiled, X=_scratch("X", (R, N + 1, loop.nx)),
                            OUT=_scratch("OUT", (R, N, nrec)))
        # a run is finite if its sum is (any NaN or inf makes the sum so; an overflowing sum of finite values is
        # checked element by element), without a boolean of every sample
        finite = np.isfinite(np.add.reduce(OUT.reshape(R, -1), axis=1))
        for r in np.flatnonzero(~finite):
            finite[r] = bool(np.isfinite(OUT[r]).all())
        cols = _Columns(OUT, rec, np.arange(R), "all")
        metrics = tracking_metrics_batch(cols["e"], cols["u"], cols["u_ff"], first.sc.Ts)
        # the blocks' own metrics, reduced over the runs of one prepared model (one set of blocks) at a time
        by_model: dict[int, list[int]] = {}
        for r, (_, _, prep, _) in enumerate(part):
            if finite[r]:
                by_model.setdefault(id(prep), []).append(r)
        for rows in by_model.values():
            prep = part[rows[0]][2]
            signals = cols if len(rows) == R else _Columns(OUT, rec, np.asarray(rows), "some")   # one at a time
            for b in prep.loop.blocks:
                if _own_metrics(b):
                    for r, own in zip(rows, b.metrics_batch(signals, prep.sc)):
                        metrics[r].update(own)
            if warn:   # from the metrics and the peak of |u_ff| past the inverse's start-up, per run
                ctx = prep.context
                for r, peak in zip(rows, np.atleast_1d(startup_peaks(signals["u_ff"], ctx)).tolist()):
                    metrics[r]["warnings"] = codes_text(diagnose(metrics[r], ctx, peak))
        progress.tick(R)   # a study's count of runs (toolbox.core.progress.activity)
        for r, (i, j, prep, _) in enumerate(part):
            if finite[r]:
                out[i][j] = metrics[r]
                continue
            try:   # not finite: check_finite raises the error that names the first bad sample and signal
                check_finite({name: OUT[r, :, k] for name, k in rec.items()}, prep.sc.Ts)
            except SimulationError as exc:
                out[i][j] = exc
