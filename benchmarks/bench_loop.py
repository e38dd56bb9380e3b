"""Benchmark: one 10,000-sample Fig. 5(b) run with fixed feedforward, three ways, side by side.

1. the toolbox, numpy arrays in and out (``toolbox.simulate``: building the blocks and
   the exogenous arrays, the rolled CasADi Function evaluated on numpy memory through
   a ``FunctionBuffer``, the Result);
2. the rolled Function called the plain way, inputs already converted to ``casadi.DM``;
3. the rolled Function called the plain way with numpy arrays (CasADi converts them to
   DM and the outputs back: the cost ``simulate`` avoids);
4. the same loop written as one python-control ``nlsys`` and run with
   ``input_output_response`` (a Python update function called every sample).

All three are checked to give the same y before anything is timed.  Timings are the
best of ``--repeat`` runs, taken in one process; the ratios are what to quote.

    python benchmarks/bench_loop.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import platform
import time

import casadi as ca
import control
import numpy as np

import toolbox
from toolbox import paper
from toolbox.core.signals import reference_signal
from toolbox.core.systems import DirectForm
from toolbox.parts.feedforward import exact_inverse


def python_control_loop(sc: toolbox.Scenario) -> tuple[control.NonlinearIOSystem, np.ndarray, np.ndarray]:
    """Fig. 1 with theta on the output, as one nlsys; inputs [r(k), r(k+d), theta(k)]."""
    P = DirectForm.from_tf(sc.plant_tf)
    C = DirectForm.from_tf(sc.controller_tf)
    F_tf, d = exact_inverse(sc.model_tf)
    F = DirectForm.from_tf(F_tf)
    nP, nC, nF = P.nx, C.nx, F.nx

    def df_out(df, x, u):
        n = df.n
        return -df.a @ x[:n] + df.b[0] * u + df.b[1:] @ x[n:] if n else df.b[0] * u

    def df_next(df, x, u, y):
        n = df.n
        return np.concatenate([[y], x[: n - 1], [u], x[n: 2 * n - 1]]) if n else x

    def signals(x, u):
        xp, xc, xf = x[:nP], x[nP:nP + nC], x[nP + nC:]
        w = df_out(P, xp, 0.0)
        y = u[2] * w
        e = u[0] - y
        u_fb = df_out(C, xc, e)
        u_ff = df_out(F, xf, u[1])
        return xp, xc, xf, w, y, e, u_fb, u_ff

    def updfcn(t, x, u, params):
        xp, xc, xf, w, y, e, u_fb, u_ff = signals(x, u)
        return np.concatenate([df_next(P, xp, u_fb + u_ff, w), df_next(C, xc, e, u_fb), df_next(F, xf, u[1], u_ff)])

    def outfcn(t, x, u, params):
        _, _, _, _, y, _, _, u_ff = signals(x, u)
        return np.array([y, u_ff])

    sys = control.nlsys(updfcn, outfcn, inputs=3, outputs=2, states=nP + nC + nF, dt=sc.Ts, name="fig1")
    r = reference_signal(sc.reference, sc.N, d, sc.Ts)
    U = np.vstack([r[: sc.N], r[d: sc.N + d], sc.theta()])
    return sys, U, np.zeros(nP + nC + nF)


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    # fixed feedforward alone: the built-in fig5b also runs the seek as an observer, which the
    # python-control and numpy versions below do not have
    sc = paper.scenario("fig5b").with_values({"duration": 40.0, "method.estimator": None})
    assert sc.N == 10_000

    toolbox.core.loop.clear_cache()
    t0 = time.perf_counter()
    res = toolbox.simulate(sc, "fixed")
    t_first = time.perf_counter() - t0

    loop = toolbox.build_loop(sc, "fixed")
    R = loop.rolled(sc.N)
    x0, W, p = ca.DM(loop.pack_x0()), ca.DM(loop.pack_signals(sc.N)), ca.DM(loop.pack_params())

    sys, U, X0 = python_control_loop(sc)
    T = np.arange(sc.N) * sc.Ts
    t0 = time.perf_counter()
    ioresp = control.input_output_response(sys, T, U, X0)
    t_pc = time.perf_counter() - t0
    y_pc = ioresp.outputs[0]
    y_dm = np.asarray(R(x0, W, p)[1])[list(loop.record).index("y")]
    scale = np.max(np.abs(res.y))
    assert np.max(np.abs(y_pc - res.y)) <= 1e-9 * scale, "python-control loop disagrees with the toolbox"
    assert np.max(np.abs(y_dm - res.y)) == 0.0

    t_np = best(lambda: toolbox.simulate(sc, "fixed"), args.repeat)
    t_dm = best(lambda: R(x0, W, p), args.repeat)
    x0n, Wn, pn = loop.pack_x0(), loop.pack_signals(sc.N), loop.pack_params()
    t_plain = best(lambda: [np.asarray(v) for v in R(x0n, Wn, pn)], args.repeat)

    print(f"# Fig. 5(b), fixed feedforward, N = {sc.N} samples; {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, casadi {ca.__version__}, control {control.__version__}")
    print(f"toolbox first call (builds and caches the Function): {t_first * 1e3:9.2f} ms")
    print(f"toolbox simulate(), numpy in/out (best of {args.repeat}):     {t_np * 1e3:9.2f} ms")
    print(f"rolled Function, inputs already DM (best of {args.repeat}):   {t_dm * 1e3:9.2f} ms")
    print(f"rolled Function, numpy in, numpy out (best of {args.repeat}): {t_plain * 1e3:9.2f} ms")
    print(f"python-control nlsys + input_output_response:        {t_pc * 1e3:9.2f} ms (one run)")
    print(f"ratio python-control / toolbox simulate():           {t_pc / t_np:9.1f} x")
    print(f"ratio python-control / rolled Function, DM inputs:   {t_pc / t_dm:9.1f} x")
    print(f"ratio python-control / rolled Function, numpy in/out:{t_pc / t_plain:9.1f} x")


if __name__ == "__main__":
    main()
