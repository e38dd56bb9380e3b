"""The heatmap of a finished sweep: a metric over two axes, one panel per method."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...errors import ScenarioError, ScenarioKeyError
from .results import read_results

__all__ = ["plot_sweep"]


def plot_sweep(out: str | Path, metric: str = "rms_e", x: str | None = None, y: str | None = None,
               path: str | Path | None = None) -> Path:
    """Heatmap of ``metric`` over two axes (mean over the others), one panel per method."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    out = Path(out)
    meta = json.loads((out / "sweep.json").read_text())
    axes = list(meta["axes"])
    if len(axes) < 2 and (x is None or y is None):
        raise ScenarioError(f"plot-sweep: the sweep has {len(axes)} axis; a heatmap needs two")
    x, y = x or axes[0], y or axes[1]
    for a in (x, y):
        if a not in axes:
            raise ScenarioKeyError(f"plot-sweep: unknown axis {a!r}; expected one of {', '.join(axes)}")
    rows = read_results(out)
    if not rows:
        raise ScenarioError(f"plot-sweep: {out / 'results.csv'} has no finished rows")
    if metric not in rows[0]:
        raise ScenarioKeyError(f"plot-sweep: unknown metric {metric!r}")
    methods = meta["methods"]
    xs, ys = sorted({r[x] for r in rows}), sorted({r[y] for r in rows})
    fig = Figure(figsize=(4.2 * len(methods), 3.6), layout="constrained")
    axs = np.atleast_1d(fig.subplots(1, len(methods)))
    grids = []
    for m in methods:
        g = np.full((len(ys), len(xs)), np.nan)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                vals = [r[metric] for r in rows if r["method"] == m and r[x] == xv and r[y] == yv
                        and isinstance(r[metric], float)]
                if vals:
                    g[i, j] = float(np.mean(vals))
        grids.append(g)
    finite = np.concatenate([g[np.isfinite(g) & (g > 0)] for g in grids])
    norm = LogNorm(vmin=finite.min(), vmax=finite.max()) if finite.size else None
    for ax, m, g in zip(axs, methods, grids):
        im = ax.pcolormesh(np.arange(len(xs) + 1), np.arange(len(ys) + 1), g, norm=norm, shading="flat")
        ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:.3g}" for v in xs], rotation=90, fontsize="x-small")
        ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:.3g}" for v in ys], fontsize="x-small")
        ax.set_xlabel(x)
        ax.set_title(m, fontsize="small")
    axs[0].set_ylabel(y)
    fig.colorbar(im, ax=list(axs), label=metric)
    target = Path(path) if path else out / f"heatmap_{metric}.png"
    fig.savefig(target, dpi=110)
    return target
