"""Study ``machines``: the whole family on machines whose plant is not theta P (issues 18-19).

Cases: ``emps`` and ``emps_payload`` (the EMPS drive, :mod:`toolbox.machines`: sign friction, an offset, the
cascade controller, the +-10 V drive), and ``integrating_switch``, our own: the ZOH of 10 / (s (0.05 s + 1))
at Ts = 4 ms whose numerator is scaled by 1.2 at 6 s (the difference-equation switch leaves a persistent
plant offset that no gain describes), theta = 1, over 20 s; and ``emps_payload_fast``, the payload case on a
move fast enough that its feedforward exceeds the drive's limit (:data:`FAST_MOVE`), over 6 trials, with
``bf+ilc:bf`` (acc, vel, coulomb, const) beside the other learning laws.

Methods: none, fixed, fixed+dob; on the EMPS the model-based nonlinear feedforward ``invdyn`` and
``invdyn+dob``; vpm+dob under each theta identification (``[method] identification``: level, differenced,
bias) with RLS at the forgetting ``Config.forgetting``, the bias mode also by the QP's exact bounded least
squares with the same memory, and with the scenario's own closed form at level; ILC (``fixed+ilc:inverse``
and ``fixed+dob+ilc:inverse``, and the optimisation-based ``fixed+ilc:nlp`` on the nominal model within the drive's
limit (:mod:`toolbox.run.nlp_ilc`), the last of the scenario's trials, the same reference each trial).

Reports per case and method: rms_e, max ``|e|``, max ``|u|``, the time the drive spends saturated (``|u_cmd|`` at the
``[actuator] limit``), the fraction of samples theta_hat sits at a bound and its RMS error.  Writes
``table.csv`` / ``table.md``, ``errors.png`` (``|e(t)|`` of each case), ``theta.png`` (theta_hat(t) per
identification against the truth) and ``manifest.json`` (scenario hashes and the configuration).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import machines, paper
from ..errors import SimulationError
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import Run, simulate_many
from ..scenario import Scenario
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = ("machines beyond theta P: the EMPS drive (friction, offset, cascade) and an integrating servo whose "
           "numerator switches")

#: The study's cases (module docstring).
CASES = ("emps", "emps_payload", "integrating_switch", "emps_payload_fast")
#: ``emps_payload_fast``: the payload case on a move fast enough that the feedforward the true plant needs
#: (M(t) r'' + F_v r' + F_c sign r' + offset) / g exceeds the drive's 10 V on 4.4 % of its samples (max 11.6 V),
#: over 6 trials (issue 30's saturating case).
FAST_MOVE = {"kind": "scurve", "distance": 0.2, "v_max": 0.4, "a_max": 2.5, "j_max": 100.0, "dwell": 0.5}
#: The identifications of theta compared (``[method] identification``).
IDENTIFICATIONS = ("level", "differenced", "bias")
#: The columns of the study's table, one row per case, method, estimator and identification.
COLUMNS = ("case", "method", "estimator", "identification", "rms_e", "max_abs_e", "max_abs_u", "saturated_fraction",
           "at_bound_fraction", "rms_theta_error")


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    cases: Sequence[str] = CASES
    duration: float | None = None      # None: the scenarios' own (10 s EMPS, 20 s integrating servo)
    forgetting: float = 0.995          # RLS's lambda for every identification mode (a memory of 200 samples)
    ilc: bool = True


def integrating_switch() -> Scenario:
    """The integrating servo of the module docstring (the case of issue 19's measurement)."""
    d = paper.scenario_dict("fig5b")
    d.update({"name": "integrating_switch", "duration": 20.0,
              "description": "ZOH of 10 / (s (0.05 s + 1)), numerator x 1.2 at 6 s (difference-equation switch)"})
    d["plant"] = {"continuous": {"num": [10.0], "den": [0.05, 1.0, 0.0]}, "discretize": "zoh",
                  "theta": {"kind": "constant", "value": 1.0},
                  "switch": {"at": 6.0, "continuous": {"num": [12.0], "den": [0.05, 1.0, 0.0]}}}
    d["controller"] = {"kind": "pd", "kp": 20.0, "kd": 0.5}
    d["method"] = {"feedforward": "fixed", "inverse": "zpetc", "estimator": "closed_form", "bounds": [0.8, 1.4]}
    return Scenario.from_dict(d)


def case_scenario(case: str, config: Config) -> Scenario:
    if case == "emps_payload_fast":
        sc = machines.scenario("emps_payload").with_values({
            "name": case, "reference": FAST_MOVE, "ilc.trials": 6, "bf.terms": ["acc", "vel", "coulomb", "const"],
            "description": "emps_payload on a move whose feedforward exceeds the 10 V limit on 4.4 % of samples"})
        return sc.with_values({"duration": config.duration}) if config.duration is not None else sc
    sc = integrating_switch() if case == "integrating_switch" else machines.scenario(case)
    return sc.with_values({"duration": config.duration}) if config.duration is not None else sc


def _runs(case: str, sc: Scenario, config: Config) -> list[tuple[dict[str, Any], Run]]:
    axis = sc.plant.kind == "ode" and "ode" not in sc.plant.parameters
    out = [({"method": m, "estimator": "", "identification": ""}, Run(sc.with_values({"method.estimator": None}), m))
           for m in ("none", "fixed", "fixed+dob", *(("invdyn", "invdyn+dob") if axis else ()))]
    own = sc.method.estimator or "closed_form"
    out.append(({"method": "vpm+dob", "estimator": own, "identification": "level"}, Run(sc, "vpm+dob", own)))
    for ident in IDENTIFICATIONS:
        s = sc.with_values({"method.identification": ident, "method.estimator": "rls",
                            "estimator.rls.forgetting": config.forgetting})
        out.append(({"method": "vpm+dob", "estimator": "rls", "identification": ident}, Run(s, "vpm+dob", "rls")))
    # the bias mode's exact bounded least squares (the QP) with the same memory as RLS
    s = sc.with_values({"method.identification": "bias", "method.estimator": "qp",
                        "estimator.qp.window": int(round(1 / (1 - config.forgetting)))})
    out.append(({"method": "vpm+dob", "estimator": "qp", "identification": "bias"}, Run(s, "vpm+dob", "qp")))
    if config.ilc:
        plain = sc.with_values({"method.estimator": None})
        out += [({"method": m, "estimator": "", "identification": ""}, Run(plain, m))
                for m in ("fixed+ilc:inverse", "fixed+dob+ilc:inverse", "fixed+ilc:nlp",
                          *(("bf+ilc:bf",) if case == "emps_payload_fast" else ()))]
    return out


def _cell(res) -> dict[str, Any]:
    m, s = res.metrics, res.signals
    limit = res.scenario.actuator.limit if res.scenario.actuator is not None else None
    saturated = float(np.mean(np.abs(s["u_cmd"]) >= limit)) if limit is not None and "u_cmd" in s else 0.0
    keep = {"rms_e": m["rms_e"], "max_abs_e": m["max_abs_e"], "max_abs_u": m["max_abs_u"],
            "saturated_fraction": saturated, "at_bound_fraction": m.get("at_bound_fraction", ""),
            "rms_theta_error": m.get("rms_theta_error", "")}
    trace = {"t": res.t, "e": s["e"]}
    if "theta_hat" in s:
        trace.update({"theta_hat": s["theta_hat"], "theta_true": s["theta_true"]})
    return {"metrics": keep, "trace": trace}


def run(config: Config = Config()) -> dict[str, Any]:
    specs, runs, used = [], [], []
    for case in config.cases:
        sc = case_scenario(case, config)
        used.append(sc)
        for spec, r in _runs(case, sc, config):
            specs.append({"case": case, **spec})
            runs.append(r)
            used.append(r.scenario)
    rows, traces = [], {}
    for spec, got in zip(specs, simulate_many(runs, reduce=_cell)):
        if isinstance(got, SimulationError):  # a lost loop is a result: recorded, not hidden
            rows.append({**spec, "rms_e": float("inf"), "max_abs_e": float("inf"), "max_abs_u": "",
                         "saturated_fraction": "", "at_bound_fraction": "", "rms_theta_error": str(got)[:80]})
            continue
        rows.append({**spec, **got["metrics"]})
        traces[(spec["case"], spec["method"], spec["estimator"], spec["identification"])] = got["trace"]
    return {"rows": rows, "traces": traces, "scenarios": used}


def plot(results: dict[str, Any], out: Path, config: Config) -> None:
    from matplotlib.figure import Figure

    cases = list(config.cases)
    fig = Figure(figsize=(10, 3.2 * len(cases)))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.06, hspace=0.45)
    axes = fig.subplots(len(cases), 1, squeeze=False)[:, 0]
    for ax, case in zip(axes, cases):
        for (c, m, est, ident), tr in results["traces"].items():
            if c == case and (m in ("none", "fixed", "fixed+dob", "invdyn+dob") or (m == "vpm+dob" and est == "rls")):
                label = m + (f" ({ident})" if ident else "")
                ax.semilogy(tr["t"], np.maximum(np.abs(tr["e"]), 1e-12), lw=0.6, label=label)
        ax.set_title(case, fontsize="small")
        ax.set_ylabel("|e|")
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize="x-small", ncol=3, loc="lower right")
    axes[-1].set_xlabel("t [s]")
    fig.savefig(out / "errors.png", dpi=100)

    fig = Figure(figsize=(10, 3.2 * len(cases)))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.06, hspace=0.45)
    axes = fig.subplots(len(cases), 1, squeeze=False)[:, 0]
    for ax, case in zip(axes, cases):
        truth = None
        for (c, m, est, ident), tr in results["traces"].items():
            if c == case and m == "vpm+dob" and est == "rls" and "theta_hat" in tr:
                ax.plot(tr["t"], tr["theta_hat"], lw=0.8, label=f"identification = {ident}")
                truth = tr
        if truth is not None:
            ax.plot(truth["t"], truth["theta_true"], "k--", lw=1.2, label="true gain ratio")
        ax.set_title(f"{case}: theta_hat (vpm+dob, RLS)", fontsize="small")
        ax.set_ylabel("theta")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="best")
    axes[-1].set_xlabel("t [s]")
    fig.savefig(out / "theta.png", dpi=100)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = results["rows"]
    write_csv(out / "table.csv", [{k: r.get(k, "") for k in COLUMNS} for r in rows])
    (out / "table.md").write_text("# Machines: tracking and identification (rms_e, max |e| in the plant's units)\n\n"
                                  + markdown_table([{k: r.get(k, "") for k in COLUMNS} for r in rows]))
    plot(results, out, config)
    write_manifest(out, results["scenarios"], {"study": "machines", "config": asdict(config)})


def main(out: str | Path = "results/machines", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)
