"""Test configuration: hypothesis runs derandomized (a fixed, reproducible set of examples per test), so
that CI's verdict does not depend on the draw; set HYPOTHESIS_PROFILE=explore to search afresh."""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
