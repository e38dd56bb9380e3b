"""Study ``paper``: the reproduction of Section V (Figs. 4 and 5) with an honest ablation.

Every built-in case (Fig. 4 (a)-(d), Fig. 5 (a)-(e), both readings of Fig. 5 (c)/(d)) times
every method: ``none``, ``fixed``, ``fixed+dob`` (no estimator), ``vpm`` and ``vpm+dob`` with
each estimator (seek, closed_form, qp, rls), and the references ``oracle``, ``oracle+dob`` (the
true theta clipped to the bounds and filtered by the VPM's Q: what a perfect estimator would
feed) and ``oracle_raw``, ``oracle_raw+dob`` (the raw true theta).  The references are not
bounds: where the model is wrong (Fig. 5(e)) every estimator beats both (without the DOB 1.9e-2
against 4.4e-2).  The paper compares its method *with* the DOB against fixed feedforward
*without* it; the fair comparison is ``vpm+dob`` against ``fixed+dob``, reported beside it.  Two
ablations back the defaults: ``inverse_order`` (pre/post) and ``qs_input``.

The **verdict table** (:func:`verdict`, :func:`verdict_summary`) asks whether that comparison's
winner survives the settings the paper never fixed: on every Fig. 5 case it reruns ``vpm+dob``
against ``fixed+dob`` over the estimator, the QS input, the inverse order, the Q_d cutoff and the
measurement noise (``Config.verdict = "full"``, the default: their Cartesian product; ``"axes"``: the
product of the first three and the last two one at a time), and summarises per case which
configurations flip the winner of the default configuration (the fair comparison's own run).

Writes ``fig4.png`` (identified vs actual theta, vpm+dob loop and PD-only loop), ``fig5.png``
(tracking errors as Fig. 5, plus fixed+dob), ``table.csv`` / ``table.md``, ``ablation.csv``,
``verdict.csv`` / ``verdict_summary.csv`` and ``manifest.json`` (versions, commit, scenario hashes
and seeds, the verdict grid and the seek settings in force).
"""

from __future__ import annotations

import itertools
import os
import statistics
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..analysis.frequency import unstable_frozen_points
from ..core.filters import butterworth_table
from ..core.registry import estimator_names
from ..errors import SimulationError
from ..parts.feedforward import DEFAULT_INVERSE_ORDER
from ..parts.vpm import DEFAULT_QS_INPUT
from ..run.output import markdown_table, scenario_entry, write_csv, write_manifest
from ..run.simulate import Run, simulate, simulate_many, submit_many
from ..scenario import Scenario
from ._main import study_main

SUMMARY = "Figs. 4 and 5 of the paper: every case x method x estimator, fair comparison, ablations"

TABLE_COLUMNS = ("case", "method", "estimator", "rms_e", "max_abs_e", "rms_e_after_1s", "max_abs_e_after_1s",
                 "rms_theta_error", "rms_theta_error_vs_clipped", "at_bound_fraction", "max_abs_u",
                 "rms_u_after_1s", "max_abs_u_ff_after_1s", "mean_estimator_steps")
FIG4 = ("fig4a", "fig4b", "fig4c", "fig4d")
FIG5 = ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e")
#: The Fig. 5 family the verdict covers; fig5d_caption is fig5c but for its name (toolbox.paper), so
#: :func:`verdict` reports it as an alias of fig5c instead of rerunning it.
VERDICT_CASES = (*FIG5, "fig5c_caption", "fig5d_caption")
VERDICT_MODES = ("full", "axes", "off")
#: The axes of the verdict, in the order of its columns.
VERDICT_AXES = ("estimator", "qs_input", "inverse_order", "q_d_cutoff_hz", "noise_sigma")
#: Q_d of eq. (44) is the 2nd-order Butterworth low-pass at fs/4 = 62.5 Hz to the printed digits.  At this
#: cutoff the verdict keeps the printed coefficients (the scenarios' own Q_d) rather than redesigning the
#: filter (which differs in the 4th digit and moves rms_e by ~1e-6 relative), so the default configuration
#: is the fair comparison's run itself.
PAPER_Q_D_CUTOFF_HZ = 62.5
#: The default configuration: the paper scenarios' own estimator and the toolbox's defaults, no noise.
VERDICT_DEFAULT: dict[str, Any] = {"estimator": "seek", "qs_input": DEFAULT_QS_INPUT,
                                   "inverse_order": DEFAULT_INVERSE_ORDER, "q_d_cutoff_hz": PAPER_Q_D_CUTOFF_HZ,
                                   "noise_sigma": 0.0}
VERDICT_COLUMNS = ("case", *VERDICT_AXES, "estimator_settings", "q_d_filter", "noise_seed", "rms_e_vpm_dob",
                   "rms_e_fixed_dob", "ratio", "winner", "stability_warning", "vpm_dob_robustly_stable",
                   "scenario_hash")
#: The columns of the verdict summary the README shows (studies/update_readme.py).
VERDICT_README_COLUMNS = ("case", "default_ratio", "default_winner", "vpm_wins", "fixed_wins", "ratio_min",
                          "ratio_max", "flips_estimator", "flips_qs_input", "flips_inverse_order",
                          "flips_q_d_cutoff_hz", "flips_noise_sigma", "lost_tracking")
#: rms_e above 10 % of the reference amplitude of (38): the loop no longer tracks (in the verdict's summary).
LOST_TRACKING_RMS_E = 0.1 * paper.R_AMPLITUDE


@dataclass(frozen=True)
class VerdictGrid:
    """The values of each verdict axis (:data:`VERDICT_AXES`); each must contain :data:`VERDICT_DEFAULT`'s.

    ``qp`` runs with ``estimator.qp.window = qp_window`` and ``rho = qp_rho``: with the default window of
    one sample and rho = 0 the QP *is* the closed form ``clip(y / phi)`` (toolbox.parts.estimators), so a
    25-sample (0.1 s) least-squares window makes it a distinct estimator.  The seek runs with
    ``toolbox.parts.estimators.SeekSettings()`` as they are at run time (recorded in ``estimator_settings``
    and the manifest, never copied here).  Q_d cutoffs are 2nd-order Butterworth designs (valid below
    the Nyquist frequency 1 / (2 Ts) = 125 Hz at Ts = 4 ms); 62.5 Hz is eq. (44) as printed.  Noise is
    Gaussian on the measured y with ``noise_seed`` (sigma = 0: no noise); r = 1.4 sin(t) (38), so
    sigma = 1e-4 is 7.1e-5 of max|r|.
    """

    estimators: Sequence[str] = ("seek", "closed_form", "rls", "qp")
    qs_inputs: Sequence[str] = ("u", "u_minus_ud")
    inverse_orders: Sequence[str] = ("pre", "post")
    q_d_cutoffs_hz: Sequence[float] = (20.0, PAPER_Q_D_CUTOFF_HZ, 110.0)
    noise_sigmas: Sequence[float] = (0.0, 1e-5, 1e-4)
    noise_seed: int = 0
    qp_window: int = 25
    qp_rho: float = 0.0

    def values(self) -> dict[str, tuple]:
        """Axis name -> its values (:data:`VERDICT_AXES` order)."""
        return {"estimator": tuple(self.estimators), "qs_input": tuple(self.qs_inputs),
                "inverse_order": tuple(self.inverse_orders),
                "q_d_cutoff_hz": tuple(float(v) for v in self.q_d_cutoffs_hz),
                "noise_sigma": tuple(float(v) for v in self.noise_sigmas)}


@dataclass(frozen=True)
class Config:
    cases: Sequence[str] = paper.SCENARIOS
    estimators: Sequence[str] = field(default_factory=estimator_names)  # every registered one, plugins too
    duration: float | None = None   # None: the paper's 40 s
    ablation: bool = True
    # "full" (default): the product of every axis of verdict_grid (144 configurations a case); "axes":
    # estimator x qs_input x inverse_order at the default Q_d and no noise, plus Q_d and noise one at a time
    # around the default (20 a case; its rows equal the same rows of "full"); "off": no verdict.  Measured in
    # one sitting on an idle 2-core machine, the whole study: 36.9 s off, 61.6 s "axes" (1.7x), 103.4 s "full"
    # (2.8x; 3.2x under load).  The cost is the loop structures, not the runs: each builds a 10^4-sample
    # mapaccum (~0.5 s), and the noise axis doubles them; "axes" misses the flips that need two axes at once.
    verdict: str = "full"
    verdict_cases: Sequence[str] | None = None   # None: the cases of VERDICT_CASES among ``cases``
    verdict_grid: VerdictGrid = field(default_factory=VerdictGrid)
    # processes for the verdict's runs (toolbox.simulate_many); None: the CPU count.  Changes no number.
    workers: int | None = None


def _scenario(case: str, config: Config, **values: Any) -> Scenario:
    if config.duration is not None:
        values["duration"] = config.duration
    return paper.scenario(case).with_values(values) if values else paper.scenario(case)


def _row(case: str, method: str, estimator: str | None, metrics: dict[str, float]) -> dict[str, Any]:
    row = {"case": case, "method": method, "estimator": estimator or ""}
    for k in TABLE_COLUMNS[3:]:
        row[k] = metrics.get(k, "")
    return row


def _runs(case: str, config: Config):
    """(method, estimator, scenario) for one case."""
    sc = _scenario(case, config)
    plain = sc.with_values({"method.estimator": None})  # nothing estimated: the estimator column stays empty
    for m in ("none", "fixed", "fixed+dob"):
        yield m, None, plain
    for est in config.estimators:
        for m in ("vpm", "vpm+dob"):
            yield m, est, sc
    for m in ("oracle", "oracle+dob", "oracle_raw", "oracle_raw+dob"):
        yield m, None, plain


def _metrics_and_trace(res) -> tuple[dict[str, float], Any]:
    """What run() keeps of a run: its metrics, and the Result itself where a figure draws it."""
    return res.metrics, (res if res.estimator in (None, "seek") else None)


def run(config: Config = Config()) -> dict[str, Any]:
    # the verdict's runs go to worker processes first; the table and the ablation run here meanwhile
    pending = verdict_submit(config) if config.verdict != "off" else None
    jobs, used = [], []   # (case, method as tabled, estimator, trace key)
    for case in config.cases:
        for method, est, sc in _runs(case, config):
            jobs.append(((case, method, est, (case, method, est)), Run(sc, method, est)))
            used.append(sc)
        if case in FIG4:  # Fig. 4 also on the PD-only loop, the estimator observing
            jobs.append(((case, "none (PD only, estimating)", "seek", (case, "pd_only", "seek")),
                         Run(_scenario(case, config), "none", "seek")))
    rows, traces = [], {}
    for (case, method, est, trace), got in zip([j for j, _ in jobs], simulate_many([r for _, r in jobs],
                                                                                     reduce=_metrics_and_trace)):
        if isinstance(got, SimulationError):
            raise got
        metrics, res = got
        rows.append(_row(case, method, est, metrics))
        if res is not None and (est in (None, "seek")):
            traces[trace] = res
    out = {"rows": rows, "traces": traces, "scenarios": used}
    if config.ablation:
        out["ablation"] = ablation(config)
    if pending is not None:
        # drawn here, while the verdict's workers finish, rather than after them in write()
        out["figures"] = render_figures(traces)
        out["verdict"] = verdict_collect(pending)
    return out


def render_figures(traces: dict) -> dict[str, bytes]:
    """``fig4.png`` and ``fig5.png`` (:func:`plot_fig4`, :func:`plot_fig5`) as PNG bytes."""
    import io

    out = {}
    for name, plot in (("fig4.png", plot_fig4), ("fig5.png", plot_fig5)):
        buf = io.BytesIO()
        plot(traces, buf)
        out[name] = buf.getvalue()
    return out


def ablation(config: Config) -> list[dict[str, Any]]:
    """The measurements behind the defaults inverse_order = "pre" and qs_input = "u"."""
    specs, runs = [], []
    for case in ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e"):
        for order in ("pre", "post"):
            sc = _scenario(case, config, **{"method.inverse_order": order})
            for method, est in (("vpm", "closed_form"), ("vpm+dob", "closed_form"), ("vpm+dob", "seek"),
                                ("oracle", None), ("oracle_raw", None)):
                specs.append(("inverse_order", case, order, method, est))
                runs.append(Run(sc, method, est))
    for case in ("fig4b", "fig4d", "fig5c_caption"):
        for qs in ("u", "u_minus_ud", "parallel_loop"):
            sc = _scenario(case, config, **{"method.qs_input": qs})
            for method in ("vpm+dob", "vpm"):
                specs.append(("qs_input", case, qs, method, "seek"))
                runs.append(Run(sc, method, "seek"))
    rows = []
    for (ablation, case, setting, method, est), m in zip(specs, simulate_many(runs, reduce=_metrics)):
        if isinstance(m, SimulationError):
            raise m
        rows.append({"ablation": ablation, "case": case, "setting": setting, "method": method,
                     "estimator": est or "", "rms_e": m["rms_e"], "rms_theta_error": m.get("rms_theta_error", "")})
    return rows


def _metrics(res) -> dict[str, float]:
    return res.metrics


def fair_comparison(rows: list[dict[str, Any]], cases: Sequence[str]) -> list[dict[str, Any]]:
    """Per case: rms_e of none, fixed, fixed+dob, vpm+dob (seek), the reference oracle+dob (the true theta,
    clipped and filtered by Q), and who wins fixed+dob vs vpm+dob."""
    get = {(r["case"], r["method"], r["estimator"]): r for r in rows}
    out = []
    for case in cases:
        try:
            vals = {"none": get[(case, "none", "")]["rms_e"], "fixed": get[(case, "fixed", "")]["rms_e"],
                    "fixed+dob": get[(case, "fixed+dob", "")]["rms_e"],
                    "vpm+dob (seek)": get[(case, "vpm+dob", "seek")]["rms_e"],
                    "oracle+dob": get[(case, "oracle+dob", "")]["rms_e"]}
        except KeyError:
            continue
        ratio = vals["vpm+dob (seek)"] / vals["fixed+dob"]
        out.append({"case": case, **vals, "vpm+dob / fixed": vals["vpm+dob (seek)"] / vals["fixed"],
                    "vpm+dob / fixed+dob": ratio, "better with the DOB": "vpm" if ratio < 1 else "fixed"})
    return out


# ---------------------------------------------------------------------------- the verdict table
def verdict_points(grid: VerdictGrid, mode: str = "full") -> list[dict[str, Any]]:
    """The configurations of the verdict, as dicts over :data:`VERDICT_AXES`.

    ``"full"``: the Cartesian product of every axis.  ``"axes"``: the product of estimator, QS input and
    inverse order at the default Q_d and noise, then each other Q_d cutoff and noise level alone, the rest
    at :data:`VERDICT_DEFAULT` (so every axis has its one-factor neighbours of the default).
    """
    if mode not in VERDICT_MODES[:2]:
        raise ValueError(f"verdict mode {mode!r}: expected one of {', '.join(VERDICT_MODES[:2])}")
    axes = grid.values()
    for axis, vals in axes.items():
        if VERDICT_DEFAULT[axis] not in vals:  # the summary measures every flip against the default
            raise ValueError(f"verdict grid: {axis} = {vals!r} lacks the default {VERDICT_DEFAULT[axis]!r}")
    if mode == "full":
        return [dict(zip(VERDICT_AXES, combo)) for combo in itertools.product(*axes.values())]
    points = [{**VERDICT_DEFAULT, "estimator": e, "qs_input": q, "inverse_order": o}
              for e, q, o in itertools.product(axes["estimator"], axes["qs_input"], axes["inverse_order"])]
    for axis in ("q_d_cutoff_hz", "noise_sigma"):
        points += [{**VERDICT_DEFAULT, axis: v} for v in axes[axis] if v != VERDICT_DEFAULT[axis]]
    return points


def _verdict_values(point: Mapping[str, Any], grid: VerdictGrid, fixed: bool) -> dict[str, Any]:
    """The dotted scenario values of one configuration; only what differs from the built-in scenario, so the
    default configuration is the built-in scenario unchanged.  ``fixed``: the fixed+dob scenario (no
    estimator: estimator, QS input and inverse order are left out, see :func:`verdict`)."""
    values: dict[str, Any] = {}
    if fixed:
        values["method.estimator"] = None
    else:
        if point["qs_input"] != DEFAULT_QS_INPUT:
            values["method.qs_input"] = point["qs_input"]
        if point["inverse_order"] != DEFAULT_INVERSE_ORDER:
            values["method.inverse_order"] = point["inverse_order"]
        if point["estimator"] == "qp":
            values["estimator.qp.window"] = grid.qp_window
            values["estimator.qp.rho"] = grid.qp_rho
    if point["q_d_cutoff_hz"] != PAPER_Q_D_CUTOFF_HZ:
        values["method.q_d_filter"] = butterworth_table(point["q_d_cutoff_hz"])
    if point["noise_sigma"] > 0:
        values["noise"] = {"sigma": point["noise_sigma"], "seed": grid.noise_seed}
    return values


def _estimator_settings(sc: Scenario, estimator: str) -> str:
    """The settings ``estimator`` ran with, read from the scenario (the seek's defaults at run time)."""
    st = sc.estimator
    guard = "guard=1e-3*max|r|" if st.guard is None else f"guard={st.guard!r}"
    sub = getattr(st, estimator, None)
    parts = [f"{f.name}={getattr(sub, f.name)!r}" for f in fields(sub)] if sub is not None else []
    return " ".join([*parts, guard])


def _robustly_stable(sc: Scenario) -> bool:
    """The vpm+dob loop stable at every frozen (theta, theta_m) that :func:`toolbox.analysis.frozen_points`
    checks: the matched gains and every mismatched pair of a 3 x 3 grid over the bounds, with P and P' if the
    plant switches (an estimator that compensates a wrong model does not sit at theta_m = theta: on Fig. 5(e)
    with Q_d at 110 Hz the loop with P' is unstable at theta = 1.1, theta_m = 0.8, |p| = 1.066)."""
    return not unstable_frozen_points(sc, "vpm+dob")


def _verdict_cell(res) -> tuple[float, bool, dict[str, Any], str]:
    """What the verdict keeps of a run (computed in the worker): :func:`_cell` of its scenario and rms_e."""
    return _cell(res.scenario, res.method, res.estimator, float(res.metrics["rms_e"]))


def _cell(sc: Scenario, method, estimator: str | None, rms_e: float) -> tuple[float, bool, dict[str, Any], str]:
    """rms_e; whether the loop with the DOB is unstable at some frozen (theta, theta_m) in the bounds
    (:func:`toolbox.analysis.unstable_frozen_points`: simulate()'s StabilityWarning; for vpm+dob, also the
    negation of :func:`_robustly_stable`); the scenario's manifest entry; the estimator's settings."""
    return (rms_e, bool(unstable_frozen_points(sc, method)), scenario_entry(sc),
            _estimator_settings(sc, estimator) if estimator else "")


def _structure(run: Run) -> tuple:
    """Runs of the verdict with one loop structure (what submit_many keeps in one worker): the method, the
    estimator, and the values that change the graph (the other values are data of one structure)."""
    v = run.values or {}
    return (str(run.method), run.estimator, v.get("method.qs_input", DEFAULT_QS_INPUT),
            v.get("method.inverse_order", DEFAULT_INVERSE_ORDER))


def _winner(ratio: float) -> str:
    """As :func:`fair_comparison`: "vpm" only when vpm+dob is strictly better (a tie goes to fixed+dob)."""
    if np.isnan(ratio):  # both loops diverged (inf / inf)
        return "neither"
    return "vpm" if ratio < 1 else "fixed"


def _alias(case: str, earlier: Sequence[str]) -> str | None:
    """An earlier case whose scenario equals ``case``'s but for name and description (fig5d_caption = fig5c)."""
    def body(name: str) -> dict[str, Any]:
        return {k: v for k, v in paper.scenario_dict(name).items() if k not in ("name", "description")}

    return next((c for c in earlier if body(c) == body(case)), None)


def verdict(config: Config) -> dict[str, Any]:
    """vpm+dob against fixed+dob on each of ``config.verdict_cases`` over :func:`verdict_points`.

    One row per case and configuration (:data:`VERDICT_COLUMNS`): the two rms_e, ``ratio`` =
    rms_e(vpm+dob) / rms_e(fixed+dob), the ``winner`` ("vpm" when ratio < 1, else "fixed", as
    :func:`fair_comparison`), the settings the estimator ran with, the noise seed, the methods whose loop
    simulate() warns about (StabilityWarning: unstable at some frozen theta in the bounds with the model it
    assumes, :func:`toolbox.analysis.check_dob_stability`), whether the vpm+dob loop is stable for every
    frozen (theta, theta_m) in the bounds (:func:`_robustly_stable`) and the hash of the vpm+dob scenario.

    fixed+dob has no estimator and theta_m = 1, so its run depends only on Q_d and the noise: it runs once
    per (Q_d, noise) and case and is reused across estimator, QS input and inverse order.  That invariance
    is checked on the first case (the e of fixed+dob with ``inverse_order = "post"`` and with
    ``qs_input = "u_minus_ud"`` equal to the default's bit for bit); were it to fail, fixed+dob would run per
    configuration.  Each distinct scenario is validated once (a cache; the estimator is an argument of
    simulate(), not part of the scenario, except qp's window).
    """
    return verdict_collect(verdict_submit(config))


def verdict_submit(config: Config) -> dict[str, Any]:
    """The first half of :func:`verdict`: its runs handed to ``config.workers`` processes (toolbox.submit_many),
    each building its scenarios from (case, values), so that this process can go on (:func:`run` computes the
    table meanwhile).  :func:`verdict_collect` waits and assembles the rows."""
    t0 = time.perf_counter()
    grid = config.verdict_grid
    points = verdict_points(grid, config.verdict)
    scenarios: dict[tuple, Scenario] = {}

    def scenario_for(case: str, values: dict[str, Any]) -> Scenario:
        key = (case, repr(sorted(values.items())))
        if key not in scenarios:
            scenarios[key] = _scenario(case, config, **values)
        return scenarios[key]

    cases, aliases = [], {}
    wanted = config.verdict_cases if config.verdict_cases is not None else \
        [c for c in VERDICT_CASES if c in config.cases]
    for case in wanted:
        same = _alias(case, cases)
        if same is None:
            cases.append(case)
        else:
            aliases[case] = same
    runs, cells = _verdict_runs(config, cases, points, reuse=True)
    pending = submit_many(runs, reduce=_verdict_cell, workers=config.workers or os.cpu_count() or 1,
                          group=_structure)
    # checked while the workers run; should it fail, verdict_collect runs fixed+dob per configuration
    invariance = _fixed_dob_invariance(cases[0], config, scenario_for) if cases else None
    return {"t0": t0, "config": config, "points": points, "cases": cases, "aliases": aliases,
            "invariance": invariance, "runs": runs, "cells": cells, "pending": pending,
            "scenarios": list(scenarios.values())}


def _verdict_runs(config: Config, cases: Sequence[str], points: Sequence[Mapping[str, Any]], reuse: bool
                  ) -> tuple[list[Run], list[tuple[str, Mapping[str, Any], int, int]]]:
    """The verdict's runs, and per row (case, point, its vpm+dob run, its fixed+dob run); ``reuse``: one fixed+dob
    run per (case, Q_d, noise), else one per configuration."""
    grid = config.verdict_grid
    duration = {} if config.duration is None else {"duration": config.duration}
    runs: list[Run] = []
    cells: list[tuple[str, Mapping[str, Any], int, int]] = []
    for case in cases:
        fixed_run: dict[tuple, int] = {}
        for point in points:
            fkey = (point["q_d_cutoff_hz"], point["noise_sigma"]) + (
                () if reuse else (point["qs_input"], point["inverse_order"]))
            if fkey not in fixed_run:
                plain_values = _verdict_values(point, grid, fixed=True)
                if not reuse:
                    plain_values.update({k: v for k, v in _verdict_values(point, grid, fixed=False).items()
                                         if k in ("method.qs_input", "method.inverse_order")})
                fixed_run[fkey] = len(runs)
                runs.append(Run(case, "fixed+dob", None, {**duration, **plain_values}))
            runs.append(Run(case, "vpm+dob", point["estimator"],
                            {**duration, **_verdict_values(point, grid, fixed=False)}))
            cells.append((case, point, len(runs) - 1, fixed_run[fkey]))
    return runs, cells


def verdict_collect(state: Mapping[str, Any]) -> dict[str, Any]:
    """The second half of :func:`verdict`: wait for the runs of :func:`verdict_submit`, assemble the rows."""
    config, runs, cells = state["config"], state["runs"], state["cells"]
    grid = config.verdict_grid
    out = state["pending"].result()
    inv = state["invariance"]
    if inv is not None and not inv["identical"]:   # fixed+dob depends on the QS input or the order: run it per row
        runs, cells = _verdict_runs(config, state["cases"], state["points"], reuse=False)
        out = simulate_many(runs, reduce=_verdict_cell, workers=config.workers or os.cpu_count() or 1,
                            group=_structure)
    for i, (run, got) in enumerate(zip(runs, out)):
        if isinstance(got, SimulationError):  # diverged: loses the comparison
            sc = _scenario(run.scenario, config, **run.values)
            out[i] = _cell(sc, run.method, run.estimator, float("inf"))
    rows, entries = [], list(state["scenarios"])
    for case, point, iv, jf in cells:
        (rms_v, bad_v, entry, settings), (rms_f, bad_f, entry_f, _) = out[iv], out[jf]
        entries += [entry, entry_f]
        ratio = rms_v / rms_f if rms_f > 0 else float("nan")
        warned = [m for m, w in (("vpm+dob", bad_v), ("fixed+dob", bad_f)) if w]
        rows.append({"case": case, **point, "estimator_settings": settings,
                     "q_d_filter": "eq. (44)" if point["q_d_cutoff_hz"] == PAPER_Q_D_CUTOFF_HZ
                     else "butterworth order 2",
                     "noise_seed": grid.noise_seed if point["noise_sigma"] > 0 else "",
                     "rms_e_vpm_dob": rms_v, "rms_e_fixed_dob": rms_f, "ratio": ratio, "winner": _winner(ratio),
                     "stability_warning": "; ".join(warned), "vpm_dob_robustly_stable": not bad_v,
                     "scenario_hash": entry["hash"]})
    cases = state["cases"]
    return {"rows": rows, "summary": verdict_summary(rows), "aliases": state["aliases"],
            "fixed_dob_invariance": state["invariance"], "scenarios": entries, "mode": config.verdict,
            "points": len(state["points"]), "runs": {"vpm+dob": len(cells), "fixed+dob": len(runs) - len(cells)},
            "seconds": time.perf_counter() - state["t0"],
            "seek_settings": asdict(paper.scenario(cases[0]).estimator.seek) if cases else None}


def _fixed_dob_invariance(case: str, config: Config, scenario_for) -> dict[str, Any]:
    """fixed+dob's e with the inverse order and QS input off their defaults against the default's (the default
    Q_d, no noise): identical when the DOB's theta_m = 1 makes pre and post the same arithmetic and no QS runs."""
    base = simulate(scenario_for(case, {"method.estimator": None}), "fixed+dob").e
    checked = {}
    for key, val in (("method.inverse_order", "post"), ("method.qs_input", "u_minus_ud")):
        e = simulate(scenario_for(case, {"method.estimator": None, key: val}), "fixed+dob").e
        checked[f"{key}={val}"] = float(np.max(np.abs(e - base)))
    return {"case": case, "max_abs_diff_e": checked, "identical": all(v == 0.0 for v in checked.values())}


def _same(axis: str, a: Any, b: Any) -> bool:
    """Axis values equal, whether from rows in memory or read back from verdict.csv (strings)."""
    if axis in ("q_d_cutoff_hz", "noise_sigma"):
        return float(a) == float(b)
    return str(a) == str(b)


def verdict_summary(rows: Sequence[Mapping[str, Any]], default: Mapping[str, Any] = VERDICT_DEFAULT
                    ) -> list[dict[str, Any]]:
    """Per case, from the verdict rows alone (rows in memory or read back from verdict.csv).

    The verdict at the ``default`` configuration (its ratio and winner), how many configurations each
    method wins, the min / median / max ratio, whether every configuration has the default's winner, per
    axis the values that flip it when only that axis leaves the default (``flips_<axis>``, "none" when no
    value does, "" when no such row exists), the number of configurations of the whole grid with the other
    winner, how many configurations simulate() warns about (StabilityWarning), how many have a vpm+dob loop
    unstable at some frozen (theta, theta_m) in the bounds, and how many lost tracking (either rms_e above
    :data:`LOST_TRACKING_RMS_E`; the ratio of such a row compares a failure, not two trackers).
    """
    by_case: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_case.setdefault(str(r["case"]), []).append(r)
    out = []
    for case, rs in by_case.items():
        at_default = [r for r in rs if all(_same(a, r[a], default[a]) for a in VERDICT_AXES)]
        if len(at_default) != 1:
            raise ValueError(f"verdict_summary: {case} has {len(at_default)} rows at the default configuration")
        d = at_default[0]
        ratios = sorted(float(r["ratio"]) for r in rs)
        row: dict[str, Any] = {
            "case": case, "default_ratio": float(d["ratio"]), "default_winner": d["winner"],
            "configurations": len(rs), "vpm_wins": sum(r["winner"] == "vpm" for r in rs),
            "fixed_wins": sum(r["winner"] == "fixed" for r in rs), "ratio_min": ratios[0],
            "ratio_median": statistics.median(ratios), "ratio_max": ratios[-1],
            "holds_everywhere": all(r["winner"] == d["winner"] for r in rs)}
        for axis in VERDICT_AXES:
            alone = [r for r in rs if not _same(axis, r[axis], d[axis])
                     and all(_same(a, r[a], d[a]) for a in VERDICT_AXES if a != axis)]
            flips = [str(r[axis]) for r in alone if r["winner"] != d["winner"]]
            row[f"flips_{axis}"] = "; ".join(flips) if flips else ("none" if alone else "")
        row["grid_flips"] = sum(r["winner"] != d["winner"] for r in rs)
        row["stability_warnings"] = sum(bool(r["stability_warning"]) for r in rs)
        row["not_robustly_stable"] = sum(not _truth(r["vpm_dob_robustly_stable"]) for r in rs)
        row["lost_tracking"] = sum(max(float(r["rms_e_vpm_dob"]), float(r["rms_e_fixed_dob"])) > LOST_TRACKING_RMS_E
                                   for r in rs)
        out.append(row)
    return out


def _truth(v: Any) -> bool:
    return v if isinstance(v, bool) else str(v) == "True"


def _legend(axes, **kw) -> None:
    """A legend on the first panel that has labelled curves (a subset of cases may leave some empty)."""
    for ax in axes:
        if ax.get_visible() and ax.get_legend_handles_labels()[0]:
            ax.legend(**kw)
            return


def plot_fig4(traces: dict, path, bounds=paper.THETA_BOUNDS) -> None:
    """Fig. 4 into ``path`` (a file name or a binary file object), PNG."""
    from matplotlib.figure import Figure

    # fixed margins, not layout="constrained": the solver costs as much as drawing (0.45 of 1.07 s for both)
    fig = Figure(figsize=(10, 7))
    fig.subplots_adjust(left=0.07, right=0.98, top=0.91, bottom=0.08, hspace=0.25, wspace=0.18)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for ax, case in zip(axes, FIG4):
        loop = traces.get((case, "vpm+dob", "seek"))
        pd = traces.get((case, "pd_only", "seek"))
        if loop is None:
            ax.set_visible(False)
            continue
        ax.plot(loop.t, loop.theta_true, "k", lw=1.6, label="actual")
        ax.plot(loop.t, loop.theta_hat, lw=0.9, label="identified (vpm+dob loop)")
        if pd is not None:
            ax.plot(pd.t, pd.theta_hat, lw=0.7, ls="--", label="identified (PD-only loop)")
        for b in bounds:
            ax.axhline(b, color="grey", ls=":", lw=0.8)
        ax.set_title(paper.scenario_dict(case)["description"], fontsize="small")
        ax.set_ylabel("theta")
        ax.grid(True, alpha=0.3)
    _legend(axes, fontsize="x-small")
    for ax in axes[2:]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Fig. 4: identification of theta by the multi-step seek (Algorithm 1)")
    fig.savefig(path, dpi=110, format="png")


def plot_fig5(traces: dict, path) -> None:
    """Fig. 5 into ``path`` (a file name or a binary file object), PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 11))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.05, hspace=0.3)
    axes = fig.subplots(len(FIG5), 1, sharex=True)
    styles = (("none", None, "without compensation"), ("fixed", None, "traditional (fixed)"),
              ("fixed+dob", None, "fixed + DOB (fair baseline)"), ("vpm+dob", "seek", "proposed (vpm + DOB, seek)"))
    for ax, case in zip(axes, FIG5):
        for method, est, label in styles:
            res = traces.get((case, method, est))
            if res is not None:
                ax.semilogy(res.t, np.maximum(np.abs(res.e), 1e-12), lw=0.6, label=label)
        ax.set_ylim(1e-8, 1.0)
        ax.set_ylabel("|e|")
        ax.set_title(paper.scenario_dict(case)["description"], fontsize="small")
        ax.grid(True, which="both", alpha=0.25)
    _legend(axes, fontsize="x-small", ncol=2, loc="lower right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Fig. 5: tracking errors (log scale)")
    fig.savefig(path, dpi=110, format="png")


def verdict_markdown(v: Mapping[str, Any]) -> str:
    """The verdict section of table.md: what was varied, the per-case summary, the caveats."""
    pts, runs = v["points"], v["runs"]
    lines = [
        "\n# Verdict: vpm+dob against fixed+dob across the settings the paper leaves open\n\n",
        f"Mode `{v['mode']}`: {pts} configurations per case ({runs['vpm+dob']} vpm+dob runs, {runs['fixed+dob']} "
        f"fixed+dob runs, {v['seconds']:.1f} s).  ratio = rms_e(vpm+dob) / rms_e(fixed+dob); winner `vpm` when "
        "ratio < 1.  Default configuration (the fair comparison's run): seek, qs_input = u, inverse_order = pre, "
        "Q_d of eq. (44) (62.5 Hz), no noise.  `flips_<axis>`: the values of that axis that change the winner "
        "when only that axis leaves the default.  Every row with its settings and seeds: verdict.csv.\n\n",
        markdown_table(v["summary"]),
    ]
    for alias, case in v["aliases"].items():
        lines.append(f"\n{alias} is {case} but for its name (same scenario): not rerun, its verdict is {case}'s.\n")
    inv = v["fixed_dob_invariance"]
    if inv is not None:
        lines.append(f"\nfixed+dob reused across estimator, QS input and inverse order: on {inv['case']} its e is "
                     f"{'identical' if inv['identical'] else 'NOT identical'} with inverse_order = post and "
                     f"qs_input = u_minus_ud (max |diff| {inv['max_abs_diff_e']}).\n")
    rows = v["rows"]
    for case, fc, ms in sorted({(r["case"], r["q_d_cutoff_hz"], r["stability_warning"]) for r in rows
                                if r["stability_warning"]}):
        lines.append(f"\nStabilityWarning: {case}, Q_d {fc} Hz: {ms} unstable at some frozen theta in the bounds "
                     "(with the model it assumes).\n")
    for case, fc in sorted({(r["case"], r["q_d_cutoff_hz"]) for r in rows if not r["vpm_dob_robustly_stable"]}):
        lost = [r for r in rows if r["case"] == case and r["q_d_cutoff_hz"] == fc
                and max(r["rms_e_vpm_dob"], r["rms_e_fixed_dob"]) > LOST_TRACKING_RMS_E]
        lines.append(f"\n{case}, Q_d {fc} Hz: vpm+dob is unstable at some frozen (theta, theta_m) in the bounds; "
                     f"{len(lost)} of its configurations lost tracking (rms_e > {LOST_TRACKING_RMS_E:.3g}).\n")
    return "".join(lines)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = results["rows"]
    write_csv(out / "table.csv", rows)
    fair = fair_comparison(rows, config.cases)
    md = ["# Fair comparison: RMS tracking error (40 s)\n\n", markdown_table(fair),
          "\n# Every case x method x estimator\n\n", markdown_table(rows)]
    if results.get("ablation"):
        write_csv(out / "ablation.csv", results["ablation"])
        md += ["\n# Ablations behind the defaults\n\n", markdown_table(results["ablation"])]
    scenarios, extra = list(results["scenarios"]), {"study": "paper", "config": asdict(config)}
    v = results.get("verdict")
    if v and v["rows"]:
        write_csv(out / "verdict.csv", v["rows"])
        write_csv(out / "verdict_summary.csv", v["summary"])
        md.append(verdict_markdown(v))
        scenarios += v["scenarios"]
        extra["verdict"] = {k: v[k] for k in ("mode", "points", "runs", "seconds", "aliases", "fixed_dob_invariance",
                                              "seek_settings")}
    (out / "table.md").write_text("".join(md))
    figures = results.get("figures") or render_figures(results["traces"])
    for name, png in figures.items():
        (out / name).write_bytes(png)
    write_manifest(out, scenarios, extra)


def main(out: str | Path = "results/paper", config: Config = Config()) -> dict[str, Any]:
    def show(results: dict[str, Any], out: Path) -> str:
        text = markdown_table(fair_comparison(results["rows"], config.cases))
        if results.get("verdict") and results["verdict"]["rows"]:
            text += "\n" + markdown_table(results["verdict"]["summary"])
        return text

    return study_main(run, write, out, config, show)


if __name__ == "__main__":
    main()
