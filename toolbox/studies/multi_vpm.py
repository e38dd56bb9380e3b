"""Study ``multi_vpm``: the multi-parameter VPM (:mod:`toolbox.parts.mvpm`) against the single gain, on plants
whose numerator changes.

Cases (theta sine (41) on the output in each, the plant switching P -> P' part-way):

``fig5e``
    The paper's Fig. 5(e): P (36) -> P' (45) at 6 s, reference 1.4 sin(t).  At 1 rad/s P' / P is
    nearly a pure gain (0.78), so the new shape is barely excited.  The built-in switch keeps the
    difference equation's past outputs (:mod:`toolbox.parts.plant`), which leaves y = P'[u] plus an offset
    that no numerator explains (the integrator holds it).
``fig5e, output-map switch``
    The same with ``[plant.switch] form = "output_map"``: the numerator (output map) changes and the
    dynamics run on, y = P'[u] exactly, what a multi-parameter model can describe.
``lead zero moves``
    (s + 5) / (s (s + 2)) -> (s + 2.5) / (s (s + 2)) at 10 s, ZOH at Ts = 4 ms (two numerator
    coefficients; the zero moves from z = 0.980 to 0.990 while the coefficients change by 0.5 %: the
    DC gain halves), a multisine reference at 1, 4 and 10 rad/s that spans the zero's corner: no
    single gain fits P' there.  PD kp = 20, kd = 0.5.
``two coefficients and a sampling zero``
    20 (s + 3) / (s (s + 2)(s + 20)) -> 20 (s + 6) / (s (s + 2)(s + 20)) at 10 s: three numerator
    coefficients (zeros at 0.988 and -0.975; P' at 0.976 and -0.979, its middle coefficient of
    the other sign), three parameters, the same multisine.

Methods: ``fixed``, the single gain ``vpm`` (seek) with the paper's bounds [0.8, 1.4] and with
bounds as wide as the multi-parameter box (a fair single gain: on Fig. 5(e) the paper's bounds, not
the model structure, are what hurts it), ``mvpm`` (the default delta basis) and ``mvpm`` in the z
basis (a gain per coefficient of (35)), and each with the DOB.  Reported per run: RMS e
(whole run and after the switch), the fraction of samples at a bound (any parameter), with the
zero-radius constraint active, the RMS parameter error against the true theta(k) b'_i / b_i, and the
largest model-zero radius of theta_m.

Writes ``table.csv``, ``table.md``, ``errors.png``, ``parameters.png`` and ``manifest.json``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..parts.mvpm import model_of
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import simulate
from ..scenario import Scenario
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "multi-parameter VPM vs the single gain (fair bounds), with/without DOB, on numerator changes"

#: The reference of the cases: a three-line multisine.
MULTISINE = {"kind": "multisine", "amplitudes": [1.0, 0.2, 0.05], "omegas": [1.0, 4.0, 10.0]}


def _continuous(num, den) -> dict[str, Any]:
    return {"continuous": {"num": list(map(float, num)), "den": list(map(float, den))}, "discretize": "zoh"}


#: The study's cases: name -> the scenario values it sets.
CASES: dict[str, dict[str, Any]] = {
    "fig5e": {"base": "fig5e", "mvpm_bounds": [[0.5, 1.6], [0.3, 1.6]]},
    "fig5e, output-map switch": {"base": "fig5e", "mvpm_bounds": [[0.5, 1.6], [0.3, 1.6]],
                                 "form": "output_map"},
    "lead zero moves": {
        "plant": _continuous([1.0, 5.0], [1.0, 2.0, 0.0]), "switch": _continuous([1.0, 2.5], [1.0, 2.0, 0.0]),
        "at": 10.0, "reference": MULTISINE, "controller": {"kind": "pd", "kp": 20.0, "kd": 0.5},
        "mvpm_bounds": [[0.3, 1.6], [0.3, 1.6]]},
    "two coefficients and a sampling zero": {
        "plant": _continuous([20.0, 60.0], np.polymul([1.0, 2.0, 0.0], [1.0, 20.0])),
        "switch": _continuous([20.0, 120.0], np.polymul([1.0, 2.0, 0.0], [1.0, 20.0])),
        "at": 10.0, "reference": MULTISINE, "controller": {"kind": "pd", "kp": 100.0, "kd": 2.0},
        # in the z basis the middle coefficient changes sign under P -> P' (theta_b1 = -0.2): its box
        # spans zero there; in the delta basis the ratios are 1.00, 1.01, 2.0
        "mvpm_bounds": [[0.3, 2.5], [0.3, 2.5], [0.3, 2.5]], "z_bounds": [[0.3, 2.5], [-1.0, 2.5], [0.3, 2.5]]},
}
#: The methods compared, single-gain VPM and multi-parameter VPM with their baselines.
METHODS = ("fixed", "vpm", "vpm (wide bounds)", "mvpm", "mvpm (z basis)", "fixed+dob", "vpm+dob",
           "vpm+dob (wide bounds)", "mvpm+dob", "mvpm+dob (z basis)")


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    cases: Sequence[str] = tuple(CASES)
    methods: Sequence[str] = METHODS
    duration: float | None = None            # None: each case's own (fig5e 40 s, the others 30 s)
    estimator: str = "seek"                  # of the single-gain vpm
    mvpm: Mapping[str, Any] = field(default_factory=dict)   # extra [mvpm] settings for every case
    switch_form: str = "output_map"          # of the user plants (see the cases for fig5e)


def scenario(config: Config, case: str) -> Scenario:
    spec = CASES[case]
    if "base" in spec:
        d = paper.scenario_dict(spec["base"])
        if "form" in spec:
            d["plant"]["switch"]["form"] = spec["form"]
    else:
        d = paper.scenario_dict("fig5b")
        d["duration"] = 30.0
        d["plant"] = {**spec["plant"], "theta": dict(paper.THETA_SINE),
                      "switch": {"at": spec["at"], **spec["switch"], "form": config.switch_form}}
        d["reference"] = dict(spec["reference"])
        d["controller"] = dict(spec["controller"])  # the paper's PD (37) does not stabilise these plants
    d["name"] = f"multi_vpm: {case}"
    if config.duration is not None:
        d["duration"] = float(config.duration)
        if "switch" in d["plant"]:
            d["plant"]["switch"]["at"] = min(d["plant"]["switch"]["at"], 0.5 * float(config.duration))
    d["mvpm"] = {"bounds": spec["mvpm_bounds"], **dict(config.mvpm)}
    return Scenario.from_dict(d)


def _wide(sc: Scenario) -> Scenario:
    """The single gain with bounds spanning the multi-parameter box (its positive part: a gain divides)."""
    mpm = model_of(sc)
    return sc.with_values({"method.bounds": [min(lo for lo in mpm.lo if lo > 0), max(mpm.hi)]})


def run(config: Config = Config()) -> dict[str, Any]:
    rows, traces, used = [], {}, []
    for case in config.cases:
        sc = scenario(config, case)
        used.append(sc)
        late = sc.t >= sc.plant.switch.at if sc.plant.switch is not None else np.ones(sc.N, bool)
        for label in config.methods:
            method = label.split(" ")[0]
            s2 = _wide(sc) if "wide" in label else sc
            if "z basis" in label:
                spec = CASES[case]
                s2 = sc.with_values({"mvpm.basis": "z", "mvpm.bounds": spec.get("z_bounds", spec["mvpm_bounds"])})
            if not method.startswith(("vpm", "mvpm")):
                s2 = s2.with_values({"method.estimator": None})  # no estimator observing: no theta columns
            res = simulate(s2, method, estimator=config.estimator if method.startswith("vpm") else None)
            m = res.metrics
            rows.append({
                "case": case, "method": label, "rms_e": m["rms_e"],
                "rms_e_after_switch": float(np.sqrt(np.mean(res.e[late] ** 2))),
                "at_bound_fraction": m.get("at_bound_fraction", ""),
                "zero_constraint_fraction": m.get("zero_constraint_fraction", ""),
                # mvpm only: the single gain's theta_true stops being the truth once the numerator changes
                "rms_parameter_error": m.get("rms_parameter_error", ""),
                "max_zero_radius_theta_m": m.get("max_zero_radius_theta_m", ""),
                "max_abs_u_ff_after_1s": m["max_abs_u_ff_after_1s"],
            })
            traces[(case, label)] = res
    return {"rows": rows, "traces": traces, "scenarios": used}


def plot_errors(results: dict[str, Any], config: Config, path: Path) -> None:
    from matplotlib.figure import Figure

    cases = list(config.cases)
    fig = Figure(figsize=(11, 3.2 * len(cases)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(cases), 1))
    for ax, case in zip(axes, cases):
        for (c, label), res in results["traces"].items():
            if c == case:
                ax.semilogy(res.t, np.maximum(np.abs(res.e), 1e-9), lw=0.6, label=label)
        ax.set_title(case, fontsize="small")
        ax.set_ylabel("|e|")
        ax.set_ylim(1e-7, 1)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize="x-small", ncol=4)
    axes[-1].set_xlabel("t [s]")
    fig.savefig(path, dpi=110)


def plot_parameters(results: dict[str, Any], config: Config, path: Path) -> None:
    from matplotlib.figure import Figure

    from ..parts.mvpm import true_parameters

    cases = [c for c in config.cases if (c, "mvpm") in results["traces"]]
    if not cases:
        return
    fig = Figure(figsize=(11, 3.0 * len(cases)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(cases), 1))
    for ax, case in zip(axes, cases):
        res = results["traces"][(case, "mvpm")]
        mpm = model_of(res.scenario)
        true = true_parameters(res.scenario, mpm, res.theta_true)
        for j, nm in enumerate(mpm.names):
            line, = ax.plot(res.t, res.signals[f"theta_hat_{nm}"], lw=0.7, label=f"theta_hat {nm}")
            if true is not None:
                ax.plot(res.t, true[:, j], "--", color=line.get_color(), lw=0.8, label=f"true {nm}")
        if (case, "vpm (wide bounds)") in results["traces"]:
            ax.plot(res.t, results["traces"][(case, "vpm (wide bounds)")].theta_hat, color="0.4", lw=0.5,
                    label="single gain (wide bounds)")
        ax.set_title(f"{case}: mvpm parameters", fontsize="small")
        ax.grid(True, alpha=0.25)
        ax.legend(fontsize="x-small", ncol=4)
    axes[-1].set_xlabel("t [s]")
    fig.savefig(path, dpi=110)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "table.csv", results["rows"])
    head = ("Multi-parameter VPM (a gain per numerator coefficient, windowed LS QP with box and zero-radius "
            "constraints, solved in the loop) vs the single gain; theta sine (41), P -> P' part-way.\n\n")
    (out / "table.md").write_text(head + markdown_table(results["rows"]))
    plot_errors(results, config, out / "errors.png")
    plot_parameters(results, config, out / "parameters.png")
    write_manifest(out, results["scenarios"], {"study": "multi_vpm", "config": asdict(config)})


def main(out: str | Path = "results/multi_vpm", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
