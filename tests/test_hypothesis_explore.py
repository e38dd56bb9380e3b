"""A short randomized hypothesis pass inside the README's test command (issue 21, CI strictness).

The property tests run derandomized by default (``tests/conftest.py``: a fixed set of examples, so CI's verdict
does not depend on the draw).  Here the same properties run again, in a subprocess, on the ``explore`` profile
(fresh examples), with a fresh seed each run and each property's own bounded ``max_examples``; the seed is
printed with a failure, which is reproduced by::

    HYPOTHESIS_PROFILE=explore python -m pytest --hypothesis-seed=<seed> <the failing test>
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: The property tests (every @given of the suite but the QP's KKT check, which solves a QP per example).
PROPERTIES = (
    "tests/test_loop.py::test_random_plants_match_plain_loop",
    "tests/test_reliability.py::test_random_lti_loops_match_python_control",
    "tests/test_signals.py::test_scurve_respects_limits_and_reaches_the_target",
    "tests/test_systems.py::test_casadi_step_is_an_exact_realisation",
    "tests/test_zpetc.py::test_zpetc_certificate_on_random_plants",
    "tests/test_zpetc.py::test_zmetc_and_npz_ignore_certificates",
    "tests/test_scenario_fuzz.py::test_random_leaf_changes_of_valid_scenarios_parse_or_raise_a_named_error",
)


def test_properties_hold_on_fresh_random_examples():
    seed = os.environ.get("VPMFF_EXPLORE_SEED") or str(random.SystemRandom().randrange(2 ** 32))
    env = {**os.environ, "HYPOTHESIS_PROFILE": "explore"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--hypothesis-seed={seed}",
                           *PROPERTIES], cwd=ROOT, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, (f"randomized hypothesis pass failed with --hypothesis-seed={seed} "
                                  f"(HYPOTHESIS_PROFILE=explore):\n{proc.stdout[-4000:]}\n{proc.stderr[-2000:]}")
    assert f"{len(PROPERTIES)} passed" in proc.stdout
