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
