"""Batch sweeps: a base scenario, axes over any scenario key, a list of methods; run on local processes or
a Dask cluster, streamed to one tidy, resumable table.

A sweep spec (TOML)::

    base = "fig5b"                         # a built-in name or a scenario .toml (relative to the spec)
    methods = ["fixed", "fixed+dob", "vpm+dob"]
    estimator = "seek"                     # optional: for the methods that estimate theta
    [axes]
    "plant.theta.amplitude" = [0.0, 0.1, 0.2, 0.3]                              # a grid
    "plant.theta.omega" = { random = "loguniform", low = 0.1, high = 10.0, n = 25, seed = 1 }

The runs are the Cartesian product of the axes (a random axis contributes its n seeded samples).
An axis is a dotted scenario key, or one of the *derived* axes of :data:`DERIVED` (declared here,
never guessed): ``bounds_width = w`` sets ``method.bounds = [1 - w/2, 1 + w/2]``.  Every run's
scenario is built and validated before anything runs, so a bad key or value fails at once.
Methods that do not estimate theta run without the scenario's estimator (as in the paper study),
so their rows carry no identification metrics.

Output, in ``--out DIR``: ``sweep.json`` (the spec, its hash, the expanded points, versions) and
``results.csv``, one row per run and method: ``point``, ``method``, the axis values, then every
metric.  Rows are appended and flushed as runs finish; an interrupted sweep keeps every finished
row, and ``--resume`` runs only the missing points (refusing a spec that changed).
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import sys
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError, ScenarioFileNotFoundError, ScenarioKeyError, ScenarioTypeError
from .methods import parse_method
from .metrics import METRIC_KEYS, THETA_METRIC_KEYS
from .output import manifest
from .registry import load_plugins, loaded_plugins
from .scenario import Scenario, builtin_scenario_names, load_scenario, read_toml
from .schema import check_int, check_number, check_string, check_table
from .simulate import Run, simulate_many

__all__ = ["DERIVED", "Sweep", "load_sweep", "run_sweep", "read_results", "read_sweep", "plot_sweep",
           "BUILTIN_SWEEPS"]

#: Derived axes: name -> (function of the value giving scenario values, description).
DERIVED: dict[str, tuple[Callable[[float], dict[str, Any]], str]] = {
    "bounds_width": (lambda w: {"method.bounds": [1.0 - w / 2.0, 1.0 + w / 2.0]},
                     "theta bounds [1 - w/2, 1 + w/2]"),
    "q_cutoff_hz": (lambda f: {"method.q_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": f}},
                    "Q of (22) as a 2nd-order Butterworth with this cutoff [Hz] (the paper's (44) is 62.5 Hz)"),
    "q_d_cutoff_hz": (lambda f: {"method.q_d_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": f}},
                      "Q_d of the DOB as a 2nd-order Butterworth with this cutoff [Hz]"),
}
RANDOM_KINDS = ("uniform", "loguniform")
_SPEC_KEYS = ("base", "methods", "estimator", "axes", "name", "description")
#: Built-in sweeps shipped as package data (toolbox/sweeps/*.toml: copy one to start your own).
BUILTIN_SWEEPS = ("theta_map", "disturbance_bounds_map")
_COLUMNS_FIXED = ("point", "method")


def _axis_values(key: str, spec: Any) -> list[Any]:
    where = f"axes.{key!r}"
    if isinstance(spec, Mapping):
        allowed = ("random", "low", "high", "n", "seed")
        check_table(spec, where, allowed, required=allowed)
        kind = check_string(spec["random"], f"{where}.random", RANDOM_KINDS)
        lo, hi = check_number(spec["low"], f"{where}.low"), check_number(spec["high"], f"{where}.high")
        n, seed = check_int(spec["n"], f"{where}.n", minimum=1), check_int(spec["seed"], f"{where}.seed", minimum=0)
        if not lo < hi:
            raise ScenarioError(f"{where}: low = {spec['low']!r} must be < high = {spec['high']!r}")
        if kind == "loguniform" and lo <= 0:
            raise ScenarioError(f"{where}: a loguniform axis needs low > 0, got {spec['low']!r}")
        rng = np.random.default_rng(seed)
        vals = rng.uniform(lo, hi, n) if kind == "uniform" else np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        return [float(v) for v in vals]
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise ScenarioTypeError(f"{where}: expected at least one value")
        return list(spec)
    raise ScenarioTypeError(f"{where}: expected a list of values or a random table, got {spec!r}")


def _scenario_values(point: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, val in point.items():
        if key in DERIVED:
            out.update(DERIVED[key][0](val))
        else:
            out[key] = val
    return out


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scenario (as a dict), methods, axes and the expanded points."""

    name: str
    base: dict
    base_dir: str | None
    methods: tuple[str, ...]
    estimator: str | None
    axes: dict
    points: tuple[dict, ...]
    spec: dict

    @property
    def spec_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.spec, sort_keys=True, default=str).encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any], base_dir: str | Path | None = None, name: str = "sweep") -> Sweep:
        check_table(spec, "sweep", _SPEC_KEYS, required=("base", "methods", "axes"))
        base_ref = spec["base"]
        sc = load_scenario(base_ref, base_dir or ".", "sweep.base")
        builtin = base_ref in builtin_scenario_names()
        base = sc.to_dict() if builtin else sc.to_dict(resolve_files=True)
        bdir = None if builtin else str((Path(base_dir or ".") / base_ref).parent.resolve())
        methods = spec["methods"]
        if isinstance(methods, str) or not isinstance(methods, (list, tuple)) or not methods:
            raise ScenarioTypeError(f"sweep.methods: expected a non-empty list of method names, got {methods!r}")
        for m in methods:
            if parse_method(m).ilc is not None:
                raise ScenarioError(f"sweep.methods: {m!r} learns over trials; sweeps run single-run methods")
        est = spec.get("estimator")
        axes_spec = spec["axes"]
        if not isinstance(axes_spec, Mapping) or not axes_spec:
            raise ScenarioTypeError("sweep.axes: expected a table with at least one axis")
        axes = {k: _axis_values(k, v) for k, v in axes_spec.items()}
        keys = list(axes)
        points = tuple(dict(zip(keys, combo)) for combo in itertools.product(*(axes[k] for k in keys)))
        sweep = cls(name=str(spec.get("name", name)), base=base, base_dir=bdir, methods=tuple(methods), estimator=est,
                    axes=axes, points=points, spec=dict(spec))
        # build every run's scenario now: a bad key or value fails before anything runs (an unknown key
        # is refused by the scenario schema, naming it)
        base_sc = Scenario.from_dict(base, base_dir=bdir)
        for i, p in enumerate(points):
            try:
                base_sc.with_values(_scenario_values(p))
            except ScenarioError as exc:
                raise type(exc)(f"sweep point {i} {p}: {exc}") from None
        return sweep

    def scenario(self, point: Mapping[str, Any]):
        return Scenario.from_dict(self.base, base_dir=self.base_dir).with_values(_scenario_values(point))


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


# ---------------------------------------------------------------------------- running
#: The columns every row ends with: ``status`` ``ok`` | ``failed`` and the ``error`` of a failed run.
STATUS_COLUMNS = ("status", "error")
#: Times a task whose worker died is run again before its runs are recorded as failed.
MAX_RETRIES = 3


def _columns(sweep: Sweep) -> list[str]:
    return [*_COLUMNS_FIXED, *sweep.axes, *METRIC_KEYS, *THETA_METRIC_KEYS, *STATUS_COLUMNS]


def _failed_rows(points: Sequence[tuple[int, dict]], methods: Sequence[str], error: str) -> list[dict[str, Any]]:
    one_line = " ".join(str(error).split())[:300]
    return [{"point": i, "method": m, **pt, "status": "failed", "error": one_line} for i, pt in points for m in methods]


def run_point(base: dict, base_dir: str | None, point: dict, methods: Sequence[str], estimator: str | None,
              index: int, plugins: Sequence[str] = ()) -> list[dict[str, Any]]:
    """One sweep point, every method: the rows of results.csv (:func:`run_points` of one point)."""
    return run_points(base, base_dir, [(index, point)], methods, estimator, plugins)


def run_points(base: dict, base_dir: str | None, points: Sequence[tuple[int, dict]], methods: Sequence[str],
               estimator: str | None, plugins: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Sweep points (index, values), every method: the rows of results.csv, point by point.

    A top-level function, so that local process pools and Dask workers can run it; ``plugins`` are imported
    first (a worker process starts with the built-in kinds only: :func:`toolbox.registry.load_plugins`).
    The base scenario is validated once per call and the runs go through :func:`toolbox.simulate_many`, so
    the runs of one loop structure (every point of a method: the axes change data) share driver calls."""
    load_plugins(plugins)
    sc0 = Scenario.from_dict(base, base_dir=base_dir)
    runs, keys, rows = [], [], []
    for index, point in points:
        try:   # a point the scenario refuses (an unstable loop, a bad value) is a failed row, and the sweep goes on
            sc = sc0.with_values(_scenario_values(point))
            planned = []
            for name in methods:
                m = parse_method(name)
                estimates = m.kind.needs_estimator
                s = sc if estimates else sc.with_values({"method.estimator": None})
                planned.append((Run(s, m, estimator if estimates else None), (index, name, point)))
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
    for (index, name, point), metrics in zip(keys, results):
        if isinstance(metrics, Exception):
            rows += _failed_rows([(index, point)], [name], f"{type(metrics).__name__}: {metrics}")
        else:
            rows.append({"point": index, "method": name, **point, **metrics, "status": "ok", "error": ""})
    return sorted(rows, key=lambda r: (r["point"], list(methods).index(r["method"])))


def _metrics(res) -> dict[str, float]:
    return res.metrics


#: Points per task of a sweep: enough to batch the runs of one structure, few enough that every worker
#: gets several tasks and that a killed sweep loses little (at most this many points per worker).
POINTS_PER_TASK = 16
#: Seconds between fsync() of results.csv (every row is flushed to the OS when its task ends).
FSYNC_SECONDS = 1.0


def read_sweep(out: str | Path):
    """A sweep's finished rows as a typed ``pandas.DataFrame``: ``point`` int64, ``method`` string, the axes
    and the metrics float64 (NaN where a metric does not apply).  Reads ``results.parquet`` when the sweep wrote
    it (pyarrow installed), else ``results.csv`` (a cut last line dropped, as ``--resume`` does).  Needs pandas
    (``pip install 'vpmff-toolbox[data]'``)."""
    from .simulate import _pandas

    pd = _pandas()
    out = Path(out)
    parquet, csv_path = out / "results.parquet", out / "results.csv"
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
        else:
            frame[col] = pd.to_numeric(frame[col].replace("", float("nan")), errors="coerce").astype("float64")
    return frame


def _write_parquet(out: Path) -> Path | None:
    """``results.parquet`` beside ``results.csv`` (the typed table of :func:`read_sweep`), where pandas and pyarrow
    are installed; the CSV stays the streamed, resumable record."""
    try:
        import pandas as pd
        import pyarrow  # noqa: F401
    except ImportError:
        return None
    path = out / "results.parquet"
    partial = path.with_suffix(".parquet.tmp")
    _typed_frame(pd, read_results(out)).to_parquet(partial, index=False)
    os.replace(partial, path)
    return path


def read_results(out: str | Path) -> list[dict[str, Any]]:
    """The finished rows of ``results.csv``: a last line without its newline (cut by a kill, a power loss or a
    full disk, even inside its last number) is dropped, as is a row of the wrong cell count."""
    path = Path(out) / "results.csv"
    if not path.is_file():
        return []
    rows = []
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):   # cut mid-write (power loss, disk full, kill): not a finished row,
        lines = lines[:-1]                        # even where the cut fell inside the last number
    reader = csv.reader(lines)
    try:
        header = next(reader)
    except StopIteration:
        return []
    for cells in reader:
        if len(cells) != len(header):
            continue
        row = {}
        for k, v in zip(header, cells):
            try:
                row[k] = float(v) if k not in ("method", "status", "error") else v
            except ValueError:
                row[k] = v
        row["point"] = int(row["point"])
        rows.append(row)
    return rows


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


def run_sweep(sweep: Sweep, out: str | Path, workers: int | None = None, dask: str | None = None,
              resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Run ``sweep`` into ``out``; returns counts and the runs per second of this call.

    ``workers``: local processes (default: all cores; 1 runs in this process).  ``dask``: the
    address of a dask.distributed scheduler (``tcp://host:port``) instead.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta_path, res_path = out / "sweep.json", out / "results.csv"
    with _SweepLock(out):
        return _run_sweep(sweep, out, meta_path, res_path, workers, dask, resume, progress)


def _run_sweep(sweep, out, meta_path, res_path, workers, dask, resume, progress) -> dict[str, Any]:
    meta = {"name": sweep.name, "spec": sweep.spec, "spec_hash": sweep.spec_hash, "axes": sweep.axes,
            "methods": list(sweep.methods), "n_points": len(sweep.points)}
    if res_path.exists() and not resume:
        raise ScenarioError(f"{res_path} exists: pass --resume to continue it, or choose another --out")
    if resume and meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old.get("spec_hash") != sweep.spec_hash:
            raise ScenarioError(f"--resume: {meta_path} holds another sweep (spec hash {old.get('spec_hash')} != "
                                f"{sweep.spec_hash}); expected the same spec")
    meta_path.write_text(json.dumps({**meta, "manifest": manifest([sweep.scenario(sweep.points[0])])}, indent=2,
                                    default=str) + "\n")
    done_rows = [r for r in read_results(out) if r.get("status", "ok") in ("ok", "")] if resume else []
    by_point: dict[int, set] = {}
    for r in done_rows:   # failed rows are run again on --resume
        by_point.setdefault(r["point"], set()).add(r["method"])
    finished = {p for p, ms in by_point.items() if ms >= set(sweep.methods)}
    todo = [i for i in range(len(sweep.points)) if i not in finished]
    columns = _columns(sweep)
    # rewrite the kept rows (drops a partial line and half-finished points), then append
    with open(res_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, restval="")
        w.writeheader()
        w.writerows([r for r in done_rows if r["point"] in finished])
    bar = _Progress(len(sweep.points), len(finished)) if progress else None
    t0 = time.perf_counter()
    plugins = loaded_plugins()  # the workers register the same kinds before they run
    n_workers = 1 if dask is None and (workers or os.cpu_count() or 1) <= 1 else (workers or os.cpu_count() or 2)
    per_task = max(1, min(POINTS_PER_TASK, -(-len(todo) // (4 * n_workers))))
    args = [(sweep.base, sweep.base_dir, [(i, sweep.points[i]) for i in todo[s:s + per_task]], sweep.methods,
             sweep.estimator, plugins) for s in range(0, len(todo), per_task)]
    with open(res_path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, restval="")
        synced = [time.perf_counter()]

        def emit(rows):
            writer.writerows(rows)
            fh.flush()
            if time.perf_counter() - synced[0] >= FSYNC_SECONDS:
                os.fsync(fh.fileno())
                synced[0] = time.perf_counter()
            if bar:
                for _ in {r["point"] for r in rows}:
                    bar.update()

        if dask:
            from dask.distributed import Client
            from dask.distributed import as_completed as dask_completed

            with Client(dask) as client:
                futures = {client.submit(run_points, *a, pure=False): a for a in args}
                for fut in dask_completed(list(futures)):
                    try:   # a lost worker's tasks the scheduler runs again by itself (up to its allowed failures)
                        emit(fut.result())
                    except Exception as exc:  # noqa: BLE001  (KilledWorker and the like: recorded, the sweep goes on)
                        a = futures[fut]
                        emit(_failed_rows(a[2], a[3], f"{type(exc).__name__}: {exc}"))
        elif n_workers <= 1:
            for a in args:
                emit(run_points(*a))
        else:
            _run_pool(args, n_workers, emit)
        fh.flush()
        os.fsync(fh.fileno())
    if bar:
        bar.close()
    elapsed = time.perf_counter() - t0
    _write_parquet(out)
    failed = sum(1 for r in read_results(out) if r.get("status") == "failed")
    return {"points": len(sweep.points), "ran": len(todo), "kept": len(finished), "seconds": elapsed,
            "runs_per_second": len(todo) / elapsed if elapsed > 0 and todo else float("nan"), "failed": failed}


def _run_pool(args: list[tuple], n_workers: int, emit: Callable[[list], None]) -> None:
    """The tasks on a local process pool that survives dead workers.

    A worker killed (SIGKILL, out of memory) breaks the whole pool: every pending future fails.  So at most
    2 x ``n_workers`` tasks are in flight; when the pool breaks, each of them is charged one retry and submitted
    again to a new pool, and a task charged more than :data:`MAX_RETRIES` times has its runs recorded as failed
    rows (a run that kills its worker every time stops being retried; the sweep goes on)."""
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    pending = deque(range(len(args)))
    retries: dict[int, int] = {}
    pool = ProcessPoolExecutor(max_workers=n_workers)
    in_flight: dict[Any, int] = {}
    try:
        while pending or in_flight:
            while pending and len(in_flight) < 2 * n_workers:
                i = pending.popleft()
                in_flight[pool.submit(run_points, *args[i])] = i
            done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                i = in_flight.pop(fut)
                try:
                    emit(fut.result())
                except BrokenProcessPool:
                    broken = True
                    retries[i] = retries.get(i, 0) + 1
                    if retries[i] > MAX_RETRIES:
                        emit(_failed_rows(args[i][2], args[i][3], f"the worker died {retries[i]} times running these "
                                                                   "points (killed or out of memory)"))
                    else:
                        pending.appendleft(i)
            if broken:   # the others in flight fail too: charge them, then start a new pool
                for fut in list(in_flight):
                    i = in_flight.pop(fut)
                    retries[i] = retries.get(i, 0) + 1
                    pending.appendleft(i)
                print("sweep: a worker process died (killed or out of memory); its tasks run again on a new pool "
                      f"(at most {MAX_RETRIES} times each)", file=sys.stderr)
                pool.shutdown(wait=False, cancel_futures=True)
                pool = ProcessPoolExecutor(max_workers=n_workers)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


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
