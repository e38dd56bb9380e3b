"""The closed-loop experiment of a motion engineer's first measurement, simulated on any scenario's plant.

An injection ``w`` (a multisine or a chirp, :mod:`toolbox.sysid.excitation`) enters the loop of the scenario
while its controller holds the plant, and what a drive would record is logged (:mod:`toolbox.sysid.log`):

* ``inject = "input"`` (default): at the plant input, u = C[e] + u_ff + u_d + w (the loop's learned-input entry,
  :mod:`toolbox.assembly.assemble`); the indirect estimate P = S_wy / S_wu needs nothing else;
* ``inject = "reference"``: on the reference, r + w (the feedforward, if the method has one, sees it too); the
  per-sample reference is a table file written to ``workdir``.

The base reference is the scenario's own, or with ``velocity`` a constant-velocity move r = v t (the ``ramp``
reference): under Coulomb friction the axis then slides in one direction, so the friction acts as a constant the
identification can absorb (a sign change at every reversal would not be linear).  The plant is the scenario's,
whatever its kind: an LTI plant, the EMPS drive with friction, its quantised encoder and its noise (``[noise]``).
The method is ``none`` by default (the controller alone, as on a drive being commissioned).

Logged: ``t``, ``r`` (the reference the loop followed, injection included), ``y`` (the measured output,
``y_meas``: quantised, noisy), ``u`` (the applied plant input, injection included), ``u_ff`` (the method's
feedforward), ``w``; and in ``meta`` Ts, the injection point, the signal's description and the scenario's hash.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..assembly.assemble import build_loop, resolve_estimator
from ..assembly.methods import parse_method
from ..assembly.validate import load_scenario
from ..core.schema import check_int, check_string
from ..core.signals import reference_signal
from ..errors import ScenarioTypeError
from ..run.output import scenario_hash
from ..run.simulate import simulate
from ..scenario import Scenario
from .excitation import Chirp, Multisine, log_chirp, multisine
from .log import Log, write_log

__all__ = ["INJECTIONS", "SIGNALS", "excite", "experiment", "run_experiment"]

#: Where the injection enters the loop (module docstring).
INJECTIONS = ("input", "reference")


def run_experiment(scenario: Scenario | str, w: np.ndarray, *, inject: str = "input", velocity: float | None = None,
                   method: str = "none", meta: Mapping[str, Any] | None = None,
                   workdir: str | Path | None = None) -> Log:
    """Run the experiment (module docstring) and return its log.

    Parameters
    ----------
    scenario : Scenario or str
        The machine: its plant, controller, noise and Ts; its duration becomes len(w) samples.
    w : ndarray (N,)
        The injection, one value a sample.
    inject : {"input", "reference"}
    velocity : float, optional
        Ride on a constant-velocity move r = velocity t instead of the scenario's reference.
    method : str
        The method the loop runs (default ``none``: the controller alone).
    meta : mapping, optional
        What to record beside the log (the signal, its band or lines, the period, the seed).
    workdir : path, optional
        Where the reference table of ``inject = "reference"`` is written (default: a temporary folder).

    Raises
    ------
    ScenarioTypeError
        A bad injection point, an injection that is not a finite 1-D array, a non-finite velocity.
    """
    if inject not in INJECTIONS:
        raise ScenarioTypeError(f"inject = {inject!r}: expected one of {', '.join(INJECTIONS)}")
    w = np.asarray(w, dtype=float)
    if w.ndim != 1 or w.size < 2 or not np.all(np.isfinite(w)):
        raise ScenarioTypeError(f"w: expected a finite 1-D array of at least 2 samples, got shape {w.shape}")
    sc = load_scenario(scenario)
    values: dict[str, Any] = {"duration": len(w) * sc.Ts}
    if velocity is not None:
        if not np.isfinite(velocity):
            raise ScenarioTypeError(f"velocity = {velocity!r}: expected a finite number")
        values["reference"] = {"kind": "ramp", "velocity": float(velocity), "offset": 0.0}
    sc = sc.with_values(values)
    m = parse_method(method)
    if inject == "input":
        res = simulate(sc, m, u_ilc=w)
    else:
        res = _reference_run(sc, m, w, workdir)
    info = {"Ts": sc.Ts, "inject": inject, "method": m.name, "velocity": velocity, "scenario": sc.name,
            "scenario_hash": scenario_hash(sc), **dict(meta or {})}
    return Log(t=np.asarray(res.t, float), y=np.asarray(res.y_meas, float), u=np.asarray(res.u, float),
               r=np.asarray(res.r, float), u_ff=np.asarray(res.u_ff, float), w=w.copy(), Ts=float(sc.Ts), meta=info)


def _reference_run(sc: Scenario, m, w: np.ndarray, workdir):
    """The run with r + w as its reference: a table of N + preview rows (the injection held at its last value
    over the preview the method's inverse reads) in ``workdir``, read when the loop is built."""
    loop = build_loop(sc, m, resolve_estimator(sc, None) if m.kind.needs_estimator else None)
    window = loop.exo_index.get("r_window")
    preview = window.stop - window.start - 1 if window is not None else 0
    r = reference_signal(sc.reference, sc.N, preview, sc.Ts)
    r[:len(w)] += w
    r[len(w):] += w[-1]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(workdir) if workdir is not None else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        np.savetxt(folder / "reference.csv", r, fmt="%.17g", header="r", comments="")
        run_sc = Scenario.from_dict({**sc.to_dict(), "reference": {"kind": "table", "file": "reference.csv"}},
                                    base_dir=folder)
        return simulate(run_sc, m)


#: The excitations of :func:`excite` (``--signal``).
SIGNALS = ("multisine", "chirp")
#: Defaults of :func:`excite`: a period of 2,048 samples (lines 1 / (2048 Ts) apart), 8 periods (the first is the
#: loop's switch-on transient, dropped by the FRF), 1 RMS unit of the plant input.
DEFAULT_PERIOD, DEFAULT_PERIODS, DEFAULT_AMPLITUDE = 2048, 8, 1.0


def excite(Ts: float, *, signal: str = "multisine", band: tuple[float, float] | None = None,
           period: int = DEFAULT_PERIOD, periods: int = DEFAULT_PERIODS, amplitude: float = DEFAULT_AMPLITUDE,
           seed: int = 0) -> Multisine | Chirp:
    """The injection of ``python -m toolbox experiment``: a multisine of ``periods`` periods of ``period``
    samples, or a log chirp of the same length, over ``band`` [Hz].

    ``band`` defaults to the first line 1 / (period Ts) up to a quarter of the sampling rate, 0.25 / Ts (half of
    Nyquist: above it a ZOH plant's response is mostly its hold).  ``amplitude`` is the multisine's RMS and the
    chirp's peak, in the units of the injection point (the plant input, or the reference).
    """
    signal = check_string(signal, "signal", SIGNALS)
    period = check_int(period, "period", minimum=4)
    periods = check_int(periods, "periods", minimum=1)
    if band is None:
        band = (1.0 / (period * Ts), 0.25 / Ts)
    if signal == "multisine":
        return multisine(period, Ts=Ts, band=band, amplitude=amplitude, periods=periods, seed=seed)
    return log_chirp(band[0], band[1], period * periods * Ts, Ts, amplitude)


def experiment(scenario: Scenario | str, out: str | Path, *, inject: str = "input", velocity: float | None = None,
               method: str = "none", **signal: Any) -> tuple[Log, tuple[Path, Path]]:
    """``python -m toolbox experiment``: :func:`excite` at the scenario's Ts (``signal``: its keywords), the
    experiment (:func:`run_experiment`), and ``out/log.csv`` with ``out/log.json`` (:func:`toolbox.sysid.write_log`).

    Returns the log and the two paths.
    """
    sc = load_scenario(scenario)
    w = excite(sc.Ts, **signal)
    meta = {**w.meta, "seed": signal.get("seed", 0)}
    lg = run_experiment(sc, w.signal, inject=inject, velocity=velocity, method=method, meta=meta,
                        workdir=Path(out) if inject == "reference" else None)
    return lg, write_log(out, lg)
