"""The README (issue 32): at most 250 lines, its generated summary recomputed from the pages whose tests recompute
them from the studies, its performance rows the page's headline rows, and every link of it and of the docs pages
valid (Markdown, MyST-compatible: relative links between pages, one ``#`` title, no skipped heading level)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from .readme_tables import ROOT, doc_block, doc_table, parse_table, readme_table

sys.path.insert(0, str(ROOT / "studies"))
import update_readme  # noqa: E402

#: The pages of the README's issue-32 split (docs/*.md and docs/guide/*.md): each must exist.
PAGES = ("docs/paper.md", "docs/verdict.md", "docs/seek.md", "docs/studies.md", "docs/schema.md", "docs/trust.md",
         "docs/sysid.md", "docs/learning.md", "docs/nlp_ilc.md", "docs/robustness.md", "docs/performance.md",
         *(f"docs/guide/{n}.md" for n in ("scenarios", "methods", "estimators", "dob", "ilc", "identification",
                                          "learning", "sweeps", "codegen", "design", "mvpm", "basis_ff",
                                          "machines", "validation", "architecture", "python")))


def _docs_pages() -> list[Path]:
    return sorted(p for p in (ROOT / "docs").rglob("*.md") if "_build" not in p.parts)


def test_readme_is_at_most_250_lines():
    n = len((ROOT / "README.md").read_text().splitlines())
    assert n <= 250, f"README.md has {n} lines: move content to docs/ (issue 32)"


def test_readme_keeps_the_two_set_up_commands():
    """.ci/run runs the README's test command verbatim; both commands stay in the README."""
    text = (ROOT / "README.md").read_text()
    for cmd in ("python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/python -m toolbox study paper "
                "--out results/paper",
                "python3 -m venv .venv && .venv/bin/pip install '.[test]' && .venv/bin/python -m pytest -q"):
        assert f"```bash\n{cmd}\n```" in text, cmd
    assert "python3 -m venv .venv && .venv/bin/pip install '.[test]' && .venv/bin/python -m pytest -q" in (
        ROOT / ".ci" / "run").read_text()


def test_readme_results_summary_comes_from_the_pages():
    """The README's summary is :func:`update_readme.summary_rows` and ``summary_text`` of docs/paper.md's
    fair comparison, docs/verdict.md's summary and docs/robustness.md's probabilities (each of which its own
    test recomputes from the study): a summary not regenerated with its pages fails here."""
    fair = list(doc_table("docs/paper.md", "paper-table")[1].values())
    verdict = list(doc_table("docs/verdict.md", "verdict-table")[1].values())
    robust = update_readme.robustness_probabilities(ROOT / "docs" / "robustness.md")
    assert robust, "docs/robustness.md has no seek block"
    rows = update_readme.summary_rows(fair, verdict, robust)
    header, shown = readme_table("results-summary")
    assert header == list(rows[0]) and list(shown) == [r["case"] for r in rows]
    for r in rows:
        assert shown[r["case"]] == r, r["case"]
    block = doc_block("README.md", "results-summary")
    assert update_readme.summary_text(rows) in block   # with how often it wins against fixed+dob


def test_readme_performance_rows_are_the_pages_headline_rows():
    """The README's perf block holds the :data:`update_readme.HEADLINES` rows of docs/performance.md's table,
    from the same suite run (the same provenance line)."""
    page = doc_block("docs/performance.md", "perf-table")
    short = doc_block("README.md", "perf-table")
    assert page.splitlines()[0] == short.splitlines()[0], "README and docs/performance.md from different suite runs"
    header, rows = parse_table(page)
    want = [r for r in rows.values() if r["what"].startswith(update_readme.HEADLINES)]
    got_header, got = parse_table(short)
    assert got_header == header and list(got.values()) == want


def test_every_named_page_exists():
    missing = [p for p in PAGES if not (ROOT / p).is_file()]
    assert not missing, missing


@pytest.mark.parametrize("path", ["README.md"] + [str(p.relative_to(ROOT)) for p in _docs_pages()])
def test_links_are_relative_and_resolve(path):
    """Every Markdown link to a file is relative and exists; from docs/ pages it stays inside docs/ (Sphinx
    cannot resolve the repository's other files: those are written as code paths)."""
    page = ROOT / path
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    bad = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#") or not re.search(r"[./]", target):
            continue   # a URL, an anchor, or not a link at all (J[u_ff](k))
        file = target.split("#", 1)[0]
        resolved = (page.parent / file).resolve()
        if file.startswith("/") or not resolved.exists():
            bad.append(f"{target}: not found")
        elif path.startswith("docs/") and (ROOT / "docs") not in resolved.parents:
            bad.append(f"{target}: outside docs/")
    assert not bad, bad


@pytest.mark.parametrize("path", [str(p.relative_to(ROOT)) for p in _docs_pages()])
def test_docs_headings_one_title_and_no_skipped_level(path):
    text = re.sub(r"```.*?```", "", (ROOT / path).read_text(), flags=re.S)
    levels = [len(m.group(1)) for m in re.finditer(r"^(#+) ", text, flags=re.M)]
    assert levels and levels[0] == 1 and levels.count(1) == 1, levels
    assert all(b <= a + 1 for a, b in zip(levels, levels[1:])), levels


def test_update_readme_writes_each_block_to_its_page(tmp_path):
    """``studies/update_readme.py RESULTS --readme DIR/README.md`` on a short paper run: the fair comparison goes
    to DIR/docs/paper.md, the summary to the README, fig5.png to DIR/docs; the README keeps no paper table."""
    import shutil

    from toolbox.studies import paper as paper_study

    res = tmp_path / "paper"
    paper_study.main(res, paper_study.Config(cases=("fig5b",), estimators=("seek",), duration=2.0, ablation=False,
                                             verdict="off"))
    tree = tmp_path / "repo"
    for rel in ("README.md", "docs/paper.md", "docs/verdict.md", "docs/robustness.md"):
        (tree / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / rel, tree / rel)
    update_readme.main([str(res), "--readme", str(tree / "README.md")])
    _, fair = doc_table(tree / "docs" / "paper.md", "paper-table")
    _, summary = doc_table(tree / "README.md", "results-summary")
    assert list(fair) == ["fig5b"] and list(summary) == ["fig5b"]
    assert summary["fig5b"]["vpm+dob / fixed+dob"] == fair["fig5b"]["vpm+dob / fixed+dob"]
    assert (tree / "docs" / "fig5.png").is_file()
    assert (tree / "docs" / "verdict.md").read_text() == (ROOT / "docs" / "verdict.md").read_text()  # no grid run
    assert "paper-table:start" not in (tree / "README.md").read_text()


def test_every_metric_is_documented_with_its_window():
    """Issue 32: the ``*_after_1s`` metrics were in no user doc. docs/metrics.md names every metric a run can
    report (the tracking, identification and multi-parameter VPM keys), the after-1-s window, and what a run of
    1 s or less gets."""
    from toolbox.core.metrics import METRIC_KEYS, THETA_METRIC_KEYS
    from toolbox.parts.mvpm.diagnostics import MVPM_METRIC_KEYS

    text = (ROOT / "docs" / "metrics.md").read_text()
    missing = [k for k in (*METRIC_KEYS, *THETA_METRIC_KEYS, *MVPM_METRIC_KEYS) if f"`{k}`" not in text]
    assert not missing, f"docs/metrics.md does not document {missing}"
    assert "k > round(1 / Ts)" in text and "A run of at most 1 s has no samples in it" in text
    assert "`null` in\n`metrics.json`" in text or "`null` in `metrics.json`" in text


def test_the_scurve_and_the_reference_table_rule_are_in_the_user_guide():
    """Issue 32: ``scurve``'s out-and-back move and its ``dwell``, and the reference table's length rule, were in no
    user doc."""
    text = (ROOT / "docs" / "guide" / "scenarios.md").read_text()
    assert "repeating out-and-back move" in text and "`dwell`" in text
    assert "at least N + p rows" in text and "Rows past N + p are ignored" in text
