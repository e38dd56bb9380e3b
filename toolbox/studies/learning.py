"""Study ``learning``: learning on a machine from its logs (issue 29).

**The machine** is an EMPS drive (:mod:`toolbox.machines`) that is not the model: 20 % more mass, 50 % more
viscous friction, the Coulomb friction (20.39 N) and the force offset (-3.16 N) that the linear model lacks, its
encoder quantised at 5e-8 m, noise sigma 1e-6 m on the measured position drawn afresh every trial (seed = the
trial's number).  It runs as :func:`toolbox.learning.run_machine` runs it (``python -m toolbox machine``): the
cascade controller, u = C[e] + u_ff, and a log.  Trial 0 runs with u_ff = 0, as a fresh machine would.

**The learner** (:func:`toolbox.learn`) sees only the logs and a scenario: the published EMPS's model
(``model = "published"``: the ZOH of g / (M s^2 + F_v s) with the published M and F_v) or the model identified
on this machine by a closed-loop multisine riding at 0.02 m/s (``model = "identified"``: the continuous fit of
:mod:`toolbox.sysid`, as ``python -m toolbox experiment`` + ``identify`` give it).  Laws: ``inverse`` with its
learning filter Q a 2nd-order Butterworth at 100 Hz (the learner's ``[ilc]``; its default law) and at the
``[ilc]`` default of 10 Hz, at 100 Hz with the DOB in the machine's loop (and the learner's), ``ptype``,
``bf`` with the default terms (acc, vel) and with the terms the physics
has (acc, vel, coulomb, const), and ``norm_optimal``, refused at N = 10,000 > ``[ilc] max_samples`` (its row
says so).  The loop runs in this process with the logs in memory; ``tests/test_learning.py`` shows that the
same steps through files and a machine process give the same numbers.

**Baselines** on the same machine, the same noise as trial 0: no feedforward, the model's own fixed feedforward
(ZPETC of the learner's model) and the same with the DOB.

Every RMS e is of r - y as the machine's log has it (the measured y: noise and quantisation included), so the
learned and the baseline rows are measured alike.  Writes ``table.csv`` (every law and trial), ``table.md``
(the last trial against trial 0 and the fixed feedforward, with the bounds of issue 29), ``trials.png`` and
``manifest.json``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import machines
from ..core.systems import coefficients
from ..errors import ToolboxError
from ..learning import learn, run_machine
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import simulate
from ..scenario import Scenario
from ..sysid import estimate_frf, fit_frf
from ..sysid.experiment import excite, run_experiment
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "learning on a machine from its logs: offline ILC steps, a machine that is not the model"

#: (label, law, [ilc] / [bf] values of the learner): the variants of the module docstring.
LAWS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("inverse, Q 100 Hz", "inverse", {}),
    ("inverse, Q 10 Hz (the [ilc] default)", "inverse",
     {"ilc.q_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": 10.0}}),
    ("ptype", "ptype", {}),
    ("bf (acc, vel)", "bf", {"bf.terms": ["acc", "vel"]}),
    ("bf (acc, vel, coulomb, const)", "bf", {"bf.terms": ["acc", "vel", "coulomb", "const"]}),
    ("inverse, Q 100 Hz, machine and learner with the DOB", "inverse", {"method.dob": True}),
    ("norm_optimal", "norm_optimal", {}),
)
#: The learner's model: the published one, or one identified from the machine.
MODELS = ("published", "identified")
#: The machine against the published EMPS (module docstring).
MASS_FACTOR, VISCOUS_FACTOR = 1.2, 1.5
#: Issue 29: the last trial at most this fraction of trial 0's RMS e, and of the fixed feedforward's.
BOUND_TRIAL0, BOUND_FIXED = 0.05, 0.2


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    trials: int = 8
    models: Sequence[str] = MODELS
    laws: Sequence[str] = tuple(label for label, _, _ in LAWS)
    q_cutoff_hz: float = 100.0           # the learner's [ilc] Q for the default law
    noise: float = 1e-6


def machine_scenario(config: Config) -> Scenario:
    """The machine of the module docstring (without its per-trial noise seed)."""
    sc = machines.scenario("emps")
    p = sc.plant.parameters
    return sc.with_values({"name": "emps_heavier", "plant.params.mass": p["mass"] * MASS_FACTOR,
                           "plant.params.viscous": p["viscous"] * VISCOUS_FACTOR, "plant.params.quantization": 5e-8,
                           "noise": {"sigma": config.noise, "seed": 0}, "method.estimator": None,
                           "description": "EMPS with 20 % more mass and 50 % more viscous friction"})


def identified_model(machine: Scenario) -> dict[str, list[float]]:
    """The machine's model from a closed-loop multisine riding at 0.02 m/s (6 x 4 s, 0.25-50 Hz, 1 V RMS): the
    continuous g' / (s (s + a)) through its ZOH, as ``toolbox.sysid`` fits it."""
    w = excite(machine.Ts, period=4000, periods=6, band=(0.25, 50.0), amplitude=1.0, seed=0)
    lg = run_experiment(machine.with_values({"noise.seed": 100}), w.signal, velocity=0.02, meta=w.meta)
    ft = fit_frf(estimate_frf(lg), 0, 2, integrators=1, continuous=True)
    return {"num": [float(v) for v in ft.num], "den": [float(v) for v in ft.den]}


def learner_scenario(model: dict[str, list[float]] | None, config: Config) -> Scenario:
    """The learner's scenario: the published EMPS, or with ``model`` an axis that is that model (as ``[plant]``:
    the loops the laws learn through are built on the plant), the inverse law with Q at ``config.q_cutoff_hz``,
    no estimator."""
    sc = machines.scenario("emps").with_values({
        "method.estimator": None, "ilc.law": "inverse",
        "ilc.q_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": config.q_cutoff_hz}})
    return sc.with_values({"plant": model, "model": None}) if model is not None else sc


def _rms(lg) -> float:
    return float(np.sqrt(np.mean((lg.r - lg.y) ** 2)))


def learn_on_machine(machine: Scenario, learner: Scenario, law: str, trials: int) -> dict[str, Any]:
    """Trial 0 with u_ff = 0, then learn -> replay, ``trials`` logs; their RMS e, the predictions, theta_ff.  The
    machine runs its DOB where the learner's scenario says the loop has one."""
    ff, state, rms, predicted, bound = None, None, [], [], None
    for j in range(trials):
        lg = run_machine(machine, ff, seed=j, dob=bool(learner.method.dob))
        rms.append(_rms(lg))
        got = learn(learner, lg, law=law, state=state)
        ff, state = got.u_ff, got.state
        predicted.append(got.predicted_rms_e)
        bound = bound or got.bound   # the first step checks the condition
    return {"rms": rms, "predicted": predicted, "theta_ff": got.theta_ff, "bound": bound}


def baselines(machine: Scenario, learner: Scenario) -> dict[str, float]:
    """none, the learner model's fixed feedforward (ZPETC) and with the DOB, on the machine at trial 0's noise."""
    num, den = coefficients(learner.model_tf)   # the learner's model, not the machine's own linear part
    sc = machine.with_values({"model": {"num": [float(v) for v in num], "den": [float(v) for v in den]},
                              "noise.seed": 0})
    out = {}
    for m in ("none", "fixed", "fixed+dob"):
        res = simulate(sc, m)
        out[m] = float(np.sqrt(np.mean(res.e_meas ** 2)))
    return out


def run(config: Config = Config()) -> dict[str, Any]:
    machine = machine_scenario(config)
    rows, curves, used = [], {}, [machine]
    ident = identified_model(machine) if "identified" in config.models else None
    for model in config.models:
        learner = learner_scenario(ident if model == "identified" else None, config)
        used.append(learner)
        base = baselines(machine, learner)
        for label, law, values in LAWS:
            if label not in config.laws:
                continue
            row = {"model": model, "law": label, "rms_none": base["none"], "rms_fixed": base["fixed"],
                   "rms_fixed_dob": base["fixed+dob"]}
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")   # ptype's condition: reported in the row, not printed
                    got = learn_on_machine(machine, learner.with_values(values), law, config.trials)
            except ToolboxError as exc:
                rows.append({**row, "note": str(exc)[:140]})
                continue
            curves[(model, label)] = got["rms"]
            last = got["rms"][-1]
            rows.append({**row, "rms_trial0": got["rms"][0], "rms_last": last, "last_over_trial0": last / got["rms"][0],
                         "last_over_fixed": last / base["fixed"], "condition_sup": got["bound"]["sup"],
                         "predicted_last": got["predicted"][-2] if len(got["predicted"]) > 1 else "",
                         "theta_ff": "" if got["theta_ff"] is None else
                         ", ".join(f"{k} {v:.4g}" for k, v in got["theta_ff"].items()),
                         "per_trial": " ".join(f"{v:.3g}" for v in got["rms"]), "note": ""})
    return {"rows": rows, "curves": curves, "scenarios": used, "identified_model": ident}


#: The columns of the study's table, one row per model and law.
COLUMNS = ("model", "law", "rms_trial0", "rms_last", "last_over_trial0", "last_over_fixed", "rms_fixed",
           "rms_fixed_dob", "condition_sup", "theta_ff", "per_trial", "note")


def plot(results: dict[str, Any], out: Path, config: Config) -> None:
    from matplotlib.figure import Figure

    models = list(config.models)
    fig = Figure(figsize=(10, 3.6 * len(models)), layout="constrained")
    axes = fig.subplots(len(models), 1, squeeze=False)[:, 0]
    for ax, model in zip(axes, models):
        for (m, label), rms in results["curves"].items():
            if m == model:
                ax.semilogy(range(len(rms)), rms, "o-", ms=3, lw=0.9, label=label)
        base = next(r for r in results["rows"] if r["model"] == model)
        ax.axhline(base["rms_fixed"], color="k", ls="--", lw=0.8, label="fixed feedforward (ZPETC)")
        ax.axhline(base["rms_fixed_dob"], color="0.5", ls=":", lw=0.8, label="fixed + DOB")
        ax.set_title(f"learner's model: {model}", fontsize="small")
        ax.set_xlabel("trial")
        ax.set_ylabel("RMS e (measured) [m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small", ncol=2)
    fig.savefig(out / "trials.png", dpi=100)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = [{k: r.get(k, "") for k in COLUMNS} for r in results["rows"]]
    write_csv(out / "table.csv", rows)
    (out / "table.md").write_text(
        "# Learning on a machine from its logs (EMPS: mass x 1.2, viscous friction x 1.5, Coulomb and offset the "
        "model lacks; RMS of r - y as measured)\n\n"
        f"Bounds of issue 29 for the default law and bf: the last trial at most {BOUND_TRIAL0:.0%} of trial 0's "
        f"RMS e and at most {BOUND_FIXED:.0%} of the fixed feedforward's.\n\n" + markdown_table(rows))
    plot(results, out, config)
    write_manifest(out, results["scenarios"], {"study": "learning", "config": asdict(config),
                                               "identified_model": results["identified_model"]})


def main(out: str | Path = "results/learning", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)
