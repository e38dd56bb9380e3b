"""The ``basis_ff`` study (issue 20): its rows recomputed from independent simulate() / run_trials() calls on a short
configuration, a refused method kept as a row, and the files it writes."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import pytest

from toolbox import simulate
from toolbox.run.trials import run_trials
from toolbox.studies import basis_ff as study

from .readme_tables import doc_table

CONFIG = study.Config(plants=("paper",), trials=3, paper_duration=2.0, workers=1,
                      choices=(("bf[adapt=rls]", "bf.forgetting", (0.999, 1.0)),
                               ("bf+ilc:bf", "bf.terms", ("main", "+jerk"))))


@pytest.fixture(scope="module")
def results():
    return study.run(CONFIG)


def _rows(results, method, task):
    return sorted((r for r in results["rows"] if r["method"] == method and r["task"] == task),
                  key=lambda r: r["trial"])


def test_every_method_and_task_has_a_row_per_trial(results):
    for task in CONFIG.tasks:
        for method in study.METHODS:
            rows = _rows(results, method, task)
            assert [r["trial"] for r in rows] == [1, 2, 3], (task, method)
            assert all(r["status"].startswith("ok") and math.isfinite(r["rms_e"]) for r in rows), (task, method)


def test_basis_ff_rows_equal_independent_runs(results):
    """The learning methods over the non-repetitive task, recomputed: ILC with basis functions by run_trials with the
    task's values, and the online RLS trial by trial with theta_ff carried from the previous trial's end."""
    sc = study.plant_scenario("paper", CONFIG).with_values({"method.estimator": None})
    values = study.task_values("paper", "non-repetitive", CONFIG)
    assert [v["reference"]["kind"] for v in values] == ["sine", "sine", "scurve"]
    ilc = run_trials(sc, "bf+dob+ilc:bf", trials=3, trial_values=values)
    assert [r["rms_e"] for r in _rows(results, "bf+dob+ilc:bf", "non-repetitive")] == list(ilc.rms_e)
    theta, expected = None, []
    for v in values:
        vals = {**v, "bf.adapt": "rls", "bf.forgetting": CONFIG.forgetting, **({"bf.theta": theta} if theta else {})}
        res = simulate(sc.with_values(vals), "bf")
        theta = [float(res[f"theta_ff_{t}"][-1]) for t in sc.bf.terms]
        expected.append(res.metrics["rms_e"])
    assert [r["rms_e"] for r in _rows(results, "bf[adapt=rls]", "non-repetitive")] == expected
    fixed = simulate(sc.with_values(values[2]), "fixed+dob").metrics
    row = _rows(results, "fixed+dob", "non-repetitive")[2]
    assert (row["rms_e"], row["max_abs_u"], row["reference"]) == (fixed["rms_e"], fixed["max_abs_u"], "scurve")


def test_a_setting_the_issue_does_not_fix_is_rerun_and_ranked(results):
    """choices.csv: the RLS at lambda = 1 recomputed here; the main setting's rows are the main table's; the jerk
    term on the paper's sines is refused (collinear with vel) and says so; the rank counts the methods below it."""
    sc = study.plant_scenario("paper", CONFIG).with_values({"method.estimator": None})
    values = study.task_values("paper", "non-repetitive", CONFIG)
    theta, expected = None, []
    for v in values:
        vals = {**v, "bf.adapt": "rls", "bf.forgetting": 1.0, **({"bf.theta": theta} if theta else {})}
        res = simulate(sc.with_values(vals), "bf")
        theta = [float(res[f"theta_ff_{t}"][-1]) for t in sc.bf.terms]
        expected.append(res.metrics["rms_e"])
    got = sorted((r for r in results["choices"] if r["value"] == "1.0"), key=lambda r: r["trial"])
    assert [r["rms_e"] for r in got] == expected
    main = [r for r in results["choices"] if r["value"] == "0.999"]
    assert [r["rms_e"] for r in main] == [r["rms_e"] for r in _rows(results, "bf[adapt=rls]", "non-repetitive")]
    summary = {(r["setting"], r["value"]): r for r in study.choice_summary(results, CONFIG)}
    assert "BasisConditionError" in summary[("bf.terms", "acc vel jerk")]["status"]
    assert summary[("bf.terms", "acc vel jerk")]["rank"] == ""
    row = summary[("bf.forgetting", "1.0")]
    others = [study._settled(_rows(results, m, "non-repetitive")) for m in CONFIG.methods if m != "bf[adapt=rls]"]
    assert row["rank"] == 1 + sum(x < row["mean_rms_e_trials_2_on"] for x in others)


def test_a_refused_method_is_a_row_that_says_why():
    """The lifted norm-optimal QP on the EMPS (N = 10,000 > ilc.max_samples): refused by name, the run goes on."""
    cfg = study.Config(plants=("emps",), tasks=("repetitive",), methods=("fixed+ilc:norm_optimal", "fixed"),
                       trials=1, workers=1, choices=())
    rows = study.run(cfg)["rows"]
    assert "max_samples" in rows[0]["status"] and math.isnan(rows[0]["rms_e"])
    assert rows[1]["status"] == "ok" and rows[1]["rms_e"] > 0


def test_basis_ff_study_writes_its_files(results, tmp_path):
    study.write(results, tmp_path, CONFIG)
    for name in ("table.csv", "table.md", "trials.png", "manifest.json", "choices.csv"):
        assert (tmp_path / name).is_file(), name
    with open(tmp_path / "table.csv") as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == study.COLUMNS
    assert {"plant", "task", "trial", "method", "rms_e", "max_abs_e", "max_abs_u"} <= set(header)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["config"]["seed"] == 0 and "paper/non-repetitive" in manifest["task_values"]


def test_basis_ff_is_listed_by_the_command_line():
    """``python -m toolbox list`` names the study (``study basis_ff --out DIR`` runs it)."""
    out = subprocess.run([sys.executable, "-m", "toolbox", "list"], capture_output=True, text=True, check=True)
    assert "basis_ff" in out.stdout


def test_readme_basis_ff_table_comes_from_the_code():
    """The basis_ff block (docs/guide/basis_ff.md): the paper plant's columns recomputed at the study's default
    configuration (the EMPS columns take 10,000-sample runs and are left to the study itself)."""
    header, table = doc_table("docs/guide/basis_ff.md", "basis-ff-table")
    cfg = study.Config(plants=("paper",), workers=1, choices=())
    fresh = study.readme_rows(study.run(cfg)["rows"])
    cols = [c for c in header if c.startswith("paper ")]
    assert len(cols) == 3
    for row in fresh:
        for c in cols:
            assert table[row["method"]][c] == row[c], (row["method"], c)
