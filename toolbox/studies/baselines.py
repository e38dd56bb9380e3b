"""Study ``baselines``: every built-in Fig. 4/5 case with no feedforward and with the
traditional fixed-model inverse (Fig. 1, Solutions 1-2), and the start-up transient
of the exact inverse.

Writes ``table.csv`` / ``table.md`` (one row per case and method, the metrics of
``metrics.json``), ``startup.json`` (the inverse's pole at the plant zero as a
mode, against the decay measured in u_ff) and ``manifest.json``.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..analysis.frequency import fit_alternating_decay, pole_info
from ..core import jsonio
from ..core.metrics import METRIC_KEYS, THETA_METRIC_KEYS
from ..parts.feedforward import exact_inverse
from ..run.output import write_manifest
from ..run.simulate import simulate
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "every Fig. 4/5 case with no feedforward and fixed feedforward; start-up transient of P^-1"


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    cases: Sequence[str] = field(default_factory=lambda: paper.SCENARIOS)
    methods: Sequence[str] = ("none", "fixed")
    duration: float | None = None  # None: the scenarios' own (40 s)


def startup(duration: float = 40.0) -> dict[str, Any]:
    """The start-up transient of fixed feedforward on the exact model (theta = 1, no disturbance)."""
    sc = paper.scenario("fig5b").with_values(
        {"plant.theta": {"kind": "constant", "value": 1.0}, "duration": duration})
    res = simulate(sc, "fixed")
    F, d = exact_inverse(sc.model_tf)
    poles = [complex(p) for p in F.poles()]
    slow = max(poles, key=abs)
    fit = fit_alternating_decay(res.u_ff, sc.Ts, 0.0, 5.0)
    steady = float(np.max(np.abs(res.u_ff[res.t > duration - 2 * np.pi])))  # the mode is gone by then
    ref = sc.reference.as_dict()  # sine reference: the smooth part of u_ff is |P^-1| * amplitude
    steady_theory = None
    if sc.reference.kind == "sine":
        steady_theory = float(ref["amplitude"] * abs(F(np.exp(1j * ref["omega"] * sc.Ts))))
    return {
        "scenario": sc.name,
        "inverse_preview_d": d,
        "inverse_poles": [[p.real, p.imag] for p in poles],
        "slow_pole": {"z": [slow.real, slow.imag], **pole_info(slow, sc.Ts)},
        "u_ff_peak": float(np.max(np.abs(res.u_ff))),
        "u_ff_peak_k": int(np.argmax(np.abs(res.u_ff))),
        "u_ff_steady_amplitude": steady,
        "u_ff_steady_amplitude_theory": steady_theory,
        "measured_envelope_fit_0_5s": fit,
        "time_until_mode_below_steady_amplitude": float(fit["tau"] * np.log(fit["c"] / steady)),
        "max_abs_e": float(np.max(np.abs(res.e))),
    }


def run(config: Config = Config()) -> dict[str, Any]:
    rows = []
    scenarios = []
    for case in config.cases:
        sc = paper.scenario(case)
        if config.duration is not None:
            sc = sc.with_values({"duration": config.duration})
        scenarios.append(sc)
        for m in config.methods:
            mt = simulate(sc, m).metrics
            rows.append({"case": case, "method": m, **mt})
    return {"rows": rows, "startup": startup(), "scenarios": scenarios}


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    keys = [k for k in (*METRIC_KEYS, *THETA_METRIC_KEYS) if any(k in row for row in results["rows"])]
    cols = ["case", "method", *keys]
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, restval="")
        w.writeheader()
        w.writerows(results["rows"])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in results["rows"]:
        vals = [f"{row[k]:.4g}" if k in row else "" for k in keys]
        lines.append("| " + " | ".join([row["case"], row["method"], *vals]) + " |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    (out / "startup.json").write_text(jsonio.dumps(results["startup"], indent=2) + "\n")
    cfg = {"cases": list(config.cases), "methods": list(config.methods), "duration": config.duration}
    write_manifest(out, results["scenarios"], {"study": "baselines", "config": cfg})


def _show(results: dict[str, Any], out: Path) -> str:
    s = results["startup"]
    pole = s["slow_pole"]
    return ((out / "table.md").read_text() +
            f"start-up: peak |u_ff| = {s['u_ff_peak']:.4g} at k = {s['u_ff_peak_k']}; inverse pole "
            f"z = {pole['z'][0]:.6g} (zeta = {pole['zeta']:.3g}, tau = {pole['tau']:.4g} s); "
            f"measured tau = {s['measured_envelope_fit_0_5s']['tau']:.4g} s; the mode stays above the steady "
            f"u_ff amplitude {s['u_ff_steady_amplitude']:.3g} for {s['time_until_mode_below_steady_amplitude']:.3g} s")


def main(out: str | Path = "results/baselines", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config, _show)


if __name__ == "__main__":
    main()
