"""Writing results to disk: metrics, time series, the resolved scenario and a manifest.

Every table the toolbox writes has its configuration beside it: ``scenario.toml`` (the resolved scenario, each
table file by its path relative to the scenario's folder and its SHA-256) and ``manifest.json`` (package versions,
git commit or installed version, the command, the scenario's hash and its seeds), so anyone can rerun it and get
the same numbers.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
import sys
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from ..core import jsonio
from ..core.jsonio import strict_json
from ..scenario import Scenario
from .single import Result

__all__ = ["scenario_hash", "manifest", "write_run", "TIMESERIES_SIGNALS", "markdown_table", "strict_json",
           "write_csv"]

#: Per-method columns of timeseries.csv (those that exist for the method).
TIMESERIES_SIGNALS = ("y", "e", "u", "u_ff", "u_d", "theta_hat")
_PACKAGES = ("vpmff-toolbox", "casadi", "control", "numpy", "scipy", "cvxpy", "osqp", "matplotlib")


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows of one shape as a Markdown table (floats to 4 significant digits)."""
    if not rows:
        return ""
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Rows of one shape as CSV (the columns of the first row)."""
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), restval="")
        w.writeheader()
        w.writerows(rows)


def scenario_hash(scenario: Scenario) -> str:
    """SHA-256 of the scenario's resolved TOML (first 16 hex digits), table files by their content (their SHA-256),
    not by where they lie; computed once per (immutable) scenario."""
    memo = scenario.memo
    if "hash" not in memo:
        memo["hash"] = hashlib.sha256(scenario.to_toml(file_hashes=True).encode()).hexdigest()[:16]
    return memo["hash"]


def scenario_entry(scenario: Scenario) -> dict[str, Any]:
    """What a manifest records of a scenario: name, hash and seeds (small: workers send it back instead)."""
    return {"name": scenario.name, "hash": scenario_hash(scenario),
            "noise_seed": scenario.noise.seed if scenario.noise else None,
            "seek_seed": scenario.estimator.seek.seed}


def _git_commit() -> str | None:
    here = Path(__file__).resolve().parents[2]   # the checkout: toolbox/run/output.py -> the repository
    if not (here / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _scenario_entries(scenarios: Sequence[Scenario | Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One entry per distinct scenario (by hash); an item may be a Scenario or its :func:`scenario_entry`."""
    out, seen = [], set()
    for s in scenarios:
        entry = dict(s) if isinstance(s, Mapping) else scenario_entry(s)
        if entry["hash"] not in seen:
            seen.add(entry["hash"])
            out.append(entry)
    return out


def manifest(scenarios: Sequence[Scenario], extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Versions, source commit, command line, and per-scenario hash and seeds."""
    versions = {}
    for pkg in _PACKAGES:
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = None
    return {
        "command": sys.argv,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": versions,
        "git_commit": _git_commit(),
        "scenarios": _scenario_entries(scenarios),
        **(extra or {}),
    }


def write_manifest(out: str | Path, scenarios: Sequence[Scenario], extra: Mapping[str, Any] | None = None) -> Path:
    """``out/manifest.json``: :func:`manifest` beside a study's outputs (tuples written as lists)."""
    path = Path(out) / "manifest.json"
    path.write_text(jsonio.dumps(manifest(scenarios, extra), indent=2, default=list) + "\n")
    return path


def write_run(out_dir: str | Path, results: Mapping[str, Result], plot: bool = True) -> dict[str, Path]:
    """Write ``metrics.json``, ``timeseries.csv``, ``errors.png``, ``scenario.toml``, ``manifest.json``.

    ``results`` maps method names to runs of one scenario.  ``metrics.json`` is strict JSON (null for a metric
    without samples); per method its metrics, the ILC trials where there are some, and ``"warnings"``: a list of
    ``{"code", "message"}`` (``Result.warnings``, :mod:`toolbox.run.diagnostics`), empty for a clean run.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    first = next(iter(results.values()))
    sc = first.scenario
    paths = {}
    metrics = {"scenario": sc.name,
               "methods": {name: {**r.metrics, **({"trials": r.trials} if r.trials is not None else {}),
                                  "warnings": [f.as_dict() for f in r.warnings]}
                           for name, r in results.items()}}
    paths["metrics"] = out / "metrics.json"
    paths["metrics"].write_text(jsonio.dumps(metrics, indent=2) + "\n")

    cols, data = ["t", "r", "theta_true"], [first.t, first.r, first.theta_true]
    for name, r in results.items():
        for sig in TIMESERIES_SIGNALS:
            if sig in r.signals:
                cols.append(f"{name}/{sig}")
                data.append(r.signals[sig])
    paths["timeseries"] = out / "timeseries.csv"
    np.savetxt(paths["timeseries"], np.column_stack(data), delimiter=",", header=",".join(cols),
               comments="", fmt="%.17g")
    paths["scenario"] = out / "scenario.toml"
    paths["scenario"].write_text(sc.to_toml(file_hashes=True))
    paths["manifest"] = out / "manifest.json"
    paths["manifest"].write_text(jsonio.dumps(manifest([sc], {"methods": list(results)}), indent=2) + "\n")
    if plot:
        from .plotting import plot_errors

        paths["figure"] = out / "errors.png"
        plot_errors(results, paths["figure"])
    return paths
