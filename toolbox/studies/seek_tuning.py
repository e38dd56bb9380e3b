"""Study ``seek_tuning``: the settings of the multi-step seek (Algorithm 1, (18)-(20)) chosen by a stated
procedure, trained on the paper's cases and validated on cases built beyond them.

The paper gives no value for the seek's step kappa of (19), N_max, the increment bound phi (``xi_max``),
the number m of tested start values, the restart period h or the stopping threshold delta.  This study
chooses them:

Loop and data
    The paper's proposed loop, ``vpm+dob`` (Fig. 3), over the full 40 s, everything else at the
    scenario's values.
Criterion
    The seek's job is to minimise J = eps^2 / 2 of (12) at every sample, whose exact minimiser within
    the bounds is the guarded closed form clip(y / phi, lo, hi).  The distance of a run is
    ``D = RMS_k(theta_seek(k) - theta_cf(k))``, theta_cf computed on the *same* samples (y_meas,
    phi) of the seek's own loop, holding its previous value where ``|phi|`` < guard as every estimator
    does; the score of a setting is D pooled over every sample of the training cases and seeds
    (the RMS of the per-run D: every run has the same length).  Pooled, not a geometric mean:
    a case where theta sits at a bound gives D = 0 for any seek that reaches the bound, and a
    geometric mean would let that one case decide (the first draft of this study chose kappa =
    1e-5 that way, with 23x the first round's distance on the validation set).
    Settings whose mean number of J evaluations per sample exceeds :data:`STEP_BUDGET` (the
    first round's N_max) are not eligible.  Reported beside it, not optimised: the tracking ratio
    ``T = rms_e(seek loop) / rms_e(closed-form loop)`` (geometric mean), the share of samples where
    ``|eps|`` < delta or the increment bound ended the seek.
Training set
    :data:`TRAINING`: Fig. 5 (a)-(e) (theta (40), (41), (42), (41) with (43), (41) with P' (45)).
Procedure (a coordinate search in three stages, each starting from the best of the last)
    A. ``update`` (both readings of (19)) x N_max x kappa, with the first round's m, h, delta, xi_max;
    B. ``xi_max`` x delta;
    C. m x h (m = 0: no tested start values; h = 0: no random restarts).

    Every setting whose start values are random (m > 0 and h > 0) runs with each of :data:`SEEDS`.
    Scores within :data:`SCORE_TIE_RTOL` are a tie: it goes to fewer mean evaluations, then to the
    values the stage started from.
Validation set
    :data:`VALIDATION`: theta rules and references that appear nowhere in the paper, on its plant and
    controller: a step in theta, a fast theta sine, a falling theta line, a two-tone reference, a
    point-to-point S-curve, and measurement noise.  None played a part in the choice.  The study's
    headline number is the chosen seek's distance D from the closed form on this set.

Writes ``grid.csv`` (every setting of every stage: its score, tracking ratio, evaluations and stop
shares per case and seed), ``choice.json`` (the chosen setting, the procedure and its numbers),
``validation.csv`` (the chosen, the first round's and the least-T settings against the closed form on
every validation case), ``table.md``, ``tradeoff.png`` (D against T for every setting) and
``manifest.json``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..core import jsonio
from ..errors import StabilityWarning
from ..parts.estimators import SeekSettings
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import Result, simulate
from ..scenario import Scenario
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "the seek's settings (kappa, N_max, xi_max, m, h, delta, update) by a stated search; validation"

#: The training cases (the paper's Fig. 5 family, text reading).
TRAINING = ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e")
#: Seeds of the random restarts for settings that have them.
SEEDS = (0, 1, 2)
#: Mean J evaluations per sample a setting may spend (the first round's N_max).
STEP_BUDGET = 20.0
#: Scores this close count as equal (D's digits beyond this move with the seeds and the restarts).
SCORE_TIE_RTOL = 1e-3
#: The method every run uses (the paper's proposal).
METHOD = "vpm+dob"
#: The settings of the first round (unsourced; kept here to compare against).
FIRST_ROUND = {"n_max": 20, "kappa": 1e-3, "delta": 1e-9, "xi_max": 0.05, "m": 7, "h": 250, "seed": 0,
               "update": "gradient_sign"}

#: Stage A's grid (module docstring).
STAGE_A = {"update": ("gradient_sign", "difference_sign"), "n_max": (5, 10, 20, 40),
           "kappa": (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3)}
#: Stage B's grid (module docstring).
STAGE_B = {"xi_max": (0.002, 0.005, 0.01, 0.02, 0.05, 0.2), "delta": (0.0, 1e-12, 1e-9, 1e-6)}
#: Stage C's grid (module docstring).
STAGE_C = {"m": (0, 3, 7, 15), "h": (0, 50, 250, 1000)}

#: Validation cases: dotted values applied to Fig. 5(b) (the paper's plant, controller, bounds, Q, Q_d).
VALIDATION: dict[str, dict[str, Any]] = {
    "theta step 1 -> 1.25 at 12 s": {"plant.theta": {"kind": "step", "before": 1.0, "after": 1.25, "at": 12.0}},
    "theta 1.05 + 0.15 sin(3t + 0.5)": {"plant.theta": {"kind": "sine", "offset": 1.05, "amplitude": 0.15,
                                                         "omega": 3.0, "phase": 0.5}},
    "theta falls 1.25 -> 0.93": {"plant.theta": {"kind": "line", "offset": 1.25, "slope": -0.008}},
    "two-tone reference, theta (41)": {"reference": {"kind": "multisine", "amplitudes": [1.0, 0.4],
                                                     "omegas": [0.7, 3.1]}},
    "S-curve moves, theta 1 + 0.1 sin(0.5t)": {
        "reference": {"kind": "scurve", "distance": 1.0, "v_max": 1.0, "a_max": 5.0, "j_max": 100.0, "dwell": 0.5},
        "plant.theta": {"kind": "sine", "offset": 1.0, "amplitude": 0.1, "omega": 0.5}},
    "theta (41), noise sigma 1e-5": {"noise": {"sigma": 1e-5, "seed": 3}},
}


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    training: Sequence[str] = TRAINING
    validation: Sequence[str] = tuple(VALIDATION)
    seeds: Sequence[int] = SEEDS
    duration: float | None = None          # None: the scenarios' own 40 s
    stage_a: Mapping[str, Sequence[Any]] = None  # type: ignore[assignment]
    stage_b: Mapping[str, Sequence[Any]] = None  # type: ignore[assignment]
    stage_c: Mapping[str, Sequence[Any]] = None  # type: ignore[assignment]
    step_budget: float = STEP_BUDGET

    def __post_init__(self) -> None:
        for name, default in (("stage_a", STAGE_A), ("stage_b", STAGE_B), ("stage_c", STAGE_C)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        unknown = [c for c in self.validation if c not in VALIDATION]
        if unknown:
            raise ValueError(f"seek_tuning: unknown validation case {unknown[0]!r}; expected one of "
                             f"{', '.join(VALIDATION)}")


def training_scenario(case: str, duration: float | None = None) -> Scenario:
    sc = paper.scenario(case)
    return sc.with_values({"duration": duration}) if duration is not None else sc


def validation_scenario(case: str, duration: float | None = None) -> Scenario:
    values = dict(VALIDATION[case])
    if duration is not None:
        values["duration"] = duration
    d = paper.scenario_dict("fig5b")
    d["name"], d["description"] = "seek_validation", f"seek_tuning validation: {case}"
    return Scenario.from_dict(d).with_values(values)


def closed_form_same_data(res: Result) -> np.ndarray:
    """The guarded, bounded closed form clip(y / phi, lo, hi) on the samples of ``res`` (its y_meas and phi),
    holding the previous value where ``|phi|`` < guard, starting from clip(1, lo, hi): the exact minimiser of
    J at every sample, as :mod:`toolbox.parts.estimators` defines it."""
    sc = res.scenario
    b = sc.method.bounds
    guard = sc.estimator.guard_for(res.r)
    y, phi = np.asarray(res.y_meas), np.asarray(res.phi)
    ok = ~(np.abs(phi) < guard)
    cf = np.clip(y / np.where(ok, phi, 1.0), b.lo, b.hi)
    idx = np.where(ok, np.arange(y.size), -1)
    last = np.maximum.accumulate(idx)
    start = float(np.clip(1.0, b.lo, b.hi))
    return np.where(last >= 0, cf[np.maximum(last, 0)], start)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _gmean(values: Sequence[float]) -> float:
    """Geometric mean of tracking ratios (each > 0)."""
    return float(np.exp(np.mean(np.log(np.asarray(values, float)))))


def _pooled(values: Sequence[float]) -> float:
    """The RMS over every sample of runs of equal length, from their RMS values."""
    return float(np.sqrt(np.mean(np.square(np.asarray(values, float)))))


def _with_seek(sc: Scenario, setting: Mapping[str, Any]) -> Scenario:
    return sc.with_values({f"estimator.seek.{k}": v for k, v in setting.items()})


def _seeded(setting: Mapping[str, Any], seeds: Sequence[int]) -> list[int]:
    """The seeds a setting runs with: all of them if its start values are random, else one."""
    return list(seeds) if setting["m"] > 0 and setting["h"] > 0 else [int(setting["seed"])]


class Evaluator:
    """Runs settings on a set of scenarios, caching the closed-form loops (T's denominator)."""

    def __init__(self, scenarios: Mapping[str, Scenario]):
        self.scenarios = dict(scenarios)
        self._cf: dict[str, float] = {}

    def closed_form_rms_e(self, case: str) -> float:
        if case not in self._cf:
            self._cf[case] = simulate(self.scenarios[case], METHOD, estimator="closed_form").metrics["rms_e"]
        return self._cf[case]

    def run(self, case: str, setting: Mapping[str, Any]) -> dict[str, float]:
        res = simulate(_with_seek(self.scenarios[case], setting), METHOD, estimator="seek")
        s = res.signals
        return {"distance": _rms(s["theta_hat"] - closed_form_same_data(res)),
                "tracking_ratio": res.metrics["rms_e"] / self.closed_form_rms_e(case),
                "rms_e": res.metrics["rms_e"], "mean_steps": float(np.mean(s["estimator_steps"])),
                "delta_stop_share": float(np.mean(s["estimator_delta_stop"])),
                "xi_stop_share": float(np.mean(s["estimator_xi_stop"]))}

    def evaluate(self, setting: Mapping[str, Any], seeds: Sequence[int]) -> dict[str, Any]:
        """One row: the setting, its score over every case and seed, and the per-case numbers."""
        per: dict[str, list[dict[str, float]]] = {}
        for case in self.scenarios:
            per[case] = [self.run(case, dict(setting, seed=sd)) for sd in _seeded(setting, seeds)]
        flat = [m for ms in per.values() for m in ms]
        row: dict[str, Any] = {k: setting[k] for k in FIRST_ROUND if k != "seed"}
        row.update({"score_distance": _pooled([m["distance"] for m in flat]),
                    "tracking_ratio": _gmean([m["tracking_ratio"] for m in flat]),
                    "mean_steps": float(np.mean([m["mean_steps"] for m in flat])),
                    "delta_stop_share": float(np.mean([m["delta_stop_share"] for m in flat])),
                    "xi_stop_share": float(np.mean([m["xi_stop_share"] for m in flat])),
                    "seeds": len(next(iter(per.values())))})
        for case, ms in per.items():
            row[f"distance {case}"] = _pooled([m["distance"] for m in ms])
            row[f"tracking_ratio {case}"] = _gmean([m["tracking_ratio"] for m in ms])
        return row


def _grid(base: Mapping[str, Any], axes: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    out = [dict(base)]
    for key, values in axes.items():
        out = [dict(s, **{key: v}) for s in out for v in values]
    return out


def _best(rows: Sequence[dict[str, Any]], budget: float, current: Mapping[str, Any]) -> dict[str, Any]:
    """The eligible row of least score; among those within :data:`SCORE_TIE_RTOL` of it, the fewest mean
    evaluations, and at equal evaluations the one with most values of the current setting (a stage changes
    a value only to gain)."""
    ok = [r for r in rows if r["mean_steps"] <= budget]
    if not ok:
        raise RuntimeError(f"seek_tuning: no setting of the stage spends <= {budget} evaluations per sample")
    best = min(r["score_distance"] for r in ok)
    tied = [r for r in ok if r["score_distance"] <= best * (1 + SCORE_TIE_RTOL)]
    fewest = min(r["mean_steps"] for r in tied)
    tied = [r for r in tied if r["mean_steps"] <= fewest * (1 + 1e-12)]
    cur = _setting(current)
    return max(tied, key=lambda r: sum(_setting(r)[k] == cur[k] for k in cur))  # first of the most alike


def _setting(row: Mapping[str, Any]) -> dict[str, Any]:
    return {k: row[k] for k in FIRST_ROUND if k != "seed"} | {"seed": 0}


def run(config: Config = Config()) -> dict[str, Any]:
    train = Evaluator({c: training_scenario(c, config.duration) for c in config.training})
    rows, current = [], dict(FIRST_ROUND)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)  # the paper's cases warn once each (P' at 1.4)
        for stage, axes in (("A", config.stage_a), ("B", config.stage_b), ("C", config.stage_c)):
            stage_rows = [dict(train.evaluate(s, config.seeds), stage=stage) for s in _grid(current, axes)]
            rows += stage_rows
            current = _setting(_best(stage_rows, config.step_budget, current))
        chosen = current
        first = train.evaluate(FIRST_ROUND, config.seeds)
        chosen_row = train.evaluate(chosen, config.seeds)
        eligible = [r for r in rows if r["mean_steps"] <= config.step_budget]
        tracking_best = min(eligible, key=lambda r: r["tracking_ratio"])
        val = Evaluator({c: validation_scenario(c, config.duration) for c in config.validation})
        validation = []
        for label, setting in (("chosen", chosen), ("first round", FIRST_ROUND),
                               ("least T", _setting(tracking_best))):
            for case in val.scenarios:
                ms = [val.run(case, dict(setting, seed=sd)) for sd in _seeded(setting, config.seeds)]
                validation.append({"setting": label, "case": case,
                                   "distance": _pooled([m["distance"] for m in ms]),
                                   "tracking_ratio": _gmean([m["tracking_ratio"] for m in ms]),
                                   "rms_e": _gmean([m["rms_e"] for m in ms]),
                                   "rms_e_closed_form": val.closed_form_rms_e(case),
                                   "mean_steps": float(np.mean([m["mean_steps"] for m in ms])),
                                   "delta_stop_share": float(np.mean([m["delta_stop_share"] for m in ms])),
                                   "xi_stop_share": float(np.mean([m["xi_stop_share"] for m in ms]))})
    headline = {label: _pooled([r["distance"] for r in validation if r["setting"] == label])
                for label in ("chosen", "first round", "least T")}
    return {"grid": rows, "chosen": chosen, "chosen_row": chosen_row, "first_round_row": first,
            "tracking_best_row": tracking_best,
            "validation": validation, "validation_distance": headline,
            "scenarios": list(train.scenarios.values()) + list(val.scenarios.values())}


def summary_rows(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The README's table: the chosen and the first round's settings on the training and validation sets."""
    out = []
    for label, row, key in (("chosen (default)", results["chosen_row"], "chosen"),
                            ("first round", results["first_round_row"], "first round"),
                            ("least T in the grid", results["tracking_best_row"], "least T")):
        val = [r for r in results["validation"] if r["setting"] == key]
        out.append({"setting": label, **{k: row[k] for k in FIRST_ROUND if k != "seed"},
                    "training D": row["score_distance"], "training T": row["tracking_ratio"],
                    "mean evaluations": row["mean_steps"], "delta stops": row["delta_stop_share"],
                    "xi_max stops": row["xi_stop_share"],
                    "validation D": _pooled([r["distance"] for r in val]),
                    "validation T": _gmean([r["tracking_ratio"] for r in val])})
    return out


def plot_tradeoff(results: Mapping[str, Any], path: Path, budget: float = STEP_BUDGET) -> None:
    """Training distance D against tracking ratio T for every setting tried (the criterion and what it
    does not optimise), the chosen, first-round and least-T settings marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 5), layout="constrained")
    ax = fig.subplots()
    for stage, marker in (("A", "o"), ("B", "s"), ("C", "^")):
        rows = [r for r in results["grid"] if r["stage"] == stage]
        ok = [r for r in rows if r["mean_steps"] <= budget]
        over = [r for r in rows if r["mean_steps"] > budget]
        ax.scatter([r["score_distance"] for r in ok], [r["tracking_ratio"] for r in ok], marker=marker, s=22,
                   label=f"stage {stage}", alpha=0.7)
        if over:
            ax.scatter([r["score_distance"] for r in over], [r["tracking_ratio"] for r in over], marker=marker,
                       s=22, facecolors="none", edgecolors="0.5", label=f"stage {stage}, over {budget:g} evaluations")
    for key, label, color in (("chosen_row", "chosen (default)", "k"), ("first_round_row", "first round", "C3"),
                              ("tracking_best_row", "least T", "C2")):
        r = results[key]
        ax.scatter([r["score_distance"]], [r["tracking_ratio"]], marker="*", s=180, color=color, label=label,
                   zorder=5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("training D = RMS(theta_seek - theta_closed_form)")
    ax.set_ylabel("training T = rms_e(seek) / rms_e(closed form)")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize="x-small")
    fig.suptitle("seek_tuning: the criterion (D) against tracking (T)")
    fig.savefig(path, dpi=110)


def write(results: Mapping[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    plot_tradeoff(results, out / "tradeoff.png", config.step_budget)
    write_csv(out / "grid.csv", results["grid"])
    write_csv(out / "validation.csv", results["validation"])
    choice = {"chosen": results["chosen"], "training": results["chosen_row"], "summary": summary_rows(results),
              "first_round": {"setting": FIRST_ROUND, "training": results["first_round_row"]},
              "validation_distance": results["validation_distance"],
              "procedure": {"criterion": "RMS over every training sample (cases x seeds) of theta_seek - "
                                         "theta_closed_form on the same samples, mean evaluations <= budget",
                            "step_budget": config.step_budget, "training": list(config.training),
                            "seeds": list(config.seeds), "stages": {"A": dict(config.stage_a),
                                                                    "B": dict(config.stage_b),
                                                                    "C": dict(config.stage_c)}}}
    (out / "choice.json").write_text(jsonio.dumps(choice, indent=2, default=list) + "\n")
    grid_cols = ["stage", *[k for k in FIRST_ROUND if k != "seed"], "score_distance", "tracking_ratio",
                 "mean_steps", "delta_stop_share", "xi_stop_share"]
    md = ["# The chosen seek against the first round's\n\n", markdown_table(summary_rows(results)),
          "\n# Validation (cases beyond the paper; D = RMS(theta_seek - theta_closed_form))\n\n",
          markdown_table(results["validation"]),
          "\n# Every setting tried\n\n", markdown_table([{c: r[c] for c in grid_cols} for r in results["grid"]])]
    (out / "table.md").write_text("".join(md))
    write_manifest(out, results["scenarios"], {"study": "seek_tuning", "config": asdict(config)})


def _show(results: Mapping[str, Any], out: Path) -> str:
    v = results["validation_distance"]
    return (markdown_table(summary_rows(results)) + f"chosen: {results['chosen']}\n"
            f"validation distance from the closed form: chosen {v['chosen']:.3g}, first round {v['first round']:.3g}")


def main(out: str | Path = "results/seek_tuning", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config, _show)


def seek_settings(setting: Mapping[str, Any]) -> SeekSettings:
    """A :class:`~toolbox.parts.estimators.SeekSettings` from a row of the study (its fields only)."""
    names = {f.name for f in fields(SeekSettings)}
    return SeekSettings(**{k: v for k, v in setting.items() if k in names})


if __name__ == "__main__":
    main()
