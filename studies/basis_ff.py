"""Batch script: the `basis_ff` study (a thin wrapper over toolbox.studies.basis_ff).

    python studies/basis_ff.py [OUT_DIR]
"""

import sys

from toolbox.studies import basis_ff

if __name__ == "__main__":
    basis_ff.main(sys.argv[1] if len(sys.argv) > 1 else "results/basis_ff")
