"""Study ``basis_ff``: the peer a motion engineer would pick (issue 20), feedforward with basis functions, tuned by
ILC over changing tasks and adapted online, against the VPM, the DOB and lifted ILC.

**Plants.**  ``paper``: the paper's plant with theta varying as in Fig. 5(b), over ``Config.paper_duration``
(4 s, N = 1000, so that the lifted norm-optimal ILC, an N x N QP, can run), basis ``acc, vel``.  ``emps``: the
EMPS drive of :mod:`toolbox.machines` (sign friction, an offset, the cascade controller, the +-10 V drive,
N = 10,000), basis ``acc, vel, coulomb, const``; there the lifted norm-optimal QP is refused (N > ``[ilc]
max_samples``) and its rows say so.

**Tasks.**  ``repetitive``: the scenario's own reference every trial.  ``non-repetitive``: the reference changes
every trial, seeded by ``Config.seed``: on ``paper`` it cycles through a sine (38) of a drawn amplitude, a sine of
a drawn frequency and an s-curve move of a drawn distance; on ``emps`` the out-and-back move gets a drawn
distance, top speed and acceleration.  The drawn values are in ``manifest.json``.

**Methods** (the ``method`` column): ``fixed``, ``fixed+dob``, ``vpm+dob`` (the scenario's estimator),
``fixed+ilc:norm_optimal`` and ``fixed+ilc:inverse`` (lifted ILC, learning a signal), ``bf`` (theta_ff fitted to
the model's inverse on each trial's reference), ``bf+ilc:bf`` and ``bf+dob+ilc:bf`` (ILC with basis functions,
from the model's fit on trial 1), ``bf[adapt=rls]`` and ``bf+dob[adapt=rls]`` (the online filtered-basis RLS of
:mod:`toolbox.parts.basis` with ``Config.forgetting``; each trial starts from the theta_ff the last one ended with,
as an adaptive feedforward that keeps running between tasks; trial 1 from the model's fit).  Methods that do not
learn run each trial's scenario once.

Writes ``table.csv`` (plant, task, trial, reference kind, method, rms_e, max_abs_e, max_abs_u, rms_e_after_1s,
theta_ff: the parameters the trial used, in the basis's order, for the bf methods; the RLS's at the trial's end),
``table.md`` (the last trial of every method, the best per plant and task, and the settings' table),
``choices.csv`` (the settings the issue does not fix, :data:`CHOICES`, one at a time on the non-repetitive task:
W_d of ILC with basis functions, the jerk term, the RLS's forgetting), ``trials.png`` (RMS e against trial) and
``manifest.json``.  A method that fails (refused, diverged, lost) is a row with its status, and the
others still run.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from .. import machines, paper
from ..errors import ToolboxError
from ..parts.ilc import ILCConvergenceWarning
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import simulate
from ..run.trials import run_trials
from ..scenario import Scenario
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = ("basis-function feedforward (model fit, ILC with basis functions, online RLS) vs VPM, DOB and lifted ILC "
           "over repetitive and non-repetitive tasks")

#: The plants the study runs on: the paper's and the EMPS drive.
PLANTS = ("paper", "emps")
#: Trials on the same reference, or on a new reference each trial.
TASKS = ("repetitive", "non-repetitive")
#: The methods compared, basis-function feedforward and its baselines.
METHODS = ("fixed", "fixed+dob", "vpm+dob", "fixed+ilc:norm_optimal", "fixed+ilc:inverse", "fixed+ilc:nlp", "bf",
           "bf+ilc:bf", "bf+dob+ilc:bf", "bf[adapt=rls]", "bf+dob[adapt=rls]")
#: The columns of the study's table, one row per plant, task, trial and method.
COLUMNS = ("plant", "task", "trial", "reference", "method", "rms_e", "max_abs_e", "max_abs_u", "rms_e_after_1s",
           "theta_ff", "status")
#: The basis terms (``[bf] terms``) per plant.
TERMS = {"paper": ("acc", "vel"), "emps": ("acc", "vel", "coulomb", "const")}
#: The families of the README's comparison: method -> family.
FAMILIES = {"fixed": "model inverse", "fixed+dob": "DOB", "vpm+dob": "VPM", "fixed+ilc:norm_optimal": "lifted ILC",
            "fixed+ilc:inverse": "lifted ILC", "fixed+ilc:nlp": "optimisation-based ILC (NLP)",
            "bf": "basis functions (model)", "bf+ilc:bf": "basis-function ILC",
            "bf+dob+ilc:bf": "basis-function ILC", "bf[adapt=rls]": "adaptive feedforward",
            "bf+dob[adapt=rls]": "adaptive feedforward"}


#: Settings the issue does not fix, varied one at a time on the non-repetitive task: (method, dotted key, values);
#: the first value of each is the main table's.  ``bf.terms`` "+jerk" adds the jerk term to the plant's basis.
CHOICES = (
    ("bf+ilc:bf", "ilc.weight_dtheta", (0.0, 0.1, 1.0)),
    ("bf+dob+ilc:bf", "ilc.weight_dtheta", (0.0, 1.0)),
    ("bf+ilc:bf", "bf.terms", ("main", "+jerk")),
    ("bf[adapt=rls]", "bf.forgetting", (0.999, 1.0, 0.995)),
    ("bf+dob[adapt=rls]", "bf.forgetting", (0.999, 1.0, 0.995)),
)


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    plants: Sequence[str] = PLANTS
    tasks: Sequence[str] = TASKS
    methods: Sequence[str] = METHODS
    trials: int = 8
    seed: int = 0
    paper_duration: float = 4.0
    emps_duration: float | None = None   # None: the scenario's 10 s
    forgetting: float = 0.999            # the online RLS's lambda (a memory of 1000 samples)
    workers: int = 2                     # processes, one (plant, task) block each
    choices: Sequence[tuple] = CHOICES   # () skips the settings' table
    choice_task: str = "non-repetitive"


def plant_scenario(plant: str, config: Config) -> Scenario:
    """The plant's scenario with its basis (module docstring)."""
    if plant == "paper":
        sc = paper.scenario("fig5b").with_values({"duration": config.paper_duration})
    elif plant == "emps":
        sc = machines.scenario("emps")
        if config.emps_duration is not None:
            sc = sc.with_values({"duration": config.emps_duration})
    else:
        raise ToolboxError(f"basis_ff: unknown plant {plant!r}; expected one of {', '.join(PLANTS)}")
    return sc.with_values({"bf.terms": list(TERMS[plant])})


def task_values(plant: str, task: str, config: Config) -> list[dict[str, Any]]:
    """Per-trial scenario values (dotted keys) of a task: none for ``repetitive``."""
    if task == "repetitive":
        return [{} for _ in range(config.trials)]
    if task != "non-repetitive":
        raise ToolboxError(f"basis_ff: unknown task {task!r}; expected one of {', '.join(TASKS)}")
    rng = np.random.default_rng([config.seed, PLANTS.index(plant) if plant in PLANTS else 99])
    out = []
    for j in range(config.trials):
        if plant == "emps":
            out.append({"reference": {"kind": "scurve", "distance": float(rng.uniform(0.1, 0.3)),
                                      "v_max": float(rng.uniform(0.09, 0.16)), "a_max": float(rng.uniform(0.5, 1.0)),
                                      "j_max": 100.0, "dwell": 0.5}})
        elif j % 3 == 0:
            out.append({"reference": {"kind": "sine", "amplitude": float(rng.uniform(0.7, 2.1)), "omega": 1.0}})
        elif j % 3 == 1:
            out.append({"reference": {"kind": "sine", "amplitude": 1.4, "omega": float(rng.uniform(0.5, 2.0))}})
        else:
            out.append({"reference": {"kind": "scurve", "distance": float(rng.uniform(0.5, 1.5)), "v_max": 1.0,
                                      "a_max": 5.0, "j_max": 100.0, "dwell": 0.5}})
    return out


def _theta_text(theta) -> str:
    return "" if theta is None else " ".join(f"{float(v):.6g}" for v in theta)


def _row(plant, task, trial, reference, method, metrics=None, status="ok", theta=None) -> dict[str, Any]:
    m = metrics or {}
    nan = float("nan")
    return {"plant": plant, "task": task, "trial": trial, "reference": reference, "method": method,
            "rms_e": m.get("rms_e", nan),
            "max_abs_e": m.get("max_abs_e", nan), "max_abs_u": m.get("max_abs_u", nan),
            "rms_e_after_1s": m.get("rms_e_after_1s", nan), "theta_ff": _theta_text(theta), "status": status}


def _bf_theta(res):
    ff = next((b for b in res.loop.blocks if b.name == "feedforward"), None)
    return getattr(ff, "theta", None) if getattr(ff, "terms", None) else None


def _static(sc, method, values):
    """A method that does not learn: each trial's scenario once."""
    out = []
    for v in values:
        res = simulate(sc.with_values(v) if v else sc, method)
        out.append((res.metrics, "ok", _bf_theta(res)))
    return out


def _adaptive(sc, method, values):
    """The online RLS (``sc`` has ``[bf] adapt = "rls"``), carrying theta_ff from the end of one trial to the start
    of the next."""
    base = method.split("[")[0]
    terms = sc.bf.terms
    theta = None
    out = []
    for v in values:
        vals = dict(v)
        if theta is not None:
            vals["bf.theta"] = theta
        res = simulate(sc.with_values(vals), base)
        theta = [float(res[f"theta_ff_{t}"][-1]) for t in terms]
        out.append((res.metrics, "ok", theta))
    return out


def _learning(sc, method, values, config: Config):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ILCConvergenceWarning)
        res = run_trials(sc, method, trials=config.trials, trial_values=values)
    status = "diverged" if res.diverged else "ok"
    if caught and status == "ok":
        status = "ok; " + str(caught[0].message)[:120]
    thetas = res.theta_ff if res.theta_ff is not None else [None] * len(res.metrics)
    out = [(m, status, th) for m, th in zip(res.metrics, thetas)]
    return out + [(None, "stopped (diverged)", None)] * (config.trials - len(out))


def _method_rows(plant: str, task: str, method: str, config: Config, extra=None) -> list[dict[str, Any]]:
    """One method over the trials of a plant and task (``extra``: dotted values set on the scenario first)."""
    sc = plant_scenario(plant, config)
    values = task_values(plant, task, config)
    kinds = [v.get("reference", {}).get("kind", sc.reference.kind) for v in values]
    adaptive = method.endswith("[adapt=rls]")
    try:
        if adaptive:
            sc = sc.with_values({"bf.adapt": "rls", "bf.forgetting": config.forgetting})
        if extra:   # after the defaults: a choice may override them
            sc = sc.with_values(extra)
        plain = sc.with_values({"method.estimator": None})
        if adaptive:
            got = _adaptive(plain, method, values)
        elif "+ilc" in method:
            got = _learning(plain, method, values, config)
        else:
            got = _static(sc if method.startswith("vpm") else plain, method, values)
    except ToolboxError as exc:  # refused or lost: a row that says so, the other methods still run
        status = " ".join(f"{type(exc).__name__}: {exc}".split())[:160]
        return [_row(plant, task, j + 1, kinds[j], method, None, status) for j in range(config.trials)]
    return [_row(plant, task, j + 1, kinds[j], method, m, s, th) for j, (m, s, th) in enumerate(got)]


def run_block(plant: str, task: str, config: Config) -> list[dict[str, Any]]:
    """Every method of ``config`` on one plant and task: the rows of ``table.csv``."""
    return [r for method in config.methods for r in _method_rows(plant, task, method, config)]


def choice_value(plant: str, key: str, value: Any) -> Any:
    """The scenario value of a choice (``bf.terms``: "main" is the plant's basis, "+jerk" adds jerk after vel)."""
    if key != "bf.terms":
        return value
    terms = list(TERMS[plant])
    return terms if value == "main" else terms[:2] + ["jerk"] + terms[2:]


def choice_label(plant: str, key: str, value: Any) -> str:
    v = choice_value(plant, key, value)
    return " ".join(v) if isinstance(v, (list, tuple)) else str(v)


def run_choice(plant: str, method: str, key: str, value: Any, config: Config) -> list[dict[str, Any]]:
    """One setting of :data:`CHOICES` on ``config.choice_task``: its rows, labelled with the setting."""
    rows = _method_rows(plant, config.choice_task, method, config, {key: choice_value(plant, key, value)})
    return [{**r, "setting": key, "value": choice_label(plant, key, value)} for r in rows]


def _block(args):
    if args[0] == "choice":
        return run_choice(*args[1:])
    return run_block(*args)


def run(config: Config = Config()) -> dict[str, Any]:
    blocks: list[tuple] = [(p, t, config) for p in config.plants for t in config.tasks]
    # the main table's setting of each choice is not run again: its rows come from the main block
    blocks += [("choice", p, m, k, v, config) for p in config.plants for m, k, vals in config.choices
               for v in vals[1:] if m in config.methods and config.choice_task in config.tasks]
    if config.workers > 1 and len(blocks) > 1:
        with ProcessPoolExecutor(min(config.workers, len(blocks)), mp_context=get_context("fork")) as pool:
            parts = list(pool.map(_block, blocks))
    else:
        parts = [_block(b) for b in blocks]
    n_main = len(config.plants) * len(config.tasks)
    rows = [r for part in parts[:n_main] for r in part]
    choice_rows = [r for part in parts[n_main:] for r in part]
    for p in config.plants:
        for m, k, vals in config.choices:
            main = [r for r in rows if r["plant"] == p and r["task"] == config.choice_task and r["method"] == m]
            choice_rows += [{**r, "setting": k, "value": choice_label(p, k, vals[0])} for r in main]
    scenarios = [plant_scenario(p, config) for p in config.plants]
    return {"rows": rows, "choices": choice_rows, "scenarios": scenarios,
            "values": {f"{p}/{t}": task_values(p, t, config) for p in config.plants for t in config.tasks}}


def _settled(rows: Sequence[dict[str, Any]]) -> float:
    """Mean rms_e over trials 2..N (the learning past its first trial); nan where a trial did not run."""
    vals = [r["rms_e"] for r in rows if r["trial"] > 1]
    return float(np.mean(vals)) if vals and all(math.isfinite(v) for v in vals) else float("nan")


def choice_summary(results: dict[str, Any], config: Config) -> list[dict[str, Any]]:
    """Per plant, method, setting and value: the mean rms_e over trials 2..N of ``config.choice_task`` and the
    method's rank by it among the main table's other methods (1 = best); a rank that moves with the value is a
    conclusion that flips with the setting."""
    main = results["rows"]
    out = []
    for p in config.plants:
        others = {m: _settled([r for r in main if r["plant"] == p and r["task"] == config.choice_task
                               and r["method"] == m]) for m in config.methods}
        for m, k, vals in config.choices:
            for v in vals:
                label = choice_label(p, k, v)
                rows = sorted((r for r in results["choices"] if r["plant"] == p and r["method"] == m
                               and r["setting"] == k and r["value"] == label), key=lambda r: r["trial"])
                if not rows:
                    continue
                stat = _settled(rows)
                rank = (1 + sum(1 for o, x in others.items() if o != m and math.isfinite(x) and x < stat)
                        if math.isfinite(stat) else "")
                out.append({"plant": p, "method": m, "setting": k, "value": label, "mean_rms_e_trials_2_on": stat,
                            "rank": rank, "status": rows[-1]["status"][:60]})
    return out


def last_trial(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The last trial's row of every (plant, task, reference kind, method): on the paper's non-repetitive task the
    sines start moving at t = 0 and the s-curves at rest, and the families rank differently on the two."""
    last: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        key = (r["plant"], r["task"], r["reference"], r["method"])
        if key not in last or r["trial"] > last[key]["trial"]:
            last[key] = r
    return list(last.values())


def winners(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per plant, task and reference kind: the best method of each family at its last trial, best first."""
    out = []
    final = [r for r in last_trial(rows) if math.isfinite(r["rms_e"])]
    for key in dict.fromkeys((r["plant"], r["task"], r["reference"]) for r in final):
        plant, task, reference = key
        fam: dict[str, dict[str, Any]] = {}
        for r in final:
            if (r["plant"], r["task"], r["reference"]) != key:
                continue
            f = FAMILIES.get(r["method"], r["method"])
            if f not in fam or r["rms_e"] < fam[f]["rms_e"]:
                fam[f] = r
        for f, r in sorted(fam.items(), key=lambda kv: kv[1]["rms_e"]):
            out.append({"plant": plant, "task": task, "reference": reference, "trial": r["trial"], "family": f,
                        "best method": r["method"], "rms_e": r["rms_e"]})
    return out


def column_label(plant: str, task: str, reference: str) -> str:
    return f"{plant} {task} ({reference})"


def readme_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, str]]:
    """The README's table: a row per method, its family and its last-trial rms_e (3 significant digits) per plant,
    task and reference kind; "refused" where the method did not run."""
    final = last_trial(rows)
    keys = list(dict.fromkeys((r["plant"], r["task"], r["reference"]) for r in final))
    got = {(r["plant"], r["task"], r["reference"], r["method"]): r for r in final}
    out = []
    for method in dict.fromkeys(r["method"] for r in final):
        row = {"method": method, "family": FAMILIES.get(method, "")}
        for key in keys:
            r = got.get((*key, method))
            row[column_label(*key)] = ("" if r is None else f"{r['rms_e']:.3g}" if math.isfinite(r["rms_e"])
                                       else "refused" if not r["status"].startswith("ok") else "nan")
        out.append(row)
    return out


def plot(rows: Sequence[dict[str, Any]], path: Path, config: Config) -> None:
    from matplotlib.figure import Figure

    plants, tasks = list(config.plants), list(config.tasks)
    fig = Figure(figsize=(6.5 * len(tasks), 3.6 * len(plants)))
    fig.subplots_adjust(left=0.07, right=0.98, top=0.93, bottom=0.08, hspace=0.4, wspace=0.2)
    axes = fig.subplots(len(plants), len(tasks), squeeze=False)
    for i, plant in enumerate(plants):
        for j, task in enumerate(tasks):
            ax = axes[i, j]
            for k, method in enumerate(config.methods):
                pts = sorted((r["trial"], r["rms_e"]) for r in rows if r["plant"] == plant and r["task"] == task
                             and r["method"] == method and math.isfinite(r["rms_e"]))
                if pts:
                    learns = "ilc" in method or "adapt" in method
                    ax.semilogy(*zip(*pts), "o-" if learns else "--", ms=3, lw=1.0, color=f"C{k % 10}",
                                label=method)
            ax.set_title(f"{plant}: {task}", fontsize="small")
            ax.set_xlabel("trial")
            ax.grid(True, which="both", alpha=0.25)
        axes[i, 0].set_ylabel("RMS e")
    axes[0, 0].legend(fontsize="x-small", ncol=2)
    fig.savefig(path, dpi=100)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = results["rows"]
    write_csv(out / "table.csv", [{k: r[k] for k in COLUMNS} for r in rows])
    final = [{k: r[k] for k in COLUMNS} for r in last_trial(rows)]
    terms = ", ".join(f"{p}: {', '.join(TERMS[p])}" for p in config.plants)
    md = ["# Basis-function feedforward: the last trial of every method and reference kind\n\n",
          "rms_e in the plant's units (paper: rad, emps: m); status 'ok' unless refused or diverged; theta_ff in "
          f"the basis's order ({terms}).\n\n",
          markdown_table(final), "\n# Best of each family per plant, task and reference kind (last trial)\n\n",
          markdown_table(winners(rows))]
    if results.get("choices"):
        write_csv(out / "choices.csv", [{**{k: r[k] for k in COLUMNS}, "setting": r["setting"], "value": r["value"]}
                                        for r in results["choices"]])
        summary = choice_summary(results, config)
        md += [f"\n# Settings the issue does not fix ({config.choice_task} task)\n\n",
               f"Mean rms_e over trials 2-{config.trials} and the rank by it among the {len(config.methods)} "
               "methods above (1 = best); the first value of each setting is the main table's.\n\n",
               markdown_table(summary)]
    (out / "table.md").write_text("".join(md))
    plot(rows, out / "trials.png", config)
    write_manifest(out, results["scenarios"], {"study": "basis_ff", "config": asdict(config),
                                               "task_values": results["values"]})


def main(out: str | Path = "results/basis_ff", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
