"""The seek's defaults come from the ``seek_tuning`` study (Algorithm 1, (18)-(20)): the table of docs/seek.md is
recomputed, the defaults equal its chosen row, and the study's procedure picks what it says it picks."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.parts.estimators import SeekSettings, run_numpy
from toolbox.studies import seek_tuning as st

from .readme_tables import doc_table

ROOT = Path(__file__).resolve().parent.parent
#: The page prints 4 significant digits.
README_RTOL = 5e-4


def _readme_rows() -> dict[str, dict[str, str]]:
    return doc_table("docs/seek.md", "seek-table")[1]


def _setting(row: dict[str, str]) -> dict:
    types = {f.name: f.type for f in dataclasses.fields(SeekSettings)}
    out = {}
    for k in st.FIRST_ROUND:
        if k == "seed":
            continue
        out[k] = row[k] if k == "update" else (int(row[k]) if types[k] == "int" else float(row[k]))
    return out


def test_seek_defaults_are_the_seek_tuning_choice():
    """The defaults of SeekSettings are the chosen row of the seek table (docs/seek.md) (itself from the study)."""
    chosen = _setting(_readme_rows()["chosen (default)"])
    defaults = dataclasses.asdict(SeekSettings())
    for k, v in chosen.items():
        assert defaults[k] == pytest.approx(v, rel=1e-12) if isinstance(v, float) else defaults[k] == v, k


def test_seek_tuning_chosen_row_recomputes_on_the_training_set():
    """The chosen row's training numbers (distance D from the closed form, tracking ratio T, mean evaluations,
    delta and xi_max stop shares) recomputed with the study's own evaluator over the 40 s training cases."""
    row = _readme_rows()["chosen (default)"]
    ev = st.Evaluator({c: st.training_scenario(c) for c in st.TRAINING})
    fresh = ev.evaluate(dict(_setting(row), seed=0), st.SEEDS)
    for col, key in (("training D", "score_distance"), ("training T", "tracking_ratio"),
                     ("mean evaluations", "mean_steps"), ("delta stops", "delta_stop_share"),
                     ("xi_max stops", "xi_stop_share")):
        assert float(row[col]) == pytest.approx(fresh[key], rel=README_RTOL, abs=1e-12), col


def test_default_delta_acts_and_xi_max_is_out_of_reach():
    """At the defaults delta ends the seek on some samples, while the increment bound cannot bind: the seek
    moves at most (N_max - 1) kappa per period, below xi_max (SeekSettings' docstring says so)."""
    s = SeekSettings()
    assert (s.n_max - 1) * s.kappa < s.xi_max
    res = simulate(paper.scenario("fig5b"), "vpm+dob", estimator="seek")
    assert res.signals["estimator_delta_stop"].mean() > 0
    assert res.signals["estimator_xi_stop"].max() == 0
    # a binding bound is seen: xi_max below kappa saturates the first step, which is evaluated and ends the seek
    tight = simulate(paper.scenario("fig5b").with_values({"estimator.seek.xi_max": 0.5 * s.kappa, "duration": 8.0}),
                     "vpm+dob", estimator="seek")
    hit = tight.signals["estimator_xi_stop"] > 0
    assert hit.mean() > 0.9
    assert np.all(tight.signals["estimator_steps"][hit] == 2)


def test_closed_form_on_the_same_samples_is_the_estimator_replayed():
    """The study's theta_cf is the closed-form estimator replayed on the seek loop's own (y_meas, phi)."""
    res = simulate(paper.scenario("fig5d").with_values({"duration": 10.0}), "vpm+dob", estimator="seek")
    sc = res.scenario
    replay = run_numpy("closed_form", sc.estimator, res.y_meas, res.phi, sc.method.bounds,
                       sc.estimator.guard_for(res.r))
    np.testing.assert_array_equal(st.closed_form_same_data(res), replay["theta_hat"])


def test_seek_tuning_study_short_follows_its_procedure(tmp_path):
    cfg = st.Config(training=("fig5b", "fig5e"), validation=("theta step 1 -> 1.25 at 12 s",), seeds=(0, 1),
                    duration=8.0, stage_a={"update": ("gradient_sign",), "n_max": (10, 20), "kappa": (3e-4, 1e-3)},
                    stage_b={"xi_max": (0.005, 0.05), "delta": (1e-9, 1e-6)}, stage_c={"m": (0, 7), "h": (0, 250)})
    res = st.main(tmp_path, cfg)
    for name in ("grid.csv", "validation.csv", "choice.json", "table.md", "manifest.json"):
        assert (tmp_path / name).is_file()
    grid = res["grid"]
    assert [r["stage"] for r in grid].count("A") == 4 and [r["stage"] for r in grid].count("C") == 4
    # each stage varies its axes around the previous stage's best, and the choice is the last stage's best
    cur = dict(st.FIRST_ROUND)
    for stage, axes in (("A", cfg.stage_a), ("B", cfg.stage_b), ("C", cfg.stage_c)):
        rows = [r for r in grid if r["stage"] == stage]
        for r in rows:
            assert all(r[k] == cur[k] for k in cur if k != "seed" and k not in axes), (stage, r)
        cur = st._setting(st._best(rows, cfg.step_budget, cur))
    assert cur == res["chosen"]
    # settings with random restarts ran with every seed, the others once
    for r in grid:
        assert r["seeds"] == (2 if r["m"] > 0 and r["h"] > 0 else 1)
    choice = json.loads((tmp_path / "choice.json").read_text())
    assert choice["chosen"] == res["chosen"] and choice["procedure"]["training"] == ["fig5b", "fig5e"]
    assert set(choice["validation_distance"]) == {"chosen", "first round", "least T"}
