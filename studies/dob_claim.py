"""Batch script: the `dob_claim` study (a thin wrapper over toolbox.studies.dob_claim).

    python studies/dob_claim.py [OUT_DIR]
"""

import sys

from toolbox.studies import dob_claim

if __name__ == "__main__":
    dob_claim.main(sys.argv[1] if len(sys.argv) > 1 else "results/dob_claim")
