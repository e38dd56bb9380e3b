"""Study ``sysid``: machine data in (issue 28). A closed-loop identification experiment on three plants, the
frequency response and the model fitted to it, and what the identified model does to the tracking.

**Cases.** Each one is an experiment (:func:`toolbox.sysid.experiment.run_experiment`): a periodic random-phase
multisine ``w`` at the plant input, ``u = C[e] + w``, while the scenario's controller holds the axis, and the log
the drive would record (y measured: with the encoder's quantisation and the stated noise).

* ``paper``: the paper's plant P(z) (fig5b's) under its PD at standstill, theta held at 1, noise sigma 1e-5 on y;
* ``paper_theta_varying``: the same with fig5b's theta(k) = 1 + 0.1 sin t acting during the experiment, the
  machine whose gain varies, measured as if it were LTI (the truth compared with: P at theta = 1);
* ``emps``: the EMPS drive (:mod:`toolbox.machines`: Coulomb friction, offset, cascade controller, +-10 V), its
  encoder quantised at 5e-8 m, noise sigma 1e-6 m, the multisine riding on a constant-velocity move of 0.02 m/s
  (the axis slides one way: the friction is a constant force, which the periodic FRF removes as drift);
* ``emps_standstill``: the same at standstill, where the friction changes sign with the velocity: the contrast
  that says why the ride;
* ``resonant``: a motion servo of our own, 100 wn^2 / (s (tau s + 1) (s^2 + 2 zeta wn s + wn^2)), tau = 5 ms,
  a resonance at 120 Hz with zeta = 0.05, ZOH at 1 kHz, under a PD with a 20 Hz lowpass given in continuous
  time (sampled by Tustin), noise sigma 2e-5 on y.

**Estimates.** The FRF by periodic averaging with the indirect S_wy / S_wu (:func:`toolbox.sysid.estimate_frf`;
the first period is the loop's transient and is dropped); the model by :func:`toolbox.sysid.fit_frf` at the
order the physics gives (the integrator fixed at z = 1, or for the EMPS the continuous g / (M s^2 + F_v s)
sampled by ZOH), and beside it the order MDL selects.  The errors are ``|H_est / H - 1|`` against the true linear
model over the excited lines, median and 90th percentile, for the FRF and for the model; for the EMPS the
recovered M = g / b_0 and F_v = a_1 M from the continuous fit b_0 / (s^2 + a_1 s) with the known gain g = 35.15.

**Consequence.** fixed+dob and vpm+dob on fig5b (the ``paper`` cases' models) and on ``emps`` (the EMPS cases'),
run with the identified model as ``[model]`` and with the true linear model: the ratio of their RMS e.

Every number comes from a run at the seeds of :class:`Config` (the multisine's phases and the noise); the table
gives each seed's row, ``table.md`` the worst over the seeds beside the bounds of issue 28.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np

from .. import machines, paper
from ..assembly.validate import validate
from ..errors import ToolboxError
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import Run, simulate_many
from ..scenario import Scenario
from ..sysid import estimate_frf, fit_frf
from ..sysid.experiment import excite, run_experiment
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "machine data in: closed-loop multisine, FRF, fitted model and its control consequence"

#: The study's cases (:data:`CASE_SPECS`).
CASES = ("paper", "paper_band_above_r", "paper_discrete", "paper_theta_varying", "emps", "emps_standstill",
         "resonant")
#: The methods run on the identified model, to show its control consequence.
CONTROL_METHODS = ("fixed+dob", "vpm+dob")
#: The EMPS's published parameters (Janot et al. 2019) and its known actuator gain.
EMPS_GAIN, EMPS_MASS, EMPS_VISCOUS = 35.15, 95.1089, 203.5034
#: Issue 28's bounds, shown beside the worst seed.
BOUNDS = {"M_error": 0.02, "F_v_error": 0.05, "control_ratio": 1.10}
#: The resonant servo (module docstring).
RESONANT = {"Ts": 1e-3, "tau": 0.005, "f_res": 120.0, "zeta": 0.05, "gain": 100.0}


@dataclass(frozen=True)
class Case:
    """One experiment: its scenario's name, the excitation and the ride, the noise, and the fit's structure."""

    name: str
    period: int
    periods: int
    band: tuple[float, float]
    amplitude: float                 # RMS of w, in the plant input's units
    noise: float                     # sigma of the noise on y, in y's units
    velocity: float = 0.0            # the ride r = v t (0: standstill)
    nb: int = 1
    na: int = 2
    integrators: int = 1
    continuous: bool = False
    control: str | None = None       # the scenario the identified model is tried on


#: Each case's experiment and fit: name -> :class:`Case`.
CASE_SPECS: dict[str, Case] = {
    "paper": Case("paper", 2500, 6, (0.1, 50.0), 2.0, 1e-5, nb=0, continuous=True, control="fig5b"),
    "paper_band_above_r": Case("paper_band_above_r", 1000, 6, (0.25, 50.0), 2.0, 1e-5, nb=0, continuous=True,
                               control="fig5b"),
    "paper_discrete": Case("paper_discrete", 2500, 6, (0.1, 50.0), 2.0, 1e-5, control="fig5b"),
    "paper_theta_varying": Case("paper_theta_varying", 2500, 6, (0.1, 50.0), 2.0, 1e-5, nb=0, continuous=True,
                                control="fig5b"),
    "emps": Case("emps", 4000, 6, (0.25, 50.0), 1.0, 1e-6, velocity=0.02, nb=0, na=2, continuous=True,
                 control="emps"),
    "emps_standstill": Case("emps_standstill", 4000, 6, (0.25, 50.0), 1.0, 1e-6, nb=0, na=2, continuous=True,
                            control="emps"),
    "resonant": Case("resonant", 2000, 6, (0.5, 200.0), 0.5, 4e-4, nb=3, na=4),
}


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    cases: Sequence[str] = CASES
    seeds: Sequence[int] = (0, 1, 2)     # the multisine's phases; the noise's seed is seed + 1
    control: bool = True                 # the consequence runs (fixed+dob, vpm+dob with each model)
    specs: dict[str, Case] = field(default_factory=lambda: dict(CASE_SPECS))


def resonant_scenario() -> Scenario:
    """The resonant servo of the module docstring, its PD + lowpass given in continuous time (Tustin)."""
    p = RESONANT
    wn = 2 * math.pi * p["f_res"]
    den = np.polymul([p["tau"], 1.0, 0.0], [1.0, 2 * p["zeta"] * wn, wn ** 2])
    return Scenario.from_dict({
        "name": "resonant", "Ts": p["Ts"], "duration": 1.0,
        "description": "motion servo: integrator, 5 ms lag, resonance 120 Hz zeta 0.05; PD + 20 Hz lowpass",
        "plant": {"continuous": {"num": [p["gain"] * wn ** 2], "den": [float(v) for v in den]}},
        "controller": control.tf([0.11 * 0.08, 0.11], [1 / (2 * math.pi * 20.0), 1.0]),
        "reference": {"kind": "sine", "amplitude": 0.01, "omega": 6.0},
        "method": {"feedforward": "fixed", "inverse": "zpetc"}})


def experiment_scenario(case: Case, seed: int) -> Scenario:
    """The machine of ``case`` with its noise (seeded) on y."""
    noise = {"sigma": case.noise, "seed": seed + 1}
    if case.name.startswith("paper"):
        sc = paper.scenario("fig5b")
        values: dict[str, Any] = {"noise": noise}
        if case.name == "paper":
            values["plant.theta"] = {"kind": "constant", "value": 1.0}
        return sc.with_values(values)
    if case.name.startswith("emps"):
        return machines.scenario("emps").with_values({"plant.params.quantization": 5e-8, "noise": noise})
    return resonant_scenario().with_values({"noise": noise})


def true_model(case: Case, sc: Scenario) -> control.TransferFunction:
    """The linear model the estimates are compared with: P at theta = 1 (for the EMPS the ZOH of the published
    g / (M s^2 + F_v s))."""
    if case.name.startswith("emps"):
        return control.sample_system(control.tf([EMPS_GAIN], [EMPS_MASS, EMPS_VISCOUS, 0.0]), sc.Ts, "zoh")
    return sc.plant_tf


def _response(tf: control.TransferFunction, f_hz: np.ndarray) -> np.ndarray:
    z = np.exp(2j * np.pi * f_hz * tf.dt)
    return np.polyval(tf.num[0][0], z) / np.polyval(tf.den[0][0], z)


def _errors(est: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    r = np.abs(est / truth - 1.0)
    return float(np.median(r)), float(np.percentile(r, 90))


def identify_case(case: Case, seed: int) -> dict[str, Any]:
    """The experiment, the FRF, the fit at the case's order and the order MDL selects; one row of the table."""
    sc = experiment_scenario(case, seed)
    w = excite(sc.Ts, period=case.period, periods=case.periods, band=case.band, amplitude=case.amplitude, seed=seed)
    lg = run_experiment(sc, w.signal, velocity=case.velocity, meta=w.meta)
    frf = estimate_frf(lg)
    ft = fit_frf(frf, case.nb, case.na, integrators=case.integrators, continuous=case.continuous)
    auto = fit_frf(frf, integrators=case.integrators)   # discrete: MDL over continuous orders costs ~100x more
    H = _response(true_model(case, sc), frf.f_hz)
    y0 = lg.y - lg.r                              # the loop's deviation from the ride, what the noise competes with
    row: dict[str, Any] = {
        "case": case.name, "seed": seed, "noise_sigma": case.noise,
        "noise_to_rms_y": case.noise / float(np.sqrt(np.mean((y0 - y0.mean()) ** 2))),
        "lines": len(frf.f_hz), "band_hz": f"{case.band[0]:g}-{case.band[1]:g}",
        "periods_averaged": frf.averages, "velocity": case.velocity}
    row["frf_median"], row["frf_p90"] = _errors(frf.response, H)
    row["model_median"], row["model_p90"] = _errors(ft.response(frf.f_hz), H)
    row.update({"order": f"{ft.nb},{ft.na}", "mdl_order": f"{auto.nb},{auto.na}", "stable": ft.stable})
    if case.name.startswith("emps"):
        num, den = ft.continuous.num[0][0], ft.continuous.den[0][0]
        b0, a1 = num[-1] / den[0], den[1] / den[0]
        M = EMPS_GAIN / b0
        row.update({"M": M, "M_error": M / EMPS_MASS - 1.0, "F_v": a1 * M, "F_v_error": a1 * M / EMPS_VISCOUS - 1.0})
    vel = np.diff(lg.y[case.period:]) / sc.Ts
    row["min_velocity"] = float(vel.min()) if case.velocity else ""
    return {"row": row, "model": {"num": [float(v) for v in ft.num], "den": [float(v) for v in ft.den]},
            "frf": frf, "fit": ft, "truth": H, "scenario": sc}


def _rms_e(res) -> float:
    return float(res.metrics["rms_e"])


def _variants(sc: Scenario) -> list[tuple[str, str, dict[str, Any]]]:
    """(inverse, qs_input, values): the scenario's own; ZPETC where its inverse is another (an identified model
    near a sampling zero at z = -1 may have it just outside the circle, where the exact inverse is refused:
    recorded, not hidden); and QS as a parallel loop, where it is open loop (``qs_input = "u"`` runs the model
    open loop, so a model error at the reference's frequency accumulates in phi) where the controller is one
    C(z) on e (a cascade's second path cannot be copied)."""
    inv, qs = sc.method.inverse, sc.method.qs_input
    out = [(inv, qs, {})]
    if inv != "zpetc":
        out.append(("zpetc", qs, {"method.inverse": "zpetc"}))
    if qs != "parallel_loop" and sc.controller_parts[1] is None:
        out.append((inv, "parallel_loop", {"method.qs_input": "parallel_loop"}))
    return out


def control_runs(ident: list[dict[str, Any]], specs: dict[str, Case]) -> tuple[list[dict[str, Any]], list]:
    """fixed+dob and vpm+dob on each case's control scenario, with the true linear model and with each seed's
    identified model as ``[model]``, under each inverse of ``_variants``: rows with the ratio of RMS e, or
    the refusal's message where validation refuses the identified model."""
    bases: dict[str, Scenario] = {}
    for item in ident:
        name = specs[item["row"]["case"]].control
        if name is not None and name not in bases:
            bases[name] = paper.scenario(name) if name in paper.SCENARIOS else machines.scenario(name)
    runs, keys, refused = [], [], {}
    for i, item in [(None, None), *enumerate(ident)]:
        for name, base in bases.items():
            if i is not None and specs[item["row"]["case"]].control != name:
                continue
            for inv, qs, values in _variants(base):
                for m in CONTROL_METHODS:
                    try:
                        sc = validate(base.with_values({**values, **({"model": item["model"]} if item else {})}), [m])
                    except ToolboxError as exc:
                        refused[(name, inv, qs, m, i)] = str(exc)
                        continue
                    runs.append(Run(sc, m))
                    keys.append((name, inv, qs, m, i))
    got: dict[tuple, Any] = dict(zip(keys, simulate_many(runs, reduce=_rms_e)))
    rows = []
    for item_i, item in enumerate(ident):
        name = specs[item["row"]["case"]].control
        if name is None:
            continue
        for inv, qs, _ in _variants(bases[name]):
            for m in CONTROL_METHODS:
                true, rms = got.get((name, inv, qs, m, None)), got.get((name, inv, qs, m, item_i))
                ok = isinstance(true, float) and isinstance(rms, float)
                note = refused.get((name, inv, qs, m, item_i)) or (str(rms) if not isinstance(rms, float) else "")
                rows.append({"case": item["row"]["case"], "seed": item["row"]["seed"], "scenario": name,
                             "inverse": inv, "qs_input": qs, "method": m, "rms_e_true_model": true if ok else "",
                             "rms_e_identified": rms if ok else "", "ratio": rms / true if ok else "",
                             "note": note[:160]})
    return rows, list(bases.values())


def run(config: Config = Config()) -> dict[str, Any]:
    ident = [identify_case(config.specs[c], s) for c in config.cases for s in config.seeds]
    rows = [it["row"] for it in ident]
    ctrl, used = control_runs(ident, config.specs) if config.control else ([], [])
    return {"rows": rows, "control": ctrl, "ident": ident,
            "scenarios": [it["scenario"] for it in ident if it["row"]["seed"] == config.seeds[0]] + used}


#: The columns of the identification table, one row per case and seed.
ID_COLUMNS = ("case", "seed", "noise_sigma", "noise_to_rms_y", "velocity", "lines", "band_hz", "periods_averaged",
              "frf_median", "frf_p90", "model_median", "model_p90", "order", "mdl_order", "stable", "M", "M_error",
              "F_v", "F_v_error", "min_velocity")


def summary(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Per case the worst over the seeds (the largest errors, the largest ``|M|`` and ``|F_v|`` errors)."""
    out = []
    for case in dict.fromkeys(r["case"] for r in results["rows"]):
        rs = [r for r in results["rows"] if r["case"] == case]
        s: dict[str, Any] = {"case": case, "seeds": len(rs), "noise_to_rms_y": max(r["noise_to_rms_y"] for r in rs)}
        for k in ("frf_median", "frf_p90", "model_median", "model_p90"):
            s[k] = max(r[k] for r in rs)
        for k in ("M_error", "F_v_error"):
            s[k] = max((abs(r[k]) for r in rs if k in r), default="")
        s["mdl_orders"] = " ".join(sorted({r["mdl_order"] for r in rs}))
        s["stable"] = all(r["stable"] for r in rs)
        out.append(s)
    return out


def control_summary(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Per case, scenario, inverse and method: the worst and best ratio over the seeds, and how many seeds'
    models were refused."""
    out = []
    rows = results["control"]
    fields = ("case", "scenario", "inverse", "qs_input", "method")
    for key in dict.fromkeys(tuple(r[k] for k in fields) for r in rows):
        rs = [r for r in rows if tuple(r[k] for k in fields) == key]
        ran = [r for r in rs if r["ratio"] != ""]
        worst = max((r["ratio"] for r in ran), default="")
        out.append({**dict(zip(fields, key)),
                    "rms_e_true_model": next((r["rms_e_true_model"] for r in ran), ""),
                    "rms_e_identified_worst": max((r["rms_e_identified"] for r in ran), default=""),
                    "ratio_worst": worst, "ratio_best": min((r["ratio"] for r in ran), default=""),
                    "refused": f"{len(rs) - len(ran)} of {len(rs)}",
                    "why": next((r["note"][:90] for r in rs if r["note"]), ""),
                    "within_10_percent": (len(ran) == len(rs) and worst <= BOUNDS["control_ratio"])})
    return out


def plot(results: dict[str, Any], out: Path) -> None:
    from matplotlib.figure import Figure

    first = [it for it in results["ident"] if it["row"]["seed"] == results["rows"][0]["seed"]]
    fig = Figure(figsize=(10, 2.8 * len(first)), layout="constrained")
    axes = fig.subplots(len(first), 2, squeeze=False)
    for (ax_m, ax_r), it in zip(axes, first):
        frf, ft, H = it["frf"], it["fit"], it["truth"]
        ax_m.loglog(frf.f_hz, np.abs(H), "k-", lw=1.2, label="truth")
        ax_m.loglog(frf.f_hz, np.abs(frf.response), ".", ms=2.5, label="FRF")
        ax_m.loglog(frf.f_hz, np.abs(ft.response(frf.f_hz)), "--", lw=0.9, label=f"model {ft.nb},{ft.na}")
        ax_m.set_title(f"{it['row']['case']} (seed {it['row']['seed']})", fontsize="small")
        ax_m.set_ylabel("|P|")
        ax_m.legend(fontsize="x-small")
        ax_r.loglog(frf.f_hz, np.maximum(np.abs(frf.response / H - 1), 1e-9), ".", ms=2.5, label="FRF")
        ax_r.loglog(frf.f_hz, np.maximum(np.abs(ft.response(frf.f_hz) / H - 1), 1e-9), "-", lw=0.9, label="model")
        ax_r.set_ylabel("|H_est / H - 1|")
        ax_r.legend(fontsize="x-small")
        for ax in (ax_m, ax_r):
            ax.grid(True, which="both", alpha=0.25)
    for ax in axes[-1]:
        ax.set_xlabel("f [Hz]")
    fig.savefig(out / "frf.png", dpi=100)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = [{k: r.get(k, "") for k in ID_COLUMNS} for r in results["rows"]]
    write_csv(out / "table.csv", rows)
    text = ["# sysid: identification from a closed-loop multisine (worst over the seeds)", "",
            f"Bounds of issue 28: M within {BOUNDS['M_error']:.0%}, F_v within {BOUNDS['F_v_error']:.0%}, RMS e with "
            f"the identified model at most {BOUNDS['control_ratio'] - 1:.0%} worse.", "",
            markdown_table(summary(results))]
    if results["control"]:
        write_csv(out / "control.csv", results["control"])
        text += ["", "## Control with the identified model as [model] (worst and best over the seeds)", "",
                 markdown_table(control_summary(results))]
    text += ["", "## Every seed", "", markdown_table(rows)]
    (out / "table.md").write_text("\n".join(text))
    plot(results, out)
    cfg = asdict(config)
    cfg["specs"] = {k: asdict(v) for k, v in config.specs.items()}
    write_manifest(out, results["scenarios"], {"study": "sysid", "config": cfg,
                                               "models": [{**it["row"], **it["model"]} for it in results["ident"]]})


def main(out: str | Path = "results/sysid", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)
