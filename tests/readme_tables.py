"""Reading the generated blocks of README.md and the docs pages (between ``<!-- NAME:start -->`` and
``<!-- NAME:end -->``, written by ``studies/update_readme.py``), for the tests that recompute them."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"


def doc_block(path: str | Path, name: str) -> str:
    """The text of the block ``name`` of ``path`` (relative to the repository root, or absolute)."""
    path = ROOT / path
    text = path.read_text()
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in text or end not in text:
        raise AssertionError(f"{path} has no {start} block: regenerate it (studies/update_readme.py)")
    return text.split(start, 1)[1].split(end, 1)[0]


def parse_table(block: str) -> tuple[list[str], dict[str, dict[str, str]]]:
    """(header, rows by their first cell) of the Markdown table in ``block``."""
    lines = [ln for ln in block.splitlines() if ln.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {cells[0]: dict(zip(header, cells)) for cells in
            ([c.strip() for c in ln.strip("|").split("|")] for ln in lines[1:])}
    return header, rows


def doc_table(path: str | Path, name: str) -> tuple[list[str], dict[str, dict[str, str]]]:
    """(header, rows by their first cell) of the Markdown table in the block ``name`` of the page ``path``
    (e.g. ``doc_table("docs/paper.md", "paper-table")``)."""
    return parse_table(doc_block(path, name))


def readme_table(name: str) -> tuple[list[str], dict[str, dict[str, str]]]:
    """(header, rows by their first cell) of the Markdown table in the README block ``name``."""
    return doc_table(README, name)
