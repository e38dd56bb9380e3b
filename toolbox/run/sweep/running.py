"""Running a sweep: its points in tasks, on this process, a local process pool that survives dead workers, or a
Dask cluster; the rows streamed to ``results.csv`` as tasks finish (:mod:`toolbox.run.sweep.results`), with
progress on stderr, under the output folder's lock (:mod:`toolbox.run.sweep.lock`).

What depends on a combination of axis values (the models and the loop's stability: a
:class:`~toolbox.errors.ModelError` such as ``UnstableModelError``) is checked once per distinct combination
(:mod:`toolbox.run.batch`): a point that fails it is a failed row, and the sweep goes on.  Methods that do not
estimate theta run without the scenario's estimator (as in the paper study), so their rows carry no
identification metrics.
"""

from __future__ import annotations

import csv
import functools
import itertools
import json
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ... import config
from ...assembly.assemble import declared_metrics
from ...assembly.methods import parse_method
from ...core import cache, jsonio
from ...core.axes import scenario_values
from ...core.procs import die_with_parent
from ...core.progress import Progress
from ...core.registry import load_plugins, loaded_plugins
from ...core.trust import apply as apply_trust
from ...core.trust import settings as trust_settings
from ...errors import ScenarioError
from ...scenario import Scenario
from ..batch import batch_metrics
from ..output import manifest
from .lock import SweepLock
from .results import (
    RESULTS_FILE,
    check_header,
    create_results,
    read_meta,
    read_results,
    repair_results,
    replace_file,
    write_parquet,
)
from .spec import Sweep

__all__ = ["MAX_RETRIES", "POINTS_PER_TASK", "FSYNC_SECONDS", "run_point", "run_points", "run_sweep"]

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
    sweep leaves no worker running: :func:`toolbox.core.procs.die_with_parent`), then ``_worker_setup`` of the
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
    worker's keyword settings (``_worker_setup``: ``plugins``, the plugin modules imported first, since a
    worker process starts with the built-in kinds only: :func:`toolbox.core.registry.load_plugins`).  The base
    scenario is read once per worker process and the runs go through :func:`toolbox.run.batch.batch_metrics`:
    each distinct model value is built and validated once, and the runs of one loop structure share driver
    calls, their metrics reduced over the batch (equal to the per-run path bit for bit).  A point the scenario
    refuses (a combination of values: an unstable loop), a run that raises, and a run reporting a metric its kinds
    do not declare (:func:`toolbox.assembly.assemble.declared_metrics`) are failed rows saying why."""
    _worker_setup(**settings)
    sc0 = _base_scenario(base, base_dir)
    values, rows, kept = [], [], []
    for index, point in points:
        try:   # a point whose derived axis refuses its value is a failed row, and the sweep goes on
            values.append(scenario_values(point))
            kept.append((index, point))
        except Exception as exc:  # noqa: BLE001  (recorded with its type and message)
            rows += _failed_rows([(index, point)], methods, f"{type(exc).__name__}: {exc}")
    results = batch_metrics(sc0, values, methods, estimator, warnings=True)
    for (index, point), vals, per_method in zip(kept, values, results):
        for name, metrics in zip(methods, per_method):
            if isinstance(metrics, Exception):
                rows += _failed_rows([(index, point)], [name], f"{type(metrics).__name__}: {metrics}")
                continue
            codes = metrics.pop("warnings")
            declared = _declared(name, vals, sc0, estimator)
            if not set(metrics) <= set(declared):
                rows += _failed_rows([(index, point)], [name], _undeclared_error(sorted(set(metrics) - set(declared))))
            else:
                rows.append({"point": index, "method": name, **point, **metrics, "status": "ok", "error": "",
                             "warnings": codes})
    order = {m: j for j, m in enumerate(methods)}
    return sorted(rows, key=lambda r: (r["point"], order[r["method"]]))


_BASES: dict[tuple[str, str | None], Scenario] = {}


def _base_scenario(base: dict, base_dir: str | None) -> Scenario:
    """The sweep's base scenario, read once per worker process (the tasks of one sweep share it; a few kept)."""
    key = (json.dumps(base, default=repr), base_dir)
    if key not in _BASES:
        if len(_BASES) >= 8:
            _BASES.pop(next(iter(_BASES)))
        _BASES[key] = Scenario.from_dict(base, base_dir=base_dir)
    return _BASES[key]


def _declared(method: str, values: Mapping[str, Any], sc0: Scenario, estimator: str | None) -> tuple[str, ...]:
    """The metrics a point's run may report (:func:`toolbox.assembly.assemble.declared_metrics`), with the
    estimator and plant kind the point's values give."""
    m = parse_method(method)
    est = None
    if m.kind.needs_estimator:
        est = estimator if estimator is not None else values.get("method.estimator", sc0.method.estimator)
    return declared_metrics(m, est, values.get("plant.kind", sc0.plant.kind))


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
    with SweepLock(out):
        return _run_sweep(sweep, out, workers, dask, resume, progress)


def _run_sweep(sweep: Sweep, out: Path, workers, dask, resume: bool, progress: bool) -> dict[str, Any]:
    meta_path, res_path = out / "sweep.json", out / RESULTS_FILE
    columns = _columns(sweep)
    if res_path.exists() and not resume:
        raise ScenarioError(f"{res_path} exists: pass --resume to continue it, or choose another --out")
    if resume and meta_path.exists():
        old = read_meta(meta_path)
        if old.get("spec_hash") != sweep.spec_hash:
            raise ScenarioError(f"--resume: {meta_path} holds another sweep (spec hash {old.get('spec_hash')} != "
                                f"{sweep.spec_hash}); expected the same spec")
    if resume and res_path.exists():
        check_header(res_path, columns)   # refused before anything is written
    try:
        first = [sweep.scenario(sweep.points[0])]
    except Exception:  # noqa: BLE001  (point 0 may fail a combination check: its rows will say so)
        first = [Scenario.from_dict(sweep.base, base_dir=sweep.base_dir)]
    meta = {"name": sweep.name, "spec": sweep.spec, "spec_hash": sweep.spec_hash, "axes": sweep.axes,
            "methods": list(sweep.methods), "n_points": len(sweep.points)}
    replace_file(meta_path, [(jsonio.dumps({**meta, "manifest": manifest(first)}, indent=2, default=str)
                               + "\n").encode("utf-8")])
    if resume:
        done = repair_results(res_path, sweep, columns)
    else:
        create_results(res_path, columns)
        done = np.zeros((len(sweep.points), len(sweep.methods)), dtype=bool)
    todo = np.flatnonzero(~done.all(axis=1))
    finished = len(sweep.points) - len(todo)
    bar = Progress(len(sweep.points), "sweep", unit="point", initial=finished) if progress else None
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
    write_parquet(out, rows)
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


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """End the surviving workers of a broken pool.  A worker SIGKILLed while it held the pool's call-queue lock
    (a worker takes it to read its next task) leaves the others blocked on that lock for ever, and the broken
    pool's manager thread, which waits for them, then holds up the end of the sweep (seen once tasks got short,
    a few ms each).  The pool keeps its processes in ``_processes`` (no public handle)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except (OSError, ValueError, AttributeError):   # gone already, or closed
            pass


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
        _kill_workers(pool)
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
