"""Study ``own_plant``: a plant that is not the paper's, every family of methods, and what the warnings say.

The plant is a resonant servo given as a continuous transfer function, a double integrator with a lightly damped
mode, sampled by a zero-order hold at Ts = 1 ms::

    P(s) = 1 / (s^2 (s^2 / wn^2 + 2 zeta s / wn + 1)),    wn = 2 pi 80 rad/s,  zeta = 0.05.

Relative degree 4, so the ZOH adds three sampling zeros: about -9.65 (outside the unit circle: the exact inverse
is refused), -0.990 and -0.102.  The controller is a lead with a low-pass, designed in s and discretised by Tustin:
crossover 10 Hz, lead ratio 10 centred there, a first-order low-pass at 40 Hz (phase margin about 40 degrees, gain
margin about 4.6).  The reference is an S-curve move of 0.05 m out and back (v_max 0.2 m/s, a_max 2 m/s^2, j_max
100 m/s^3, 0.3 s dwell) and theta steps from 1 to 1.25 at t = 0.6 s, in the middle of the first move.

The cases are the two on which the toolbox used to stay silent, and their remedies:

``input``
    theta on the plant input (the default ``inverse_order = "pre"``, QS driven by u): theta_hat runs to the lower
    bound 0.8 against a true 1.25 and the VPM's u_ff rings (:class:`~toolbox.errors.BoundWarning`,
    :class:`~toolbox.errors.RingingWarning`).
``input, post``
    the same with ``inverse_order = "post"``, which is exact for theta on the input: no ringing, the bound stays.
``input, post, differenced``
    and theta fitted to differences (``method.identification = "differenced"``, delta y = theta delta phi): the
    level form y = theta P[u] does not hold for a gain that steps on the input of an integrating plant (y keeps
    the motion made before the step, at the old gain), its differences nearly do; theta_hat then follows 1.25
    and no warning is left.
``output``
    theta on the plant output with ``"pre"``: a theta estimate that moves excites the inverse's pole at -0.990
    through r / theta_m; ``|u_ff|`` reaches about 6e4 against a steady 2 (:class:`~toolbox.errors.RingingWarning`).
``output, post``
    ``"post"`` there: no ringing, at the price of the residual "post" leaves with theta on the output (vpm+dob's
    RMS e 13 times fixed+dob's).
``output, slow Q``
    "pre" kept (exact with theta on the output) and Q on theta a 2 Hz Butterworth instead of (44)'s: theta_m moves
    slowly, ``|u_ff|`` stays near 4 and no warning is left; vpm+dob and fixed+dob then track alike.

Every case runs each family: no feedforward, fixed (ZPETC), fixed + DOB, VPM, VPM + DOB, basis functions (with
and without the DOB), ILC (model inverse; on fixed + DOB) and ILC with basis functions.  The table holds rms_e,
max ``|e|``, max ``|u_ff|``, theta_hat's share at a bound, and the codes of the warnings each run gave.
``inverses.csv`` holds what each approximate inverse does as the fixed feedforward with theta = 1 (the model
exact: what the inverse alone achieves), and the exact inverse's refusal.

Writes ``table.csv``, ``table.md``, ``inverses.csv``, ``u_ff.png`` and ``manifest.json``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np

from ..errors import RunWarning, ToolboxError
from ..run.diagnostics import codes_text
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import simulate
from ..scenario import Scenario
from ._main import study_main

SUMMARY = "a resonant servo of your own: an inverse for its sampling zero, every family, what the warnings say"

#: The resonant mode [rad/s] and its damping; the sampling period [s].
WN, ZETA, TS = 2 * math.pi * 80.0, 0.05, 1e-3
#: The controller: crossover [Hz], lead ratio, low-pass [Hz].
CROSSOVER_HZ, LEAD_RATIO, LOWPASS_HZ = 10.0, 10.0, 40.0
#: The move and theta's step.
MOVE = {"kind": "scurve", "distance": 0.05, "v_max": 0.2, "a_max": 2.0, "j_max": 100.0, "dwell": 0.3}
THETA_STEP = {"kind": "step", "before": 1.0, "after": 1.25, "at": 0.6}
BOUNDS = (0.8, 1.3)
CASES: dict[str, dict[str, str]] = {
    "input": {"plant.theta_acts_on": "input"},
    "input, post": {"plant.theta_acts_on": "input", "method.inverse_order": "post"},
    "input, post, differenced": {"plant.theta_acts_on": "input", "method.inverse_order": "post",
                                 "method.identification": "differenced"},
    "output": {"plant.theta_acts_on": "output"},
    "output, post": {"plant.theta_acts_on": "output", "method.inverse_order": "post"},
    "output, slow Q": {"plant.theta_acts_on": "output",
                       "method.q_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": 2.0}},
}
METHODS = ("none", "fixed", "fixed+dob", "vpm", "vpm+dob", "bf", "bf+dob", "fixed+dob+ilc", "bf+ilc:bf")
INVERSES = ("exact", "zpetc", "zmetc", "npz_ignore", "fir")


def plant(wn: float = WN, zeta: float = ZETA) -> control.TransferFunction:
    """P(s) = 1 / (s^2 (s^2 / wn^2 + 2 zeta s / wn + 1)), continuous time."""
    return control.tf([1.0], [1.0 / wn ** 2, 2.0 * zeta / wn, 1.0, 0.0, 0.0])


def controller(crossover_hz: float = CROSSOVER_HZ, ratio: float = LEAD_RATIO,
               lowpass_hz: float = LOWPASS_HZ) -> control.TransferFunction:
    """K (s / wz + 1) / (s / wp + 1) / (s / wl + 1), continuous time: the lead's zero and pole a factor sqrt(ratio)
    either side of the crossover wc, and K = wc^2 / sqrt(ratio), which puts ``|C P|`` = 1 near wc on the double
    integrator below the resonance."""
    wc = 2 * math.pi * crossover_hz
    wz, wp, wl = wc / math.sqrt(ratio), wc * math.sqrt(ratio), 2 * math.pi * lowpass_hz
    return wc ** 2 / math.sqrt(ratio) * control.tf([1.0 / wz, 1.0], [1.0 / wp, 1.0]) * control.tf([1.0],
                                                                                                  [1.0 / wl, 1.0])


def scenario(duration: float = 2.0, **values: Any) -> Scenario:
    """The resonant servo's scenario (ZOH plant, Tustin controller, ZPETC, the seek within :data:`BOUNDS`), with
    ``values`` (dotted keys) set on it, e.g. ``scenario(**{"plant.theta_acts_on": "output"})``."""
    sc = Scenario.from_dict({
        "name": "resonant_servo", "description": "1/(s^2 (s^2/wn^2 + 2 zeta s/wn + 1)), 80 Hz, zeta 0.05, ZOH at 1 ms",
        "Ts": TS, "duration": duration,
        "plant": {"tf": plant(), "discretize": "zoh", "theta": dict(THETA_STEP)},
        "controller": {"kind": "tf", "tf": controller(), "discretize": "tustin"},
        "reference": dict(MOVE),
        "method": {"feedforward": "fixed", "inverse": "zpetc", "estimator": "seek", "bounds": list(BOUNDS)},
    })
    return sc.with_values(values) if values else sc


@dataclass(frozen=True)
class Config:
    cases: Sequence[str] = tuple(CASES)
    methods: Sequence[str] = METHODS
    duration: float = 2.0
    estimator: str = "seek"


def _run_one(sc: Scenario, method: str, estimator: str) -> tuple[Any, dict[str, Any]]:
    with warnings.catch_warnings():   # recorded in the table (codes) and in the findings, not printed per run
        warnings.simplefilter("ignore", RunWarning)
        res = simulate(sc, method, estimator=estimator)
    m = res.metrics
    return res, {"rms_e": m["rms_e"], "max_abs_e": m["max_abs_e"], "max_abs_u_ff": m["max_abs_u_ff"],
                 "at_bound_fraction": m.get("at_bound_fraction", float("nan")), "warnings": codes_text(res.warnings)}


def inverse_rows(sc: Scenario, inverses: Sequence[str] = INVERSES) -> list[dict[str, Any]]:
    """Each approximate inverse as the fixed feedforward on ``sc``: rms_e and max ``|u_ff|``, or why it is refused."""
    rows = []
    for inv in inverses:
        try:
            _, got = _run_one(sc.with_values({"method.inverse": inv}), "fixed", "seek")
            rows.append({"inverse": inv, "rms_e": got["rms_e"], "max_abs_u_ff": got["max_abs_u_ff"], "refused": ""})
        except ToolboxError as exc:
            rows.append({"inverse": inv, "rms_e": float("nan"), "max_abs_u_ff": float("nan"),
                         "refused": f"{type(exc).__name__}: {exc}"})
    return rows


def warning_measures(cases: Sequence[str], methods: Sequence[str] = ("fixed+dob", "vpm+dob"),
                     orders: Sequence[str] = ("pre", "post"), estimator: str = "seek") -> list[dict[str, Any]]:
    """What each warning's check measured (:func:`toolbox.run.diagnostics.measures`) on built-in scenarios
    (the paper's cases) for each method and ``inverse_order``: how far each run is from each threshold."""
    from .. import paper

    rows = []
    for case in cases:
        for order in orders:
            sc = paper.scenario(case).with_values({"method.inverse_order": order})
            for method in methods:
                res, got = _run_one(sc, method, estimator)
                rows.append({"case": case, "inverse_order": order, "method": method, **res.warning_measures,
                             "warnings": got["warnings"]})
    return rows


def run(config: Config = Config()) -> dict[str, Any]:
    unknown = [c for c in config.cases if c not in CASES]
    if unknown:
        raise ToolboxError(f"own_plant: unknown case(s) {', '.join(map(repr, unknown))}; expected some of "
                           f"{', '.join(CASES)}")
    rows, findings, scenarios, traces = [], {}, [], {}
    for case in config.cases:
        sc = scenario(config.duration, **CASES[case])
        scenarios.append(sc)
        for method in config.methods:
            res, got = _run_one(sc, method, config.estimator)
            rows.append({"case": case, "method": method, **got})
            findings[(case, method)] = [f.as_dict() for f in res.warnings]
            if method == "vpm+dob":
                traces[case] = (res.t, res.u_ff)
    base = scenario(config.duration)   # the inverses with the model exact (theta = 1): what each alone achieves
    exact = base.with_values({"plant.theta": {"kind": "constant", "value": 1.0}})
    return {"rows": rows, "findings": findings, "inverses": inverse_rows(exact), "scenarios": scenarios,
            "traces": traces, "zeros": np.roots(base.plant.model.num)}


def plot(traces: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.2 * len(traces)), layout="constrained")
    axes = fig.subplots(len(traces), 1, squeeze=False)[:, 0]
    for ax, (case, (t, u)) in zip(axes, traces.items()):
        ax.plot(t, u, lw=0.8)
        ax.set_title(f"vpm+dob, theta on the {case}: u_ff")
        ax.set_xlabel("t [s]")
    fig.savefig(path, dpi=100)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "table.csv", results["rows"])
    write_csv(out / "inverses.csv", results["inverses"])
    zs = ", ".join(f"{z.real:.4g}" for z in results["zeros"])
    lines = [f"Resonant servo (wn = 2 pi 80 rad/s, zeta = {ZETA}, ZOH at {TS} s): sampling zeros {zs}.", "",
             markdown_table(results["inverses"]), markdown_table(results["rows"]), "Warnings:", ""]
    for (case, method), found in results["findings"].items():
        lines += [f"- {case} / {method}: {f['message']}" for f in found]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    if results["traces"]:   # vpm+dob's u_ff per case, where the study ran it
        plot(results["traces"], out / "u_ff.png")
    write_manifest(out, results["scenarios"], {"study": "own_plant", "config": asdict(config)})


def main(out: str | Path = "results/own_plant", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
