"""The robustness study (issue 31): its draws, the plant it makes of them, the Wilson interval, its rows against
the per-run path, its summary recomputed from its rows, the same rows on a Dask cluster."""

from __future__ import annotations

import csv
import json
import math
import os

import control
import numpy as np
import pytest

import toolbox
from toolbox.core.axes import scenario_values
from toolbox.studies import robustness as R


def test_wilson_interval_known_values():
    """Wilson's score interval, z = 1.96: 5 of 10 -> [0.2366, 0.7634]; 0 of 10 -> [0, 0.2775]; 10 of 10 ->
    [0.7225, 1] (textbook values, Newcombe 1998, to 4 digits)."""
    assert R.wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert R.wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert R.wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert all(math.isnan(x) for x in R.wilson(0, 0))


def test_draw_i_does_not_depend_on_the_number_of_draws():
    a, b = R.draws("fig5c", 50, seed=3), R.draws("fig5c", 7, seed=3)
    assert all(np.array_equal(a[k][:7], b[k]) for k in a)
    tail = R.draws("fig5c", 10, seed=3, start=40)
    assert all(np.array_equal(a[k][40:], tail[k]) for k in a)
    assert set(a["noise_sigma"]) <= {0.0, 1e-5, 1e-4}
    assert a["q_d_cutoff_hz"].min() >= 20 and a["q_d_cutoff_hz"].max() <= 110


def test_drawn_plant_has_the_drawn_gain_zero_and_pole():
    """The plant of a draw, read back through python-control: its zero, its slow pole, and its velocity gain
    lim_{z->1} (z - 1) P(z) as plant_gain times the nominal's (the study's choice, module docstring)."""
    sc = toolbox.load_scenario("fig5b")
    nom = R.nominal(sc)
    row = {"plant_gain": 1.15, "plant_zero": 0.93, "plant_pole": 0.9905, "theta_amplitude": 0.2,
           "theta_omega": 2.0, "noise_sigma": 1e-5, "q_d_cutoff_hz": 50.0}
    drawn = sc.with_values(scenario_values(R.draw_values(nom, row, 4)))
    P, P0 = drawn.plant_tf, sc.plant_tf
    z0 = control.zeros(P0)[0].real
    assert control.zeros(P)[0].real == pytest.approx(-1 + 0.93 * (1 + z0), rel=1e-12)
    assert sorted(control.poles(P).real)[0] == pytest.approx(0.9905, rel=1e-12)

    def kv(G):   # (z - 1) G(z) at z = 1, from the coefficients
        num, den = np.asarray(G.num[0][0], float), np.asarray(G.den[0][0], float)
        return np.polyval(num, 1.0) / np.polyval(np.polydiv(den, [1.0, -1.0])[0], 1.0)

    assert kv(P) / kv(P0) == pytest.approx(1.15, rel=1e-9)
    assert drawn.model_tf.num[0][0].tolist() == P0.num[0][0].tolist()   # the model stays the nominal
    assert drawn.noise.sigma == 1e-5 and drawn.noise.seed == 4
    with pytest.raises(toolbox.errors.ScenarioError, match="expected K"):
        R.nominal(sc.with_values({"plant.num": [1e-5, 1e-5, 1e-6]}))


def test_a_small_study_rows_and_summary(tmp_path):
    cfg = R.Config(cases=("fig5a", "fig5b"), draws=6, seed=1, estimator="closed_form", workers=1)
    res = R.run(cfg, tmp_path)
    R.write(res, tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "draws.csv")))
    assert len(rows) == 12 and [r["draw"] for r in rows[:6]] == [str(i) for i in range(6)]
    # each row's two rms_e against simulate() on the draw's own scenario
    for r in rows[:2] + rows[6:8]:
        sc = toolbox.load_scenario(r["case"])
        table = R.draws(r["case"], 1, seed=1, start=int(r["draw"]))
        draw = {k: float(v[0]) for k, v in table.items()}
        values = scenario_values(R.draw_values(R.nominal(sc), draw, int(r["draw"])))
        v = toolbox.simulate(sc.with_values({**values, "method.estimator": "closed_form"}), "vpm+dob").metrics
        f = toolbox.simulate(sc.with_values({**values, "method.estimator": None}), "fixed+dob").metrics
        assert float(r["rms_e_vpm_dob"]) == v["rms_e"] and float(r["rms_e_fixed_dob"]) == f["rms_e"]
        assert float(r["ratio"]) == v["rms_e"] / f["rms_e"]
    assert all(r["theta_amplitude"] == "nan" for r in rows[:6])   # fig5a's theta is a line: nothing drawn
    sc = toolbox.load_scenario("fig5b")   # the ratio where the draws start: the paper's own plant
    v = toolbox.simulate(sc.with_values({"method.estimator": "closed_form"}), "vpm+dob").metrics["rms_e"]
    f = toolbox.simulate(sc.with_values({"method.estimator": None}), "fixed+dob").metrics["rms_e"]
    assert res["summary"]["fig5b"]["nominal_ratio"] == v / f
    # the summary recomputed from the rows
    summary = json.loads((tmp_path / "summary.json").read_text())["summary"]
    for case in cfg.cases:
        ok = [r for r in rows if r["case"] == case and r["status"] == "ok"]
        wins = sum(float(r["ratio"]) < 1 for r in ok)
        assert summary[case]["ok"] == len(ok) and summary[case]["vpm_wins"] == wins
        assert summary[case]["wilson95"] == pytest.approx(list(R.wilson(wins, len(ok))), abs=0)
        assert summary[case]["ratio_quantiles"]["q50"] == pytest.approx(
            float(np.median([float(r["ratio"]) for r in ok])), rel=1e-12)
    again = R.summarize_dir(tmp_path, cfg, res["seconds"])   # the same summary from draws.csv
    assert json.dumps(again["summary"]) == json.dumps(res["summary"])
    text = (tmp_path / "table.md").read_text()
    assert "P(vpm+dob beats fixed+dob)" in text and "study robustness --draws 6 --seed 1" in text
    # the docs page's block, generated from this summary.json as from the full run's
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "studies"))
    import update_readme

    page = tmp_path / "robustness.md"
    page.write_text("<!-- robustness-table-closed_form:start -->\n<!-- robustness-table-closed_form:end -->\n")
    update_readme.robustness_block(tmp_path, page)
    body = page.read_text()
    assert text in body and "at commit" in body
    for case in cfg.cases:
        wins, ok = summary[case]["vpm_wins"], summary[case]["ok"]
        assert f"| {case} | 6 | {ok} |" in body and f"{wins / ok:.4g}" in body
    docs = (Path(__file__).resolve().parent.parent / "docs" / "robustness.md").read_text()
    assert "<!-- robustness-table-seek:start -->" in docs and "Wilson" in docs


def test_unstable_draws_are_counted_not_dropped(monkeypatch, tmp_path):
    """A draw whose loop is unstable is a row with status unstable and its message, counted in the summary."""
    real = R.draw_values

    def unstable(nom, row, index):
        out = real(nom, row, index)
        if index == 1:
            out["controller.kd"] = -40.0
        return out

    monkeypatch.setattr(R, "draw_values", unstable)
    res = R.run(R.Config(cases=("fig5b",), draws=3, estimator="closed_form", workers=1), progress=False)
    statuses = [r["status"] for r in res["rows"]]
    assert statuses == ["ok", "unstable", "ok"] and "Unstable" in res["rows"][1]["error"]
    assert res["summary"]["fig5b"]["unstable"] == 1 and res["summary"]["fig5b"]["ok"] == 2


def test_the_same_rows_on_a_dask_cluster():
    from dask.distributed import LocalCluster

    cfg = R.Config(cases=("fig5d",), draws=5, estimator="closed_form", workers=1)
    local = R.run(cfg, progress=False)["rows"]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        dask = R.run(R.Config(cases=("fig5d",), draws=5, estimator="closed_form", dask=cluster.scheduler_address),
                     progress=False)["rows"]
    key = lambda r: r["draw"]  # noqa: E731
    assert json.dumps(sorted(local, key=key)) == json.dumps(sorted(dask, key=key))


def test_bad_settings_are_refused_by_name():
    with pytest.raises(toolbox.errors.ScenarioError, match="draws = 0"):
        R.Config(draws=0)
    with pytest.raises(toolbox.errors.ScenarioError, match="case 'fig9'"):
        R.Config(cases=("fig9",))
    with pytest.raises(toolbox.errors.ToolboxError, match="magic"):
        R.Config(estimator="magic")
    with pytest.raises(toolbox.errors.ScenarioError, match="workers = 0"):
        R.Config(workers=0)
    with pytest.raises(toolbox.errors.ScenarioError, match="option 'bogus'"):
        R.main("/tmp/never", bogus=1)


def test_cli_passes_the_study_options_and_refuses_them_elsewhere(tmp_path, capsys, monkeypatch):
    from toolbox.cli import main

    # cli.main exports the loaded plugins to VPMFF_PLUGINS for its sweep workers: restored after this test, so
    # that later subprocesses do not load the plugins earlier tests registered here
    monkeypatch.setenv("VPMFF_PLUGINS", os.environ.get("VPMFF_PLUGINS", ""))

    assert main(["study", "paper", "--draws", "3", "--out", str(tmp_path / "p")]) == 2
    assert "--draws is not one of its options" in capsys.readouterr().err
    assert main(["study", "robustness", "--out", str(tmp_path / "r"), "--draws", "2", "--cases", "fig5b",
                 "--estimator", "closed_form", "--workers", "1"]) == 0
    assert "P(vpm+dob beats fixed+dob)" in (tmp_path / "r" / "table.md").read_text()
    summary = json.loads((tmp_path / "r" / "summary.json").read_text(), parse_constant=lambda c: 1 / 0)
    assert summary["config"]["draws"] == 2 and summary["config"]["cases"] == ["fig5b"]
