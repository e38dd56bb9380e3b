"""Study ``ilc``: the ILC comparison the paper promises (Section V) and the claim of Section I that ILC
"performs badly in the systems with uncertain factors".

(i) Repetitive: each Fig. 5 case, 10 trials of ILC from zero (model-inverse and P-type) and of
model-inverse ILC on top of the fixed feedforward, against ``vpm+dob`` and ``fixed+dob`` (which do
not learn: the same every trial).  (ii) Non-repetitive: the task changes between trials: theta's
phase (seeded random), theta's offset alternating +-0.2, theta drifting slowly, the reference
amplitude, the reference frequency.

Writes ``repetitive.csv``, ``nonrepetitive.csv``, ``table.md``, ``trials.png`` and ``manifest.json``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..parts.ilc import ILCConvergenceWarning
from ..run.output import write_csv, write_manifest
from ..run.simulate import simulate
from ..run.trials import run_trials
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "ILC (inverse, P-type, on top of fixed) vs vpm+dob over repetitive and non-repetitive trials"

#: The ILC methods, learned over the trials.
ILC_METHODS = ("ilc:inverse", "ilc:ptype", "fixed+ilc:inverse")
#: The methods that do not learn, run on each trial's reference to compare.
STATIC_METHODS = ("vpm+dob", "fixed+dob")


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    cases: Sequence[str] = ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e", "fig5c_caption")
    trials: int = 10
    seed: int = 0
    duration: float | None = None


def variations(trials: int, seed: int) -> dict[str, list[dict[str, Any]]]:
    """Per-trial scenario values of the non-repetitive tasks (on fig5b)."""
    rng = np.random.default_rng(seed)
    return {
        "theta random phase": [{"plant.theta.phase": float(p)} for p in rng.uniform(0, 2 * np.pi, trials)],
        "theta offset +-0.2": [{"plant.theta.offset": 1.0 + 0.2 * (-1) ** j} for j in range(trials)],
        "theta slow drift": [{"plant.theta.offset": 1.0 + 0.03 * j} for j in range(trials)],
        "reference amplitude": [{"reference.amplitude": float(a)} for a in rng.uniform(0.7, 2.1, trials)],
        "reference frequency": [{"reference.omega": (1.0, 2.0, 0.5)[j % 3]} for j in range(trials)],
    }


def _scenario(case: str, config: Config):
    vals: dict[str, Any] = {}
    if config.duration is not None:
        vals["duration"] = config.duration
    return paper.scenario(case).with_values(vals) if vals else paper.scenario(case)


def _run(sc, trial_values, config: Config) -> dict[str, list[float]]:
    out = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ILCConvergenceWarning)
        for m in ILC_METHODS:
            res = run_trials(sc.with_values({"method.estimator": None}), m, trials=config.trials,
                             trial_values=trial_values)
            out[m] = [float(x) for x in res.rms_e] + [float("nan")] * (config.trials - len(res.rms_e))
    for m in STATIC_METHODS:
        vals = trial_values or [{}] * config.trials
        base = sc if m.startswith("vpm") else sc.with_values({"method.estimator": None})
        out[m] = [simulate(base.with_values(v) if v else base, m).metrics["rms_e"] for v in vals[: config.trials]]
    out["_warnings"] = [str(w.message) for w in caught]
    return out


def run(config: Config = Config()) -> dict[str, Any]:
    rep, nonrep, used = {}, {}, []
    for case in config.cases:
        sc = _scenario(case, config)
        used.append(sc)
        rep[case] = _run(sc, None, config)
    base = _scenario("fig5b", config)
    for name, vals in variations(config.trials, config.seed).items():
        nonrep[name] = _run(base, vals, config)
        nonrep[name]["_values"] = vals
    return {"repetitive": rep, "nonrepetitive": nonrep, "scenarios": used}


def _rows(block: dict[str, Any], key: str) -> list[dict[str, Any]]:
    rows = []
    for task, res in block.items():
        for m in (*ILC_METHODS, *STATIC_METHODS):
            for j, v in enumerate(res[m]):
                rows.append({key: task, "method": m, "trial": j + 1, "rms_e": v})
    return rows


def _summary(block: dict[str, Any], key: str) -> str:
    methods = (*ILC_METHODS, *STATIC_METHODS)
    lines = [f"| {key} | " + " | ".join(f"{m} trial 1 / 10 (mean 2-10)" for m in methods) + " |",
             "|" + "---|" * (len(methods) + 1)]
    for task, res in block.items():
        cells = []
        for m in methods:
            v = np.asarray(res[m], float)
            cells.append(f"{v[0]:.3g} / {v[-1]:.3g} ({np.nanmean(v[1:]):.3g})")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(results: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    blocks = [("repetitive", k, v) for k, v in results["repetitive"].items()] + \
             [("non-repetitive", k, v) for k, v in results["nonrepetitive"].items()]
    ncol = 4
    nrow = int(np.ceil(len(blocks) / ncol))
    fig = Figure(figsize=(14, 3.2 * nrow), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    for ax, (kind, task, res) in zip(axes, blocks):
        for m in (*ILC_METHODS, *STATIC_METHODS):
            v = np.asarray(res[m], float)
            ax.semilogy(np.arange(1, v.size + 1), v, "o-" if m in ILC_METHODS else "--", ms=3, label=m)
        ax.set_title(f"{kind}: {task}", fontsize="small")
        ax.set_xlabel("trial")
        ax.grid(True, which="both", alpha=0.25)
    for ax in axes[len(blocks):]:
        ax.set_visible(False)
    axes[0].set_ylabel("RMS e")
    axes[0].legend(fontsize="x-small")
    fig.savefig(path, dpi=100)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, block, key in (("repetitive.csv", results["repetitive"], "case"),
                             ("nonrepetitive.csv", results["nonrepetitive"], "task")):
        write_csv(out / name, _rows(block, key))
    warns = sorted({w for b in (results["repetitive"], results["nonrepetitive"]) for r in b.values()
                    for w in r["_warnings"]})
    md = ["# Repetitive trials: RMS e at trial 1 / trial 10 (mean of trials 2-10)\n\n",
          _summary(results["repetitive"], "case"),
          "\n# Non-repetitive trials (fig5b; the task changes between trials)\n\n",
          _summary(results["nonrepetitive"], "task"),
          "\n# Warnings\n\n" + ("\n".join(f"- {w}" for w in warns) if warns else "none") + "\n"]
    (out / "table.md").write_text("".join(md))
    plot(results, out / "trials.png")
    write_manifest(out, results["scenarios"], {"study": "ilc", "config": asdict(config),
                                               "variations": variations(config.trials, config.seed)})


def main(out: str | Path = "results/ilc", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
