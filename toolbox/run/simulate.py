"""Run a scenario: assemble the blocks of the loop, roll it in CasADi, return a
:class:`~toolbox.run.simulate.Result`.

``simulate(scenario)`` runs the scenario's own method (``[method]``);
``simulate(scenario, "none")`` or :func:`simulate_methods` run others on the same
scenario.  Everything the loop needs is computed before the run as arrays (the
reference with its preview, theta_true, the disturbance, seeded noise); the horizon
loop itself is one call of a ``mapaccum`` Function.

Every public function here takes any method: one run of a single-run method is :mod:`toolbox.run.single`'s,
and an ILC method (``ilc:LAW``, ``FF+ilc``) goes to :func:`toolbox.run.trials.run_trials`, which runs its
trials with :mod:`toolbox.run.single` itself.  This module sits above both, so no import goes back up.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .. import config
from ..assembly.assemble import ESTIMATOR_RECORDED, RECORDED, build_loop, resolve_method
from ..assembly.methods import Method, parse_method
from ..assembly.validate import load_scenario, validate
from ..core import jsonio
from ..core.loop import compile_loops, run_loops
from ..core.metrics import tracking_metrics
from ..errors import SimulationError
from ..scenario import Scenario
from .diagnostics import emit
from .single import Result, check_finite, make_result, prepare_run
from .trials import run_trials

__all__ = ["RECORDED", "ESTIMATOR_RECORDED", "PendingRuns", "Result", "Run", "build_loop", "simulate",
           "simulate_many", "simulate_methods", "simulate_stream", "submit_many"]


def simulate(scenario: Scenario | str, method: str | Method | None = None, *, estimator: str | None = None,
             x0: Mapping[str, Any] | None = None, u_ilc: np.ndarray | None = None,
             compiled: bool | None = None) -> Result:
    """Simulate ``scenario`` (a Scenario, built-in name or .toml path) with ``method``.

    Parameters
    ----------
    scenario : Scenario or str
    method : str or Method, optional
        ``FF[:INVERSE][+dob]`` (:mod:`toolbox.assembly.methods`); default: the scenario's ``[method]``.
    estimator : str, optional
        seek | closed_form | qp | rls; default: the scenario's ``[method] estimator`` (maybe none).
    x0 : mapping, optional
        Initial values of named states, e.g. ``{"plant.lti": [...]}``; the rest start at rest.
    u_ilc : ndarray, optional
        A learned feedforward input added to u.  For an ILC method (``ilc:LAW``, ``FF+ilc``) the
        trials of :func:`toolbox.run.trials.run_trials` run and the last trial is returned, with the
        per-trial metrics in ``Result.trials``.
    compiled : bool, optional
        Run the rolled loop as generated C (cached on disk; the VM with a warning when no C
        compiler is found).  Default: ``toolbox.config.defaults["compiled"]`` (``VPMFF_COMPILED=1``).

    Raises
    ------
    SimulationError
        A signal became NaN or infinite (the message names the first sample and signal).

    Warns
    -----
    BoundWarning, RingingWarning, TrackingLossWarning
        What the finished run's metrics say is wrong with it (``Result.warnings``, :mod:`toolbox.run.diagnostics`):
        theta_hat at a bound, a ringing inverse, a lost reference.
    """
    prepared = _prepare(scenario, method, estimator, u_ilc)
    if isinstance(prepared, Result):
        emit(prepared.warnings)
        return prepared
    sc, m, est, loop = prepared
    result = make_result(sc, m, est, loop, loop.run(sc.N, x0, compiled))
    emit(result.warnings)
    return result


def simulate_stream(scenario: Scenario | str, method: str | Method | None = None, directory=None, *,
                    estimator: str | None = None, chunk: int = 100_000, compiled: bool | None = None
                    ) -> dict[str, Any]:
    """A long run streamed to ``directory`` in chunks (:meth:`toolbox.core.loop.Loop.run_stream`): every recorded
    signal as ``<name>.npy``, the metrics and the final state in ``run.json``, no trajectory held in memory (a
    10^7-sample run: tests/test_memory.py).  Returns ``{"signals": memory maps, "metrics", "final_state",
    "directory"}``; the numbers equal :func:`simulate`'s bit for bit.

    Raises
    ------
    SimulationError
        A signal became NaN or infinite (checked on the written signals).
    """
    from pathlib import Path

    if directory is None:
        raise ValueError("simulate_stream: directory (where the signals go) is required")
    prepared = _prepare(scenario, method, estimator, how="stream", chunk=chunk)
    if isinstance(prepared, Result):
        raise SimulationError("simulate_stream: an ILC method learns over trials; stream its last trial with "
                              "simulate() instead")
    sc, m, est, loop = prepared
    signals, x_end, finite = loop.run_stream(sc.N, directory, chunk=chunk, compiled=compiled)
    if not finite:   # find and name the first bad sample (reads the files; only when there is one)
        check_finite(signals, sc.Ts)
    metrics = tracking_metrics(signals, sc.Ts)
    for b in loop.blocks:
        metrics.update(b.metrics(signals, sc))
    Path(directory, "run.json").write_text(jsonio.dumps(
        {"scenario": sc.name, "method": m.name, "estimator": est, "N": sc.N, "chunk": chunk, "metrics": metrics,
         "final_state": {k: x_end[sl].tolist() for k, sl in loop.state_index.items()}}, indent=2) + "\n")
    return {"signals": signals, "metrics": metrics, "final_state": x_end, "directory": Path(directory)}


def _prepare(scenario, method, estimator, u_ilc=None, how="simulate", chunk=100_000):
    """What simulate() does before the run: the loop to roll (:func:`toolbox.run.single.prepare_run`), or the
    Result of an ILC method, whose trials :func:`toolbox.run.trials.run_trials` runs (the last trial, with the
    per-trial metrics in ``Result.trials``).  The scenario is read and validated once
    (:func:`toolbox.assembly.validate.validate`), and for the method."""
    sc = load_scenario(scenario)
    m = resolve_method(sc, method)
    validate(sc, [m])
    if m.ilc is not None:
        ilc = run_trials(sc, m)
        return replace(ilc.last, method=m, trials=ilc.metrics)
    return prepare_run(sc, m, estimator, u_ilc, how, chunk)


@dataclass(frozen=True)
class Run:
    """One run of :func:`simulate_many`: the arguments of :func:`simulate` (a scenario, built-in name or file),
    and ``values``, dotted keys set on it (:meth:`Scenario.with_values`) where the run is prepared, so that a
    worker builds the variant instead of receiving it (runs naming the same scenario and values share one)."""

    scenario: Any
    method: str | Method | None = None
    estimator: str | None = None
    values: Mapping[str, Any] | None = None


#: Runs prepared and rolled together by :func:`simulate_many` (their signals are held until ``reduce``): 16 runs
#: as fast per run as 64 in steady state, with a quarter of the memory (~3 MB of states and signals a run).
MANY_CHUNK = 16


def simulate_many(runs: Iterable[Run | tuple], *, reduce: Callable[[Result], Any] | None = None, workers: int = 1,
                  group: Callable[[Run], Hashable] | None = None, compiled: bool | None = None) -> list[Any]:
    """Many :func:`simulate` calls, with the runs of equal loop structure rolled by one call of the compiled driver.

    Parameters
    ----------
    runs : iterable of Run or (scenario, method, estimator) tuples
        The returned list is in this order.
    reduce : callable, optional
        Applied to each Result where it was computed (in the worker), so that only what it returns is kept
        and sent back, e.g. a function returning ``r.metrics["rms_e"]`` (module-level when ``workers > 1``).
        Default: the Results themselves.
    workers : int
        Processes (``fork`` where the platform has it, so workers inherit what is imported and built);
        1: this process.  The runs of one ``group`` stay in one worker (so a structure compiles once), and
        the groups go to the least loaded worker, largest first.
    group : callable, optional
        Run -> a hashable, equal for runs of one loop structure; default: (method, estimator) as written.
    compiled : bool, optional
        As :func:`simulate`.

    Returns
    -------
    list
        Per run, ``reduce(result)`` (or the Result), or the :class:`~toolbox.errors.SimulationError` the run
        raised (a diverged run does not stop the others).  Every entry equals what :func:`simulate` gives,
        bit for bit (tests/test_loop.py).
    """
    return submit_many(runs, reduce=reduce, workers=workers, group=group, compiled=compiled).result()


class PendingRuns:
    """Runs of :func:`submit_many` under way in worker processes; :meth:`~PendingRuns.result` waits for them."""

    def __init__(self, n: int, parts=None, futures=None, pool=None, done: list | None = None) -> None:
        self._n, self._parts, self._futures, self._pool, self._done = n, parts, futures, pool, done

    def result(self) -> list[Any]:
        """The list :func:`simulate_many` returns (waits for the workers, then shuts them down)."""
        if self._done is None:
            out: list[Any] = [None] * self._n
            try:
                for p, f in zip(self._parts, self._futures):
                    for i, x in zip(p, f.result()):
                        out[i] = x
            finally:
                self._pool.shutdown()
            self._done = out
        return self._done


def submit_many(runs: Iterable[Run | tuple], *, reduce: Callable[[Result], Any] | None = None, workers: int = 1,
                group: Callable[[Run], Hashable] | None = None, compiled: bool | None = None) -> PendingRuns:
    """:func:`simulate_many` without waiting: with ``workers > 1`` the runs go to worker processes at once and
    this process may go on with other work (the paper study runs its table while the verdict runs); with
    ``workers = 1`` they run here, now."""
    jobs = [r if isinstance(r, Run) else Run(*r) for r in runs]
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"simulate_many: workers = {workers!r}; expected an integer >= 1")
    key = group or _default_group
    if workers == 1 or len(jobs) < 2:
        return PendingRuns(len(jobs), done=_simulate_part(jobs, reduce, compiled, key))
    groups: dict[Hashable, list[int]] = {}
    for i, job in enumerate(jobs):
        groups.setdefault(key(job), []).append(i)
    load, parts = [0] * workers, [[] for _ in range(workers)]
    for idx in sorted(groups.values(), key=len, reverse=True):
        w = load.index(min(load))
        parts[w].extend(idx)
        load[w] += len(idx)
    parts = [sorted(p) for p in parts if p]
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods and os.name == "posix" else "spawn")
    pool = ProcessPoolExecutor(len(parts), mp_context=ctx)
    futures = [pool.submit(_simulate_part, [jobs[i] for i in p], reduce, compiled, key) for p in parts]
    return PendingRuns(len(jobs), parts, futures, pool)


def _default_group(run: Run) -> tuple:
    return str(run.method), run.estimator


def _simulate_part(jobs: Sequence[Run], reduce, compiled, group=_default_group) -> list[Any]:
    out: list[Any] = []
    variants: dict[tuple, Any] = {}   # (scenario, values) -> the Scenario, built once here

    def scenario_of(job: Run):
        if not job.values:
            return job.scenario
        key = (job.scenario if isinstance(job.scenario, str) else id(job.scenario), repr(sorted(job.values.items())))
        if key not in variants:
            variants[key] = load_scenario(job.scenario).with_values(job.values)
        return variants[key]

    if len(jobs) > MANY_CHUNK and (config.compiled_default() if compiled is None else compiled):
        # one run of each group first, so that their structures compile together (toolbox.core.loop.compile_loops:
        # one compiler process per core, several structures a unit) instead of a chunk at a time
        firsts = {}
        for job in jobs:
            firsts.setdefault(group(job), job)
        loops = []
        for job in firsts.values():
            try:
                prepared = _prepare(scenario_of(job), job.method, job.estimator)
            except SimulationError:
                continue
            if not isinstance(prepared, Result):
                loops.append(prepared[3])
        compile_loops(loops)
    for start in range(0, len(jobs), MANY_CHUNK):
        chunk = jobs[start:start + MANY_CHUNK]
        done: list[Any] = [None] * len(chunk)
        todo = []
        for i, job in enumerate(chunk):
            try:
                prepared = _prepare(scenario_of(job), job.method, job.estimator)
            except SimulationError as exc:
                done[i] = exc
                continue
            if isinstance(prepared, Result):
                done[i] = reduce(prepared) if reduce is not None else prepared
            else:
                todo.append((i, prepared))
        raws = run_loops([p[3] for _, p in todo], [p[0].N for _, p in todo], compiled=compiled)
        for (i, (sc, m, est, loop)), raw in zip(todo, raws):
            try:
                res = make_result(sc, m, est, loop, raw)
            except SimulationError as exc:
                done[i] = exc
                continue
            done[i] = reduce(res) if reduce is not None else res
        out.extend(done)
    return out


def simulate_methods(scenario: Scenario | str, methods: Iterable[str | Method],
                     estimator: str | None = None) -> dict[str, Result]:
    """Run several methods on one scenario; keys are the method names as written."""
    sc = load_scenario(scenario)
    out: dict[str, Result] = {}
    for m in methods:
        mm = m if isinstance(m, Method) else parse_method(m)
        out[mm.name] = simulate(sc, mm, estimator=estimator)
    return out
