"""Batch script: the `design` study (a thin wrapper over toolbox.studies.design).

    python studies/design.py [OUT_DIR]
"""

import sys

from toolbox.studies import design

if __name__ == "__main__":
    design.main(sys.argv[1] if len(sys.argv) > 1 else "results/design")
