"""Batch script: the `sysid` study (a thin wrapper over toolbox.studies.sysid).

    python studies/sysid.py [OUT_DIR]
"""

import sys

from toolbox.studies import sysid

if __name__ == "__main__":
    sysid.main(sys.argv[1] if len(sys.argv) > 1 else "results/sysid")
