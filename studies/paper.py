"""Batch script: the `paper` study (a thin wrapper over toolbox.studies.paper).

    python studies/paper.py [OUT_DIR]
"""

import sys

from toolbox.studies import paper

if __name__ == "__main__":
    paper.main(sys.argv[1] if len(sys.argv) > 1 else "results/paper")
