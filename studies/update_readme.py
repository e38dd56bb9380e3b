"""Regenerate the numbers in README.md and its docs pages from runs of the studies (never typed by hand).

    python -m toolbox study paper --out results/paper
    python -m toolbox study seek_tuning --out results/seek_tuning
    python -m toolbox study multi_vpm --out results/multi_vpm
    python -m toolbox study basis_ff --out results/basis_ff
    python benchmarks/bench_suite.py --out benchmarks/results [--baseline REV]
    python studies/update_readme.py results/paper [--seek results/seek_tuning] [--mvpm results/multi_vpm]
        [--basis-ff results/basis_ff] [--bench benchmarks/results/suite.json --perf-page docs/performance.md]
        [--robustness results/robustness]

Replaces the blocks between the markers ``<!-- NAME:start -->`` and ``<!-- NAME:end -->``, each on its page
(:data:`PAGES`; the pages' paths are relative to the README's folder, so ``--readme`` moves them too):

``paper-table`` (in ``docs/paper.md``)
    the fair-comparison table of ``results/paper/table.csv``; also copies the main job's
    ``fig5.png`` to ``docs/fig5.png`` (the picture in the README and on that page);
``verdict-table`` (in ``docs/verdict.md``)
    the per-case verdict summary of ``results/paper/verdict_summary.csv`` (if the study wrote it);
``results-summary`` (in ``README.md``)
    the README's summary of the same two files: per Fig. 5 case, vpm+dob against fixed and against
    fixed+dob at the defaults, and its wins in the verdict grid (:func:`summary_rows`);
``seek-table`` (in ``docs/seek.md``)
    the chosen seek against the first round's, from ``results/seek_tuning/choice.json``;
``mvpm-table`` (in ``docs/guide/mvpm.md``)
    rms_e after the switch per case and method, from ``results/multi_vpm/table.csv``;
``basis-ff-table`` (in ``docs/guide/basis_ff.md``)
    last-trial rms_e per method, plant and task, from ``results/basis_ff/table.csv``;
``robustness-table-ESTIMATOR`` (in ``docs/robustness.md``)
    the robustness study's probability and conditional tables, from ``results/robustness/summary.json``;
``perf-table`` (in ``docs/performance.md`` with ``--perf-page``, and in ``README.md``)
    the benchmark suite's figures and ratios against issue 17's figures at filing and its goals, from
    ``suite.json`` (refused if the suite ran ``--tiny``): every row on the page, the :data:`HEADLINES` rows
    in the README (every row there without ``--perf-page``).

Each block names the commit and the command beside it; ``tests/test_studies.py``, ``tests/test_verdict.py``,
``tests/test_seek_tuning.py``, ``tests/test_basis_ff_study.py``, ``tests/test_readme.py`` and
``tests/test_robustness.py`` recompute them, so a stale page fails the tests.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

from toolbox.run.output import markdown_table
from toolbox.studies.paper import fair_comparison


def _read_csv(path: Path) -> list[dict]:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            try:
                r[k] = float(v)
            except (TypeError, ValueError):
                pass
    return rows


def replace_block(readme: Path, name: str, body: str) -> None:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = readme.read_text()
    if start not in text or end not in text:
        raise SystemExit(f"{readme}: markers {start} ... {end} not found")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    readme.write_text(head + start + "\n" + body + end + tail)


def _provenance(man: dict, study: str, what: str) -> str:
    return (f"_From `python -m toolbox study {study}` at commit `{man.get('git_commit')}` (casadi "
            f"{man['packages'].get('casadi')}, python-control {man['packages'].get('control')}); {what}_\n\n")


#: Where each generated block lives, relative to the README's folder (``robustness-table-*``: every estimator's).
PAGES = {"paper-table": "docs/paper.md", "verdict-table": "docs/verdict.md", "results-summary": "README.md",
         "seek-table": "docs/seek.md", "mvpm-table": "docs/guide/mvpm.md", "basis-ff-table": "docs/guide/basis_ff.md",
         "robustness-table": "docs/robustness.md", "perf-table": "docs/performance.md"}


def page(readme: Path, name: str) -> Path:
    """The file that holds the block ``name`` (:data:`PAGES`), beside ``readme``."""
    return readme if PAGES[name] == "README.md" else readme.parent / PAGES[name]


#: The summary's columns: fair-comparison columns (as printed there), then the verdict grid's and the Monte Carlo's.
SUMMARY_FAIR = ("fixed", "fixed+dob", "vpm+dob (seek)", "vpm+dob / fixed", "vpm+dob / fixed+dob",
                "better with the DOB")


def _g4(v) -> str:
    return v if isinstance(v, str) else f"{float(v):.4g}"


def summary_rows(fair: list[dict], verdict: list[dict] | None = None,
                 robust: dict[str, str] | None = None) -> list[dict[str, str]]:
    """The README's summary table: a row per Fig. 5 case of the fair comparison (``fair``: its rows, numbers or
    the strings printed on docs/paper.md; with ``verdict``, the cases of the verdict grid), with that case's wins
    of vpm+dob in the verdict grid (``verdict``: the verdict summary's rows) and, where given, P(vpm+dob beats
    fixed+dob) over the robustness study's draws (``robust``: case -> the probability as printed on
    docs/robustness.md).  Numbers as the pages print them (4 significant digits), so the summary recomputes
    exactly from either the study's files or the pages."""
    wins = {r["case"]: (int(float(r["vpm_wins"])), int(float(r["vpm_wins"])) + int(float(r["fixed_wins"])))
            for r in verdict or ()}
    rows = []
    for r in fair:
        if not str(r["case"]).startswith("fig5") or (verdict is not None and r["case"] not in wins):
            continue
        row = {"case": r["case"], **{k: _g4(r[k]) for k in SUMMARY_FAIR}}
        if verdict is not None:
            w = wins.get(r["case"])
            row["vpm+dob wins in the verdict grid"] = f"{w[0]} of {w[1]}" if w else ""
        if robust is not None:
            row["P(vpm+dob wins), plant not the model"] = robust.get(r["case"], "")
        rows.append(row)
    return rows


def summary_text(rows: list[dict[str, str]]) -> str:
    """The summary's sentences, counted from its rows."""
    n = len(rows)
    vs_fixed = [float(r["vpm+dob / fixed"]) for r in rows]
    beat_fixed = sum(v < 1 for v in vs_fixed)
    dob_wins = [r["case"] for r in rows if r["better with the DOB"] == "vpm"]
    text = (f"The paper's method, `vpm+dob` with its seek, beats the traditional fixed feedforward without a DOB "
            f"in {beat_fixed} of the {n} Fig. 5 cases below (vpm+dob / fixed {min(vs_fixed):.2g} to "
            f"{max(vs_fixed):.2g}). "
            f"**Against the fair baseline, the same DOB on the fixed model (`fixed+dob`), it wins {len(dob_wins)} of "
            f"the {n} at the paper's settings** ({', '.join(dob_wins) or 'none'})")
    grid = [r.get("vpm+dob wins in the verdict grid", "") for r in rows]
    if all(grid):
        won, total = (sum(int(g.split(" of ")[i]) for g in grid) for i in (0, 1))
        text += f", and {won} of {total} configurations of the verdict grid"
    probs = [float(r["P(vpm+dob wins), plant not the model"]) for r in rows
             if r.get("P(vpm+dob wins), plant not the model")]
    if probs:
        text += (f"; when the plant is not the model, it wins in {100 * min(probs):.2g} % to "
                 f"{100 * max(probs):.2g} % of the draws")
    return text + ".\n"


def robustness_probabilities(robustness_page: Path, estimator: str = "seek") -> dict[str, str] | None:
    """case -> P(vpm+dob beats fixed+dob) as the robustness block of ``estimator`` prints it (None without one)."""
    start, end = f"<!-- robustness-table-{estimator}:start -->", f"<!-- robustness-table-{estimator}:end -->"
    text = robustness_page.read_text() if robustness_page.is_file() else ""
    if start not in text:
        return None
    lines = [ln for ln in text.split(start, 1)[1].split(end, 1)[0].splitlines() if ln.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    col = header.index("P(vpm+dob beats fixed+dob)")
    out = {}
    for ln in lines[1:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if cells[0] == "case":   # the next table of the block
            break
        out[cells[0]] = cells[col]
    return out


def summary_block(man: dict, fair: list[dict], verdict: list[dict] | None, robust: dict[str, str] | None) -> str:
    rows = summary_rows(fair, verdict, robust)
    where = "`docs/robustness.md` (seek, its draws)" if robust is not None else ""
    return (f"_From `python -m toolbox study paper` at commit `{man.get('git_commit')}`"
            + (f" and {where}" if where else "") + "; RMS of e = r - y over 40 s; a ratio below 1 favours vpm+dob. "
            "Every number: [the paper's reproduction](docs/paper.md), [the verdict](docs/verdict.md)._\n\n"
            + markdown_table(rows) + "\n" + summary_text(rows))


def paper_blocks(results_dir: str | Path, readme: Path) -> None:
    res = Path(results_dir)
    rows = _read_csv(res / "table.csv")
    cases = list(dict.fromkeys(r["case"] for r in rows))
    man = json.loads((res / "manifest.json").read_text())
    fair = fair_comparison(rows, cases)
    replace_block(page(readme, "paper-table"), "paper-table", _provenance(
        man, "paper", "RMS of e = r - y over 40 s, no noise; the seek's random restarts use seed 0.")
        + markdown_table(fair))
    summary = None
    if (res / "verdict_summary.csv").is_file():
        from toolbox.studies import paper

        summary = _read_csv(res / "verdict_summary.csv")
        cols = getattr(paper, "VERDICT_README_COLUMNS", None) or list(summary[0])
        replace_block(page(readme, "verdict-table"), "verdict-table", _provenance(
            man, "paper", "vpm+dob against fixed+dob over every configuration of `verdict.csv`.")
            + markdown_table([{k: r[k] for k in cols} for r in summary]))
    if "<!-- results-summary:start -->" in readme.read_text():
        robust = robustness_probabilities(page(readme, "robustness-table"))
        replace_block(readme, "results-summary", summary_block(man, fair, summary, robust))
    docs = readme.parent / "docs"
    docs.mkdir(exist_ok=True)
    shutil.copyfile(res / "fig5.png", docs / "fig5.png")


def seek_block(results_dir: str | Path, readme: Path) -> None:
    res = Path(results_dir)
    choice = json.loads((res / "choice.json").read_text())
    man = json.loads((res / "manifest.json").read_text())
    replace_block(page(readme, "seek-table"), "seek-table", _provenance(
        man, "seek_tuning", "D = RMS(theta_seek - theta_closed_form) on the same samples, pooled over the set; "
        "T = rms_e(seek) / rms_e(closed form), geometric mean; vpm+dob, 40 s, seeds 0, 1, 2.")
        + markdown_table(choice["summary"]))


#: The mvpm table's column -> the multi_vpm study's method label (rms_e after the switch, 3 significant digits)
MVPM_COLUMNS = {"fixed": "fixed", "vpm": "vpm", "vpm, wide bounds": "vpm (wide bounds)", "mvpm": "mvpm",
                "fixed+dob": "fixed+dob", "vpm+dob": "vpm+dob", "mvpm+dob": "mvpm+dob"}


def mvpm_block(results_dir: str | Path, readme: Path) -> None:
    rows = _read_csv(Path(results_dir) / "table.csv")
    get = {(r["case"], r["method"]): r["rms_e_after_switch"] for r in rows}
    table = ["| case | " + " | ".join(MVPM_COLUMNS) + " |", "|" + "---|" * (len(MVPM_COLUMNS) + 1)]
    for case in dict.fromkeys(r["case"] for r in rows):
        table.append(f"| {case} | " + " | ".join(f"{get[(case, m)]:.3g}" for m in MVPM_COLUMNS.values()) + " |")
    replace_block(page(readme, "mvpm-table"), "mvpm-table", "\n".join(table) + "\n")


def basis_ff_block(results_dir: str | Path, readme: Path) -> None:
    from toolbox.studies import basis_ff

    res = Path(results_dir)
    rows = _read_csv(res / "table.csv")
    for r in rows:
        r["trial"] = int(r["trial"])
    man = json.loads((res / "manifest.json").read_text())
    replace_block(page(readme, "basis-ff-table"), "basis-ff-table", _provenance(
        man, "basis_ff", f"last-trial RMS e (paper: rad over {man['config']['paper_duration']:g} s; emps: m over "
        f"10 s), {man['config']['trials']} trials, task seed {man['config']['seed']}.")
        + markdown_table(basis_ff.readme_rows(rows)))


def _ms(v: float) -> str:
    return f"{v:.3g} ms"


def perf_rows(suite: dict) -> list[dict[str, str]]:
    """The README's performance table: what, at filing (issue 17), now (this suite.json), goal, met."""
    s, f = suite["sections"], suite["at_filing"]
    mj, one, sw, cs, cl = (s.get(k, {}) for k in ("main_job", "single_run", "sweep", "controller_step",
                                                   "compile_level"))
    rows = []

    def add(what, filing, now, goal="", met=None):
        rows.append({"what": what, "at filing": filing, "now": now, "goal": goal,
                     "met": "" if met is None else ("yes" if met else "no")})

    add("main job (`study paper`), fresh process, empty compile cache", f"{f['main_job_s']:.3g} s",
        f"{mj['cold_cache_s']:.3g} s" + (f" ({mj['speedup_cold']:.2f}x faster than `{mj['baseline']}`, "
                                         f"{mj['baseline_s']:.3g} s, in the same sitting)" if "baseline" in mj else ""),
        "<= 8 s", mj["cold_cache_s"] <= 8.0)
    add("main job, compile cache filled", "", f"{mj['warm_cache_s']:.3g} s")
    if "ratio_driver_to_hand_c" in one:
        add("one 10,000-sample run (fig5b vpm+dob, closed form), compiled, on prepared inputs / hand-written C "
            "(`benchmarks/limit_loop.c`, e identical)", f"{f['single_run_compiled_ms']:.3g} / {f['hand_c_ms']:.3g} ms "
            f"({f['single_run_compiled_ms'] / f['hand_c_ms']:.1f}x)",
            f"{_ms(one['driver_prepared_ms'])} / {_ms(one['hand_c_ms'])} ({one['ratio_driver_to_hand_c']:.2f}x)",
            "<= 3x", one["ratio_driver_to_hand_c"] <= 3.0)
        add("the same through `Loop.run` (packing the inputs) / hand-written C", "",
            f"{_ms(one['loop_run_ms'])} ({one['ratio_loop_run_to_hand_c']:.2f}x)")
        add("`simulate()` end to end, structure built", "", _ms(one["simulate_ms"]), "<= 1.5 ms",
            one["simulate_ms"] <= 1.5)
        add("the same equations as a plain Python loop (`tests/reference_vpm_loop.py`; at filing another one) / "
            "`simulate()`", f"{f['plain_python_ms']:.3g} ms",
            f"{_ms(one['plain_python_ms'])} ({one['ratio_plain_python_to_simulate']:.0f}x)")
        add("`simulate()` on the CasADi VM (`compiled=False`) / compiled", f"{f['single_run_vm_ms']:.3g} ms",
            f"{_ms(one['simulate_vm_ms'])} ({one['ratio_vm_to_simulate']:.1f}x)")
    add("sweep, marginal run (fig5b vpm+dob, closed form): 2 workers (the default on 2 cores) / 1 worker",
        f"{f['sweep_marginal_ms']:.3g} ms (VM), {f['sweep_marginal_compiled_ms']:.3g} ms (compiled), 1 worker",
        f"{_ms(sw['marginal_ms_2_worker'])} / {_ms(sw['marginal_ms_1_worker'])}", "<= 2 ms (stretch 1 ms)",
        sw["marginal_ms_2_worker"] <= 2.0)
    add("sweep: 2 workers / 1 worker on the marginal run", "", f"{sw['ratio_2_workers_to_1']:.2f}x", ">= 1.8x",
        sw["ratio_2_workers_to_1"] >= 1.8)
    if "ns_per_step_seek" in cs:
        add("generated C controller step (`codegen`), closed form", "", f"{cs['ns_per_step_closed_form']:.3g} ns",
            "<= 50 ns", cs["ns_per_step_closed_form"] <= 50.0)
        add("generated C controller step, the seek at N_max = 20", f"{f['controller_step_seek_ns']:.3g} ns",
            f"{cs['ns_per_step_seek']:.3g} ns", "<= 150 ns", cs["ns_per_step_seek"] <= 150.0)
    if "compile_s-O1" in cl:
        add(f"compile / run of the seek loop's library ({cl['instructions']} instructions a sample) at -O0, -O1 "
            "(used), -O2", "", ", ".join(f"{cl[f'compile_s{o}']:.2f} s / {_ms(cl[f'run_ms{o}'])}"
                                        for o in ("-O0", "-O1", "-O2")))
    nl = s.get("nonlinear", {})
    if "ratio_nlsys_to_toolbox" in nl:
        add(f"nonlinear plant: the EMPS loop (ODE by RK4, {nl['substeps']} sub-steps a sample, cascade), compiled / "
            "python-control `nlsys` with the same RK4 (same y)", "",
            f"{nl['toolbox_us_per_sample']:.3g} / {nl['nlsys_us_per_sample']:.3g} us a sample "
            f"({nl['ratio_nlsys_to_toolbox']:.0f}x)")
    ib = s.get("ilc_bf", {})
    if "ratio_norm_optimal_to_bf" in ib:
        when = f"; measured {ib['created']}" if "created" in ib else ""
        add(f"ILC trial, fig5b over {ib['samples']} samples (with the convergence check): basis functions "
            f"(`bf+ilc:bf`) / lifted norm-optimal QP / model inverse{when}", "",
            f"{_ms(ib['ms_per_trial_bf+ilc:bf'])} / {_ms(ib['ms_per_trial_fixed+ilc:norm_optimal'])} / "
            f"{_ms(ib['ms_per_trial_fixed+ilc:inverse'])} (lifted {ib['ratio_norm_optimal_to_bf']:.1f}x basis "
            f"functions); operator memory at N = 10,000: {ib['lifted_matrix_MB_at_10000']:.0f} MB lifted, "
            f"{ib['jpsi_MB_at_10000']:.2f} MB J Psi")
    if "norm_optimal_bounded_direct_solve_ms" in ib:
        add(f"lifted norm-optimal update at N = {ib['samples']}, setup / one warm solve, unbounded and bounded "
            "(abs(u) <= 5): "
            "direct (Cholesky; exact active set) / the cvxpy law", "",
            " and ".join(f"{ib[f'norm_optimal_{t}_direct_setup_s']:.2f} s / "
                         f"{_ms(ib[f'norm_optimal_{t}_direct_solve_ms'])}" for t in ("unbounded", "bounded"))
            + f" ({ib['ratio_norm_optimal_bounded_cvxpy_to_direct_solve']:.0f}x faster than cvxpy bounded)",
            "setup <= 2 s, <= 0.2 s a trial", ib["norm_optimal_bounded_direct_setup_s"] <= 2.0
            and ib["norm_optimal_bounded_direct_solve_ms"] <= 200.0)
    bt = s.get("batch", {})
    if "ratio_marginal_to_hand_c" in bt:
        add("sweep, marginal run of a one-worker sweep (fig5b vpm+dob, closed form: `toolbox.run.batch`) / the "
            "hand-written C loop, same sitting", "12-14x (issue 31)",
            f"{_ms(bt['marginal_ms_1_worker'])} / {_ms(bt['hand_c_ms'])} ({bt['ratio_marginal_to_hand_c']:.2f}x)",
            "<= 3x (stretch 1.5x)", bt["ratio_marginal_to_hand_c"] <= 3.0)
    if "runs_big_seconds_2_workers" in bt:
        secs = bt["runs_big_seconds_2_workers"]
        add(f"{bt['runs_big']:,} runs of fig5b vpm+dob (closed form): a fresh CLI sweep on 2 workers",
            "9 min (issue 31, one core)", f"{secs:.1f} s", "<= 120 s", secs <= 120)
        per_row = ((bt["runs_big_peak_rss_mb"] - bt["runs_small_peak_rss_mb"]) * 1024
                   / max(1, bt["runs_big"] - bt["runs_small"]))
        add(f"peak RSS of that sweep and its workers at {bt['runs_small']:,} / {bt['runs_big']:,} runs (the largest "
            "process: the parent, when it reads results.csv back for the Parquet table)", "",
            f"{bt['runs_small_peak_rss_mb']:.0f} / {bt['runs_big_peak_rss_mb']:.0f} MB ({per_row:.1f} KB a row)",
            "bounded", False)
    if bt.get("first_row_s") is not None:
        add(f"a {bt['first_row_points']:,}-point sweep (a 1000 x 1000 grid), fresh CLI process: its first row",
            "~15 min (issue 31)", f"{bt['first_row_s']:.2f} s", "<= 10 s", bt["first_row_s"] <= 10.0)
    for rev, b in (mj.get("baselines") or {}).items():
        add(f"main job cold: `{rev}` / this commit, in the same sitting", "", f"{b['baseline_s']:.3g} s / "
            f"{mj['cold_cache_s']:.3g} s ({b['speedup_cold']:.2f}x)", "<= 5 s (issue 31)", mj["cold_cache_s"] <= 5.0)
    idf = s.get("identify", {})
    if "order_selected_s" in idf:
        add(f"`identify --method frf`, {idf['samples']:,} periodic samples (read, FRF, fit, five files, figure), "
            "order given / selected by MDL", "", f"{idf['order_given_s']:.2f} s / {idf['order_selected_s']:.2f} s "
            f"({idf['ratio_order_selected_to_read_log']:.0f}x reading the log alone)", "<= 2 s", idf["met"])
    return rows


def robustness_block(results_dir: str | Path, page: Path) -> None:
    """docs/robustness.md's tables from ``results_dir/summary.json`` of ``study robustness``
    (:func:`toolbox.studies.robustness.page`), with the commit and configuration beside them."""
    from toolbox.studies import robustness

    data = json.loads((Path(results_dir) / "summary.json").read_text())
    cfg = robustness.Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()})
    man = data.get("manifest", {})
    head = f"_From `python -m toolbox study robustness` at commit `{man.get('git_commit')}`._\n\n" if man else ""
    replace_block(page, f"robustness-table-{cfg.estimator}", head + robustness.page(data["summary"], cfg,
                                                                                    data["seconds"]))


#: The rows the README keeps (by the start of "what"); the whole table is on docs/performance.md.
HEADLINES = ("main job (`study paper`)", "one 10,000-sample run", "sweep, marginal run of a one-worker",
             "100,000 runs of fig5b", "main job cold:")


def bench_block(suite_json: str | Path, readme: Path, page: Path | None = None) -> None:
    """The perf table: every row on ``page`` (docs/performance.md) when given, and then the README's block holds
    the :data:`HEADLINES` rows only; without ``page``, the README's block holds every row."""
    suite = json.loads(Path(suite_json).read_text())
    if suite.get("tiny"):
        raise SystemExit(f"{suite_json}: the suite ran --tiny; its timings are not the README's")
    m = suite["machine"]
    head = (f"_From `python benchmarks/bench_suite.py` on {suite['created']} ({m['cpu']}, {m['cores']} cores, "
            f"Python {m['python']}, casadi {m['casadi']}, python-control {m['control']}, {m['compiler']}, "
            f"driver flags `{' '.join(m['driver_cflags'])}`); best of a few repeats, side by side in one run; "
            "\"at filing\": the figures of issue 17 when it was filed._\n\n")
    rows = perf_rows(suite)
    if page is None:
        replace_block(readme, "perf-table", head + markdown_table(rows))
        return
    replace_block(page, "perf-table", head + markdown_table(rows))
    short = [r for r in rows if r["what"].startswith(HEADLINES)]
    replace_block(readme, "perf-table", head + markdown_table(short) + f"\nEvery figure: [{page.name}]({page}).\n")


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paper", nargs="?", default="results/paper", help="output of `study paper`")
    ap.add_argument("--seek", help="output of `study seek_tuning`")
    ap.add_argument("--mvpm", help="output of `study multi_vpm`")
    ap.add_argument("--basis-ff", help="output of `study basis_ff`")
    ap.add_argument("--bench", help="suite.json of benchmarks/bench_suite.py")
    ap.add_argument("--perf-page", help="the docs page that gets the whole perf table (docs/performance.md); the "
                    "README then keeps the headline rows (without it the README's block gets every row)")
    ap.add_argument("--only-bench", action="store_true", help="leave the paper's blocks alone (update only the "
                    "blocks named by the other options)")
    ap.add_argument("--robustness", help="outputs of `study robustness`, comma-separated (each run's tables go to "
                    "docs/robustness.md, in the block of its estimator)")
    ap.add_argument("--readme", default="README.md", help="the README; the docs pages are beside it (docs/...)")
    args = ap.parse_args(argv)
    path = Path(args.readme)
    if not args.only_bench:
        paper_blocks(args.paper, path)
    if args.seek:
        seek_block(args.seek, path)
    if args.mvpm:
        mvpm_block(args.mvpm, path)
    if args.basis_ff:
        basis_ff_block(args.basis_ff, path)
    for run_dir in (args.robustness or "").split(","):
        if run_dir.strip():
            robustness_block(run_dir.strip(), page(path, "robustness-table"))
    if args.bench:
        bench_block(args.bench, path, Path(args.perf_page) if args.perf_page else None)
    print(f"updated {args.readme} and its docs pages from " + ", ".join(
        d for d in ((None if args.only_bench else args.paper), args.seek, args.mvpm, args.basis_ff, args.robustness,
                    args.bench)
        if d))


if __name__ == "__main__":
    main()
