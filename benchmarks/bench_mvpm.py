"""Benchmark: the multi-parameter VPM's cost per sample against the 4 ms control period, and the in-loop
active-set QP against OSQP called from Python, side by side in one process (ratios; absolute times are
noisy and machine-dependent).

    python benchmarks/bench_mvpm.py

Measured on Fig. 5(e) (P -> P', two parameters, 10,000 samples):
* the rolled loop with ``mvpm+dob`` against ``vpm+dob`` (seek, N_max = 20) and ``fixed+dob``, VM and compiled;
* the generated C controller (``toolbox.codegen``) per step, as a fraction of Ts = 4 ms;
* the same per-sample QP solved by OSQP from Python (``toolbox.parts.mvpm.osqp_reference``) per solve.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from toolbox import codegen, paper
from toolbox.parts.mvpm import model_of, osqp_reference, qp_matrices
from toolbox.run.simulate import build_loop, simulate
from toolbox.studies.estimators import best_time


def _osqp_warm(mpm, problems, thetas) -> tuple[float, float]:
    """One OSQP solver updated per sample (P, q and the scaled A change; the sparsity does not)."""
    import osqp
    import scipy.sparse as sp

    from toolbox.parts.estimators import quiet_c_stdout
    from toolbox.parts.mvpm.qp import constraint_rows

    G, h = (np.array(v, float) for v in constraint_rows(mpm, mpm.df.b, mpm.lo, mpm.hi, mpm.zero_radius))

    def scaled(H, g):
        s = 1.0 / np.sqrt(np.diag(H))
        return s, sp.csc_matrix(np.triu(H * np.outer(s, s))), -g * s, sp.csc_matrix(G * s[None, :])

    s0, P0, q0, A0 = scaled(*problems[0])
    solver = osqp.OSQP()
    with quiet_c_stdout():
        solver.setup(P=P0, q=q0, A=A0, l=np.full(h.size, -np.inf), u=h, eps_abs=1e-8, eps_rel=1e-8,
                     max_iter=20_000, polishing=True, verbose=False, warm_starting=True)
    out = []

    def run():
        out.clear()
        with quiet_c_stdout():
            for H, g in problems:
                s, P, q, A = scaled(H, g)
                solver.update(Px=P.data, q=q, Ax=A.data)
                out.append(solver.solve(raise_error=True).x * s)

    t = best_time(run, repeat=3)
    return t / len(problems) * 1e6, float(np.max(np.abs(np.array(out) - thetas)))


def main() -> None:
    sc = paper.scenario("fig5e").with_values({"mvpm": {"bounds": [[0.5, 1.6], [0.3, 1.6]]}})
    N = sc.N
    print(f"# Fig. 5(e), N = {N} samples, Ts = {sc.Ts * 1e3:g} ms")
    times = {}
    plain = sc.with_values({"method.estimator": None})   # fixed+dob without a seek observing beside it
    for method in ("fixed+dob", "vpm+dob", "mvpm+dob"):
        loop = build_loop(plain if method == "fixed+dob" else sc, method)
        for compiled in (False, True):
            loop.run(N, compiled=compiled)  # warm-up (build, compile, cache)
            times[(method, compiled)] = best_time(lambda: loop.run(N, compiled=compiled), 5)
    base = times[("fixed+dob", False)]
    print(f"{'loop':<12} {'VM us/sample':>13} {'C us/sample':>12} {'VM x fixed+dob':>15}")
    for method in ("fixed+dob", "vpm+dob", "mvpm+dob"):
        vm, c = times[(method, False)], times[(method, True)]
        print(f"{method:<12} {vm / N * 1e6:13.3f} {c / N * 1e6:12.3f} {vm / base:15.2f}")

    res = simulate(sc, "mvpm")
    mpm, st = model_of(sc), sc.mvpm
    W = st.window
    phi = np.column_stack([res.signals[f"phi_{nm}"] for nm in mpm.names])
    target = res.y_meas - res.mvpm_phi0
    th = np.column_stack([res.signals[f"theta_hat_{nm}"] for nm in mpm.names])
    ks = np.arange(W + 1, N, max(1, N // 500))
    problems = [qp_matrices(mpm, phi[k - W + 1:k + 1][::-1], target[k - W + 1:k + 1][::-1], th[k - 1], st.rho,
                            st.shape_rho) for k in ks]
    t = best_time(lambda: [osqp_reference(mpm, H, g) for H, g in problems], repeat=3)
    osqp_us = t / len(problems) * 1e6
    warm_us, warm_err = _osqp_warm(mpm, problems, th[ks])
    in_loop_us = (times[("mvpm+dob", False)] - times[("fixed+dob", False)]) / N * 1e6
    print(f"OSQP from Python: {osqp_us:.1f} us/solve with setup (polished, eps 1e-10), {warm_us:.1f} us/solve "
          f"warm-started with update() (eps 1e-8, max |theta - in-loop| {warm_err:.1e}); the in-loop solve adds "
          f"{in_loop_us:.3f} us/sample to the VM loop: OSQP warm/in-loop = {warm_us / max(in_loop_us, 1e-9):.0f}x")

    if shutil.which("cc") or shutil.which("gcc"):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            full = simulate(sc, "mvpm+dob")
            gen = codegen.generate(sc, tmp / "c", "mvpm+dob")
            codegen.replay_inputs(full, gen).astype("<f8").tofile(tmp / "in.bin")
            exe = codegen.compile_harness(gen)
            p = subprocess.run([str(exe), str(tmp / "in.bin"), str(tmp / "out.bin"), "20"], capture_output=True,
                               text=True, check=True)
            ns = float(p.stdout.split()[0])
            print(f"generated C controller (mvpm+dob): {ns:.0f} ns/step = {ns / (sc.Ts * 1e9):.2e} of the "
                  f"{sc.Ts * 1e3:g} ms period")


if __name__ == "__main__":
    main()
