"""The ending every study's ``main()`` shares: run, write, print the study's table, list what it wrote."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..core import progress

__all__ = ["study_main"]


def study_main(run: Callable[[Any], dict], write: Callable[[dict, Path, Any], None], out: str | Path, config: Any,
               show: Callable[[dict, Path], str] | None = None) -> dict[str, Any]:
    """``run(config)``, ``write(results, out, config)``, then print ``show(results, out)`` (default: the
    study's ``table.md``) and the files this call wrote (by modification time, not a typed list)."""
    out = Path(out)
    start = time.time()
    name = run.__module__.rsplit(".", 1)[-1]
    with progress.activity(f"study {name}"):   # the runs counted as they finish, on stderr past 2 s
        results = run(config)
    write(results, out, config)
    print(show(results, out) if show is not None else (out / "table.md").read_text())
    written = sorted(p.name for p in out.iterdir() if p.is_file() and p.stat().st_mtime >= start - 1.0)
    print(f"wrote {out}/{', '.join(written)}")
    return results
