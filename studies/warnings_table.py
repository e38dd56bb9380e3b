"""Regenerate the table of docs/warnings.md: what each warning's check measures on the paper's cases.

    python studies/warnings_table.py [docs/warnings.md]

Runs fixed+dob and vpm+dob (seek) on every built-in paper case with ``inverse_order`` "pre" (the paper's) and
"post" (:func:`toolbox.studies.own_plant.warning_measures`) and writes the block ``warnings-table`` with the
commit beside it; ``tests/test_warnings.py`` recomputes rows of it, so a stale page fails.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

from toolbox.paper import SCENARIOS
from toolbox.run.diagnostics import BOUND_SHARE, RINGING_RATIO, TRACKING_LOSS_SHARE
from toolbox.run.output import markdown_table
from toolbox.studies.own_plant import warning_measures

sys.path.insert(0, str(Path(__file__).resolve().parent))
from update_readme import replace_block  # noqa: E402


def main(page: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = warning_measures(list(SCENARIOS))
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip() or "?"
    head = (f"_From `python studies/warnings_table.py` at commit `{commit}`: fixed+dob and vpm+dob (seek) on each "
            f"built-in case; thresholds bound_share > {BOUND_SHARE:g}, ringing_ratio > {RINGING_RATIO:g}, "
            f"tracking_share > {TRACKING_LOSS_SHARE:g} (nan: the check does not apply)._\n\n")
    replace_block(page, "warnings-table", head + markdown_table(rows))
    print(f"wrote the warnings-table block of {page} ({len(rows)} rows)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "docs" / "warnings.md")
