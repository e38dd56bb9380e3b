"""Study ``paper``: the reproduction of Section V (Figs. 4 and 5) with an honest ablation.

Every built-in case (Fig. 4 (a)-(d), Fig. 5 (a)-(e), both readings of Fig. 5 (c)/(d)) times
every method: ``none``, ``fixed``, ``fixed+dob`` (no estimator), ``vpm`` and ``vpm+dob`` with
each estimator (seek, closed_form, qp, rls), and the references ``oracle``, ``oracle+dob`` (the
true theta clipped to the bounds and filtered by the VPM's Q: what a perfect estimator would
feed) and ``oracle_raw``, ``oracle_raw+dob`` (the raw true theta).  The references are not
bounds: where the model is wrong (Fig. 5(e)) every estimator beats both (without the DOB 1.9e-2
against 4.4e-2).  The paper compares its method *with* the DOB against fixed feedforward
*without* it; the fair comparison is ``vpm+dob`` against ``fixed+dob``, reported beside it.  Two
ablations back the defaults: ``inverse_order`` (pre/post) and ``qs_input``.

The **verdict table** (:mod:`toolbox.studies.paper_verdict`: :func:`verdict`, :func:`verdict_summary`) asks
whether that comparison's winner survives the settings the paper never fixed: on every Fig. 5 case it reruns
``vpm+dob`` against ``fixed+dob`` over the estimator, the QS input, the inverse order, the Q_d cutoff and the
measurement noise, and summarises per case which configurations flip the winner of the default configuration.

Writes ``fig4.png`` (identified vs actual theta, vpm+dob loop and PD-only loop), ``fig5.png``
(tracking errors as Fig. 5, plus fixed+dob), ``table.csv`` / ``table.md``, ``ablation.csv``,
``verdict.csv`` / ``verdict_summary.csv`` and ``manifest.json`` (versions, commit, scenario hashes
and seeds, the verdict grid and the seek settings in force).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..core.registry import estimator_names
from ..errors import SimulationError
from ..run.output import markdown_table, write_csv, write_manifest
from ..run.simulate import Run, simulate_many
from ._main import study_main
from .paper_verdict import (
    FIG5,
    LOST_TRACKING_RMS_E,
    PAPER_Q_D_CUTOFF_HZ,
    VERDICT_AXES,
    VERDICT_CASES,
    VERDICT_COLUMNS,
    VERDICT_DEFAULT,
    VERDICT_MODES,
    VERDICT_README_COLUMNS,
    VerdictGrid,
    case_scenario,
    verdict,
    verdict_collect,
    verdict_markdown,
    verdict_points,
    verdict_submit,
    verdict_summary,
)

__all__ = ["SUMMARY", "TABLE_COLUMNS", "FIG4", "FIG5", "Config", "run", "render_figures", "ablation", "fair_comparison",
           "plot_fig4", "plot_fig5", "write", "main",
           # the verdict's names (toolbox.studies.paper_verdict), where the study's users have found them
           "LOST_TRACKING_RMS_E", "PAPER_Q_D_CUTOFF_HZ", "VERDICT_AXES", "VERDICT_CASES", "VERDICT_COLUMNS",
           "VERDICT_DEFAULT", "VERDICT_MODES", "VERDICT_README_COLUMNS", "VerdictGrid", "verdict", "verdict_collect",
           "verdict_markdown", "verdict_points", "verdict_submit", "verdict_summary"]

#: The study's line in ``python -m toolbox list``.
SUMMARY = "Figs. 4 and 5 of the paper: every case x method x estimator, fair comparison, ablations"

#: The columns of ``table.csv``, one row per case, method and estimator.
TABLE_COLUMNS = ("case", "method", "estimator", "rms_e", "max_abs_e", "rms_e_after_1s", "max_abs_e_after_1s",
                 "rms_theta_error", "rms_theta_error_vs_clipped", "at_bound_fraction", "max_abs_u",
                 "rms_u_after_1s", "max_abs_u_ff_after_1s", "mean_estimator_steps")
#: The cases of Fig. 4.
FIG4 = ("fig4a", "fig4b", "fig4c", "fig4d")


@dataclass(frozen=True)
class Config:
    """The study's settings, for :func:`run` and :func:`main` (the defaults: the full study)."""

    cases: Sequence[str] = paper.SCENARIOS
    estimators: Sequence[str] = field(default_factory=estimator_names)  # every registered one, plugins too
    duration: float | None = None   # None: the paper's 40 s
    ablation: bool = True
    # "full" (default): the product of every axis of verdict_grid (144 configurations a case); "axes":
    # estimator x qs_input x inverse_order at the default Q_d and no noise, plus Q_d and noise one at a time
    # around the default (20 a case; its rows equal the same rows of "full"); "off": no verdict.  Measured in
    # one sitting on an idle 2-core machine, the whole study: 36.9 s off, 61.6 s "axes" (1.7x), 103.4 s "full"
    # (2.8x; 3.2x under load).  The cost is the loop structures, not the runs: each builds a 10^4-sample
    # mapaccum (~0.5 s), and the noise axis doubles them; "axes" misses the flips that need two axes at once.
    verdict: str = "full"
    verdict_cases: Sequence[str] | None = None   # None: the cases of VERDICT_CASES among ``cases``
    verdict_grid: VerdictGrid = field(default_factory=VerdictGrid)
    # processes for the verdict's runs (toolbox.simulate_many); None: the CPU count.  Changes no number.
    workers: int | None = None


def _row(case: str, method: str, estimator: str | None, metrics: dict[str, float]) -> dict[str, Any]:
    row = {"case": case, "method": method, "estimator": estimator or ""}
    for k in TABLE_COLUMNS[3:]:
        row[k] = metrics.get(k, "")
    return row


def _runs(case: str, config: Config):
    """(method, estimator, scenario) for one case."""
    sc = case_scenario(case, config)
    plain = sc.with_values({"method.estimator": None})  # nothing estimated: the estimator column stays empty
    for m in ("none", "fixed", "fixed+dob"):
        yield m, None, plain
    for est in config.estimators:
        for m in ("vpm", "vpm+dob"):
            yield m, est, sc
    for m in ("oracle", "oracle+dob", "oracle_raw", "oracle_raw+dob"):
        yield m, None, plain


def _metrics_and_trace(res) -> tuple[dict[str, float], Any]:
    """What run() keeps of a run: its metrics, and the Result itself where a figure draws it."""
    return res.metrics, (res if res.estimator in (None, "seek") else None)


def run(config: Config = Config()) -> dict[str, Any]:
    # the verdict's runs go to worker processes first; the table and the ablation run here meanwhile
    pending = verdict_submit(config) if config.verdict != "off" else None
    jobs, used = [], []   # (case, method as tabled, estimator, trace key)
    for case in config.cases:
        for method, est, sc in _runs(case, config):
            jobs.append(((case, method, est, (case, method, est)), Run(sc, method, est)))
            used.append(sc)
        if case in FIG4:  # Fig. 4 also on the PD-only loop, the estimator observing
            jobs.append(((case, "none (PD only, estimating)", "seek", (case, "pd_only", "seek")),
                         Run(case_scenario(case, config), "none", "seek")))
    rows, traces = [], {}
    for (case, method, est, trace), got in zip([j for j, _ in jobs], simulate_many([r for _, r in jobs],
                                                                                     reduce=_metrics_and_trace)):
        if isinstance(got, SimulationError):
            raise got
        metrics, res = got
        rows.append(_row(case, method, est, metrics))
        if res is not None and (est in (None, "seek")):
            traces[trace] = res
    out = {"rows": rows, "traces": traces, "scenarios": used}
    if config.ablation:
        out["ablation"] = ablation(config)
    if pending is not None:
        # drawn here, while the verdict's workers finish, rather than after them in write()
        out["figures"] = render_figures(traces)
        out["verdict"] = verdict_collect(pending)
    return out


def render_figures(traces: dict) -> dict[str, bytes]:
    """``fig4.png`` and ``fig5.png`` (:func:`plot_fig4`, :func:`plot_fig5`) as PNG bytes."""
    import io

    out = {}
    for name, plot in (("fig4.png", plot_fig4), ("fig5.png", plot_fig5)):
        buf = io.BytesIO()
        plot(traces, buf)
        out[name] = buf.getvalue()
    return out


def ablation(config: Config) -> list[dict[str, Any]]:
    """The measurements behind the defaults inverse_order = "pre" and qs_input = "u"."""
    specs, runs = [], []
    for case in ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e"):
        for order in ("pre", "post"):
            sc = case_scenario(case, config, **{"method.inverse_order": order})
            for method, est in (("vpm", "closed_form"), ("vpm+dob", "closed_form"), ("vpm+dob", "seek"),
                                ("oracle", None), ("oracle_raw", None)):
                specs.append(("inverse_order", case, order, method, est))
                runs.append(Run(sc, method, est))
    for case in ("fig4b", "fig4d", "fig5c_caption"):
        for qs in ("u", "u_minus_ud", "parallel_loop"):
            sc = case_scenario(case, config, **{"method.qs_input": qs})
            for method in ("vpm+dob", "vpm"):
                specs.append(("qs_input", case, qs, method, "seek"))
                runs.append(Run(sc, method, "seek"))
    rows = []
    for (ablation, case, setting, method, est), m in zip(specs, simulate_many(runs, reduce=_metrics)):
        if isinstance(m, SimulationError):
            raise m
        rows.append({"ablation": ablation, "case": case, "setting": setting, "method": method,
                     "estimator": est or "", "rms_e": m["rms_e"], "rms_theta_error": m.get("rms_theta_error", "")})
    return rows


def _metrics(res) -> dict[str, float]:
    return res.metrics


def fair_comparison(rows: list[dict[str, Any]], cases: Sequence[str]) -> list[dict[str, Any]]:
    """Per case: rms_e of none, fixed, fixed+dob, vpm+dob (seek), the reference oracle+dob (the true theta,
    clipped and filtered by Q), and who wins fixed+dob vs vpm+dob."""
    get = {(r["case"], r["method"], r["estimator"]): r for r in rows}
    out = []
    for case in cases:
        try:
            vals = {"none": get[(case, "none", "")]["rms_e"], "fixed": get[(case, "fixed", "")]["rms_e"],
                    "fixed+dob": get[(case, "fixed+dob", "")]["rms_e"],
                    "vpm+dob (seek)": get[(case, "vpm+dob", "seek")]["rms_e"],
                    "oracle+dob": get[(case, "oracle+dob", "")]["rms_e"]}
        except KeyError:
            continue
        ratio = vals["vpm+dob (seek)"] / vals["fixed+dob"]
        out.append({"case": case, **vals, "vpm+dob / fixed": vals["vpm+dob (seek)"] / vals["fixed"],
                    "vpm+dob / fixed+dob": ratio, "better with the DOB": "vpm" if ratio < 1 else "fixed"})
    return out


def _legend(axes, **kw) -> None:
    """A legend on the first panel that has labelled curves (a subset of cases may leave some empty)."""
    for ax in axes:
        if ax.get_visible() and ax.get_legend_handles_labels()[0]:
            ax.legend(**kw)
            return


def plot_fig4(traces: dict, path, bounds=paper.THETA_BOUNDS) -> None:
    """Fig. 4 into ``path`` (a file name or a binary file object), PNG."""
    from matplotlib.figure import Figure

    # fixed margins, not layout="constrained": the solver costs as much as drawing (0.45 of 1.07 s for both)
    fig = Figure(figsize=(10, 7))
    fig.subplots_adjust(left=0.07, right=0.98, top=0.91, bottom=0.08, hspace=0.25, wspace=0.18)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for ax, case in zip(axes, FIG4):
        loop = traces.get((case, "vpm+dob", "seek"))
        pd = traces.get((case, "pd_only", "seek"))
        if loop is None:
            ax.set_visible(False)
            continue
        ax.plot(loop.t, loop.theta_true, "k", lw=1.6, label="actual")
        ax.plot(loop.t, loop.theta_hat, lw=0.9, label="identified (vpm+dob loop)")
        if pd is not None:
            ax.plot(pd.t, pd.theta_hat, lw=0.7, ls="--", label="identified (PD-only loop)")
        for b in bounds:
            ax.axhline(b, color="grey", ls=":", lw=0.8)
        ax.set_title(paper.scenario_dict(case)["description"], fontsize="small")
        ax.set_ylabel("theta")
        ax.grid(True, alpha=0.3)
    _legend(axes, fontsize="x-small")
    for ax in axes[2:]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Fig. 4: identification of theta by the multi-step seek (Algorithm 1)")
    fig.savefig(path, dpi=110, format="png")


def plot_fig5(traces: dict, path) -> None:
    """Fig. 5 into ``path`` (a file name or a binary file object), PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 11))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.05, hspace=0.3)
    axes = fig.subplots(len(FIG5), 1, sharex=True)
    styles = (("none", None, "without compensation"), ("fixed", None, "traditional (fixed)"),
              ("fixed+dob", None, "fixed + DOB (fair baseline)"), ("vpm+dob", "seek", "proposed (vpm + DOB, seek)"))
    for ax, case in zip(axes, FIG5):
        for method, est, label in styles:
            res = traces.get((case, method, est))
            if res is not None:
                ax.semilogy(res.t, np.maximum(np.abs(res.e), 1e-12), lw=0.6, label=label)
        ax.set_ylim(1e-8, 1.0)
        ax.set_ylabel("|e|")
        ax.set_title(paper.scenario_dict(case)["description"], fontsize="small")
        ax.grid(True, which="both", alpha=0.25)
    _legend(axes, fontsize="x-small", ncol=2, loc="lower right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Fig. 5: tracking errors (log scale)")
    fig.savefig(path, dpi=110, format="png")


def write(results: dict[str, Any], out: Path, config: Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = results["rows"]
    write_csv(out / "table.csv", rows)
    fair = fair_comparison(rows, config.cases)
    md = ["# Fair comparison: RMS tracking error (40 s)\n\n", markdown_table(fair),
          "\n# Every case x method x estimator\n\n", markdown_table(rows)]
    if results.get("ablation"):
        write_csv(out / "ablation.csv", results["ablation"])
        md += ["\n# Ablations behind the defaults\n\n", markdown_table(results["ablation"])]
    scenarios, extra = list(results["scenarios"]), {"study": "paper", "config": asdict(config)}
    v = results.get("verdict")
    if v and v["rows"]:
        write_csv(out / "verdict.csv", v["rows"])
        write_csv(out / "verdict_summary.csv", v["summary"])
        md.append(verdict_markdown(v))
        scenarios += v["scenarios"]
        extra["verdict"] = {k: v[k] for k in ("mode", "points", "runs", "seconds", "aliases", "fixed_dob_invariance",
                                              "seek_settings")}
    (out / "table.md").write_text("".join(md))
    figures = results.get("figures") or render_figures(results["traces"])
    for name, png in figures.items():
        (out / name).write_bytes(png)
    write_manifest(out, scenarios, extra)


def main(out: str | Path = "results/paper", config: Config = Config()) -> dict[str, Any]:
    def show(results: dict[str, Any], out: Path) -> str:
        text = markdown_table(fair_comparison(results["rows"], config.cases))
        if results.get("verdict") and results["verdict"]["rows"]:
            text += "\n" + markdown_table(results["verdict"]["summary"])
        return text

    return study_main(run, write, out, config, show)


if __name__ == "__main__":
    main()
