"""Batch script: the `unstable_zero` study (a thin wrapper over toolbox.studies.unstable_zero).

    python studies/unstable_zero.py [OUT_DIR]
"""

import sys

from toolbox.studies import unstable_zero

if __name__ == "__main__":
    unstable_zero.main(sys.argv[1] if len(sys.argv) > 1 else "results/unstable_zero")
