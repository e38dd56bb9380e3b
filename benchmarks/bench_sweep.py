"""Benchmark: a 1,000-run sweep (Fig. 5(b), vpm+dob, 40 s each) with 1 and 2 local workers, side by side.

    python benchmarks/bench_sweep.py [--points 1000]

Prints runs per second for each and their ratio (the speed-up of the second core).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from toolbox.run.sweep import Sweep, run_sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=1000)
    args = ap.parse_args()
    n_omega = max(1, args.points // 10)
    spec = {"name": "bench", "base": "fig5b", "methods": ["vpm+dob"], "estimator": "seek",
            "axes": {"plant.theta.amplitude": [0.02 * i for i in range(10)],
                     "plant.theta.omega": {"random": "loguniform", "low": 0.1, "high": 10.0, "n": n_omega, "seed": 0}}}
    sw = Sweep.from_dict(spec)
    tmp = Path(tempfile.mkdtemp())
    rates = {}
    try:
        for workers in (1, 2):
            info = run_sweep(sw, tmp / f"w{workers}", workers=workers, progress=False)
            rates[workers] = info["runs_per_second"]
            print(f"{len(sw.points)} runs, {workers} worker(s): {info['seconds']:.1f} s, "
                  f"{info['runs_per_second']:.1f} runs/s")
    finally:
        shutil.rmtree(tmp)
    print(f"speed-up with 2 workers: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
