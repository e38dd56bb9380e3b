"""Regenerate the numbers in README.md from runs of the studies (never typed by hand).

    python -m toolbox study paper --out results/paper
    python -m toolbox study seek_tuning --out results/seek_tuning
    python -m toolbox study multi_vpm --out results/multi_vpm
    python studies/update_readme.py results/paper [--seek results/seek_tuning] [--mvpm results/multi_vpm]

Replaces the blocks between the markers ``<!-- NAME:start -->`` and ``<!-- NAME:end -->``:

``paper-table``
    the fair-comparison table of ``results/paper/table.csv``; also copies the main job's
    ``fig5.png`` to ``docs/fig5.png`` (the picture in the README);
``verdict-table``
    the per-case verdict summary of ``results/paper/verdict_summary.csv`` (if the study wrote it);
``seek-table``
    the chosen seek against the first round's, from ``results/seek_tuning/choice.json``;
``mvpm-table``
    rms_e after the switch per case and method, from ``results/multi_vpm/table.csv``.

Each block names the commit and the command beside it; ``tests/test_studies.py``,
``tests/test_verdict.py`` and ``tests/test_seek_tuning.py`` recompute them, so a stale README fails
the tests.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

from toolbox.output import markdown_table
from toolbox.studies.paper import fair_comparison


def _read_csv(path: Path) -> list[dict]:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            try:
                r[k] = float(v)
            except (TypeError, ValueError):
                pass
    return rows


def replace_block(readme: Path, name: str, body: str) -> None:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = readme.read_text()
    if start not in text or end not in text:
        raise SystemExit(f"{readme}: markers {start} ... {end} not found")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    readme.write_text(head + start + "\n" + body + end + tail)


def _provenance(man: dict, study: str, what: str) -> str:
    return (f"_From `python -m toolbox study {study}` at commit `{man.get('git_commit')}` (casadi "
            f"{man['packages'].get('casadi')}, python-control {man['packages'].get('control')}); {what}_\n\n")


def paper_blocks(results_dir: str | Path, readme: Path) -> None:
    res = Path(results_dir)
    rows = _read_csv(res / "table.csv")
    cases = list(dict.fromkeys(r["case"] for r in rows))
    man = json.loads((res / "manifest.json").read_text())
    replace_block(readme, "paper-table", _provenance(
        man, "paper", "RMS of e = r - y over 40 s, no noise; the seek's random restarts use seed 0.")
        + markdown_table(fair_comparison(rows, cases)))
    if (res / "verdict_summary.csv").is_file() and "<!-- verdict-table:start -->" in readme.read_text():
        from toolbox.studies import paper

        summary = _read_csv(res / "verdict_summary.csv")
        cols = getattr(paper, "VERDICT_README_COLUMNS", None) or list(summary[0])
        replace_block(readme, "verdict-table", _provenance(
            man, "paper", "vpm+dob against fixed+dob over every configuration of `verdict.csv`.")
            + markdown_table([{k: r[k] for k in cols} for r in summary]))
    docs = readme.parent / "docs"
    docs.mkdir(exist_ok=True)
    shutil.copyfile(res / "fig5.png", docs / "fig5.png")


def seek_block(results_dir: str | Path, readme: Path) -> None:
    res = Path(results_dir)
    choice = json.loads((res / "choice.json").read_text())
    man = json.loads((res / "manifest.json").read_text())
    replace_block(readme, "seek-table", _provenance(
        man, "seek_tuning", "D = RMS(theta_seek - theta_closed_form) on the same samples, pooled over the set; "
        "T = rms_e(seek) / rms_e(closed form), geometric mean; vpm+dob, 40 s, seeds 0, 1, 2.")
        + markdown_table(choice["summary"]))


#: README column -> the multi_vpm study's method label (rms_e after the switch, 3 significant digits)
MVPM_COLUMNS = {"fixed": "fixed", "vpm": "vpm", "vpm, wide bounds": "vpm (wide bounds)", "mvpm": "mvpm",
                "fixed+dob": "fixed+dob", "vpm+dob": "vpm+dob", "mvpm+dob": "mvpm+dob"}


def mvpm_block(results_dir: str | Path, readme: Path) -> None:
    rows = _read_csv(Path(results_dir) / "table.csv")
    get = {(r["case"], r["method"]): r["rms_e_after_switch"] for r in rows}
    table = ["| case | " + " | ".join(MVPM_COLUMNS) + " |", "|" + "---|" * (len(MVPM_COLUMNS) + 1)]
    for case in dict.fromkeys(r["case"] for r in rows):
        table.append(f"| {case} | " + " | ".join(f"{get[(case, m)]:.3g}" for m in MVPM_COLUMNS.values()) + " |")
    replace_block(readme, "mvpm-table", "\n".join(table) + "\n")


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paper", nargs="?", default="results/paper", help="output of `study paper`")
    ap.add_argument("--seek", help="output of `study seek_tuning`")
    ap.add_argument("--mvpm", help="output of `study multi_vpm`")
    ap.add_argument("--readme", default="README.md")
    args = ap.parse_args(argv)
    path = Path(args.readme)
    paper_blocks(args.paper, path)
    if args.seek:
        seek_block(args.seek, path)
    if args.mvpm:
        mvpm_block(args.mvpm, path)
    print(f"updated {args.readme} (and docs/fig5.png) from " + ", ".join(
        d for d in (args.paper, args.seek, args.mvpm) if d))


if __name__ == "__main__":
    main()
