"""Batch script: the `learning` study (a thin wrapper over toolbox.studies.learning).

    python studies/learning.py [OUT_DIR]
"""

import sys

from toolbox.studies import learning

if __name__ == "__main__":
    learning.main(sys.argv[1] if len(sys.argv) > 1 else "results/learning")
