"""Study ``paper``: the reproduction of Section V (Figs. 4 and 5) with an honest ablation.

Every built-in case (Fig. 4 (a)-(d), Fig. 5 (a)-(e), both readings of Fig. 5 (c)/(d)) times
every method: ``none``, ``fixed``, ``fixed+dob`` (no estimator), ``vpm`` and ``vpm+dob`` with
each estimator (seek, closed_form, qp, rls), and the references ``oracle``, ``oracle+dob`` (the
true theta clipped to the bounds and filtered by the VPM's Q: what a perfect estimator would
feed) and ``oracle_raw``, ``oracle_raw+dob`` (the raw true theta).  The references are not bounds:
Q's lag, the bounds and a wrong model (Fig. 5(e)) each let an estimator do better than either.  The paper compares its method *with* the DOB against fixed
feedforward *without* it; the fair comparison is ``vpm+dob`` against ``fixed+dob``, reported
beside it.  Two ablations back the defaults: ``inverse_order`` (pre/post) and ``qs_input``.

Writes ``fig4.png`` (identified vs actual theta, vpm+dob loop and PD-only loop), ``fig5.png``
(tracking errors as Fig. 5, plus fixed+dob), ``table.csv`` / ``table.md``, ``ablation.csv``
and ``manifest.json`` (versions, commit, scenario hashes and seeds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..output import markdown_table, write_csv, write_manifest
from ..scenario import Scenario
from ..simulate import simulate

SUMMARY = "Figs. 4 and 5 of the paper: every case x method x estimator, fair comparison, ablations"

TABLE_COLUMNS = ("case", "method", "estimator", "rms_e", "max_abs_e", "rms_e_after_1s", "max_abs_e_after_1s",
                 "rms_theta_error", "rms_theta_error_vs_clipped", "at_bound_fraction", "max_abs_u",
                 "rms_u_after_1s", "max_abs_u_ff_after_1s", "mean_estimator_steps")
ESTIMATORS = ("seek", "closed_form", "qp", "rls")
FIG4 = ("fig4a", "fig4b", "fig4c", "fig4d")
FIG5 = ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e")


@dataclass(frozen=True)
class Config:
    cases: Sequence[str] = paper.SCENARIOS
    estimators: Sequence[str] = ESTIMATORS
    duration: float | None = None   # None: the paper's 40 s
    ablation: bool = True


def _scenario(case: str, config: Config, **values: Any) -> Scenario:
    if config.duration is not None:
        values["duration"] = config.duration
    return paper.scenario(case).with_values(values) if values else paper.scenario(case)


def _row(case: str, method: str, estimator: str | None, metrics: dict[str, float]) -> dict[str, Any]:
    row = {"case": case, "method": method, "estimator": estimator or ""}
    for k in TABLE_COLUMNS[3:]:
        row[k] = metrics.get(k, "")
    return row


def _runs(case: str, config: Config):
    """(method, estimator, scenario) for one case."""
    sc = _scenario(case, config)
    plain = sc.with_values({"method.estimator": None})  # nothing estimated: the estimator column stays empty
    for m in ("none", "fixed", "fixed+dob"):
        yield m, None, plain
    for est in config.estimators:
        for m in ("vpm", "vpm+dob"):
            yield m, est, sc
    for m in ("oracle", "oracle+dob", "oracle_raw", "oracle_raw+dob"):
        yield m, None, plain


def run(config: Config = Config()) -> dict[str, Any]:
    rows, traces, used = [], {}, []
    for case in config.cases:
        for method, est, sc in _runs(case, config):
            res = simulate(sc, method, estimator=est)
            used.append(sc)
            rows.append(_row(case, method, est, res.metrics))
            if est in (None, "seek"):
                traces[(case, method, est)] = res
        if case in FIG4:  # Fig. 4 also on the PD-only loop, the estimator observing
            res = simulate(_scenario(case, config), "none", estimator="seek")
            traces[(case, "pd_only", "seek")] = res
            rows.append(_row(case, "none (PD only, estimating)", "seek", res.metrics))
    out = {"rows": rows, "traces": traces, "scenarios": used}
    if config.ablation:
        out["ablation"] = ablation(config)
    return out


def ablation(config: Config) -> list[dict[str, Any]]:
    """The measurements behind the defaults inverse_order = "pre" and qs_input = "u"."""
    rows = []
    for case in ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e"):
        for order in ("pre", "post"):
            for method, est in (("vpm", "closed_form"), ("vpm+dob", "closed_form"), ("vpm+dob", "seek"),
                                ("oracle", None), ("oracle_raw", None)):
                sc = _scenario(case, config, **{"method.inverse_order": order})
                m = simulate(sc, method, estimator=est).metrics
                rows.append({"ablation": "inverse_order", "case": case, "setting": order, "method": method,
                             "estimator": est or "", "rms_e": m["rms_e"],
                             "rms_theta_error": m.get("rms_theta_error", "")})
    for case in ("fig4b", "fig4d", "fig5c_caption"):
        for qs in ("u", "u_minus_ud", "parallel_loop"):
            sc = _scenario(case, config, **{"method.qs_input": qs})
            for method in ("vpm+dob", "vpm"):
                m = simulate(sc, method, estimator="seek").metrics
                rows.append({"ablation": "qs_input", "case": case, "setting": qs, "method": method,
                             "estimator": "seek", "rms_e": m["rms_e"], "rms_theta_error": m["rms_theta_error"]})
    return rows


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


def plot_fig4(traces: dict, path: Path, bounds=paper.THETA_BOUNDS) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7), layout="constrained")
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
    fig.savefig(path, dpi=110)


def plot_fig5(traces: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 11), layout="constrained")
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
    fig.savefig(path, dpi=110)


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
    (out / "table.md").write_text("".join(md))
    plot_fig4(results["traces"], out / "fig4.png")
    plot_fig5(results["traces"], out / "fig5.png")
    write_manifest(out, results["scenarios"], {"study": "paper", "config": asdict(config)})


def main(out: str | Path = "results/paper", config: Config = Config()) -> dict[str, Any]:
    results = run(config)
    write(results, Path(out), config)
    fair = fair_comparison(results["rows"], config.cases)
    print(markdown_table(fair))
    print(f"wrote {out}/fig4.png, fig5.png, table.csv, table.md, ablation.csv, manifest.json")
    return results


if __name__ == "__main__":
    main()
