"""Study ``design``: design by optimisation (:mod:`toolbox.design`), checked and tuned.

(a) **The gradient.**  On Fig. 5(b), the AD gradient (reverse mode through the rolled loop) of the
RMS tracking error with respect to the smooth design parameters, against Richardson-extrapolated
central finite differences (steps of 2% and 1% of each value), for the raw oracle with the DOB and for
the VPM with the DOB and the ``qp`` estimator (rho > 0: no sign or argmin on the path).  A component
is checked when ``|g_i|`` > 1e-8 ``||g||``; smaller ones (e.g. Q_d in the oracle loop, which without a
disturbance has nothing to reject) are listed but not judged.  The filters start at the paper's (44) stated as
the design it is, the 62.5 Hz 2nd-order Butterworth at Ts = 4 ms (:data:`START_FILTER`): a filter given by
coefficients has no cutoff to differentiate.

(b) **Tuning by IPOPT** on the example spec ``studies/designs/q_d_fixed_dob.toml`` (:data:`SPEC`, a
copy a test keeps identical): kd and the Q_d cutoff of fixed+dob, trained on Fig. 5(b) and 5(d),
held out on 5(a) and 5(e), subject to the largest closed-loop pole radius over theta in the bounds
<= 0.9995.  Reported: initial and optimal values, the RMS error on every scenario before and after
(the held-out ones too, also when they get worse), IPOPT's status and iterations, the pole radius
as constrained (5 thetas) and again on a finer theta grid, the cost along the segment from the
initial design to the optimum, and the optimum re-run through :func:`toolbox.run.simulate.simulate`.

(c) **Derivative-free outer search** (:func:`toolbox.design.grid_search`) over non-smooth settings
of vpm+dob with the seek estimator (the theta bounds and kappa), which have no useful gradient.

Writes ``gradient.csv``, ``table.csv`` (RMS before/after per scenario), ``parameters.csv``,
``stability.csv``, ``outer.csv``, ``line.csv``, ``table.md``, ``design.json``, ``design.png`` and ``manifest.json``.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import design, paper
from ..analysis.frequency import closed_loop_poles, theta_grid
from ..assembly.methods import parse_method
from ..assembly.validate import load_scenario
from ..core import jsonio
from ..core.filters import butterworth_table
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import simulate
from ._main import study_main

#: The study's line in ``python -m toolbox list``.
SUMMARY = "design by optimisation: AD gradient vs finite differences, IPOPT tuning (train/held out), outer grid"

#: The example spec, as studies/designs/q_d_fixed_dob.toml holds it (tests keep the two identical).
SPEC: dict[str, Any] = {
    "method": "fixed+dob",
    "parameters": ["kd", "q_d_cutoff_hz"],
    "train": ["fig5b", "fig5d"],
    "test": ["fig5a", "fig5e"],
    "radius": 0.9995,
    "max_iter": 20,
    "box": {"kd": [5.0, 20.0], "q_d_cutoff_hz": [2.0, 110.0]},
    "values": {"method.q_d_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": 62.5}},
}

#: Where the gradient check's filters start: eq. (44) is this design (Q = Q_d, cutoff fs/4 at Ts = 4 ms), stated as
#: one so that its cutoff is a design parameter (the same coefficients to rounding; the loop's are butter2's).
START_FILTER = butterworth_table(62.5)

#: label -> (method, scenario values on top of fig5b, smooth parameters) for the gradient check
GRADIENT_CASES: dict[str, tuple[str, dict[str, Any], tuple[str, ...]]] = {
    "oracle_raw+dob": ("oracle_raw+dob", {"method.q_d_filter": START_FILTER}, ("kp", "kd", "q_d_cutoff_hz")),
    "vpm+dob, qp": ("vpm+dob", {"method.estimator": "qp", "method.q_filter": START_FILTER,
                                "method.q_d_filter": START_FILTER},
                    ("kp", "kd", "q_cutoff_hz", "q_d_cutoff_hz", "rho")),
}

#: a component of the gradient is judged when ``|g_i|`` > RELEVANT * ``||g||``
RELEVANT = 1e-8


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    gradient_cases: Sequence[str] = tuple(GRADIENT_CASES)
    gradient_duration: float = paper.DURATION
    rho: float = 0.05            # the qp estimator's weight (rho > 0 keeps the path smooth)
    fd_step: float = 0.02        # relative FD step; Richardson combines h and h/2
    duration: float | None = None  # None: the spec's scenarios as they are (40 s); else every one shortened
    max_iter: int | None = None    # None: the spec's
    line_points: int = 11
    radius_check_points: int = 41  # thetas over the bounds for the independent check of the constraint
    outer_method: str = "vpm+dob"
    outer_estimator: str = "seek"
    # the paper's bounds [0.8, 1.4] and kappa 1e-3 first; theta of Fig. 5(b), 5(d) stays in [0.9, 1.1]
    outer_grid: Sequence[tuple[str, Sequence[Any]]] = (("method.bounds", ((0.8, 1.4), (0.8, 1.2), (0.6, 1.6))),
                                                       ("estimator.seek.kappa", (1e-3, 1e-2)))
    outer_duration: float | None = None

    @classmethod
    def quick(cls) -> Config:
        """The short configuration notebooks (VPMFF_NOTEBOOK_QUICK=1) and tests use: the gradient check on the
        whole 40 s run as the claim has it (cheap: one reverse sweep and a few forward runs; on 4 s the smallest
        component, Q's cutoff at 2e-9, is only within 1.3e-5 of its FD), the tuning on 8 s runs (Fig. 5(e)
        switches the plant at 6 s) with at most 6 IPOPT iterations, the outer grid on 4 s runs."""
        return cls(duration=8.0, max_iter=6, line_points=5, radius_check_points=21,
                   outer_grid=(("method.bounds", ((0.8, 1.4), (0.8, 1.2))), ("estimator.seek.kappa", (1e-3, 1e-2))),
                   outer_duration=4.0)

    @classmethod
    def from_env(cls) -> Config:
        return cls.quick() if os.environ.get("VPMFF_NOTEBOOK_QUICK") == "1" else cls()


def spec(config: Config) -> dict[str, Any]:
    """The design spec this configuration runs (the example spec, shortened if asked)."""
    s = copy.deepcopy(SPEC)
    if config.duration is not None:
        s["values"]["duration"] = float(config.duration)
    if config.max_iter is not None:
        s["max_iter"] = int(config.max_iter)
    return s


def _richardson(f, x: np.ndarray, i: int, h: float) -> float:
    def central(step):
        e = np.zeros_like(x)
        e[i] = step * x[i]
        return (f(x + e) - f(x - e)) / (2 * e[i])

    return (4 * central(h / 2) - central(h)) / 3


def gradient_check(config: Config) -> tuple[list[dict[str, Any]], list]:
    rows, used = [], []
    for label in config.gradient_cases:
        method, extra, names = GRADIENT_CASES[label]
        vals = {**extra, "duration": config.gradient_duration}
        if extra.get("method.estimator") == "qp":
            vals["estimator"] = {"qp": {"rho": config.rho}}
        sc = paper.scenario("fig5b").with_values(vals)
        used.append(sc)
        J = design.cost_function(sc, method, names)
        x = np.array([p.value for p in design.design_parameters(sc, method, names).values()])
        cost, g = J(x)
        g = np.asarray(g).ravel()

        def f(v):
            return float(J(v)[0])

        norm = float(np.linalg.norm(g))
        for i, n in enumerate(names):
            fd = _richardson(f, x, i, config.fd_step)
            checked = abs(g[i]) > RELEVANT * norm
            rows.append({"case": label, "method": method, "component": n, "value": float(x[i]),
                         "ad": float(g[i]), "fd": float(fd),
                         "rel_diff": float(abs(fd - g[i]) / abs(g[i])) if g[i] != 0 else float("inf"),
                         "checked": "yes" if checked else "no (|g_i| <= 1e-8 ||g||)", "cost": float(cost)})
    return rows, used


def _fine_radius(scenario, method: str, points: int, switched: bool = False) -> float:
    """Max closed-loop pole radius over ``points`` thetas in the bounds (theta_m = 1 for a fixed model, theta for
    vpm and oracle), with the plant P or (``switched``) P': recomputed with toolbox.analysis, independently of
    the constraint inside :func:`toolbox.design.tune`."""
    kind = parse_method(method).kind
    return max(float(np.max(np.abs(closed_loop_poles(scenario, method, theta=float(t), theta_m=kind.theta_m(float(t)),
                                                     switched=switched))))
               for t in theta_grid(scenario.method.bounds, points))


def tuning(config: Config) -> dict[str, Any]:
    s = spec(config)
    out = design.run_spec(s)
    r = out["result"]
    method, names = s["method"], r.names
    train = [load_scenario(n).with_values(s["values"]) for n in s["train"]]
    test = [load_scenario(n).with_values(s["values"]) for n in s["test"]]
    costs = []
    for role, scs, before, after in (("train", train, r.train_before, r.train_after),
                                     ("test (held out)", test, r.test_before, r.test_after)):
        for sc, b, a in zip(scs, before, after):
            costs.append({"scenario": sc.name, "role": role, "rms_e_before": float(b), "rms_e_after": float(a),
                          "change_percent": 100.0 * (a - b) / b,
                          "rms_e_after_by_simulate": float(simulate(design.apply_design(sc, names, r.optimum, method),
                                                                    method).metrics["rms_e"])})
    box = s["box"]
    params = [{"parameter": n, "initial": float(x0), "optimum": float(x1), "box_lo": float(box[n][0]),
               "box_hi": float(box[n][1]),
               "at_bound": "lower" if np.isclose(x1, box[n][0], rtol=0, atol=1e-6 * (box[n][1] - box[n][0]))
               else "upper" if np.isclose(x1, box[n][1], rtol=0, atol=1e-6 * (box[n][1] - box[n][0])) else ""}
              for n, x0, x1 in zip(names, r.initial, r.optimum)]
    # the cost along the segment from the initial design to the optimum, every scenario
    ts = np.linspace(0.0, 1.0, config.line_points)
    line = []
    fns = [(sc.name, role, design.cost_function(sc, method, names)) for role, scs in (("train", train), ("test", test))
           for sc in scs]
    for t in ts:
        x = r.initial + t * (r.optimum - r.initial)
        row = {"t": float(t), **{n: float(v) for n, v in zip(names, x)}}
        for name, role, J in fns:
            row[f"{name} ({role})"] = float(J(x)[0])
        line.append(row)
    stability = []
    for role, scs in (("train", train), ("test (held out)", test)):
        for sc in scs:
            for switched in ([False, True] if sc.plant.switch is not None else [False]):
                before = _fine_radius(design.apply_design(sc, names, r.initial, method), method,
                                      config.radius_check_points, switched)
                after = _fine_radius(design.apply_design(sc, names, r.optimum, method), method,
                                     config.radius_check_points, switched)
                stability.append({"scenario": sc.name, "role": role, "plant": "P'" if switched else "P",
                                  "max_pole_radius_before": before, "max_pole_radius_after": after,
                                  "within_limit_after": "yes" if after <= s["radius"] else "NO"})
    summary = {"ipopt_status": r.ipopt_status, "iterations": r.iterations, "radius_limit": float(s["radius"]),
               "max_pole_radius_after": float(r.radius_after),
               "max_pole_radius_after_fine_grid": stability[0]["max_pole_radius_after"],
               "max_pole_radius_before_fine_grid": stability[0]["max_pole_radius_before"],
               "radius_check_points": config.radius_check_points,
               "mean_train_before": float(np.mean(r.train_before)), "mean_train_after": float(np.mean(r.train_after)),
               "mean_test_before": float(np.mean(r.test_before)) if r.test_before else None,
               "mean_test_after": float(np.mean(r.test_after)) if r.test_after else None}
    return {"spec": s, "result": r, "costs": costs, "parameters": params, "line": line, "summary": summary,
            "stability": stability,
            "scenarios": train + test}


def outer(config: Config) -> tuple[dict[str, Any], list]:
    scs = [paper.scenario(n) for n in SPEC["train"]]
    if config.outer_duration is not None:
        scs = [sc.with_values({"duration": float(config.outer_duration)}) for sc in scs]
    grid = {k: [list(x) if isinstance(x, tuple) else x for x in v] for k, v in config.outer_grid}
    gs = design.grid_search(scs, config.outer_method, grid, config.outer_estimator)
    return gs, scs


def run(config: Config = Config()) -> dict[str, Any]:
    grad, gsc = gradient_check(config)
    tun = tuning(config)
    gs, osc = outer(config) if config.outer_grid else ({"rows": [], "best": None}, [])
    return {"gradient": grad, "tuning": tun, "outer": gs, "scenarios": gsc + tun["scenarios"] + osc}


def plot(results: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    tun = results["tuning"]
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    line = tun["line"]
    ts = [r["t"] for r in line]
    for key in (k for k in line[0] if k.endswith(")")):
        ys = np.array([r[key] for r in line])
        ax1.plot(ts, ys / ys[0], "-o" if "(train)" in key else "--s", ms=3, label=key)
    ax1.axhline(1.0, color="0.6", lw=0.6)
    ax1.set_xlabel("t: design = initial + t (optimum - initial)")
    ax1.set_ylabel("RMS e / RMS e at the initial design")
    ax1.set_title("cost along the segment to the IPOPT optimum", fontsize="small")
    ax1.legend(fontsize="x-small")
    ax1.grid(True, alpha=0.25)
    costs = tun["costs"]
    x = np.arange(len(costs))
    ax2.bar(x - 0.2, [c["rms_e_before"] for c in costs], 0.4, label="initial")
    ax2.bar(x + 0.2, [c["rms_e_after"] for c in costs], 0.4, label="optimum")
    ax2.set_xticks(x, [f"{c['scenario']}\n{c['role'].split()[0]}" for c in costs], fontsize="small")
    ax2.set_ylabel("RMS e")
    ax2.set_title("train and held-out RMS error, before and after", fontsize="small")
    ax2.legend(fontsize="x-small")
    ax2.grid(True, axis="y", alpha=0.25)
    r = tun["result"]
    fig.suptitle(f"{tun['spec']['method']}: {', '.join(r.names)} = "
                 f"{', '.join(f'{v:.4g}' for v in r.initial)} -> {', '.join(f'{v:.4g}' for v in r.optimum)} "
                 f"({r.ipopt_status}, {r.iterations} iterations)")
    fig.savefig(path, dpi=110)


def _design_json(results: dict[str, Any]) -> dict[str, Any]:
    tun = results["tuning"]
    r = tun["result"]
    return {"parameters": r.names, "initial": r.initial.tolist(), "optimum": r.optimum.tolist(),
            "train_before": r.train_before, "train_after": r.train_after, "test_before": r.test_before,
            "test_after": r.test_after, **tun["summary"], "spec": tun["spec"], "outer_best": results["outer"]["best"]}


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tun = results["tuning"]
    su = tun["summary"]
    write_csv(out / "gradient.csv", results["gradient"])
    write_csv(out / "table.csv", tun["costs"])
    write_csv(out / "parameters.csv", tun["parameters"])
    write_csv(out / "line.csv", tun["line"])
    write_csv(out / "stability.csv", tun["stability"])
    if results["outer"]["rows"]:
        write_csv(out / "outer.csv", results["outer"]["rows"])
    md = ["# (a) AD gradient of RMS(e) vs central finite differences (Richardson, steps "
          f"{config.fd_step:g} and {config.fd_step / 2:g} relative), Fig. 5(b), {config.gradient_duration:g} s\n\n",
          markdown_table(results["gradient"]),
          f"\n# (b) IPOPT on the example spec ({tun['spec']['method']}; train {', '.join(tun['spec']['train'])}, "
          f"held out {', '.join(tun['spec'].get('test', []))})\n\n",
          markdown_table(tun["parameters"]), "\n", markdown_table(tun["costs"]),
          f"\nIPOPT: {su['ipopt_status']}, {su['iterations']} iterations. Max closed-loop pole radius over theta "
          f"in the bounds (every training scenario, P and P'): {su['max_pole_radius_after']:.6f} at the optimum "
          f"as constrained (9 thetas; limit "
          f"{su['radius_limit']:g}), {su['max_pole_radius_after_fine_grid']:.6f} on {su['radius_check_points']} "
          f"thetas (initial design: {su['max_pole_radius_before_fine_grid']:.6f}). Mean RMS e on train "
          f"{su['mean_train_before']:.4g} -> {su['mean_train_after']:.4g}"
          + (f", held out {su['mean_test_before']:.4g} -> {su['mean_test_after']:.4g}" if su["mean_test_before"]
             else "") + ".\n"]
    md += ["\nMax closed-loop pole radius over theta in the bounds, every scenario, with P and (if it switches) "
           f"P' ({su['radius_check_points']} thetas; the constraint sees the training scenarios only):\n\n",
           markdown_table(tun["stability"])]
    unstable = [x for x in tun["stability"] if x["within_limit_after"] != "yes"]
    if unstable:
        md.append("\nPast the radius limit at the optimum: " + ", ".join(
            f"{x['scenario']} with {x['plant']} ({x['max_pole_radius_after']:.4f})" for x in unstable)
            + " -- the constraint did not cover it.\n")
    worse = [c for c in tun["costs"] if c["role"].startswith("test") and c["rms_e_after"] > c["rms_e_before"]]
    if worse:
        md.append("\nHeld out and worse after tuning: " + ", ".join(
            f"{c['scenario']} ({c['change_percent']:+.0f}%)" for c in worse) + " -- the optimiser never saw it.\n")
    if results["outer"]["rows"]:
        b = results["outer"]["best"]
        md += [f"\n# (c) Derivative-free grid over non-smooth settings ({config.outer_method}, "
               f"{config.outer_estimator}; mean RMS e over {', '.join(SPEC['train'])})\n\n",
               markdown_table(results["outer"]["rows"]),
               "\nBest: " + ", ".join(f"{k} = {v}" for k, v in b.items() if k != "mean_rms_e")
               + f" (mean RMS e {b['mean_rms_e']:.4g}).\n"]
    (out / "table.md").write_text("".join(md))
    (out / "design.json").write_text(jsonio.dumps(_design_json(results), indent=2, default=str) + "\n")
    plot(results, out / "design.png")
    write_manifest(out, results["scenarios"], {"study": "design", "config": asdict(config), "spec": tun["spec"]})


def main(out: str | Path = "results/design", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
