"""The verdict table of the paper study (toolbox.studies.paper_verdict.verdict): vpm+dob against fixed+dob across
the settings the paper leaves open, recomputed here from independent simulate() calls.

One restricted but faithful verdict (the paper's 40 s on fig5b and fig5e, the switch P -> P'; every axis
with the default and one other value, in the "axes" mode) is computed once and checked three ways: (a) every
row's rms_e and ratio against simulate() on scenarios built here from the row's columns, (b) the summary
against counts made here from the rows, (c) the default row against the study's own fair comparison.  The
command-line run (2 s, the full default grid on fig5b, fig5d with the disturbance (43) fed back, fig5c and
its alias fig5d_caption) checks the files, the summary recomputed from verdict.csv, and (a) on a sample.
"""

from __future__ import annotations

import csv
import functools
import json
import statistics
from dataclasses import replace

import pytest

from toolbox import paper
from toolbox.run.simulate import simulate
from toolbox.studies import paper as study

from .readme_tables import doc_table

CASES = ("fig5b", "fig5e")
GRID = study.VerdictGrid(estimators=("seek", "qp"), qs_inputs=("u", "u_minus_ud"), inverse_orders=("pre", "post"),
                         q_d_cutoffs_hz=(62.5, 110.0), noise_sigmas=(0.0, 1e-4), qp_window=25, qp_rho=0.0)
CONFIG = study.Config(cases=CASES, estimators=("seek",), ablation=False, verdict="axes", verdict_cases=CASES,
                      verdict_grid=GRID)


@pytest.fixture(scope="module")
def verdict():
    return study.verdict(CONFIG)


def _scenarios(row, duration=None):
    """The vpm+dob and fixed+dob scenarios of one row, written out from its columns (not the study's code)."""
    values = {} if duration is None else {"duration": duration}
    if row["q_d_cutoff_hz"] != 62.5:  # 62.5 Hz: the scenario's own Q_d, eq. (44) as printed
        values["method.q_d_filter"] = {"kind": "butterworth", "order": 2, "cutoff_hz": row["q_d_cutoff_hz"]}
    if row["noise_sigma"] > 0:
        values["noise"] = {"sigma": row["noise_sigma"], "seed": GRID.noise_seed}
    plain = paper.scenario(row["case"]).with_values({**values, "method.estimator": None})
    values.update({"method.qs_input": row["qs_input"], "method.inverse_order": row["inverse_order"]})
    if row["estimator"] == "qp":
        values.update({"estimator.qp.window": GRID.qp_window, "estimator.qp.rho": GRID.qp_rho})
    return paper.scenario(row["case"]).with_values(values), plain


def test_verdict_grid_shape(verdict):
    rows = verdict["rows"]
    assert [r["case"] for r in rows[::10]] == list(CASES)   # 2 x 2 x 2 products + one more Q_d + one more noise
    assert len(rows) == 2 * 10 and verdict["points"] == 10
    assert len(study.verdict_points(study.VerdictGrid(), "full")) == 4 * 2 * 2 * 3 * 3
    assert len(study.verdict_points(study.VerdictGrid(), "axes")) == 4 * 2 * 2 + 2 + 2
    with pytest.raises(ValueError, match="lacks the default"):
        study.verdict_points(replace(GRID, q_d_cutoffs_hz=(20.0, 110.0)))
    assert list(rows[0]) == list(study.VERDICT_COLUMNS)
    # fixed+dob is run once per (Q_d, noise) and reused: its e does not move with the inverse order or QS input
    assert verdict["fixed_dob_invariance"]["identical"]
    assert verdict["runs"] == {"vpm+dob": 20, "fixed+dob": 2 * 3}
    qp = next(r for r in rows if r["estimator"] == "qp")
    assert "window=25" in qp["estimator_settings"] and "rho=0.0" in qp["estimator_settings"]
    # Q_d at 110 Hz on Fig. 5(e): simulate() warns about fixed+dob (theta_m = 1 against P' at theta = 1.1) and
    # about vpm+dob, stable at every matched theta_m = theta but unstable at theta_m < theta
    flagged = {(r["case"], r["q_d_cutoff_hz"], r["stability_warning"], r["vpm_dob_robustly_stable"]) for r in rows}
    assert flagged == {("fig5b", 62.5, "", True), ("fig5b", 110.0, "", True), ("fig5e", 62.5, "", True),
                       ("fig5e", 110.0, "vpm+dob; fixed+dob", False)}


def _check_rows(rows, duration=None):
    """(a) each row's two rms_e and its ratio from simulate() on scenarios built from the row's columns."""
    for row in rows:
        sc, plain = _scenarios(row, duration)
        v = simulate(sc, "vpm+dob", estimator=row["estimator"]).metrics["rms_e"]
        f = simulate(plain, "fixed+dob").metrics["rms_e"]
        assert row["rms_e_vpm_dob"] == pytest.approx(v, rel=1e-12), row
        assert row["rms_e_fixed_dob"] == pytest.approx(f, rel=1e-12), row
        assert row["ratio"] == pytest.approx(v / f, rel=1e-12), row
        assert row["winner"] == ("vpm" if v / f < 1 else "fixed")


def test_verdict_rows_match_independent_simulations(verdict):
    _check_rows(verdict["rows"])


def _counted(rows):
    """The summary counted here, one case at a time, from the rows alone."""
    out = {}
    for case in dict.fromkeys(r["case"] for r in rows):
        rs = [r for r in rows if r["case"] == case]

        def differs(r, d):
            return [a for a in study.VERDICT_AXES if r[a] != d[a]]

        (d,) = [r for r in rs if not differs(r, study.VERDICT_DEFAULT)]
        one = {a: [r for r in rs if differs(r, d) == [a]] for a in study.VERDICT_AXES}
        ratios = [r["ratio"] for r in rs]
        out[case] = {
            "case": case, "default_ratio": d["ratio"], "default_winner": d["winner"], "configurations": len(rs),
            "vpm_wins": sum(r["ratio"] < 1 for r in rs), "fixed_wins": sum(r["ratio"] >= 1 for r in rs),
            "ratio_min": min(ratios), "ratio_median": statistics.median(ratios), "ratio_max": max(ratios),
            "holds_everywhere": len({r["winner"] for r in rs}) == 1,
            **{f"flips_{a}": "; ".join(str(r[a]) for r in one[a] if r["winner"] != d["winner"]) or "none"
               for a in study.VERDICT_AXES},
            "grid_flips": sum(r["winner"] != d["winner"] for r in rs),
            "stability_warnings": sum(r["stability_warning"] != "" for r in rs),
            "not_robustly_stable": sum(r["vpm_dob_robustly_stable"] is False for r in rs),
            "lost_tracking": sum(r["rms_e_vpm_dob"] > 0.14 or r["rms_e_fixed_dob"] > 0.14 for r in rs)}
    return out


def test_verdict_summary_follows_from_rows(verdict):
    """(b) the summary the study reports equals verdict_summary(rows) and the counts made here."""
    rows, summary = verdict["rows"], verdict["summary"]
    assert summary == study.verdict_summary(rows)
    counted = _counted(rows)
    assert [s["case"] for s in summary] == list(CASES)
    for s in summary:
        assert s == counted[s["case"]]
        assert s["vpm_wins"] + s["fixed_wins"] == s["configurations"] == 10


def test_verdict_summary_is_pure_on_synthetic_rows():
    """One flip per axis placed by hand; ties go to fixed+dob as in the fair comparison."""
    base = {"case": "x", **study.VERDICT_DEFAULT, "stability_warning": "", "vpm_dob_robustly_stable": True,
            "rms_e_vpm_dob": 1e-4, "rms_e_fixed_dob": 1e-4}
    rows = [{**base, "ratio": 1.0, "winner": "fixed"},
            {**base, "estimator": "rls", "ratio": 0.5, "winner": "vpm"},
            {**base, "estimator": "qp", "ratio": 2.0, "winner": "fixed", "rms_e_fixed_dob": 0.5},
            {**base, "q_d_cutoff_hz": 110.0, "ratio": 0.9, "winner": "vpm", "stability_warning": "fixed+dob",
             "vpm_dob_robustly_stable": False},
            {**base, "estimator": "rls", "noise_sigma": 1e-4, "ratio": 0.8, "winner": "vpm"}]
    (s,) = study.verdict_summary(rows)
    assert (s["default_winner"], s["vpm_wins"], s["fixed_wins"], s["grid_flips"]) == ("fixed", 3, 2, 3)
    assert (s["ratio_min"], s["ratio_median"], s["ratio_max"]) == (0.5, 0.9, 2.0)
    assert (s["flips_estimator"], s["flips_q_d_cutoff_hz"], s["flips_noise_sigma"], s["flips_qs_input"]) == \
        ("rls", "110.0", "", "")   # the noisy rls row changes two axes: no one-factor neighbour
    assert not s["holds_everywhere"]
    assert (s["stability_warnings"], s["not_robustly_stable"], s["lost_tracking"]) == (1, 1, 1)
    with pytest.raises(ValueError, match="default configuration"):
        study.verdict_summary(rows[1:])


def test_verdict_default_row_is_the_fair_comparison(verdict):
    """(c) at the default configuration the ratio is the fair comparison's "vpm+dob / fixed+dob", exactly."""
    res = study.run(replace(CONFIG, verdict="off"))
    fair = {r["case"]: r for r in study.fair_comparison(res["rows"], CASES)}
    for s in verdict["summary"]:
        assert s["default_ratio"] == fair[s["case"]]["vpm+dob / fixed+dob"]
        assert s["default_winner"] == fair[s["case"]]["better with the DOB"]
    d = next(r for r in verdict["rows"] if r["case"] == "fig5b" and r["estimator"] == "seek"
             and r["qs_input"] == "u" and r["inverse_order"] == "pre" and r["q_d_cutoff_hz"] == 62.5
             and r["noise_sigma"] == 0.0)
    assert d["rms_e_fixed_dob"] == fair["fig5b"]["fixed+dob"] and d["rms_e_vpm_dob"] == fair["fig5b"]["vpm+dob (seek)"]


def test_cli_study_paper_writes_the_verdict(tmp_path, monkeypatch):
    """``python -m toolbox study paper`` with a short Config (2 s, the full default grid) writes verdict.csv and
    verdict_summary.csv; the summary recomputed from verdict.csv as read back equals the written one."""
    from toolbox.cli import main as cli_main

    short = study.Config(cases=("fig5b",), estimators=("seek",), duration=2.0, ablation=False, verdict="full",
                         verdict_cases=("fig5b", "fig5d", "fig5c", "fig5d_caption"))
    monkeypatch.setattr(study, "main", functools.partial(study.main, config=short))
    assert cli_main(["study", "paper", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "verdict.csv") as fh:
        rows = list(csv.DictReader(fh))
    with open(tmp_path / "verdict_summary.csv") as fh:
        written = list(csv.DictReader(fh))
    assert list(rows[0]) == list(study.VERDICT_COLUMNS) and len(rows) == 3 * 144   # fig5d_caption = fig5c
    assert [{k: str(v) for k, v in s.items()} for s in study.verdict_summary(rows)] == written
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["verdict"]["aliases"] == {"fig5d_caption": "fig5c"} and man["config"]["verdict"] == "full"
    assert man["verdict"]["seek_settings"] == {f: getattr(paper.scenario("fig5b").estimator.seek, f)
                                               for f in man["verdict"]["seek_settings"]}
    assert man["config"]["verdict_grid"]["qp_window"] == 25
    hashes = {e["hash"] for e in man["scenarios"]}
    assert {r["scenario_hash"] for r in rows} <= hashes
    assert "# Verdict" in (tmp_path / "table.md").read_text()
    typed = [{**r, "q_d_cutoff_hz": float(r["q_d_cutoff_hz"]), "noise_sigma": float(r["noise_sigma"]),
              **{k: float(r[k]) for k in ("rms_e_vpm_dob", "rms_e_fixed_dob", "ratio")}} for r in rows]
    _check_rows(typed[::13], duration=2.0)   # 34 rows spread over the cases and every axis


def test_readme_verdict_summary_comes_from_the_code():
    """The verdict block (docs/verdict.md) is the summary of the paper study's full verdict grid (144 configurations on
    each Fig. 5 case, 40 s): recompute it and compare every cell (4 significant digits, as printed)."""
    header, shown = doc_table("docs/verdict.md", "verdict-table")
    assert header == list(study.VERDICT_README_COLUMNS)
    fresh = study.verdict_summary(study.verdict(study.Config(ablation=False))["rows"])
    assert set(shown) == {r["case"] for r in fresh}
    for r in fresh:
        for col in header:
            want, got = r[col], shown[r["case"]][col]
            if isinstance(want, float):
                assert float(got) == pytest.approx(want, rel=5e-4), (r["case"], col)
            else:
                assert got == str(want), (r["case"], col)


def test_a_failed_fixed_dob_invariance_runs_fixed_dob_per_configuration(monkeypatch):
    """The verdict submits its runs assuming fixed+dob does not depend on the QS input or the inverse order and
    checks that (on the first case) while the workers run; were the check to fail, fixed+dob runs per
    configuration, and every row's rms_e_fixed_dob is that configuration's own run."""
    grid = study.VerdictGrid(estimators=("seek",), qs_inputs=("u", "u_minus_ud"), inverse_orders=("pre",),
                             q_d_cutoffs_hz=(62.5,), noise_sigmas=(0.0,))
    config = study.Config(cases=("fig5b",), estimators=("seek",), ablation=False, duration=2.0,
                          verdict_cases=("fig5b",), verdict_grid=grid, workers=1)
    from toolbox.studies import paper_verdict

    real = paper_verdict._fixed_dob_invariance
    monkeypatch.setattr(paper_verdict, "_fixed_dob_invariance",
                        lambda *a: {**real(*a), "identical": False})
    v = study.verdict(config)
    assert v["runs"] == {"vpm+dob": 2, "fixed+dob": 2}
    for row in v["rows"]:
        values = {"duration": 2.0, "method.estimator": None}
        if row["qs_input"] != "u":
            values["method.qs_input"] = row["qs_input"]
        sc = paper.scenario("fig5b").with_values(values)
        assert row["rms_e_fixed_dob"] == simulate(sc, "fixed+dob").metrics["rms_e"]
