"""The benchmark suite (not part of CI's pass/fail): every figure side by side in one process, as ratios.

    python benchmarks/bench_suite.py [--quick]

1. One 10,000-sample Fig. 5(b) ``vpm+dob`` run (seek, N_max = 20): the toolbox on the CasADi VM and
   compiled, each with numpy in/out (``simulate``) and with inputs already converted (the rolled
   Function evaluated alone); the same loop written as a plain per-sample numpy loop; the same numpy
   step as a python-control ``nlsys`` run by ``input_output_response``.  All four are checked to give
   the same y first.
2. The whole paper study (every Fig. 4 and Fig. 5 run, no ablation), after warm-up, VM and compiled.
3. Estimator cost per call (closed form, seek, OSQP direct, cvxpy): toolbox.studies.estimators.costs.
4. Sweep throughput with 1 and 2 workers.
5. The generated C controller's time per step (harness), against the 4 ms period.
"""

from __future__ import annotations

import argparse
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import control
import numpy as np

import toolbox
from toolbox import codegen, paper
from toolbox.estimators import NUMPY, estimator_step, seek_candidates
from toolbox.feedforward import exact_inverse
from toolbox.signals import reference_signal
from toolbox.systems import DirectForm


def best(fn, repeat):
    t = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


class NumpyVPMDOB:
    """Fig. 3 (vpm+dob, seek, theta on the output) as a plain per-sample numpy step on a flat state."""

    def __init__(self, sc):
        self.sc = sc
        self.P = DirectForm.from_tf(sc.plant_tf)
        self.M = DirectForm.from_tf(sc.model_tf)
        self.C = DirectForm.from_tf(sc.controller_tf)
        F, self.d = exact_inverse(sc.model_tf)
        self.F = DirectForm.from_tf(F)
        self.Q = DirectForm.from_tf(sc.q_tf)
        self.Qd = DirectForm.from_tf(sc.q_d_tf)
        self.blocks = [("P", self.P), ("M", self.M), ("Q", self.Q), ("C", self.C), ("F", self.F), ("I", self.F),
                       ("Qd", self.Qd)]
        sizes = [2 * df.n for _, df in self.blocks] + [1, 1]  # + theta_prev, u_delay
        self.sl, start = {}, 0
        for (name, _), n in zip(self.blocks + [("theta", None), ("udel", None)], sizes):
            self.sl[name] = slice(start, start + n)
            start += n
        self.nx = start
        self.settings, self.bounds = sc.estimator, sc.method.bounds
        self.r = reference_signal(sc.reference, sc.N, self.d, sc.Ts)
        self.cand = seek_candidates(sc.estimator.seek, sc.N)
        self.guard = sc.estimator.guard_for(self.r[: sc.N])

    def x0(self):
        x = np.zeros(self.nx)
        x[self.sl["Q"]] = 1.0
        x[self.sl["theta"]] = 1.0
        return x

    @staticmethod
    def _out(df, h, u):
        n = df.n
        return -df.a @ h[:n] + df.b[0] * u + df.b[1:] @ h[n:] if n else df.b[0] * u

    @staticmethod
    def _upd(df, h, u, y):
        n = df.n
        return np.concatenate([[y], h[: n - 1], [u], h[n: 2 * n - 1]]) if n else h

    def step(self, x, k, theta_true):
        s, o, up = self.sl, self._out, self._upd
        w = o(self.P, x[s["P"]], 0.0)
        y = theta_true * w
        phi = o(self.M, x[s["M"]], 0.0)
        lo, hi = self.bounds.lo, self.bounds.hi
        cands = [lo + f * (hi - lo) for f in self.cand[:, k]]
        th, _, _ = estimator_step(NUMPY, "seek", self.settings, y, phi, float(x[s["theta"]][0]), lo, hi,
                                  self.guard, {}, cands)
        thm = o(self.Q, x[s["Q"]], th)
        e = self.r[k] - y
        u_fb = o(self.C, x[s["C"]], e)
        v = self.r[k + self.d] / thm
        u_ff = o(self.F, x[s["F"]], v)
        y_in = y / thm
        pinv = o(self.F, x[s["I"]], y_in)
        wd = x[s["udel"]][0] - pinv
        u_d = o(self.Qd, x[s["Qd"]], wd)
        u = u_fb + u_ff + u_d
        xn = np.concatenate([up(self.P, x[s["P"]], u, w), up(self.M, x[s["M"]], u, phi), up(self.Q, x[s["Q"]], th, thm),
                             up(self.C, x[s["C"]], e, u_fb), up(self.F, x[s["F"]], v, u_ff),
                             up(self.F, x[s["I"]], y_in, pinv), up(self.Qd, x[s["Qd"]], wd, u_d), [th], [u]])
        return xn, y

    def run(self, theta):
        x = self.x0()
        ys = np.empty(self.sc.N)
        for k in range(self.sc.N):
            x, ys[k] = self.step(x, k, theta[k])
        return ys


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and a 200-run sweep")
    args = ap.parse_args()
    rep = 3 if args.quick else 7
    print(f"# machine: {platform.machine()}, {platform.processor() or '?'}, python {platform.python_version()}, "
          f"casadi {ca.__version__}, control {control.__version__}, numpy {np.__version__}")

    # 1. one run, four ways
    sc = paper.scenario("fig5b")
    theta = sc.theta()
    toolbox.simulate(sc, "vpm+dob")
    ref = toolbox.simulate(sc, "vpm+dob", compiled=True)
    loop = toolbox.build_loop(sc, "vpm+dob")
    t_vm = best(lambda: toolbox.simulate(sc, "vpm+dob", compiled=False), rep)
    t_c = best(lambda: toolbox.simulate(sc, "vpm+dob", compiled=True), rep)
    R_vm, R_c = loop.rolled(sc.N), loop.rolled(sc.N, compiled=True)
    x0, W, p = ca.DM(loop.pack_x0()), ca.DM(loop.pack_signals(sc.N)), ca.DM(loop.pack_params())
    t_vm_dm = best(lambda: R_vm(x0, W, p), rep)
    t_c_dm = best(lambda: R_c(x0, W, p), rep)
    nloop = NumpyVPMDOB(sc)
    t0 = time.perf_counter()
    y_np = nloop.run(theta)
    t_np = time.perf_counter() - t0
    assert np.max(np.abs(y_np - ref.y)) <= 1e-9 * np.max(np.abs(ref.y)), "numpy loop disagrees"

    def upd(t, x, u, params):
        return nloop.step(x, int(round(t / sc.Ts)), u[0])[0]

    def out(t, x, u, params):
        return np.array([nloop.step(x, int(round(t / sc.Ts)), u[0])[1]])

    sys = control.nlsys(upd, out, inputs=1, outputs=1, states=nloop.nx, dt=sc.Ts)
    t0 = time.perf_counter()
    io = control.input_output_response(sys, sc.t, theta[None, :], nloop.x0())
    t_pc = time.perf_counter() - t0
    assert np.max(np.abs(np.atleast_2d(io.outputs)[0] - ref.y)) <= 1e-9 * np.max(np.abs(ref.y)), "nlsys disagrees"
    print("\n## one 10,000-sample Fig. 5(b) vpm+dob run (seek, N_max = 20)")
    print(f"toolbox VM, simulate() numpy in/out           {t_vm * 1e3:9.2f} ms")
    print(f"toolbox VM, rolled Function, inputs as DM      {t_vm_dm * 1e3:9.2f} ms")
    print(f"toolbox compiled, simulate() numpy in/out     {t_c * 1e3:9.2f} ms")
    print(f"toolbox compiled, rolled Function, DM inputs   {t_c_dm * 1e3:9.2f} ms")
    print(f"plain per-sample numpy loop                   {t_np * 1e3:9.2f} ms")
    print(f"python-control nlsys + input_output_response  {t_pc * 1e3:9.2f} ms")
    print(f"ratios: python-control / compiled {t_pc / t_c:.0f}x (numpy in/out), {t_pc / t_c_dm:.0f}x (DM inputs); "
          f"numpy loop / compiled {t_np / t_c:.0f}x, {t_np / t_c_dm:.0f}x; VM / compiled {t_vm / t_c:.1f}x")

    # 2. the paper study
    from toolbox.studies import paper as study

    cfg = study.Config(ablation=False, verdict="off")  # the study as the table describes it: no verdict grid
    times = {}
    for compiled in (False, True):
        with toolbox.config.use(compiled=compiled):
            study.run(cfg)
            times[compiled] = best(lambda: study.run(cfg), 1 if args.quick else 3)
    n_runs = len(study.run(cfg)["rows"])
    print(f"\n## the paper study ({n_runs} runs, no ablation, after warm-up): VM {times[False]:.2f} s, "
          f"compiled {times[True]:.2f} s")

    # 3. estimators
    from toolbox.studies.estimators import Config, costs

    c = costs(Config(cost_samples=1000 if args.quick else 2000, cost_repeat=rep))
    e = c["estimators"]
    print("\n## estimator cost per call")
    for name in ("closed_form", "qp", "seek", "rls"):
        v = e[name]
        print(f"{name:<12} in loop {v['in_loop_casadi_us_per_sample']:7.3f} us/sample "
              f"(loop x {v['rolled_loop_ratio_to_no_estimator']:.2f}), numpy {v['numpy_us_per_call']:7.2f} us")
    q = e["qp"]
    print(f"qp: OSQP direct {q['osqp_direct_us_per_solve']:.1f} us, cvxpy {q['cvxpy_osqp_us_per_solve']:.0f} us "
          f"per solve ({q['cvxpy_over_osqp_direct']:.0f}x)")

    # 4. sweeps
    from toolbox.sweep import Sweep, run_sweep

    n = 200 if args.quick else 1000
    sw = Sweep.from_dict({"base": "fig5b", "methods": ["vpm+dob"], "estimator": "seek",
                          "axes": {"plant.theta.amplitude": [0.02 * i for i in range(10)],
                                   "plant.theta.omega": {"random": "loguniform", "low": 0.1, "high": 10.0,
                                                         "n": n // 10, "seed": 0}}})
    tmp = Path(tempfile.mkdtemp())
    rates = {w: run_sweep(sw, tmp / f"w{w}", workers=w, progress=False)["runs_per_second"] for w in (1, 2)}
    print(f"\n## sweep of {len(sw.points)} vpm+dob runs: {rates[1]:.1f} runs/s on 1 worker, {rates[2]:.1f} on 2 "
          f"({rates[2] / rates[1]:.2f}x)")

    # 5. the generated C controller
    if any(shutil.which(x) for x in ("cc", "gcc", "clang")):
        sc5 = paper.scenario("fig5d")
        res = toolbox.simulate(sc5, "vpm+dob")
        gen = codegen.generate(sc5, tmp / "c", "vpm+dob")
        codegen.replay_inputs(res, gen).astype("<f8").tofile(tmp / "in.bin")
        exe = codegen.compile_harness(gen)
        outp = subprocess.run([str(exe), str(tmp / "in.bin"), str(tmp / "out.bin"), "50"], capture_output=True,
                              text=True).stdout.strip()
        ns = float(outp.split()[0])
        print(f"\n## generated C controller (vpm+dob, 20-step seek): {outp}; {4e-3 / (ns * 1e-9):.0f}x headroom on "
              "the 4 ms period")
    else:
        print("\n## generated C controller: skipped (no C compiler)")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
