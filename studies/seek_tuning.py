"""Batch script: the `seek_tuning` study (a thin wrapper over toolbox.studies.seek_tuning).

    python studies/seek_tuning.py [OUT_DIR]
"""

import sys

from toolbox.studies import seek_tuning

if __name__ == "__main__":
    seek_tuning.main(sys.argv[1] if len(sys.argv) > 1 else "results/seek_tuning")
