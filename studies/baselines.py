"""Batch script: the `baselines` study (a thin wrapper over toolbox.studies.baselines).

    python studies/baselines.py [OUT_DIR]
"""

import sys

from toolbox.studies import baselines

if __name__ == "__main__":
    baselines.main(sys.argv[1] if len(sys.argv) > 1 else "results/baselines")
