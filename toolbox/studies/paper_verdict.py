"""The verdict table of the paper study (:mod:`toolbox.studies.paper`): does the fair comparison's winner
survive the settings the paper never fixed?

On every Fig. 5 case it reruns ``vpm+dob`` against ``fixed+dob`` over the estimator, the QS input, the inverse
order, the Q_d cutoff and the measurement noise (``Config.verdict = "full"``, the default: their Cartesian
product; ``"axes"``: the product of the first three and the last two one at a time), and summarises per case
which configurations flip the winner of the default configuration (the fair comparison's own run):
:func:`verdict`, :func:`verdict_summary`, written by the study as ``verdict.csv`` / ``verdict_summary.csv`` and
the verdict section of ``table.md`` (:func:`verdict_markdown`).
"""

from __future__ import annotations

import itertools
import os
import statistics
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, Protocol

import numpy as np

from .. import paper
from ..analysis.frequency import unstable_frozen_points
from ..core.filters import butterworth_table
from ..errors import SimulationError
from ..parts.feedforward import DEFAULT_INVERSE_ORDER
from ..parts.vpm import DEFAULT_QS_INPUT
from ..run.output import markdown_table, scenario_entry
from ..run.simulate import Run, simulate, simulate_many, submit_many
from ..scenario import Scenario

__all__ = ["FIG5", "VERDICT_CASES", "VERDICT_MODES", "VERDICT_AXES", "PAPER_Q_D_CUTOFF_HZ", "VERDICT_DEFAULT",
           "VERDICT_COLUMNS", "VERDICT_README_COLUMNS", "LOST_TRACKING_RMS_E", "VerdictGrid", "VerdictConfig",
           "case_scenario", "verdict_points", "verdict", "verdict_submit", "verdict_collect", "verdict_summary",
           "verdict_markdown"]

#: The cases of Fig. 5 (the study's fig5.png draws them too).
FIG5 = ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e")
#: The Fig. 5 family the verdict covers; fig5d_caption is fig5c but for its name (toolbox.paper), so
#: :func:`verdict` reports it as an alias of fig5c instead of rerunning it.
VERDICT_CASES = (*FIG5, "fig5c_caption", "fig5d_caption")
#: The paper study's ``verdict`` settings: ``full`` (every configuration of the grid), ``axes`` (one axis at a
#: time around the default) or ``off``.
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
#: The columns of ``verdict.csv``, one row per case and configuration.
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


class VerdictConfig(Protocol):
    """What the verdict reads of its configuration (the paper study's :class:`~toolbox.studies.paper.Config`)."""

    cases: Sequence[str]
    duration: float | None   # None: the paper's 40 s
    verdict: str             # one of VERDICT_MODES
    verdict_cases: Sequence[str] | None
    verdict_grid: VerdictGrid
    workers: int | None


def case_scenario(case: str, config: VerdictConfig, **values: Any) -> Scenario:
    """The built-in scenario ``case`` (:mod:`toolbox.paper`) with ``config.duration`` (where set) and ``values``
    (dotted scenario keys)."""
    if config.duration is not None:
        values["duration"] = config.duration
    return paper.scenario(case).with_values(values) if values else paper.scenario(case)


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
    with Q_d at 110 Hz the loop with P' is unstable at theta = 1.1, theta_m = 0.8, ``|p|`` = 1.066)."""
    return not unstable_frozen_points(sc, "vpm+dob")


def _verdict_cell(res) -> tuple[float, bool, dict[str, Any], str]:
    """What the verdict keeps of a run (computed in the worker): :func:`_cell` of its scenario and rms_e."""
    return _cell(res.scenario, res.method, res.estimator, float(res.metrics["rms_e"]))


def _cell(sc: Scenario, method, estimator: str | None, rms_e: float) -> tuple[float, bool, dict[str, Any], str]:
    """rms_e; whether the loop with the DOB is unstable at some frozen (theta, theta_m) in the bounds
    (:func:`toolbox.analysis.unstable_frozen_points`: simulate()'s StabilityWarning; for vpm+dob, also the
    negation of ``_robustly_stable``); the scenario's manifest entry; the estimator's settings."""
    return (rms_e, bool(unstable_frozen_points(sc, method)), scenario_entry(sc),
            _estimator_settings(sc, estimator) if estimator else "")


def _structure(run: Run) -> tuple:
    """Runs of the verdict with one loop structure (what submit_many keeps in one worker): the method, the
    estimator, and the values that change the graph (the other values are data of one structure)."""
    v = run.values or {}
    return (str(run.method), run.estimator, v.get("method.qs_input", DEFAULT_QS_INPUT),
            v.get("method.inverse_order", DEFAULT_INVERSE_ORDER))


def _winner(ratio: float) -> str:
    """As :func:`toolbox.studies.paper.fair_comparison`: "vpm" only when vpm+dob is strictly better (a tie goes
    to fixed+dob)."""
    if np.isnan(ratio):  # both loops diverged (inf / inf)
        return "neither"
    return "vpm" if ratio < 1 else "fixed"


def _alias(case: str, earlier: Sequence[str]) -> str | None:
    """An earlier case whose scenario equals ``case``'s but for name and description (fig5d_caption = fig5c)."""
    def body(name: str) -> dict[str, Any]:
        return {k: v for k, v in paper.scenario_dict(name).items() if k not in ("name", "description")}

    return next((c for c in earlier if body(c) == body(case)), None)


def verdict(config: VerdictConfig) -> dict[str, Any]:
    """vpm+dob against fixed+dob on each of ``config.verdict_cases`` over :func:`verdict_points`.

    One row per case and configuration (:data:`VERDICT_COLUMNS`): the two rms_e, ``ratio`` =
    rms_e(vpm+dob) / rms_e(fixed+dob), the ``winner`` ("vpm" when ratio < 1, else "fixed", as
    :func:`toolbox.studies.paper.fair_comparison`), the settings the estimator ran with, the noise seed, the
    methods whose loop simulate() warns about (StabilityWarning: unstable at some frozen theta in the bounds with
    the model it assumes, :func:`toolbox.analysis.check_dob_stability`), whether the vpm+dob loop is stable for
    every frozen (theta, theta_m) in the bounds (``_robustly_stable``) and the hash of the vpm+dob scenario.

    fixed+dob has no estimator and theta_m = 1, so its run depends only on Q_d and the noise: it runs once
    per (Q_d, noise) and case and is reused across estimator, QS input and inverse order.  That invariance
    is checked on the first case (the e of fixed+dob with ``inverse_order = "post"`` and with
    ``qs_input = "u_minus_ud"`` equal to the default's bit for bit); were it to fail, fixed+dob would run per
    configuration.  Each distinct scenario is validated once (a cache; the estimator is an argument of
    simulate(), not part of the scenario, except qp's window).
    """
    return verdict_collect(verdict_submit(config))


def verdict_submit(config: VerdictConfig) -> dict[str, Any]:
    """The first half of :func:`verdict`: its runs handed to ``config.workers`` processes (toolbox.submit_many),
    each building its scenarios from (case, values), so that this process can go on (the study's
    :func:`~toolbox.studies.paper.run` computes the table meanwhile).  :func:`verdict_collect` waits and assembles
    the rows."""
    t0 = time.perf_counter()
    grid = config.verdict_grid
    points = verdict_points(grid, config.verdict)
    scenarios: dict[tuple, Scenario] = {}

    def scenario_for(case: str, values: dict[str, Any]) -> Scenario:
        key = (case, repr(sorted(values.items())))
        if key not in scenarios:
            scenarios[key] = case_scenario(case, config, **values)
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


def _verdict_runs(config: VerdictConfig, cases: Sequence[str], points: Sequence[Mapping[str, Any]], reuse: bool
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
            sc = case_scenario(run.scenario, config, **run.values)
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


def _fixed_dob_invariance(case: str, config: VerdictConfig, scenario_for) -> dict[str, Any]:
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
