"""Benchmark: the law ``nlp`` side by side with gILC on gILC's own tutorial (issue 30, item 3).

    python benchmarks/bench_gilc.py --gilc PATH/TO/gilc/python [--n-long 10000] [--json out.json]

gILC (Volckaert, Diehl & Swevers 2013; github.com/meco-group/gilc, GPL, not shipped here) is fetched by the
user; ``PATH/TO/gilc/python`` is the folder holding its ``gilc/`` and ``examples/``.  In one sitting:

1. gILC's ``examples/a_create_reference.py`` runs with its one port to today's numpy (float slice indices
   ``2.0*tac`` ... made integers; nothing else changed) and writes ``reference.txt``; the toolbox's
   :func:`toolbox.machines.pendulum_reference` must equal it bit for bit.
2. gILC's ``examples/b_tutorial1.py`` runs as it is (matplotlib's Agg backend, ``plt.show`` a no-op), timed from
   its first line to its last: 5 trials on the pendulum (N = 2,000), 11 NLPs each rebuilt from Python loops.
3. The same problem posed to ``ilc:nlp`` (:func:`toolbox.machines.pendulum_scenario_dict`: the Euler model as a
   user ODE, an input correction without regularisation, no input weights, IPOPT tol 1e-10, the first trial the
   plan on the model), timed from the scenario to the 5th trial's result (build included), then per trial.
4. Per trial: ||u_nlp - u_gilc|| / ||u_gilc||, max |u_nlp - u_gilc|, and both ||e||.
5. ``ilc:nlp`` at N = ``--n-long`` (the same swing sampled n_long times, Ts = 4 s / n_long; IPOPT tol 1e-8,
   the toolbox's default: gILC's 1e-10 is round-off there), build and per-trial solve times.

The goal: the toolbox's 5 trials in at most 1/10 of gILC's time in the same sitting.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from toolbox import config  # noqa: E402
from toolbox.assembly.methods import parse_method  # noqa: E402
from toolbox.core.signals import reference_signal  # noqa: E402
from toolbox.machines import pendulum_reference, pendulum_scenario_dict  # noqa: E402
from toolbox.run.nlp_ilc import NLPUpdate  # noqa: E402
from toolbox.run.single import simulate_single  # noqa: E402
from toolbox.run.trials import run_trials  # noqa: E402
from toolbox.scenario import Scenario  # noqa: E402

GOAL_RATIO = 0.1
#: The port of a_create_reference.py to today's numpy: float slice bounds made integers.
PORT = ((r"(\d)\.0\*(tac|tvel)", r"\1*\2"),)


def _run_script(path: Path, cwd: Path, patch: tuple = ()) -> dict:
    """Execute a gILC example in ``cwd`` (its own folder layout), quietly, its figures not shown."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    src = path.read_text()
    for pat, rep in patch:
        src = re.sub(pat, rep, src)
    ns = {"__name__": "__main__", "__file__": str(path)}
    old, show = os.getcwd(), plt.show
    sys.path[:0] = [str(path.parent), str(path.parent.parent / "gilc")]
    plt.show = lambda *a, **k: None
    try:
        os.chdir(cwd)
        with contextlib.redirect_stdout(io.StringIO()):
            exec(compile(src, str(path), "exec"), ns)
    finally:
        os.chdir(old)
        plt.show = show
        plt.close("all")
    return ns


def _nlp_trials(folder: Path, ref: np.ndarray, trials: int = 5):
    np.savetxt(folder / "reference.csv", ref, fmt="%.17g")
    d = pendulum_scenario_dict("reference.csv", trials=trials)
    d["duration"] = len(ref) * d["Ts"]
    with config.use(allow_imports=["toolbox.machines"]):
        sc = Scenario.from_dict(d, base_dir=folder)
        t0 = time.perf_counter()
        res = run_trials(sc, "ilc:nlp", progress=False)
        total = time.perf_counter() - t0
    return sc, res, total


def _long(folder: Path, n_long: int) -> dict:
    """Build and per-trial times of ilc:nlp at N = n_long (the reference repeated)."""
    base = pendulum_reference()
    d = pendulum_scenario_dict("reference.csv", trials=3)
    span = len(base) * d["Ts"]
    d["Ts"] = span / n_long   # the same 4 s swing sampled n_long times (repeating it would hold the pendulum
    d["duration"] = span      # upright open loop for seconds: a different, unstable problem)
    ref = np.interp(np.arange(n_long) * d["Ts"], np.arange(len(base)) * span / len(base), base)
    np.savetxt(folder / "reference.csv", ref, fmt="%.17g")
    d["ilc"]["nlp"]["tol"] = 1e-8   # the toolbox's default (gILC's 1e-10 sits at round-off at N = 10^4)
    with config.use(allow_imports=["toolbox.machines"]):
        sc = Scenario.from_dict(d, base_dir=folder)
        t0 = time.perf_counter()
        solver = NLPUpdate(sc, sc.ilc, sc.N)
        build = time.perf_counter() - t0
    # the trials' solves, timed one by one: the plan, then (simulate, correct, plan) per trial
    times, norms = [], []
    with config.use(allow_imports=["toolbox.machines"]):
        t0 = time.perf_counter()
        u = solver.plan(reference_signal(sc.reference, sc.N, 0, sc.Ts))
        times.append(time.perf_counter() - t0)
        base_m = parse_method("ilc:nlp").without_ilc()
        for _ in range(3):
            res = simulate_single(sc, base_m, u_ilc=u)
            norms.append(float(np.linalg.norm(res.e)))
            t0 = time.perf_counter()
            u = solver.update(res.r, res.y_meas, res.u, u)
            times.append(time.perf_counter() - t0)
    return {"N": n_long, "build_s": build, "plan_s": times[0], "trial_solve_s": times[1:], "norm_e": norms}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gilc", required=True, type=Path, help="gILC's python/ folder (holding gilc/ and examples/)")
    ap.add_argument("--n-long", type=int, default=10_000)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    ex = args.gilc / "examples"
    for f in ("a_create_reference.py", "b_tutorial1.py", "invpen.py"):
        if not (ex / f).is_file():
            raise SystemExit(f"--gilc {args.gilc}: no examples/{f}; expected gILC's python/ folder")
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        _run_script(ex / "a_create_reference.py", work, PORT)
        ref_g = np.loadtxt(work / "reference.txt")
        ref = pendulum_reference()
        out["reference_equal"] = bool(np.array_equal(ref_g, ref))
        # gILC's tutorial, as it is
        t0 = time.perf_counter()
        ns = _run_script(ex / "b_tutorial1.py", work)
        out["gilc_s"] = time.perf_counter() - t0
        u_g, e_g = np.asarray(ns["uSave"]), np.asarray(ns["eSave"])
        # the same problem posed to ilc:nlp
        sc, res, total = _nlp_trials(work, ref_g)
        out["nlp_s"] = total
        out["ratio"] = total / out["gilc_s"]
        rows = []
        for j, tr in enumerate(res.trials):
            u_n, e_n = np.asarray(tr.u, float), np.asarray(tr.e, float)
            rows.append({"trial": j + 1, "norm_e_gilc": float(np.linalg.norm(e_g[j])),
                         "norm_e_nlp": float(np.linalg.norm(e_n)),
                         "du_rel": float(np.linalg.norm(u_n - u_g[j]) / np.linalg.norm(u_g[j])),
                         "du_max": float(np.max(np.abs(u_n - u_g[j]))),
                         # the last two inputs reach y only after the trial: neither problem determines them
                         "du_rel_determined": float(np.linalg.norm((u_n - u_g[j])[:-2]) /
                                                    np.linalg.norm(u_g[j][:-2])),
                         "de_max": float(np.max(np.abs(e_n - e_g[j])))})
        out["trials"] = rows
        out["long"] = _long(work, args.n_long)
    print(f"reference: toolbox == gILC's (ported) bit for bit: {out['reference_equal']}")
    print(f"5 trials, N = 2000: gILC {out['gilc_s']:.2f} s, ilc:nlp {out['nlp_s']:.2f} s (build included): "
          f"ratio {out['ratio']:.3f} (goal <= {GOAL_RATIO})")
    print("trial  ||e|| gILC    ||e|| nlp     ||du||/||u||  (first N-2)  max|du|     max|de|")
    for r in rows:
        print(f"{r['trial']:5d}  {r['norm_e_gilc']:.4e}  {r['norm_e_nlp']:.4e}  {r['du_rel']:.3e}     "
              f"{r['du_rel_determined']:.3e}    {r['du_max']:.3e}  {r['de_max']:.3e}")
    lg = out["long"]
    print(f"N = {lg['N']}: build {lg['build_s']:.2f} s, plan {lg['plan_s']:.2f} s, per trial (correction + "
          f"control) {', '.join(f'{t:.2f}' for t in lg['trial_solve_s'])} s; ||e|| {lg['norm_e']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
