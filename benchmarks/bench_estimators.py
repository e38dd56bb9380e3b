"""Benchmark: per-call cost of the theta estimators, side by side in one process, as ratios.

    python benchmarks/bench_estimators.py

Targets (issue: estimators): the closed form adds <= 2x to the rolled simulation, the seek
with N_max = 20 <= 10x; OSQP direct, warm-started along a Fig. 4(b) trajectory, >= 30x faster
per solve than cvxpy.  The measurement is toolbox.studies.estimators.costs (the study prints
the same table).
"""

from toolbox.studies.estimators import Config, costs


def main() -> None:
    c = costs(Config(cost_samples=2000, cost_repeat=5))
    est = c["estimators"]
    base_ms = c["rolled_loop_without_estimator_s"] * 1e3
    print(f"# rolled Fig. 4(b) loop, N = {c['N']}, without estimator: {base_ms:.2f} ms")
    print(f"{'estimator':<16} {'loop x':>8} {'in-loop us/sample':>18} {'numpy us/call':>14}")
    for name, v in est.items():
        print(f"{name:<16} {v['rolled_loop_ratio_to_no_estimator']:8.2f} {v['in_loop_casadi_us_per_sample']:18.3f}"
              f" {v['numpy_us_per_call']:14.2f}")
    q = est["qp"]
    print(f"qp numerically: cvxpy {q['cvxpy_osqp_us_per_solve']:.1f} us/solve, OSQP direct "
          f"{q['osqp_direct_us_per_solve']:.1f} us/solve, ratio {q['cvxpy_over_osqp_direct']:.1f}x")
    print(f"targets: closed_form {est['closed_form']['rolled_loop_ratio_to_no_estimator']:.2f}x <= 2x, "
          f"seek {est['seek']['rolled_loop_ratio_to_no_estimator']:.2f}x <= 10x, "
          f"cvxpy/OSQP {q['cvxpy_over_osqp_direct']:.1f}x >= 30x")


if __name__ == "__main__":
    main()
