"""Study ``unstable_zero``: Solution 3 (ZPETC, eq. (8)) on a servo plant with an unstable sampling zero.

The plant is the paper's motor 1/(s (s + 2)) with a 10 ms amplifier lag, K/(s (s + 2)(tau s + 1))
with K = 1, tau = 0.01 s, discretised with a zero-order hold at the paper's Ts = 4 ms: relative
degree 3 in continuous time, so the ZOH adds two sampling zeros, at about -3.38 (outside the
unit circle: the exact inverse is unstable) and -0.24.  The paper's PD (37) still stabilises it.
The paper's theta rules (40), (41), (42) and (41) with the disturbance (43) are run with ZPETC,
ZMETC and NPZ-ignore, each as the fixed feedforward and as the VPM feedforward (seek), with and
without the DOB (whose z^-p Pv^-1 uses the same approximate inverse).

Writes ``table.csv``, ``table.md``, ``errors.png``, ``zeros.json`` and ``manifest.json``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..errors import ToolboxError
from ..output import manifest, markdown_table, write_csv
from ..scenario import Scenario
from ..simulate import simulate

SUMMARY = "ZPETC vs ZMETC vs NPZ-ignore on a servo with an unstable sampling zero (fixed, VPM, +DOB)"

CASES = {  # name -> (theta rule, disturbance)
    "line (40)": (paper.THETA_LINE, None),
    "sine (41)": (paper.THETA_SINE, None),
    "sine over range (42)": (paper.THETA_SINE_OVER_RANGE, None),
    "sine (41) + (43)": (paper.THETA_SINE, {"kind": "output_cosine", "amplitude": paper.D_AMPLITUDE,
                                            "gain": paper.D_GAIN}),
}
INVERSES = ("zpetc", "zmetc", "npz_ignore")


@dataclass(frozen=True)
class Config:
    tau: float = 0.01
    cases: Sequence[str] = tuple(CASES)
    inverses: Sequence[str] = INVERSES
    duration: float = paper.DURATION
    estimator: str = "seek"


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
    return Scenario.from_dict(d)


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
        m0 = simulate(plain, "none").metrics
        rows.append({"case": case, "method": "none", "inverse": "", "rms_e": m0["rms_e"],
                     "max_abs_e_after_1s": m0["max_abs_e_after_1s"], "max_abs_u_ff_after_1s": 0.0,
                     "rms_theta_error": ""})
        for inv in config.inverses:
            for method, s2, est in ((f"fixed:{inv}", plain, None), (f"fixed:{inv}+dob", plain, None),
                                    (f"vpm:{inv}", sc, config.estimator), (f"vpm:{inv}+dob", sc, config.estimator)):
                res = simulate(s2, method, estimator=est)
                m = res.metrics
                rows.append({"case": case, "method": method.split(":")[0] + ("+dob" if "+dob" in method else ""),
                             "inverse": inv, "rms_e": m["rms_e"], "max_abs_e_after_1s": m["max_abs_e_after_1s"],
                             "max_abs_u_ff_after_1s": m["max_abs_u_ff_after_1s"],
                             "rms_theta_error": m.get("rms_theta_error", "")})
                if case == "sine (41)":
                    traces[method] = res
    return {"rows": rows, "traces": traces, "zeros": zeros, "exact_inverse": exact_note, "scenarios": used,
            "plant": {"num": list(sc0.plant.model.num), "den": list(sc0.plant.model.den)}}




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
    (out / "table.md").write_text(head + markdown_table(results["rows"]))
    (out / "zeros.json").write_text(json.dumps({"zeros": [[z.real, z.imag] for z in results["zeros"]],
                                                "plant": results["plant"]}, indent=2) + "\n")
    plot(results["traces"], out / "errors.png")
    (out / "manifest.json").write_text(json.dumps(
        manifest(results["scenarios"], {"study": "unstable_zero", "config": asdict(config)}), indent=2,
        default=list) + "\n")


def main(out: str | Path = "results/unstable_zero", config: Config = Config()) -> dict[str, Any]:
    results = run(config)
    write(results, Path(out), config)
    print((Path(out) / "table.md").read_text())
    print(f"wrote {out}/table.csv, table.md, errors.png, zeros.json, manifest.json")
    return results


if __name__ == "__main__":
    main()
