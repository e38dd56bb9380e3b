"""Batch script: the `multi_vpm` study (a thin wrapper over toolbox.studies.multi_vpm).

    python studies/multi_vpm.py [OUT_DIR]
"""

import sys

from toolbox.studies import multi_vpm

if __name__ == "__main__":
    multi_vpm.main(sys.argv[1] if len(sys.argv) > 1 else "results/multi_vpm")
