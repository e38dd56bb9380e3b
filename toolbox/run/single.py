"""One run of a single-run method (every method but the ILC ones, which learn over trials): the loop assembled,
checked, rolled, and its :class:`~toolbox.run.simulate.Result`.

This is the machinery :mod:`toolbox.run.trials` runs each trial with and :mod:`toolbox.run.simulate` builds on;
``simulate()`` sits above both, so that it can hand an ILC method (``ilc:LAW``, ``FF+ilc``) to the trials and
run any other one here, with no import going back up.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..analysis.frequency import check_dob_stability
from ..assembly.assemble import build_loop, resolve_estimator, resolve_method
from ..assembly.methods import Method
from ..assembly.validate import load_scenario, validate
from ..core import memory, progress
from ..core.loop import Loop, RawRun
from ..core.metrics import tracking_metrics
from ..errors import MethodError, SimulationError
from ..scenario import Scenario

__all__ = ["Result", "check_finite", "import_pandas", "prepare_run", "make_result", "simulate_single"]


@dataclass(frozen=True)
class Result:
    """One run: the time grid, every recorded signal by name, the state trajectory and the metrics."""

    scenario: Scenario
    method: Method
    estimator: str | None
    t: np.ndarray = field(repr=False)
    signals: Mapping[str, np.ndarray] = field(repr=False)
    loop: Loop = field(repr=False)
    states: np.ndarray = field(repr=False)
    trials: list | None = field(default=None, repr=False)   # ILC: per-trial metrics

    def __getattr__(self, name: str) -> np.ndarray:
        signals = self.__dict__.get("signals", {})
        if name in signals:
            return signals[name]
        raise AttributeError(f"Result has no attribute or signal {name!r}; signals: {', '.join(signals)}")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def state(self, name: str) -> np.ndarray:
        """Trajectory of a named state (``"plant.lti"``, ``"feedforward.x"``...), shape (N + 1, size)."""
        idx = self.loop.state_index
        if name not in idx:
            raise KeyError(f"unknown state {name!r}; known: {', '.join(idx)}")
        return self.states[:, idx[name]]

    @property
    def name(self) -> str:
        """The method name as written (the key in metrics.json)."""
        return self.method.name

    def to_timeresponse(self):
        """The run as a ``control.TimeResponseData`` on its N sample times (python-control's ``.plot()``,
        ``.to_pandas()``): outputs y and e, inputs u, u_ff and u_d (zero without a DOB), and the named states
        at the N samples (x(0) .. x(N-1): the trajectory's last row, x(N), is dropped, as python-control pairs a
        state with each time), labelled ``block.state[i]``; one trace (arrays signal x trace x time), labelled
        by the method."""
        import control

        N = len(self.t)
        zeros = np.zeros(N)
        inputs = [self.signals.get(k, zeros) for k in ("u", "u_ff", "u_d")]
        labels = []
        for name, sl in self.loop.state_index.items():
            n = sl.stop - sl.start
            labels += [name] if n == 1 else [f"{name}[{i}]" for i in range(n)]
        states = np.asarray(self.states[:N]).T[:, None, :]
        # one trace (python-control's multi-trace layout: signal x trace x time), labelled by the method
        return control.TimeResponseData(
            self.t, np.vstack([self.signals["y"], self.signals["e"]])[:, None, :],
            states=states if states.size else None, inputs=np.vstack(inputs)[:, None, :],
            output_labels=["y", "e"], input_labels=["u", "u_ff", "u_d"], state_labels=labels or None,
            title=f"{self.scenario.name}: {self.name}", sysname=self.scenario.name, multi_trace=True,
            trace_labels=[self.name], trace_types=["forced"], issiso=False)

    def to_pandas(self):
        """Every recorded signal as a column of a ``pandas.DataFrame`` (float64), indexed by the time ``t``
        [s].  Needs pandas (``pip install 'vpmff-toolbox[data]'``)."""
        pd = import_pandas()
        frame = pd.DataFrame({k: np.asarray(v, dtype=float) for k, v in self.signals.items()},
                             index=pd.Index(np.asarray(self.t, dtype=float), name="t"))
        frame.attrs.update({"scenario": self.scenario.name, "method": self.name, "Ts": self.scenario.Ts})
        return frame

    @functools.cached_property
    def warnings(self) -> tuple:
        """What the run's metrics say is wrong with it (:mod:`toolbox.run.diagnostics`): a tuple of
        :class:`~toolbox.run.diagnostics.Finding` (code, message), empty for a clean run.  ``simulate`` issues each
        as a warning of its class (:class:`~toolbox.errors.BoundWarning`, ...); ``metrics.json`` records them."""
        from .diagnostics import diagnose

        ctx, peak = self._diagnosis
        return diagnose(self.metrics, ctx, peak, self.signals)

    @functools.cached_property
    def warning_measures(self) -> dict[str, float]:
        """What each warning's check compared with its threshold (:func:`toolbox.run.diagnostics.measures`)."""
        from .diagnostics import measures

        ctx, peak = self._diagnosis
        return measures(self.metrics, ctx, peak)

    @functools.cached_property
    def _diagnosis(self) -> tuple:
        """The run's :class:`~toolbox.run.diagnostics.RunContext` and its peak of ``|u_ff|`` past the start-up."""
        from .diagnostics import run_context, startup_peaks

        ctx = run_context(self.scenario, self.method, self.loop)
        return ctx, startup_peaks(self.signals["u_ff"], ctx)

    @functools.cached_property
    def metrics(self) -> dict[str, float]:
        """Tracking metrics, then every block's own (an estimator's identification metrics, the
        multi-parameter VPM's diagnostics); computed once per result."""
        out = tracking_metrics(self.signals, self.scenario.Ts)
        for b in self.loop.blocks:
            out.update(b.metrics(self.signals, self.scenario))
        return out


def import_pandas():
    """pandas, or an ImportError saying how to install it (an optional dependency: ``Result.to_pandas`` and
    :func:`toolbox.run.sweep.read_sweep` need it, nothing else does).

    Returns
    -------
    module
        The ``pandas`` module.
    """
    try:
        import pandas
    except ImportError:
        raise ImportError("pandas is not installed: pip install 'vpmff-toolbox[data]' (pandas and pyarrow)") from None
    return pandas


def check_finite(signals: Mapping[str, np.ndarray], Ts: float) -> None:
    """Refuse a run whose signals are not all finite, naming the first bad sample.

    Raises
    ------
    SimulationError
        A signal became NaN or infinite (the message names the earliest sample k, its time and the signal).
    """
    if all(np.isfinite(v).all() for v in signals.values()):
        return
    first = None
    for name, v in signals.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name, v[bad[0]])
    if first is not None:
        k, name, val = first
        raise SimulationError(
            f"signal {name!r} became {val} at sample k = {k} (t = {k * Ts:.6g} s); the run is unstable or "
            "ill-posed and no result is returned"
        )


def prepare_run(sc: Scenario, m: Method, estimator: str | None, u_ilc: np.ndarray | None = None,
                how: str = "simulate", chunk: int = 100_000, check_dob: bool = True
                ) -> tuple[Scenario, Method, str | None, Loop]:
    """What a run does before it rolls: the estimator resolved, the loop built, its memory and its DOB checked.

    The run's memory is estimated here, for the way it will run (``how``: simulate or stream), and a run over the
    bound is refused before its buffers exist (:mod:`toolbox.core.memory`).

    Parameters
    ----------
    sc : Scenario
    m : Method
        A single-run method (``m.ilc is None``), resolved against ``sc``.
    estimator : str, optional
        As :func:`toolbox.run.simulate.simulate`.
    u_ilc : ndarray, optional
        A learned input added to u, shape (N,).
    how : {"simulate", "stream"}
    chunk : int
        Samples per chunk of a streamed run (its memory estimate).
    check_dob : bool
        Warn when the loop with the DOB is unstable at a frozen (theta, theta_m) in the bounds
        (:func:`toolbox.analysis.frequency.check_dob_stability`: a warning, no number depends on it).  False
        skips it: it costs ~40 ms a method (12 frozen loops through python-control), which a Monte Carlo
        over the plant cannot pay per draw.

    Returns
    -------
    tuple
        ``(sc, m, estimator, loop)``, the estimator resolved.

    Raises
    ------
    SimulationError
        ``u_ilc`` of another length than the run's.
    """
    est = resolve_estimator(sc, estimator)
    if u_ilc is not None and np.shape(u_ilc) != (sc.N,):
        raise SimulationError(f"u_ilc has shape {np.shape(u_ilc)}; expected ({sc.N},)")
    loop = build_loop(sc, m, est, u_ilc)
    need, detail = memory.run_bytes(loop, sc.N, how, chunk)
    memory.check(need, f"scenario {sc.name!r}, method {m.name!r}" + (" (streamed)" if how == "stream" else ""),
                 detail)
    if m.dob and check_dob:
        check_dob_stability(sc, m, loop)
    return sc, m, est, loop


def make_result(sc: Scenario, m: Method, est: str | None, loop: Loop, raw: RawRun) -> Result:
    """The :class:`Result` of a rolled run (:func:`prepare_run`'s loop), its signals checked finite first
    (:func:`check_finite`)."""
    check_finite(raw.signals, sc.Ts)
    progress.tick()   # a study's count of runs (toolbox.core.progress.activity)
    return Result(scenario=sc, method=m, estimator=est, t=sc.t, signals=raw.signals, loop=loop, states=raw.states)


def simulate_single(scenario: Scenario | str, method: str | Method | None = None, *, estimator: str | None = None,
                    x0: Mapping[str, Any] | None = None, u_ilc: np.ndarray | None = None,
                    compiled: bool | None = None) -> Result:
    """:func:`toolbox.run.simulate.simulate` of a single-run method: what each ILC trial runs.

    Parameters are :func:`~toolbox.run.simulate.simulate`'s.

    Raises
    ------
    MethodError
        An ILC method: it learns over trials (:func:`toolbox.run.simulate.simulate` runs it).
    SimulationError
        A signal became NaN or infinite.
    """
    sc = load_scenario(scenario)   # read and validated, once per scenario and method
    m = resolve_method(sc, method)
    validate(sc, [m])
    if m.ilc is not None:
        raise MethodError(f"method {m.name!r} learns over trials: toolbox.simulate runs it (toolbox.run.trials), "
                          "not one run")
    sc, m, est, loop = prepare_run(sc, m, estimator, u_ilc)
    return make_result(sc, m, est, loop, loop.run(sc.N, x0, compiled))
