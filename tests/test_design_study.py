"""The `design` study (issue 10, item 5: a study, a notebook and claims as tests for design by optimisation).

The AD-vs-FD claim on the toolbox itself is tests/test_design.py; these test what the study writes: its
files, its gradient table, and its reported optimum against the constraint recomputed independently.
"""

from __future__ import annotations

import csv
import json
import tomllib
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from toolbox import paper
from toolbox.analysis import closed_loop_poles
from toolbox.studies import STUDIES
from toolbox.studies import design as study

ROOT = Path(__file__).resolve().parent.parent
FILES = ("gradient.csv", "table.csv", "parameters.csv", "stability.csv", "line.csv", "outer.csv", "table.md",
         "design.json", "design.png", "manifest.json")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    res = study.main(out, study.Config.quick())
    return out, res


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_design_study_is_registered_and_its_spec_is_the_shipped_example():
    assert STUDIES["design"] is study
    with open(ROOT / "studies" / "designs" / "q_d_fixed_dob.toml", "rb") as fh:
        assert tomllib.load(fh) == study.SPEC


def test_design_study_quick_writes_its_files_with_the_configuration_beside_them(quick):
    out, _ = quick
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    man = json.loads((out / "manifest.json").read_text())
    assert man["study"] == "design"
    assert man["config"] == json.loads(json.dumps(asdict(study.Config.quick()), default=list))
    assert man["spec"] == study.spec(study.Config.quick()) and man["spec"]["values"]["duration"] == 8.0
    assert {"fig5a", "fig5b", "fig5d", "fig5e"} <= {e["name"] for e in man["scenarios"]}
    md = (out / "table.md").read_text()
    assert "(a) AD gradient" in md and "(b) IPOPT" in md and "(c) Derivative-free" in md


def test_issue10_item5_study_gradient_table_ad_matches_central_fd_to_1e_5(quick):
    """Every judged component (|g_i| > 1e-8 ||g||) of the written gradient table: |FD - AD| <= 1e-5 |AD|,
    recomputed from its AD and FD columns; at least two judged components per loop."""
    out, _ = quick
    rows = _rows(out / "gradient.csv")
    assert {r["case"] for r in rows} == set(study.GRADIENT_CASES)
    for case in study.GRADIENT_CASES:
        mine = [r for r in rows if r["case"] == case]
        g = np.array([float(r["ad"]) for r in mine])
        judged = [r for r in mine if abs(float(r["ad"])) > study.RELEVANT * np.linalg.norm(g)]
        assert {r["component"] for r in judged} == {r["component"] for r in mine if r["checked"] == "yes"}
        assert len(judged) >= 2, case
        for r in judged:
            ad, fd = float(r["ad"]), float(r["fd"])
            assert abs(fd - ad) <= 1e-5 * abs(ad), (case, r["component"], ad, fd)


def test_issue10_item5_study_optimum_is_in_the_box_lowers_the_training_cost_and_meets_the_radius(quick):
    """The reported optimum, recomputed independently: inside the box, training RMS error lower, and the
    largest closed-loop pole radius over theta in the bounds (toolbox.analysis on a finer theta grid than
    the optimiser's) within the spec's radius on the constrained scenario."""
    out, _ = quick
    res = json.loads((out / "design.json").read_text())
    spec = study.spec(study.Config.quick())
    names, x = res["parameters"], np.array(res["optimum"])
    for n, v in zip(names, x):
        lo, hi = spec["box"][n]
        assert lo <= v <= hi, (n, v)
    assert all(a < b for a, b in zip(res["train_after"], res["train_before"]))
    from toolbox.design import apply_design

    sc = apply_design(paper.scenario(spec["train"][0]).with_values(spec["values"]), names, x)
    b = sc.method.bounds
    worst = max(float(np.max(np.abs(closed_loop_poles(sc, spec["method"], theta=float(t), theta_m=1.0))))
                for t in np.linspace(b.lo, b.hi, 25))
    assert worst <= spec["radius"] + 1e-9
    assert worst == pytest.approx(res["max_pole_radius_after_fine_grid"], abs=1e-6)


def test_design_study_costs_are_the_simulators_rms_and_the_outer_grid_picks_its_minimum(quick):
    out, res = quick
    for r in _rows(out / "table.csv"):
        assert float(r["rms_e_after"]) == pytest.approx(float(r["rms_e_after_by_simulate"]), rel=1e-9)
    assert {r["role"] for r in _rows(out / "table.csv")} == {"train", "test (held out)"}
    rows = res["outer"]["rows"]
    assert len(rows) == 4 and res["outer"]["best"]["mean_rms_e"] == min(r["mean_rms_e"] for r in rows)
    line = _rows(out / "line.csv")
    assert float(line[0]["t"]) == 0.0 and float(line[-1]["t"]) == 1.0
