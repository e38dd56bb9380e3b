"""Benchmark: checking a 10^5-point sweep before its runs, side by side: each axis value once against the base
scenario (``Sweep.from_dict`` now) against every point's scenario built (what ``from_dict`` did before issue 26).

    python benchmarks/bench_sweep_validation.py [--points 100000]

The sweep is a grid of 100 theta amplitudes x (points / 100) theta frequencies on Fig. 5(b), three methods.
Prints both times and their ratio.  (Measured on the 2-core VM at 10^5 points: 0.93 s against 96 s, 103x; the code
before issue 26 itself took 102 s.)
"""

from __future__ import annotations

import argparse
import time

from toolbox.assembly.validate import validate
from toolbox.core.axes import scenario_values
from toolbox.run.sweep import Sweep
from toolbox.scenario import Scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=100_000)
    args = ap.parse_args()
    n_omega = max(1, args.points // 100)
    spec = {"base": "fig5b", "methods": ["fixed", "fixed+dob", "vpm+dob"], "estimator": "seek",
            "axes": {"plant.theta.amplitude": [0.004 * i for i in range(100)],
                     "plant.theta.omega": [0.1 + 0.01 * i for i in range(n_omega)]}}
    t0 = time.perf_counter()
    sw = Sweep.from_dict(spec)
    new = time.perf_counter() - t0
    print(f"{len(sw.points):,} points, each axis value once ({100 + n_omega:,} scenarios): {new:.2f} s")
    t0 = time.perf_counter()
    base = Scenario.from_dict(sw.base, base_dir=sw.base_dir)
    for p in sw.points:   # the check before issue 26: every point's scenario built (and, since 27, validated)
        validate(base.with_values(scenario_values(p)))
    old = time.perf_counter() - t0
    print(f"{len(sw.points):,} points, every point's scenario: {old:.2f} s")
    print(f"ratio: {old / new:.0f}x")


if __name__ == "__main__":
    main()
