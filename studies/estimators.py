"""Batch script: the `estimators` study (a thin wrapper over toolbox.studies.estimators).

    python studies/estimators.py [OUT_DIR]
"""

import sys

from toolbox.studies import estimators

if __name__ == "__main__":
    estimators.main(sys.argv[1] if len(sys.argv) > 1 else "results/estimators")
