"""Study ``unstable_zero``: Solution 3 (ZPETC, eq. (8)) on a servo plant with an unstable sampling zero.

The plant is the paper's motor 1/(s (s + 2)) with a 10 ms amplifier lag, K/(s (s + 2)(tau s + 1))
with K = 1, tau = 0.01 s, discretised with a zero-order hold at the paper's Ts = 4 ms: relative
degree 3 in continuous time, so the ZOH adds two sampling zeros, at about -3.38 (outside the
unit circle: the exact inverse is unstable) and -0.24.  The paper's PD (37) still stabilises it.
The paper's theta rules (40), (41), (42) and (41) with the disturbance (43), and theta = 1 (the
model exact: what the inverse alone achieves), are run with ZPETC, ZMETC, NPZ-ignore and the
optimal FIR inverse with preview (:func:`toolbox.parts.feedforward.fir_inverse`, ``Config.fir``), each as
the fixed feedforward and as the VPM feedforward (seek), with and without the DOB (whose
z^-p Pv^-1 uses the same approximate inverse, so the FIR's preview p is also the DOB's delay).

Besides the run metrics the table gives ``max_abs_e_last_10s``, the error once the start-up
transient (the reference starts with a non-zero slope) has decayed: inverses with more preview
kick harder at k = 0 and their start-up dominates ``rms_e``.  ``inverse_error.csv`` holds
``|z^p G_c P - 1|`` over frequency for each inverse.

Writes ``table.csv``, ``table.md``, ``errors.png``, ``inverse_error.csv``, ``inverse_error.png``,
``zeros.json`` and ``manifest.json``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..core import jsonio
from ..errors import ToolboxError
from ..parts.feedforward import approximate_inverse
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import simulate
from ..scenario import Scenario
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "ZPETC vs ZMETC vs NPZ-ignore vs the optimal FIR inverse on a servo with an unstable sampling zero"

#: The study's cases: name -> (theta rule, disturbance).
CASES = {  # name -> (theta rule, disturbance)
    "line (40)": (paper.THETA_LINE, None),
    "sine (41)": (paper.THETA_SINE, None),
    "sine over range (42)": (paper.THETA_SINE_OVER_RANGE, None),
    "sine (41) + (43)": (paper.THETA_SINE, {"kind": "output_cosine", "amplitude": paper.D_AMPLITUDE,
                                            "gain": paper.D_GAIN}),
    "theta = 1": ({"kind": "constant", "value": 1.0}, None),
}
#: The approximate inverses compared (``[method] inverse``).
INVERSES = ("zpetc", "zmetc", "npz_ignore", "fir")
#: Frequencies [rad/s] of the inverse-error table.
ERROR_FREQUENCIES = (1.0, 10.0, 50.0, 200.0)


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    tau: float = 0.01
    cases: Sequence[str] = tuple(CASES)
    inverses: Sequence[str] = INVERSES
    duration: float = paper.DURATION
    estimator: str = "seek"
    fir: Mapping[str, Any] = field(default_factory=lambda: {"taps": 30, "preview": 10})


def scenario(config: Config, case: str) -> Scenario:
    theta, dist = CASES[case]
    d = paper.scenario_dict("fig5b")
    d["name"] = f"unstable_zero: {case}"
    d["description"] = f"K/(s(s+2)(tau s+1)), tau = {config.tau}, ZOH at Ts = {paper.TS}; {case}"
    d["duration"] = config.duration
    d["plant"] = {"continuous": {"num": [1.0], "den": list(np.polymul([1.0, 2.0, 0.0], [config.tau, 1.0]))},
                  "discretize": "zoh", "theta": dict(theta)}
    d["disturbance"] = dist or {"kind": "none"}
    d["method"]["inverse"] = "zpetc"
    d["method"]["fir"] = dict(config.fir)
    return Scenario.from_dict(d)


def inverse_error(sc: Scenario, inverses: Sequence[str], w: np.ndarray) -> dict[str, np.ndarray]:
    """``|z^p G_c(z) P(z) - 1|`` on z = e^(j w Ts) for each inverse: what it leaves of the reference."""
    z = np.exp(1j * np.asarray(w) * sc.Ts)
    Pz = np.asarray(sc.plant_tf(z)).ravel()
    out = {}
    for inv in inverses:
        G, p = approximate_inverse(sc.plant_tf, inv, sc.method.zero_radius, "plant", sc.method.fir)
        out[inv] = np.abs(np.asarray(G(z)).ravel() * Pz * z ** p - 1.0)
    return out


def run(config: Config = Config()) -> dict[str, Any]:
    rows, traces, used = [], {}, []
    sc0 = scenario(config, config.cases[0])
    zeros = [complex(z) for z in sc0.plant_tf.zeros()]
    for case in config.cases:
        sc = scenario(config, case)
        used.append(sc)
        plain = sc.with_values({"method.estimator": None})
        try:
            simulate(plain, "fixed:exact")
            exact_note = "ran"
        except ToolboxError as exc:
            exact_note = str(exc).split(";")[0]
        r0 = simulate(plain, "none")
        m0 = r0.metrics
        late = sc.t >= sc.t[-1] - 10.0
        rows.append({"case": case, "method": "none", "inverse": "", "rms_e": m0["rms_e"],
                     "max_abs_e_after_1s": m0["max_abs_e_after_1s"],
                     "max_abs_e_last_10s": float(np.max(np.abs(r0.e[late]))),
                     "max_abs_u_ff_after_1s": 0.0, "rms_theta_error": ""})
        for inv in config.inverses:
            for method, s2, est in ((f"fixed:{inv}", plain, None), (f"fixed:{inv}+dob", plain, None),
                                    (f"vpm:{inv}", sc, config.estimator), (f"vpm:{inv}+dob", sc, config.estimator)):
                res = simulate(s2, method, estimator=est)
                m = res.metrics
                rows.append({"case": case, "method": method.split(":")[0] + ("+dob" if "+dob" in method else ""),
                             "inverse": inv, "rms_e": m["rms_e"], "max_abs_e_after_1s": m["max_abs_e_after_1s"],
                             "max_abs_e_last_10s": float(np.max(np.abs(res.e[late]))),
                             "max_abs_u_ff_after_1s": m["max_abs_u_ff_after_1s"],
                             "rms_theta_error": m.get("rms_theta_error", "")})
                if case == "sine (41)":
                    traces[method] = res
    w = np.geomspace(0.1, np.pi / sc0.Ts, 200)
    errs = inverse_error(sc0, config.inverses, w)
    return {"rows": rows, "traces": traces, "zeros": zeros, "exact_inverse": exact_note, "scenarios": used,
            "inverse_error": {"w": w, **errs},
            "plant": {"num": list(sc0.plant.model.num), "den": list(sc0.plant.model.den)}}


def plot_inverse_error(err: Mapping[str, np.ndarray], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.subplots()
    for inv, v in err.items():
        if inv != "w":
            ax.loglog(err["w"], np.maximum(v, 1e-12), label=inv)
    ax.set_xlabel("w [rad/s]")
    ax.set_ylabel("|z^p G_c P - 1|")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize="small")
    ax.set_title("What each inverse leaves of the reference (unstable-zero plant)", fontsize="small")
    fig.savefig(path, dpi=110)


def plot(traces: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for ax, dob in zip(axes, ("", "+dob")):
        for name, res in traces.items():
            if name.endswith("+dob") == bool(dob) and name.startswith(("fixed", "vpm")):
                ax.semilogy(res.t, np.maximum(np.abs(res.e), 1e-12), lw=0.6, label=name)
        ax.set_ylabel("|e|")
        ax.set_ylim(1e-7, 1)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize="x-small", ncol=3)
        ax.set_title("with the DOB" if dob else "without the DOB", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Unstable sampling zero, theta sine (41): tracking errors")
    fig.savefig(path, dpi=110)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "table.csv", results["rows"])
    zs = ", ".join(f"{z.real:.4g}" + (f"{z.imag:+.4g}j" if abs(z.imag) > 1e-12 else "") for z in results["zeros"])
    head = (f"Plant K/(s(s+2)(tau s+1)), tau = {config.tau} s, ZOH at Ts = {paper.TS} s: zeros {zs}.\n"
            f"Exact inverse: {results['exact_inverse']}.\n\n")
    (out / "zeros.json").write_text(jsonio.dumps({"zeros": [[z.real, z.imag] for z in results["zeros"]],
                                                "plant": results["plant"]}, indent=2) + "\n")
    plot(results["traces"], out / "errors.png")
    err = results["inverse_error"]
    w = err["w"]
    picks = [int(np.argmin(np.abs(w - f))) for f in ERROR_FREQUENCIES]
    write_csv(out / "inverse_error.csv", [{"w_rad_s": float(w[i]), **{k: float(v[i]) for k, v in err.items()
                                                                      if k != "w"}} for i in range(w.size)])
    head += ("|z^p G_c P - 1| at " + ", ".join(f"{w[i]:.3g}" for i in picks) + " rad/s:\n\n"
             + markdown_table([{"inverse": k, **{f"w={w[i]:.3g}": float(v[i]) for i in picks}}
                               for k, v in err.items() if k != "w"]))
    (out / "table.md").write_text(head + "\n\n" + markdown_table(results["rows"]))
    plot_inverse_error(err, out / "inverse_error.png")
    write_manifest(out, results["scenarios"], {"study": "unstable_zero", "config": asdict(config)})


def main(out: str | Path = "results/unstable_zero", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
