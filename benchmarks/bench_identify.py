"""Benchmark: ``python -m toolbox identify --method frf`` on 16,384 samples of periodic closed-loop data (issue 28).

    python benchmarks/bench_identify.py [--samples 16384] [--repeat 5]

The log: a motion plant (an integrator, a 5 ms motor lag and a resonance at 120 Hz, zeta = 0.05, ZOH at 1 kHz)
held by a PD with a lowpass, a multisine w of 8 periods of 2,048 samples (0.5 .. 200 Hz) at the plant input, noise
on y of 1e-2 of y's RMS; simulated by ``scipy.signal.lfilter`` and written by ``toolbox.sysid.write_log``.

Timed in this process (best of ``--repeat``), through ``toolbox.cli.main`` (so the CSV is read, the FRF estimated,
the model fitted, the five files written and the figure drawn): with the order given (``--order 3,4``) and with the
order selected by MDL (na = 1 .. 8).  Side by side, as the stable references of the ratios: numpy's FFT of the
log's six columns (``np.fft.rfft``), and ``read_log`` of the CSV alone.  Once, for context only, the command as a
fresh process (its time is mostly importing the toolbox, python-control and CasADi).  The goal: identify at most
2 s.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import control
import numpy as np
import scipy.signal

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from toolbox.cli import main as cli_main  # noqa: E402
from toolbox.sysid import multisine, read_log, write_log  # noqa: E402

GOAL_S = 2.0


def motion_log(directory: Path, samples: int = 16384, period: int = 2048, noise: float = 1e-2, seed: int = 0) -> Path:
    """The log of the module docstring, written to ``directory`` (log.csv, log.json); its path."""
    Ts, tau, wn, zeta = 1e-3, 0.005, 2 * np.pi * 120, 0.05
    Pd = control.sample_system(control.tf([100.0 * wn ** 2], np.polymul([tau, 1, 0], [1, 2 * zeta * wn, wn ** 2])),
                               Ts, "zoh")
    Cd = control.sample_system(control.tf([0.11 * 0.08, 0.11], [1 / (2 * np.pi * 20), 1]), Ts, "tustin")
    nP, dP, nC, dC = Pd.num[0][0], Pd.den[0][0], Cd.num[0][0], Cd.den[0][0]
    dcl = np.polyadd(np.polymul(dP, dC), np.polymul(nP, nC))

    def lf(num, x):
        return scipy.signal.lfilter(np.concatenate([np.zeros(len(dcl) - len(num)), num]), dcl, x)

    ms = multisine(period, Ts=Ts, band=(0.5, 200.0), periods=max(1, samples // period), seed=seed)
    w = ms.signal
    y0 = lf(np.polymul(nP, dC), w)
    n = np.random.default_rng(seed + 1).normal(0.0, noise * np.sqrt(np.mean(y0 ** 2)), len(w))
    u = lf(np.polymul(dP, dC), w) - lf(np.polymul(nC, dP), n)
    y = y0 + lf(np.polymul(dP, dC), n)
    t = np.arange(len(w)) * Ts
    lg = read_log({"t": t, "r": np.zeros_like(t), "y": y, "u": u, "w": w}, meta=ms.meta)
    return write_log(directory, lg)[0]


def best(fn, repeat: int) -> float:
    t = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


def run(tmp: Path, samples: int = 16384, repeat: int = 5) -> dict:
    """The figures (module docstring) as a dict, in seconds and ratios."""
    period = 2048 if samples >= 4096 else max(64, samples // 8)
    log = motion_log(tmp, samples, period)
    lg = read_log(log)
    cols = np.column_stack([lg.column(c) for c in ("t", "r", "y", "u", "w")])

    def identify(*extra):
        with contextlib.redirect_stdout(io.StringIO()):
            rc = cli_main(["identify", str(log), "--out", str(tmp / "out"), "--method", "frf", *extra])
        if rc != 0:
            raise AssertionError("identify failed")

    out = {"samples": lg.N, "period": period, "order_given_s": best(lambda: identify("--order", "3,4"), repeat),
           "order_selected_s": best(identify, repeat),
           "numpy_rfft_of_the_columns_s": best(lambda: np.fft.rfft(cols, axis=0), repeat * 20),
           "read_log_s": best(lambda: read_log(log), repeat)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "toolbox", "identify", str(log), "--out", str(tmp / "out_proc")],
                   check=True, cwd=ROOT, capture_output=True)
    out["fresh_process_s"] = time.perf_counter() - t0
    out["ratio_order_selected_to_numpy_rfft"] = out["order_selected_s"] / out["numpy_rfft_of_the_columns_s"]
    out["ratio_order_selected_to_read_log"] = out["order_selected_s"] / out["read_log_s"]
    out["ratio_order_given_to_read_log"] = out["order_given_s"] / out["read_log_s"]
    out["goal"] = f"identify --method frf on 16,384 periodic samples <= {GOAL_S} s (issue 28), in-process"
    out["met"] = bool(max(out["order_given_s"], out["order_selected_s"]) <= GOAL_S)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=16384)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="vpmff_bench_identify_") as tmp:
        print(json.dumps(run(Path(tmp), args.samples, args.repeat), indent=2))


if __name__ == "__main__":
    main()
