"""Figures, drawn on ``matplotlib.figure.Figure`` objects (no pyplot: works headless)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from matplotlib.figure import Figure

from .single import Result

__all__ = ["plot_errors"]


def plot_errors(results: Mapping[str, Result], path: str | Path | None = None, title: str | None = None) -> Figure:
    """Tracking error e(t) of every method (as Fig. 5), with theta_true(t) underneath."""
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax_e, ax_th = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    first = next(iter(results.values()))
    for name, res in results.items():
        ax_e.plot(res.t, res.e, lw=0.9, label=name)
    ax_e.set_ylabel("e = r - y")
    ax_e.grid(True, alpha=0.3)
    ax_e.legend(loc="upper right", fontsize="small")
    ax_e.set_title(title or f"{first.scenario.name}: tracking error")
    ax_th.plot(first.t, first.theta_true, color="k", lw=0.9)
    ax_th.set_ylabel("theta_true")
    ax_th.set_xlabel("t [s]")
    ax_th.grid(True, alpha=0.3)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
