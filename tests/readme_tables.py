"""Reading the generated tables of README.md (between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->``), for the
tests that recompute them."""

from __future__ import annotations

from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_table(name: str) -> tuple[list[str], dict[str, dict[str, str]]]:
    """(header, rows by their first cell) of the Markdown table in the README block ``name``."""
    text = README.read_text()
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in text:
        raise AssertionError(f"README has no {start} block: regenerate it (studies/update_readme.py)")
    block = text.split(start, 1)[1].split(end, 1)[0]
    lines = [ln for ln in block.splitlines() if ln.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {cells[0]: dict(zip(header, cells)) for cells in
            ([c.strip() for c in ln.strip("|").split("|")] for ln in lines[1:])}
    return header, rows
