"""Regenerate the numbers in README.md from a run of the paper study (never typed by hand).

    python -m toolbox study paper --out results/paper
    python studies/update_readme.py results/paper

Replaces the block between the markers ``<!-- paper-table:start -->`` and
``<!-- paper-table:end -->`` with the fair-comparison table of ``results/paper/table.csv``,
names the commit and the command beside it, and copies the main job's ``fig5.png`` to
``docs/fig5.png`` (the picture in the README).  ``tests/test_studies.py`` recomputes two
rows of it, so a stale README fails the tests.
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

from toolbox.output import markdown_table
from toolbox.studies.paper import fair_comparison

START, END = "<!-- paper-table:start -->", "<!-- paper-table:end -->"


def main(results_dir: str = "results/paper", readme: str = "README.md") -> None:
    res = Path(results_dir)
    with open(res / "table.csv") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            try:
                r[k] = float(v)
            except ValueError:
                pass
    cases = list(dict.fromkeys(r["case"] for r in rows))
    fair = fair_comparison(rows, cases)
    man = json.loads((res / "manifest.json").read_text())
    body = (f"{START}\n_From `python -m toolbox study paper` at commit `{man.get('git_commit')}` "
            f"(casadi {man['packages'].get('casadi')}, python-control {man['packages'].get('control')}); "
            "RMS of e = r - y over 40 s, no noise; the seek's random restarts use seed 0._\n\n"
            + markdown_table(fair) + END)
    path = Path(readme)
    text = path.read_text()
    if START not in text or END not in text:
        raise SystemExit(f"{readme}: markers {START} ... {END} not found")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    path.write_text(head + body + tail)
    docs = path.parent / "docs"
    docs.mkdir(exist_ok=True)
    shutil.copyfile(res / "fig5.png", docs / "fig5.png")
    print(f"updated {readme} and docs/fig5.png from {results_dir}")


if __name__ == "__main__":
    main(*sys.argv[1:])
