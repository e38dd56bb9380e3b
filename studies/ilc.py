"""Batch script: the `ilc` study (a thin wrapper over toolbox.studies.ilc).

    python studies/ilc.py [OUT_DIR]
"""

import sys

from toolbox.studies import ilc

if __name__ == "__main__":
    ilc.main(sys.argv[1] if len(sys.argv) > 1 else "results/ilc")
