"""The figure of an identification: the measured FRF with the fitted model, its coherence or noise level, and the
residuals; drawn on a ``matplotlib.figure.Figure`` (no pyplot: headless, as :mod:`toolbox.run.plotting`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .frf import FRFEstimate
from .model import FitResult

__all__ = ["plot_fit"]


def plot_fit(frf: FRFEstimate, fit: FitResult, path: str | Path | None = None, title: str | None = None) -> Figure:
    """Magnitude and phase of the FRF (points) and the model (line, on a dense grid over the FRF's band); below,
    the relative residual ``|G_k - G(z_k)| / |G_k|`` against the coherence (Welch) or the relative standard deviation
    of the FRF (periodic)."""
    fig = Figure(figsize=(8.0, 7.5), layout="constrained")
    ax_m, ax_p, ax_r = fig.subplots(3, 1, sharex=True, height_ratios=[3, 2, 2])
    f, G = frf.f_hz, frf.response
    fd = np.geomspace(f.min(), min(f.max() * 1.5, 0.5 / frf.Ts), 800)
    Gm = fit.response(fd)
    ax_m.semilogx(f, 20 * np.log10(np.abs(G)), ".", ms=3, label="FRF")
    ax_m.semilogx(fd, 20 * np.log10(np.abs(Gm)), lw=1.0, label=f"model nb = {fit.nb}, na = {fit.na}, D = {fit.delay}")
    ax_m.set_ylabel("|G| [dB]")
    ax_m.legend(loc="best", fontsize="small")
    ax_m.set_title(title or f"{frf.method}; {fit.method}", fontsize="small")
    ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(G))), ".", ms=3)
    ax_p.semilogx(fd, np.degrees(np.unwrap(np.angle(Gm))), lw=1.0)
    ax_p.set_ylabel("phase [deg]")
    rel = np.abs(G - fit.response(f)) / np.abs(G)
    ax_r.loglog(f, np.maximum(rel, 1e-17), ".", ms=3, label="|G - model| / |G|")
    if frf.coherence is not None:
        ax_c = ax_r.twinx()
        ax_c.semilogx(f, frf.coherence, color="0.5", lw=0.8)
        ax_c.set_ylabel("coherence", color="0.4")
        ax_c.set_ylim(0, 1.05)
    else:
        var = frf.noise_variance()
        if var is not None:
            ax_r.loglog(f, np.sqrt(var) / np.abs(G), color="0.5", lw=0.8, label="std(FRF) / |G|")
    ax_r.set_ylabel("relative residual")
    ax_r.set_xlabel("f [Hz]")
    ax_r.legend(loc="best", fontsize="small")
    for ax in (ax_m, ax_p, ax_r):
        ax.grid(True, which="both", alpha=0.3)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
