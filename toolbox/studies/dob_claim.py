"""Study ``dob_claim``: eq. (28), H'_DE = H_DE (1 - z^-1 Q_d), in the frequency domain, and robust stability.

H_DE (no DOB) and H'_DE (with the DOB) are assembled with ``control.interconnect`` from the
simulator's own blocks (:mod:`toolbox.analysis`), for the plant gain over model gain
theta / theta_m in [0.8, 1.4] and for P' (45) with the model P.  Reported: the magnitude gap
| ``|H'_DE|`` - ``|H_DE (1 - z^-1 Q_d)|`` | / ``|H_DE|``, its maximum, where it occurs and its maximum
below 10 rad/s; the closed-loop stability margins (1 - max ``|pole|``) with and without the DOB
and of the DOB's inner loop (leaving out the model's own integrator, which it keeps); the
inverse's lightly damped pole at the plant zero and its start-up transient in u_ff.

Writes ``gap.csv``, ``stability.csv``, ``table.md``, ``dob_claim.png``, ``startup.json``,
``manifest.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..analysis.frequency import closed_loop_poles, dob_inner_loop_poles, eq28_gap, frequency_grid, stability_margin
from ..core import jsonio
from ..run.output import markdown_table, write_csv, write_manifest
from ._main import study_main
from .baselines import startup

#: The study's line in ``python -m toolbox list``.
SUMMARY = "eq. (28) H'_DE = H_DE (1 - z^-1 Q_d): gap under mismatch, robust stability, the inverse's mode"


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    ratios: Sequence[float] = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4)
    n_freq: int = 600
    low_band: float = 10.0  # rad/s


def _cases(config: Config):
    base = paper.scenario("fig5b")
    for r in config.ratios:
        yield f"theta/theta_m = {r:g}", base, {"theta": r}
    yield "P' (45), model P", paper.scenario("fig5e"), {"switched": True}


def run(config: Config = Config()) -> dict[str, Any]:
    w = frequency_grid(paper.TS, config.n_freq)
    gaps, stab, curves = [], [], {}
    for label, sc, op in _cases(config):
        g = eq28_gap(sc, w, **op)
        mg = g["magnitude_gap"]
        low = w < config.low_band
        gaps.append({"case": label, "max_gap": float(mg.max()), "w_at_max_rad_s": float(w[mg.argmax()]),
                     "max_gap_below_10_rad_s": float(mg[low].max()), "max_complex_gap": float(g["complex_gap"].max())})
        curves[label] = g
        cl = closed_loop_poles(sc, "fixed", **op)
        cld = closed_loop_poles(sc, "fixed+dob", **op)
        inner = dob_inner_loop_poles(sc, **op)
        stab.append({"case": label, "margin_without_dob": stability_margin(cl),
                     "margin_with_dob": stability_margin(cld),
                     "dob_inner_margin_excl_integrator": stability_margin(inner, exclude=[1.0]),
                     "slowest_pole_with_dob": float(np.max(np.abs(cld)))})
    return {"w": w, "gaps": gaps, "stability": stab, "curves": curves, "startup": startup(),
            "scenarios": [paper.scenario("fig5b"), paper.scenario("fig5e")]}




def plot(results: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    labels = list(results["curves"])
    fig = Figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    picks = [labels[0], labels[len(labels) // 2], labels[-2], labels[-1]]
    for ax, label in zip(axes, picks):
        g = results["curves"][label]
        w = g["w"]
        ax.loglog(w, np.abs(g["H_DE"]), label="|H_DE| (no DOB)")
        ax.loglog(w, np.abs(g["H_DE_dob"]), label="|H'_DE| (DOB)")
        ax.loglog(w, np.abs(g["prediction"]), "--", label="|H_DE (1 - z^-1 Q_d)| (eq. 28)")
        ax.set_title(label, fontsize="small")
        ax.set_xlabel("w [rad/s]")
        ax.grid(True, which="both", alpha=0.25)
    axes[0].legend(fontsize="x-small")
    fig.suptitle("Disturbance to tracking error with and without the DOB (Fig. 3), and eq. (28)")
    fig.savefig(path, dpi=110)


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "gap.csv", results["gaps"])
    write_csv(out / "stability.csv", results["stability"])
    s = results["startup"]
    md = ["# Eq. (28): magnitude gap | |H'_DE| - |H_DE (1 - z^-1 Q_d)| | / |H_DE|\n\n",
          markdown_table(results["gaps"]),
          "\n# Robust stability (1 - max |pole|)\n\n", markdown_table(results["stability"]),
          f"\n# The inverse's pole at the plant zero\n\nz = {s['slow_pole']['z'][0]:.6g}, damping ratio "
          f"{s['slow_pole']['zeta']:.3g}, time constant {s['slow_pole']['tau']:.4g} s (measured in u_ff: "
          f"{s['measured_envelope_fit_0_5s']['tau']:.4g} s); u_ff starts at {s['u_ff_peak']:.4g} against a steady "
          f"amplitude of {s['u_ff_steady_amplitude']:.3g} and stays above it for "
          f"{s['time_until_mode_below_steady_amplitude']:.3g} s.\n"]
    (out / "table.md").write_text("".join(md))
    (out / "startup.json").write_text(jsonio.dumps(s, indent=2) + "\n")
    plot(results, out / "dob_claim.png")
    write_manifest(out, results["scenarios"], {"study": "dob_claim", "config": asdict(config)})


def main(out: str | Path = "results/dob_claim", config: Config = Config()) -> dict[str, Any]:
    return study_main(run, write, out, config)


if __name__ == "__main__":
    main()
