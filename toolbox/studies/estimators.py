"""Study ``estimators``: the theta estimators of Section III on the Fig. 4 cases.

For Fig. 4 (a)-(d) and each estimator (the seek of Algorithm 1, the bounded closed
form, the exact QP (rho = 0, and a weighted 5-sample window), RLS): identification
RMS against theta and against clip(theta, lo, hi), the share of samples at a bound,
mean J evaluations per sample; on the PD-only loop (``none``), the fixed-feedforward
loop (``fixed``), where the estimators observe, and the proposed loop ``vpm+dob``, where the
estimate drives F(z, theta) and the DOB (closing the loop through the estimate).  Then the
estimators' robustness to measurement noise on y
(sigma = 1e-6, 1e-5, 1e-4, seeded), the drift of ``qs_input = "u"`` under a constant
input disturbance, and the per-call cost of each estimator measured side by side in one
process (numpy, in-loop CasADi, cvxpy, OSQP direct).

Writes ``table.csv``, ``table.md``, ``noise.csv``, ``costs.json``, ``fig4.png`` and
``manifest.json``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..core import jsonio
from ..core.metrics import THETA_METRIC_KEYS
from ..parts.estimators import CvxpyQP, OsqpQP, quiet_c_stdout, run_numpy
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import build_loop, simulate
from ..scenario import Scenario
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "theta estimators (seek, closed form, QP, RLS) on Fig. 4 (a)-(d): accuracy, noise, cost"

#: (label, estimator, extra scenario values)
VARIANTS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("seek", "seek", {}),
    ("closed_form", "closed_form", {}),
    ("qp", "qp", {}),
    ("qp_w5_rho0.01", "qp", {"estimator": {"qp": {"window": 5, "rho": 0.01}}}),
    ("rls", "rls", {}),
)


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    cases: Sequence[str] = ("fig4a", "fig4b", "fig4c", "fig4d")
    loops: Sequence[str] = ("none", "vpm+dob", "fixed")   # the last one's traces are plotted
    noise_sigmas: Sequence[float] = (1e-6, 1e-5, 1e-4)
    noise_seed: int = 1
    duration: float | None = None      # None: the scenarios' own 40 s
    cost_samples: int = 2000           # samples of the Fig. 4(b) trajectory used for the per-call costs
    cost_repeat: int = 3
    variants: Sequence[str] = field(default_factory=lambda: tuple(v[0] for v in VARIANTS))


def _scenario(case: str, config: Config, extra: dict[str, Any] | None = None) -> Scenario:
    sc = paper.scenario(case)
    vals = dict(extra or {})
    if config.duration is not None:
        vals["duration"] = config.duration
    return sc.with_values(vals) if vals else sc


def _variants(config: Config):
    return [v for v in VARIANTS if v[0] in config.variants]


def accuracy(config: Config) -> tuple[list[dict[str, Any]], dict[str, Any], list[Scenario]]:
    rows, traces, used = [], {}, []
    for case in config.cases:
        for label, est, extra in _variants(config):
            sc = _scenario(case, config, extra)
            used.append(sc)
            for loop in config.loops:
                res = simulate(sc, loop, estimator=est)
                m = res.metrics
                rows.append({"case": case, "loop": loop, "estimator": label,
                             **{k: m[k] for k in THETA_METRIC_KEYS}, "rms_e": m["rms_e"]})
                if loop == config.loops[-1]:
                    traces[(case, label)] = (res.t, res.theta_true, res.theta_hat)
    return rows, traces, used


def noise(config: Config) -> list[dict[str, Any]]:
    rows = []
    for sigma in config.noise_sigmas:
        for label, est, extra in _variants(config):
            sc = _scenario("fig4b", config, {**extra, "noise": {"sigma": sigma, "seed": config.noise_seed}})
            m = simulate(sc, "fixed", estimator=est).metrics
            rows.append({"case": "fig4b", "sigma": sigma, "seed": config.noise_seed, "estimator": label,
                         "rms_theta_error": m["rms_theta_error"], "at_bound_fraction": m["at_bound_fraction"]})
    return rows


def drift(config: Config) -> dict[str, Any]:
    """qs_input = "u" under a constant input disturbance: theta_hat error per quarter of the run."""
    out = {}
    for qs in ("u", "parallel_loop"):
        sc = _scenario("fig4b", config, {"plant.theta": {"kind": "constant", "value": 1.0},
                                         "disturbance": {"kind": "constant", "value": 0.01},
                                         "method.qs_input": qs})
        res = simulate(sc, "fixed", estimator="closed_form")
        err = (res.theta_hat - 1.0) ** 2
        n = err.size // 4 * 4
        out[qs] = {"rms_theta_error_per_quarter": np.sqrt(err[:n].reshape(4, -1).mean(axis=1)).tolist(),
                   "y_minus_phi_at_end": float(res.y[-1] - res.phi[-1])}
    return out


def best_time(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def costs(config: Config) -> dict[str, Any]:
    """Per-call cost of each estimator, side by side in this process (best of ``cost_repeat``)."""
    sc = _scenario("fig4b", config)
    N = sc.N
    ref = simulate(sc, "fixed", estimator="closed_form")
    y, phi = ref.y_meas, ref.phi
    guard = sc.estimator.guard_for(ref.r)
    bounds = sc.method.bounds
    out: dict[str, Any] = {"N": N, "numpy_samples": config.cost_samples}

    def rolled_time(loop) -> float:
        return best_time(lambda: loop.run(N), config.cost_repeat)

    base = rolled_time(build_loop(sc.with_values({"method.estimator": None}), "fixed"))
    out["rolled_loop_without_estimator_s"] = base
    per = {}
    n_np = min(config.cost_samples, N)
    for label, est, extra in _variants(config):
        s2 = sc.with_values(extra) if extra else sc
        t_loop = rolled_time(build_loop(s2, "fixed", est))
        t_np = best_time(lambda s2=s2, est=est: run_numpy(est, s2.estimator, y[:n_np], phi[:n_np], bounds, guard),
                     config.cost_repeat)
        # a difference of two best-of timings: a cheap estimator can come out below zero by noise
        per[label] = {"in_loop_casadi_us_per_sample": max((t_loop - base) / N * 1e6, 0.0),
                      "in_loop_within_timing_noise": bool(t_loop <= base),
                      "rolled_loop_ratio_to_no_estimator": t_loop / base,
                      "numpy_us_per_call": t_np / n_np * 1e6}
    # the QP solved numerically along the trajectory (rho = 0, window 1), warm-started
    n_qp = min(config.cost_samples, N)
    ks = [k for k in range(n_qp) if abs(phi[k]) >= guard]
    cv, osq = CvxpyQP(bounds), OsqpQP(bounds)
    cv.solve([y[ks[0]]], [phi[ks[0]]], 1.0)  # compile the cvxpy problem once before timing

    def run(solver):
        prev = 1.0
        for k in ks:
            prev = solver.solve([y[k]], [phi[k]], prev)

    with quiet_c_stdout():  # OSQP's unguarded "Polishing not needed" line (osqp/osqp#785)
        t_cv = best_time(lambda: run(cv), 1)
        t_os = best_time(lambda: run(osq), config.cost_repeat)
    per["qp"].update({"cvxpy_osqp_us_per_solve": t_cv / len(ks) * 1e6, "osqp_direct_us_per_solve": t_os / len(ks) * 1e6,
                      "cvxpy_over_osqp_direct": t_cv / t_os})
    out["estimators"] = per
    return out


def run(config: Config = Config()) -> dict[str, Any]:
    rows, traces, used = accuracy(config)
    return {"rows": rows, "traces": traces, "noise": noise(config), "drift": drift(config), "costs": costs(config),
            "scenarios": used}






def plot(traces: dict, path: Path, cases: Sequence[str], bounds=paper.THETA_BOUNDS) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for ax, case in zip(axes, cases):
        first = True
        for (c, label), (t, th, th_hat) in traces.items():
            if c != case:
                continue
            if first:
                ax.plot(t, th, "k", lw=1.6, label="actual")
                first = False
            ax.plot(t, th_hat, lw=0.8, label=f"identified ({label})", alpha=0.9 if label == "seek" else 0.6)
        for b in bounds:
            ax.axhline(b, color="grey", ls=":", lw=0.8)
        ax.set_title(f"{case}: {paper.scenario_dict(case)['description'].split(': ', 1)[1]}", fontsize="small")
        ax.set_ylabel("theta")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize="x-small", loc="best")
    for ax in axes[2:]:
        ax.set_xlabel("t [s]")
    fig.savefig(path, dpi=110)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "table.csv", results["rows"])
    write_csv(out / "noise.csv", results["noise"])
    md = ["# Fig. 4 cases: identification by estimator and loop\n", markdown_table(results["rows"]),
          "\n# Robustness to measurement noise (fig4b, fixed loop)\n", markdown_table(results["noise"]),
          "\n# qs_input under a constant input disturbance 0.01 (theta = 1): rms theta error per quarter\n",
          "```\n" + json.dumps(results["drift"], indent=2) + "\n```\n",
          "\n# Per-call cost (this machine, one process)\n",
          "```\n" + json.dumps(results["costs"], indent=2) + "\n```\n"]
    (out / "table.md").write_text("".join(md))
    (out / "costs.json").write_text(jsonio.dumps(results["costs"], indent=2) + "\n")
    plot(results["traces"], out / "fig4.png", config.cases)
    write_manifest(out, results["scenarios"], {"study": "estimators", "config": asdict(config)})


def main(out: str | Path = "results/estimators", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
