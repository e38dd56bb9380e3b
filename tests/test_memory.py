"""Memory (issue 21, part 5): the peak resident memory of the 10^6-sample run, measured as ru_maxrss in a fresh
process (tracemalloc misses CasADi's and the compiled driver's memory), bounded by a stated figure."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: Peak RSS of one 10^6-sample Fig. 5(d) vpm+dob run (the seek, N_max = 20) in a fresh process.  Measured 700 MB on
#: x86_64 (Python, numpy, scipy, CasADi and python-control take about 150 MB before the run); the run itself holds
#: its inputs (the reference window, theta, the seek's 15 tested values a sample: about 300 MB), the state
#: trajectory (29 states, 230 MB) and the recorded signals (17, 140 MB).  The bound leaves 45 % above that.
MAX_RSS_MB = 1024

CODE = """
import resource, sys, toolbox
res = toolbox.simulate(toolbox.paper.scenario("fig5d").with_values({"duration": 4000.0}), "vpm+dob")
assert res.scenario.N == 10 ** 6
kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(kb / 1024 if sys.platform != "darwin" else kb / 2 ** 20)
"""


@pytest.mark.skipif(sys.platform == "win32", reason="ru_maxrss is POSIX")
def test_the_million_sample_run_stays_within_its_memory_bound(tmp_path):
    proc = subprocess.run([sys.executable, "-c", CODE], cwd=ROOT, capture_output=True, text=True, check=True)
    peak_mb = float(proc.stdout.strip().splitlines()[-1])
    assert 100 < peak_mb < MAX_RSS_MB, f"peak RSS {peak_mb:.0f} MB (bound {MAX_RSS_MB} MB)"


def test_a_streamed_run_equals_simulate_bit_for_bit(tmp_path):
    """simulate_stream writes every signal to disk in chunks, each starting from the state the last ended in: the
    same numbers as simulate(), compiled and on the VM, with chunks that do not divide N."""
    import numpy as np

    from toolbox import paper, simulate, simulate_stream

    sc = paper.scenario("fig5d").with_values({"duration": 8.0})
    ref = simulate(sc, "vpm+dob", compiled=False)
    for compiled in (True, False):
        out = simulate_stream(sc, "vpm+dob", tmp_path / f"c{compiled}", chunk=333, compiled=compiled)
        for name, v in ref.signals.items():
            np.testing.assert_array_equal(out["signals"][name], v, err_msg=name)
        np.testing.assert_array_equal(out["final_state"], ref.states[-1])
        assert out["metrics"]["rms_e"] == ref.metrics["rms_e"]
        assert (tmp_path / f"c{compiled}" / "run.json").is_file()


STREAM_CODE = """
import resource, sys, tempfile, toolbox
sc = toolbox.paper.scenario("fig5b").with_values({"duration": 40000.0, "method.estimator": None})
out = toolbox.simulate_stream(sc, "fixed+dob", sys.argv[1], chunk=200_000)
assert sc.N == 10 ** 7 and out["signals"]["e"].shape == (10 ** 7,)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""
#: Peak RSS of the streamed 10^7-sample fixed+dob run, measured 720 MB: the libraries (about 150 MB), the inputs
#: the blocks hold (theta, the reference window, the disturbance, noise and switch rows: 80 MB per row), one chunk,
#: and the three signals the metrics read back; not the trajectory (its 17 states and 12 recorded signals would be
#: 2.3 GB).  The signals go to the files by plain appends, not a writable memory map, whose written pages stay
#: resident (1.49 GB measured that way).
MAX_STREAM_RSS_MB = 1024


@pytest.mark.skipif(sys.platform == "win32", reason="ru_maxrss is POSIX")
def test_a_ten_million_sample_run_streams_without_holding_its_trajectory(tmp_path):
    proc = subprocess.run([sys.executable, "-c", STREAM_CODE, str(tmp_path / "run")], cwd=ROOT, capture_output=True,
                          text=True, check=True)
    peak_mb = float(proc.stdout.strip().splitlines()[-1])
    assert peak_mb < MAX_STREAM_RSS_MB, f"peak RSS {peak_mb:.0f} MB (bound {MAX_STREAM_RSS_MB} MB)"
    assert (tmp_path / "run" / "e.npy").stat().st_size >= 8 * 10 ** 7


# ---------------------------------------------------------------------------- the estimates (issue 26, part 5)
#: How far above the measured peak an estimate may lie and still be useful (it is an upper bound by design).
MAX_OVERESTIMATE = 3.0


@pytest.mark.parametrize("case, method, compiled", [("fig5b", "vpm+dob", True), ("fig5b", "vpm+dob", False),
                                                    ("fig5b", "fixed", True), ("fig5d", "vpm+dob", True),
                                                    ("fig5c", "fixed+dob", False)])
def test_the_run_estimate_bounds_the_measured_peak(case, method, compiled):
    """toolbox.core.memory.run_bytes is an upper bound of the Python-side peak (tracemalloc: numpy's buffers) of a
    10^5-sample run, built and run, and within MAX_OVERESTIMATE of it."""
    import gc
    import tracemalloc

    from toolbox import memory, paper, simulate

    simulate(paper.scenario(case).with_values({"duration": 4.0}), method, compiled=compiled)   # the structure
    gc.collect()
    tracemalloc.start()
    try:
        res = simulate(paper.scenario(case).with_values({"duration": 400.0}), method, compiled=compiled)
        res.metrics
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    need, _ = memory.run_bytes(res.loop, res.scenario.N)
    assert peak <= need <= MAX_OVERESTIMATE * peak, (peak, need)


@pytest.mark.parametrize("backend, u_max", [("direct", None), ("direct", 5.0), ("cvxpy", None), ("cvxpy", 5.0)])
def test_the_lifted_ilc_estimate_bounds_the_measured_peak(backend, u_max):
    """toolbox.core.memory.lifted_bytes bounds the peak of building and solving the lifted norm-optimal QP (two
    trials: a cold and a warm solve), by solver, with and without a bound on u that acts."""
    import tracemalloc

    import numpy as np

    from toolbox import memory, paper, simulate
    from toolbox.parts.ilc import ILCSettings, NormOptimalUpdate

    sc = paper.scenario("fig5b").with_values({"duration": 2.4, "method.estimator": None})
    e = simulate(sc, "none").e_meas
    tracemalloc.start()
    try:
        solver = NormOptimalUpdate(sc, ILCSettings(law="norm_optimal", u_max=u_max), sc.N, backend=backend)
        u = solver(e, np.zeros(sc.N))
        solver(0.5 * e, u)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert u_max is None or np.max(np.abs(u)) == pytest.approx(u_max)   # the bound acts
    need, _ = memory.lifted_bytes(sc.N, backend, u_max is not None)
    assert peak <= need <= MAX_OVERESTIMATE * peak, (peak, need)


def test_the_stream_estimate_bounds_the_measured_peak(tmp_path):
    """The streamed run holds the inputs and one chunk: run_bytes(..., "stream") bounds its Python-side peak."""
    import tracemalloc

    from toolbox import memory, paper, simulate, simulate_stream

    sc = paper.scenario("fig5d").with_values({"duration": 400.0})
    simulate(sc.with_values({"duration": 4.0}), "vpm+dob")
    tracemalloc.start()
    try:
        simulate_stream(sc, "vpm+dob", tmp_path, chunk=10_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    from toolbox.assembly.assemble import build_loop

    need, _ = memory.run_bytes(build_loop(sc, "vpm+dob", sc.method.estimator), sc.N, "stream", 10_000)
    assert peak <= need <= MAX_OVERESTIMATE * peak, (peak, need)
