"""Study ``long_run``: 10^6 samples (4000 s at 4 ms) of the proposed method, and how phi drifts.

(i) Fig. 5(b) extended, ``vpm+dob`` with the seek: non-finite signals, theta outside the bounds,
the error bound, and the drift of the metrics between the first and the last 10^5 samples.
(ii) Fig. 5(d) extended (the output-dependent disturbance (43)), for each ``qs_input``: how phi,
the model output of the identification system, drifts from y / theta; per window of 10^5 samples,
the maximum of ``|y / theta - phi|``, and whether it stays bounded (the last window within twice the
second's).

Writes ``table.md`` and ``long_run.json``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..core import jsonio
from ..run.output import manifest
from ..run.simulate import simulate
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "10^6 samples of vpm+dob: invariants, metric drift, and phi's drift under (43) per qs_input"


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    duration: float = 4000.0     # 10^6 samples at Ts = 4 ms
    window: int = 100_000


def _windows(x: np.ndarray, n: int) -> list[float]:
    return [float(np.max(np.abs(x[i:i + n]))) for i in range(0, x.size - n + 1, n)]


def run(config: Config = Config()) -> dict[str, Any]:
    n = config.window
    sc = paper.scenario("fig5b").with_values({"duration": config.duration})
    res = simulate(sc, "vpm+dob")
    lo, hi = sc.method.bounds.lo, sc.method.bounds.hi

    def rms(x):
        return float(np.sqrt(np.mean(x ** 2)))

    inv = {
        "samples": sc.N,
        "non_finite": int(np.sum(~np.isfinite(res.e)) + np.sum(~np.isfinite(res.u))),
        "theta_outside_bounds": int(np.sum((res.theta_hat < lo) | (res.theta_hat > hi))),
        "max_abs_e": float(np.max(np.abs(res.e))),
        "rms_e_second_window": rms(res.e[n:2 * n]),
        "rms_e_last_window": rms(res.e[-n:]),
        "rms_theta_error_second_window": rms((res.theta_hat - res.theta_true)[n:2 * n]),
        "rms_theta_error_last_window": rms((res.theta_hat - res.theta_true)[-n:]),
    }
    drift = {}
    base = paper.scenario("fig5d").with_values({"duration": config.duration})
    for qs in ("u", "u_minus_ud", "parallel_loop"):
        r = simulate(base.with_values({"method.qs_input": qs}), "vpm+dob")
        gap = r.y / r.theta_true - r.phi
        w = _windows(gap, n)
        drift[qs] = {"max_abs_gap_per_window": w, "bounded": bool(len(w) < 2 or w[-1] <= 2 * w[1]),
                     "rms_theta_error": r.metrics["rms_theta_error"], "rms_e": r.metrics["rms_e"]}
    return {"invariants": inv, "phi_drift": drift, "scenarios": [sc, base]}


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    inv, drift = results["invariants"], results["phi_drift"]
    lines = ["# 10^6 samples of fig5b, vpm+dob (seek)\n", "| quantity | value |", "|---|---|"]
    lines += [f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in inv.items()]
    lines += ["", "# phi against y / theta under the disturbance (43) (fig5d extended), per qs_input", "",
              "| qs_input | max abs gap, first window | ... last window | bounded | rms theta error | rms e |",
              "|---|---|---|---|---|---|"]
    for qs, d in drift.items():
        w = d["max_abs_gap_per_window"]
        lines.append(f"| {qs} | {w[0]:.4g} | {w[-1]:.4g} | {d['bounded']} | {d['rms_theta_error']:.4g} | "
                     f"{d['rms_e']:.4g} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    payload = {k: v for k, v in results.items() if k != "scenarios"}
    payload["manifest"] = manifest(results["scenarios"], {"study": "long_run", "config": asdict(config)})
    (out / "long_run.json").write_text(jsonio.dumps(payload, indent=2, default=str) + "\n")


def main(out: str | Path = "results/long_run", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
