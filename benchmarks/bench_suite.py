"""The benchmark suite (not part of CI's pass/fail): the figures of issue 17 side by side in one run, as ratios.

    python benchmarks/bench_suite.py [--out benchmarks/results] [--baseline REV] [--tiny]

Writes ``OUT/suite.json``: a description of the machine, and per section every figure and ratio, with the
goal it is held against.  ``python studies/update_readme.py --bench OUT/suite.json`` regenerates the
README's performance table from it (never typed by hand).  Timings are noisy: each figure is the best of a
few repeats, and ratios are taken between figures measured side by side in this one run.

1. ``main_job``: ``python -m toolbox study paper`` in a fresh process with an empty compile cache (every
   compile counts), then again with the cache filled.  ``--baseline REV`` also runs the main job of the
   commit REV (a git worktree, imported first on the PYTHONPATH) in the same sitting.
2. ``single_run``: one 10,000-sample Fig. 5(b) ``vpm+dob`` run with the closed-form theta: the hand-written
   C loop of the same equations (``benchmarks/limit_loop.c``, gcc -O2; its e is checked against the
   toolbox's to 1e-12 first), the compiled driver on prepared inputs, ``Loop.run``, ``simulate()`` end to
   end on a built structure, the CasADi VM, and the same equations as a plain Python loop
   (``tests/reference_vpm_loop.py``).
3. ``sweep``: the marginal cost of a sweep run (fig5b, vpm+dob, closed form: the difference of two sweep
   lengths over the difference of their runs) on 1 and on 2 workers.
4. ``controller_step``: the generated C controller (``python -m toolbox codegen``), ns per step from its
   harness, with the closed-form theta and with the 20-step seek.
5. ``compile_level``: the compile time and run time of the driver library of the seek loop at -O0, -O1
   and -O2 (the choice of ``toolbox.core.loop.DRIVER_CFLAGS``).
6. ``nonlinear``: the EMPS loop (an ODE by RK4 at 10 sub-steps a sample, the cascade controller) compiled,
   against python-control's ``nlsys`` running the same RK4 in numpy (checked to give the same y first).
7. ``ilc_bf``: trials of ILC with basis functions (``bf+ilc:bf``) against the lifted norm-optimal ILC
   (``fixed+ilc:norm_optimal``, an N x N QP by OSQP) and the model-inverse ILC (``fixed+ilc:inverse``) on
   Fig. 5(b) over 4 s (N = 1000), each including its convergence check; and the memory each learning
   operator holds (the lifted N x N matrix against J Psi, N x n), also at N = 10,000.

8. ``identify``: ``python -m toolbox identify --method frf`` on 16,384 samples of a periodic closed-loop log
   (``benchmarks/bench_identify.py``: in this process through the CLI, order given and order by MDL, against
   numpy's FFT of the columns and ``read_log`` alone; issue 28's goal: at most 2 s).
9. ``batch``: issue 31's figures side by side: the hand-written C loop, the marginal run of a one-worker sweep
   (now :mod:`toolbox.run.batch`), 10^5 runs on 2 workers and a 10^6-point sweep's first row (fresh CLI
   processes), the peak RSS at 2 x 10^4 and 10^5 runs.

``--only a,b`` runs those sections alone and merges them into an existing ``OUT/suite.json`` (each section
then carries the time it was measured, ``created``; ratios stay within a section).

``--tiny`` runs every section at a tiny size (a few hundred samples, a few sweep points): it checks that the
suite runs (tests/test_bench_suite.py), not the timings.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import control
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import toolbox  # noqa: E402
import toolbox.core.compiled as C  # noqa: E402
import toolbox.core.loop as L  # noqa: E402
from toolbox import cache, codegen, paper  # noqa: E402
from toolbox.assembly.assemble import plant_block  # noqa: E402
from toolbox.core.signals import reference_signal  # noqa: E402
from toolbox.core.systems import DirectForm  # noqa: E402
from toolbox.parts.feedforward import exact_inverse  # noqa: E402

#: Issue 17's figures at filing (measured then on this machine class; the "before" of the README's table).
AT_FILING = {"main_job_s": 33.0, "single_run_compiled_ms": 3.73, "single_run_vm_ms": 8.75, "plain_python_ms": 28.5,
             "hand_c_ms": 0.30, "sweep_marginal_ms": 18.7, "sweep_marginal_compiled_ms": 11.2,
             "controller_step_seek_ns": 206.0}


def best(fn, repeat: int) -> float:
    t = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


def machine() -> dict:
    cpu = "?"
    try:
        cpu = next(ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                   if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    cc = C._compiler()
    ccv = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0] if cc else None
    return {"platform": platform.platform(), "machine": platform.machine(), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version(), "casadi": ca.__version__, "control": control.__version__,
            "numpy": np.__version__, "compiler": ccv, "driver_cflags": list(L.DRIVER_CFLAGS)}


# ---------------------------------------------------------------------------- 1. the main job
def _study_command(tiny: bool, out: Path) -> list[str]:
    if not tiny:
        return [sys.executable, "-m", "toolbox", "study", "paper", "--out", str(out)]
    code = (f"from toolbox.studies import paper; paper.main({str(out)!r}, paper.Config(cases=('fig5a', 'fig5b'), "
            "duration=1.0, verdict='axes', ablation=False))")
    return [sys.executable, "-c", code]


def _timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - t0


def main_job(tmp: Path, tiny: bool, baseline: str | None) -> dict:
    env = {**os.environ, "VPMFF_CACHE_DIR": str(tmp / "cache_main")}
    cold = _timed(_study_command(tiny, tmp / "paper_cold"), env)
    warm = _timed(_study_command(tiny, tmp / "paper_warm"), env)
    same = (tmp / "paper_cold" / "table.csv").read_bytes() == (tmp / "paper_warm" / "table.csv").read_bytes()
    out = {"cold_cache_s": cold, "warm_cache_s": warm, "table_csv_identical_cold_warm": same,
           "goal": "cold_cache_s <= 8 (issue 17, goal 1)"}
    for rev in [b.strip() for b in (baseline or "").split(",") if b.strip()]:
        tree = tmp / f"baseline_{rev}"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev], check=True,
                       capture_output=True)
        try:
            benv = {**os.environ, "PYTHONPATH": str(tree), "VPMFF_CACHE_DIR": str(tmp / f"cache_base_{rev}")}
            t0 = time.perf_counter()
            subprocess.run(_study_command(tiny, tmp / f"paper_base_{rev}"), env=benv, check=True, cwd=tree,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            base = time.perf_counter() - t0
            out.setdefault("baselines", {})[rev] = {
                "baseline_s": base, "speedup_cold": base / cold, "speedup_warm": base / warm,
                "table_csv_identical_to_baseline": (tmp / f"paper_base_{rev}" / "table.csv").read_bytes()
                == (tmp / "paper_cold" / "table.csv").read_bytes()}
            if "baseline" not in out:   # the first, under the names the README's table has read
                out.update({"baseline": rev, **out["baselines"][rev]})
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    return out


# ---------------------------------------------------------------------------- 2. one run
def _limit_library(tmp: Path) -> ctypes.CDLL | None:
    cc = C._compiler()
    if cc is None:
        return None
    so = tmp / "limit_loop.so"
    subprocess.run([cc, "-O2", "-ffp-contract=off", "-fPIC", "-shared", str(ROOT / "benchmarks" / "limit_loop.c"),
                    "-o", str(so), "-lm"], check=True)
    return ctypes.CDLL(str(so))


def limit_loop(lib: ctypes.CDLL, sc):
    """A call of the hand-written C loop on ``sc`` (vpm+dob, closed form, pre, QS input u) and its outputs."""
    F, p = exact_inverse(sc.model_tf)
    dfs = [DirectForm.from_tf(t) for t in (sc.plant_tf, sc.switch_tf or sc.plant_tf, sc.controller_tf, F, sc.q_tf,
                                           sc.q_d_tf)]
    D = ctypes.POINTER(ctypes.c_double)
    n = (ctypes.c_int * 6)(*[d.n for d in dfs])
    keep = [np.ascontiguousarray(d.b, float) for d in dfs] + [np.concatenate([d.a, [0.0]]) for d in dfs]
    B = (D * 6)(*[x.ctypes.data_as(D) for x in keep[:6]])
    A = (D * 6)(*[x.ctypes.data_as(D) for x in keep[6:]])
    r = reference_signal(sc.reference, sc.N, p, sc.Ts)
    r = np.ascontiguousarray(r[:, 0] if r.ndim > 1 else r, float)
    theta = np.ascontiguousarray(sc.theta(), float)
    d_ext = np.ascontiguousarray(sc.disturbance_exogenous(), float)
    fb = plant_block(sc).feedback_disturbance or (0.0, 0.0)
    b = sc.method.bounds
    e, u, th = (np.empty(sc.N) for _ in range(3))
    fn = lib.limit_loop
    fn.argtypes = [ctypes.c_long, ctypes.c_int, ctypes.POINTER(ctypes.c_int), D * 6, D * 6, D, D, D, ctypes.c_double,
                   ctypes.c_double, ctypes.c_long, ctypes.c_double, ctypes.c_double, ctypes.c_double, D, D, D]
    args = (sc.N, p, n, B, A, r.ctypes.data_as(D), theta.ctypes.data_as(D), d_ext.ctypes.data_as(D), fb[0], fb[1],
            sc.switch_k if sc.switch_k is not None else -1, b.lo, b.hi, sc.estimator.guard_for(r[:sc.N]),
            e.ctypes.data_as(D), u.ctypes.data_as(D), th.ctypes.data_as(D))

    def call(keep=keep, r=r, theta=theta, d_ext=d_ext):  # the arrays the pointers point into stay alive
        fn(*args)

    return call, e


def single_run(tmp: Path, tiny: bool, rep: int) -> dict:
    sc = paper.scenario("fig5b").with_values({"duration": 2.0} if tiny else {})
    est = "closed_form"
    ref = toolbox.simulate(sc, "vpm+dob", estimator=est, compiled=False)
    out: dict = {"case": "fig5b", "method": "vpm+dob", "estimator": est, "samples": sc.N}
    lib = _limit_library(tmp)
    if lib is not None:
        call, e = limit_loop(lib, sc)
        call()
        out["hand_c_max_rel_diff_e"] = float(np.max(np.abs(e - ref.e)) / np.max(np.abs(ref.e)))
        if not out["hand_c_max_rel_diff_e"] <= 1e-12:
            raise AssertionError(f"benchmarks/limit_loop.c disagrees with simulate(): {out['hand_c_max_rel_diff_e']}")
        out["hand_c_ms"] = best(call, rep * 3) * 1e3
    loop = toolbox.build_loop(sc, "vpm+dob", est)
    drv = L.compile_loops([loop])[0]
    if drv is not None:
        W = np.ascontiguousarray(loop.pack_signals(sc.N).T)[None]
        p = loop.pack_params()[None]
        X = np.empty((1, sc.N + 1, drv.nx))
        X[0, 0] = loop.pack_x0()
        OUT = np.empty((1, sc.N, drv.nrec))
        out["driver_prepared_ms"] = best(lambda: drv(W, p, X, OUT), rep * 3) * 1e3
        out["loop_run_ms"] = best(lambda: loop.run(sc.N, compiled=True), rep * 3) * 1e3
        out["simulate_ms"] = best(lambda: toolbox.simulate(sc, "vpm+dob", estimator=est), rep * 3) * 1e3
    out["simulate_vm_ms"] = best(lambda: toolbox.simulate(sc, "vpm+dob", estimator=est, compiled=False), rep) * 1e3
    sys.path.insert(0, str(ROOT / "tests"))
    import reference_vpm_loop as R

    t0 = time.perf_counter()
    plain = R.run_case("fig5b", sc.duration, feedforward="vpm", dob=True, estimator="closed_form")
    out["plain_python_ms"] = (time.perf_counter() - t0) * 1e3
    out["plain_python_max_abs_diff_e"] = float(np.max(np.abs(plain["e"] - ref.e)))
    if "hand_c_ms" in out and "driver_prepared_ms" in out:
        out["ratio_driver_to_hand_c"] = out["driver_prepared_ms"] / out["hand_c_ms"]
        out["ratio_loop_run_to_hand_c"] = out["loop_run_ms"] / out["hand_c_ms"]
        out["ratio_plain_python_to_simulate"] = out["plain_python_ms"] / out["simulate_ms"]
        out["ratio_vm_to_simulate"] = out["simulate_vm_ms"] / out["simulate_ms"]
    out["goal"] = "Loop.run within 3x of the hand-written C loop; simulate() <= 1.5 ms (issue 17, goal 2)"
    return out


# ---------------------------------------------------------------------------- 3. sweeps
def sweep(tmp: Path, tiny: bool) -> dict:
    from toolbox.run.sweep import Sweep, run_sweep

    def spec(n: int) -> Sweep:
        return Sweep.from_dict({"base": "fig5b", "methods": ["vpm+dob"], "estimator": "closed_form",
                                "axes": {"plant.theta.amplitude": [0.02 * i for i in range(10)],
                                         "plant.theta.omega": {"random": "loguniform", "low": 0.1, "high": 10.0,
                                                               "n": max(1, n // 10), "seed": 0}}})

    # the difference of two lengths takes out the fixed costs (pool start, first compile); best of two sittings,
    # as one sitting varied the 2-worker ratio from 1.5x to 2.2x at 200 / 1,200 runs
    n1, n2 = (20, 60) if tiny else (400, 2400)
    out: dict = {"case": "fig5b", "method": "vpm+dob", "estimator": "closed_form", "runs": [n1, n2]}
    for w in (1, 2):
        t = {n: min(run_sweep(spec(n), tmp / f"sweep_w{w}_{n}_{i}", workers=w, progress=False)["seconds"]
                    for i in range(1 if tiny else 2)) for n in (n1, n2)}
        out[f"marginal_ms_{w}_worker"] = (t[n2] - t[n1]) / (n2 - n1) * 1e3
    out["ratio_2_workers_to_1"] = out["marginal_ms_1_worker"] / out["marginal_ms_2_worker"]
    out["goal"] = "marginal run <= 2 ms on the default path (all cores), 2 workers >= 1.8x one (issue 17, goal 3)"
    return out


# ---------------------------------------------------------------------------- 9. batched runs (issue 31)
def _batch_spec(n_amp: int, n_omega: int) -> dict:
    return {"name": "bench_batch", "base": "fig5b", "methods": ["vpm+dob"], "estimator": "closed_form",
            "axes": {"plant.theta.amplitude": [0.3 * i / max(1, n_amp - 1) for i in range(n_amp)],
                     "plant.theta.omega": {"random": "loguniform", "low": 0.1, "high": 10.0, "n": n_omega,
                                           "seed": 0}}}


def _cli_sweep(tmp: Path, name: str, spec: dict, env: dict, first_row_only: bool = False) -> dict:
    """The sweep ``spec`` through the CLI in a fresh process (2 workers): its wall time and the peak RSS of it and
    its workers, or the time to its first row (then it is stopped).  The peak RSS: the sweep runs under a fresh
    parent (30 ms of start-up, in the time) whose RUSAGE_CHILDREN then holds only its descendants (ru_maxrss:
    the largest of them, KiB on Linux)."""
    import signal

    import tomli_w

    path, out = tmp / f"{name}.toml", tmp / f"{name}_out"
    path.write_text(tomli_w.dumps(spec))
    cmd = [sys.executable, "-m", "toolbox", "sweep", str(path), "--out", str(out), "--workers", "2"]
    t0 = time.perf_counter()
    if first_row_only:
        proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        csv_path, res = out / "results.csv", {}
        while proc.poll() is None:
            if csv_path.is_file() and csv_path.read_bytes().count(b"\n") >= 2:
                res["first_row_s"] = time.perf_counter() - t0
                break
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return res
    wrap = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL, "
            "stderr=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    got = subprocess.run([sys.executable, "-c", wrap, *cmd], env=env, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if got.returncode != 0:
        raise AssertionError(f"the sweep {name} failed: {got.stderr.strip()[-300:]}")
    return {"seconds": seconds, "peak_rss_mb": int(got.stdout.split()[-1]) / 1024.0}


def batch(tmp: Path, tiny: bool, rep: int) -> dict:
    """Issue 31's figures in one sitting: the hand-written C loop of fig5b vpm+dob (closed form), the marginal
    run of a one-worker sweep of the same (in this process), 10^5 runs on 2 workers and a 10^6-point sweep's
    first row (each a fresh CLI process), and the peak RSS at two sweep lengths (memory bounded with reduce)."""
    from toolbox.run.sweep import Sweep, run_sweep

    sc = paper.scenario("fig5b").with_values({"duration": 2.0} if tiny else {})
    out: dict = {"case": "fig5b", "method": "vpm+dob", "estimator": "closed_form", "samples": sc.N}
    lib = _limit_library(tmp)
    call = limit_loop(lib, sc)[0] if lib is not None else None
    hand = [best(call, rep * 10)] if call is not None else []   # before and after the sweeps: the best of both
    n1, n2 = (20, 60) if tiny else (400, 2400)
    env = {**os.environ, "VPMFF_CACHE_DIR": os.environ["VPMFF_CACHE_DIR"]}
    t = {}
    for n in (n1, n2):
        sp = _batch_spec(10, n // 10)
        if tiny:
            sp["axes"]["duration"] = [2.0]
        t[n] = min(run_sweep(Sweep.from_dict(sp), tmp / f"batch_w1_{n}_{i}", workers=1, progress=False)["seconds"]
                   for i in range(1 if tiny else 2))
    out["marginal_ms_1_worker"] = (t[n2] - t[n1]) / (n2 - n1) * 1e3
    if call is not None:
        hand.append(best(call, rep * 10))
        out["hand_c_ms"] = min(hand) * 1e3
        out["hand_c_ms_before_after"] = [h * 1e3 for h in hand]
        out["ratio_marginal_to_hand_c"] = out["marginal_ms_1_worker"] / out["hand_c_ms"]
    big, small = (200, 50) if tiny else (100_000, 20_000)
    for n, key in ((small, "small"), (big, "big")):
        sp = _batch_spec(10, n // 10)
        if tiny:
            sp["axes"]["duration"] = [2.0]
        got = _cli_sweep(tmp, f"runs_{n}", sp, env)
        out[f"runs_{key}"] = n
        out[f"runs_{key}_seconds_2_workers"] = got["seconds"]
        out[f"runs_{key}_peak_rss_mb"] = got["peak_rss_mb"]
    huge = _batch_spec(1000, 1000) if not tiny else _batch_spec(100, 100)
    out["first_row_points"] = 1000 * 1000 if not tiny else 100 * 100
    out["first_row_s"] = _cli_sweep(tmp, "first_row", huge, env, first_row_only=True).get("first_row_s")
    out["goal"] = ("marginal run <= 3x the hand-written C loop (stretch 1.5x); 10^5 runs <= 120 s on 2 cores; a "
                   "10^6-point sweep's first row <= 10 s; peak RSS about the same at 2x10^4 and 10^5 runs (issue 31)")
    return out


# ---------------------------------------------------------------------------- 4. the generated controller
def controller_step(tmp: Path, tiny: bool) -> dict:
    if C._compiler() is None:
        return {"skipped": "no C compiler"}
    out = {}
    sc = paper.scenario("fig5d").with_values({"duration": 2.0} if tiny else {})
    for est in ("closed_form", "seek"):
        res = toolbox.simulate(sc, "vpm+dob", estimator=est)
        gen = codegen.generate(sc, tmp / f"c_{est}", "vpm+dob", est)
        codegen.replay_inputs(res, gen).astype("<f8").tofile(tmp / f"in_{est}.bin")
        exe = codegen.compile_harness(gen)
        text = subprocess.run([str(exe), str(tmp / f"in_{est}.bin"), str(tmp / f"out_{est}.bin"),
                               "5" if tiny else "50"], capture_output=True, text=True, check=True).stdout.strip()
        out[f"ns_per_step_{est}"] = float(text.split()[0])
    out["goal"] = "<= 50 ns with the closed form, <= 150 ns with the seek at N_max = 20 (issue 17, goal 4)"
    return out


# ---------------------------------------------------------------------------- 5. the compile level
def compile_level(tmp: Path, tiny: bool, rep: int) -> dict:
    cc = C._compiler()
    if cc is None:
        return {"skipped": "no C compiler"}
    sc = paper.scenario("fig5b").with_values({"duration": 2.0} if tiny else {})
    loop = toolbox.build_loop(sc, "vpm+dob", "seek")
    F = loop.step()
    src = tmp / "seek_driver.c"
    src.write_text(C._driver_source(F))
    sizes = (F.size1_in(0), F.size1_in(1), F.size1_in(2), F.size1_out(1))
    W = np.ascontiguousarray(loop.pack_signals(sc.N).T)[None]
    p = loop.pack_params()[None]
    out: dict = {"loop": "fig5b vpm+dob seek", "instructions": F.n_instructions()}
    for level in ("-O0", "-O1", "-O2"):
        so = tmp / f"seek{level}.so"
        t0 = time.perf_counter()
        subprocess.run([cc, level, "-ffp-contract=off", "-fPIC", "-shared", str(src), "-o", str(so), "-lm"], check=True)
        out[f"compile_s{level}"] = time.perf_counter() - t0
        drv = L.CompiledLoop(so, sizes, image=cache.image_of(so))   # built here, not in the cache: no record
        X = np.empty((1, sc.N + 1, drv.nx))
        X[0, 0] = loop.pack_x0()
        OUT = np.empty((1, sc.N, drv.nrec))
        out[f"run_ms{level}"] = best(lambda: drv(W, p, X, OUT), rep) * 1e3
    return out


# ---------------------------------------------------------------------------- 6. a nonlinear plant
def nonlinear(tmp: Path, tiny: bool, rep: int) -> dict:
    """The EMPS loop (``none``: the ODE by RK4 at 10 sub-steps, the cascade, the drive's limit), compiled, against
    the same closed loop as a python-control ``nlsys`` whose update runs the same RK4 in numpy (issue 18)."""
    from toolbox import machines

    sc = machines.scenario("emps").with_values({"duration": 0.5 if tiny else 2.0})
    res = toolbox.simulate(sc, "none")
    t_c = best(lambda: toolbox.simulate(sc, "none"), rep)
    E = machines.EMPS
    n, Ts = 10, sc.Ts
    h = Ts / n
    r = reference_signal(sc.reference, sc.N, 0, sc.Ts)

    def f(x, u):
        return np.array([x[1], (E["gain"] * u - E["viscous"] * x[1] - E["coulomb"] * np.sign(x[1])
                                - E["offset"]) / E["mass"]])

    def update(t, x, u, params):   # state: q, v, y(k-1); input: r(k)
        y = x[0]
        uu = min(max(E["kv"] * (E["kp"] * (u[0] - y) - (y - x[2]) / Ts), -10.0), 10.0)
        z = x[:2]
        for _ in range(n):
            k1 = f(z, uu)
            k2 = f(z + h / 2 * k1, uu)
            k3 = f(z + h / 2 * k2, uu)
            k4 = f(z + h * k3, uu)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.array([z[0], z[1], y])

    sys_ = control.nlsys(update, lambda t, x, u, params: x[:1], inputs=1, outputs=1, states=3, dt=Ts)
    t0 = time.perf_counter()
    io = control.input_output_response(sys_, sc.t, r[None, :], np.zeros(3))
    t_nl = time.perf_counter() - t0
    diff = float(np.max(np.abs(np.atleast_2d(io.outputs)[0] - res.y)) / np.max(np.abs(res.y)))
    if not diff <= 1e-9:
        raise AssertionError(f"the nlsys EMPS loop disagrees with simulate(): {diff}")
    return {"case": "emps", "method": "none", "samples": sc.N, "substeps": n, "nlsys_max_rel_diff_y": diff,
            "toolbox_us_per_sample": t_c / sc.N * 1e6, "nlsys_us_per_sample": t_nl / sc.N * 1e6,
            "ratio_nlsys_to_toolbox": t_nl / t_c}


# ---------------------------------------------------------------------------- 7. ILC with basis functions
def _lifted_update(sc, rep: int) -> dict:
    """The lifted norm-optimal update alone (no simulation): setup and one solve, the direct solver against the
    cvxpy law, unbounded and with |u| <= 5 (about a tenth of the samples at the bound on fig5b), on one trial's e."""
    from toolbox.parts.ilc import ILCSettings, NormOptimalUpdate

    e = toolbox.simulate(sc, "none").e_meas
    out = {}
    for tag, u_max in (("unbounded", None), ("bounded", 5.0)):
        s = ILCSettings(law="norm_optimal", u_max=u_max)
        for backend in ("direct", "cvxpy"):
            t0 = time.perf_counter()
            f = NormOptimalUpdate(sc, s, sc.N, backend=backend)
            setup = time.perf_counter() - t0
            u1 = f(e, np.zeros(sc.N))   # the first trial's solve (cold), then warm ones
            solve = best(lambda: f(0.5 * e, u1), rep)
            out[f"norm_optimal_{tag}_{backend}_setup_s"] = setup
            out[f"norm_optimal_{tag}_{backend}_solve_ms"] = solve * 1e3
        out[f"ratio_norm_optimal_{tag}_cvxpy_to_direct_solve"] = (out[f"norm_optimal_{tag}_cvxpy_solve_ms"]
                                                                  / out[f"norm_optimal_{tag}_direct_solve_ms"])
    return out


def ilc_bf(tmp: Path, tiny: bool, rep: int) -> dict:
    """Trials of the three ILC laws side by side (module docstring, 7)."""
    import warnings

    from toolbox.run.trials import run_trials

    sc = paper.scenario("fig5b").with_values({"duration": 1.0 if tiny else 4.0, "method.estimator": None})
    trials = 2 if tiny else 4
    methods = ("bf+ilc:bf", "fixed+ilc:norm_optimal", "fixed+ilc:inverse")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for m in methods:   # compile each loop structure first
            run_trials(sc, m, trials=1)
        t = {m: best(lambda m=m: run_trials(sc, m, trials=trials), rep) for m in methods}
    n = len(sc.bf.terms)
    lifted = _lifted_update(sc, rep)
    return {"case": "fig5b", "samples": sc.N, "trials": trials, "terms": n, **lifted,
            **{f"ms_per_trial_{m}": t[m] / trials * 1e3 for m in methods},
            "ratio_norm_optimal_to_bf": t["fixed+ilc:norm_optimal"] / t["bf+ilc:bf"],
            "ratio_inverse_to_bf": t["fixed+ilc:inverse"] / t["bf+ilc:bf"],
            "lifted_matrix_MB": sc.N ** 2 * 8 / 1e6, "jpsi_MB": sc.N * n * 8 / 1e6,
            "lifted_matrix_MB_at_10000": 1e4 ** 2 * 8 / 1e6, "jpsi_MB_at_10000": 1e4 * n * 8 / 1e6}


def identify(tmp: Path, tiny: bool, rep: int) -> dict:
    """``identify --method frf`` on a periodic log (module docstring, 8)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_identify

    d = tmp / "identify"
    d.mkdir(parents=True, exist_ok=True)
    return bench_identify.run(d, samples=1024 if tiny else 16384, repeat=rep)


SECTIONS = ("main_job", "single_run", "sweep", "batch", "controller_step", "compile_level", "nonlinear", "ilc_bf",
            "identify")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="where suite.json goes")
    ap.add_argument("--baseline", help="commits (comma-separated) whose main job to time beside this one (git "
                                       "worktrees)")
    ap.add_argument("--tiny", action="store_true", help="every section at a tiny size (checks the suite runs)")
    ap.add_argument("--only", help="comma-separated sections, merged into an existing OUT/suite.json")
    args = ap.parse_args(argv)
    only = [x.strip() for x in args.only.split(",")] if args.only else list(SECTIONS)
    bad = [x for x in only if x not in SECTIONS]
    if bad:
        raise SystemExit(f"--only: unknown section {bad[0]!r}; expected some of {', '.join(SECTIONS)}")
    rep = 2 if args.tiny else 5
    tmp = Path(tempfile.mkdtemp(prefix="vpmff_bench_"))
    os.environ.setdefault("VPMFF_CACHE_DIR", str(tmp / "cache"))   # this process's compiles: a fresh cache too
    results = {"machine": machine(), "tiny": args.tiny, "at_filing": AT_FILING,
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "sections": {}}
    out = Path(args.out)
    if args.only:
        if not (out / "suite.json").is_file():
            raise SystemExit(f"--only merges into {out / 'suite.json'}, which does not exist: run the whole suite "
                             "first")
        results = json.loads((out / "suite.json").read_text())
        if results.get("tiny") != args.tiny:
            raise SystemExit(f"--only: {out / 'suite.json'} has tiny = {results.get('tiny')}; this run {args.tiny}")
    runners = {"main_job": lambda: main_job(tmp, args.tiny, args.baseline),
               "single_run": lambda: single_run(tmp, args.tiny, rep),
               "sweep": lambda: sweep(tmp, args.tiny),
               "batch": lambda: batch(tmp, args.tiny, rep),
               "controller_step": lambda: controller_step(tmp, args.tiny),
               "compile_level": lambda: compile_level(tmp, args.tiny, rep),
               "nonlinear": lambda: nonlinear(tmp, args.tiny, rep),
               "ilc_bf": lambda: ilc_bf(tmp, args.tiny, rep),
               "identify": lambda: identify(tmp, args.tiny, rep)}
    try:
        for name in only:
            t0 = time.perf_counter()
            results["sections"][name] = runners[name]()
            if args.only:
                results["sections"][name]["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
            print(f"{name} ({time.perf_counter() - t0:.1f} s): {json.dumps(results['sections'][name])}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "suite.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out / 'suite.json'}")
    return results


if __name__ == "__main__":
    main()
