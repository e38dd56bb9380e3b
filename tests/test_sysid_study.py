"""Study ``sysid`` (issue 28, item 6), at one seed: the EMPS's M and F_v from a closed-loop multisine riding on a
constant-velocity move, and the control consequence of the identified model on fig5b and on the ``emps`` move.

The truths are the published parameters and the scenario's own linear model, computed apart from the estimates;
the bounds are the issue's.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from toolbox.assembly.validate import validate
from toolbox.errors import ScenarioKeyError, UnstableModelError
from toolbox.studies import sysid

#: Issue 28: M within 2 %, F_v within 5 % (measured over seeds 0-2: 0.05 %, 1.5 %).
M_RTOL, FV_RTOL = 0.02, 0.05
#: Issue 28: RMS e with the identified [model] at most 10 % worse than with the true linear model (measured at
#: seed 0: fig5b 1.000 / 0.999, emps 0.996 / 0.980 for fixed+dob / vpm+dob; worst of seeds 0-2: 1.076).
CONTROL_RATIO = 1.10


@pytest.fixture(scope="module")
def results():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the emps DOB's StabilityWarning at a frozen corner of its bounds
        return sysid.run(sysid.Config(cases=("paper", "emps", "emps_standstill"), seeds=(0,)))


def test_the_emps_mass_and_viscous_friction_are_recovered_from_the_ride(results):
    row = next(r for r in results["rows"] if r["case"] == "emps")
    assert abs(row["M"] / sysid.EMPS_MASS - 1) < M_RTOL and abs(row["F_v"] / sysid.EMPS_VISCOUS - 1) < FV_RTOL
    assert row["min_velocity"] > 0   # the axis never reverses: Coulomb friction stayed a constant
    assert row["stable"] and row["model_median"] < 0.01


def test_at_standstill_the_friction_flips_and_the_same_fit_is_far_off(results):
    """The contrast that says why the ride: the sign friction is not linear at a reversal."""
    row = next(r for r in results["rows"] if r["case"] == "emps_standstill")
    assert abs(row["F_v"] / sysid.EMPS_VISCOUS - 1) > 1.0 and row["frf_median"] > 0.1


@pytest.mark.parametrize("case, scenario, inverse", [("paper", "fig5b", "exact"), ("emps", "emps", "zpetc")])
def test_the_identified_model_controls_within_ten_percent_of_the_true_one(results, case, scenario, inverse):
    rows = [r for r in results["control"] if r["case"] == case and r["inverse"] == inverse and r["qs_input"] == "u"]
    assert {r["method"] for r in rows} == set(sysid.CONTROL_METHODS) and all(r["scenario"] == scenario for r in rows)
    for r in rows:
        assert r["note"] == "" and r["ratio"] <= CONTROL_RATIO, r


def test_a_refused_model_is_a_row_with_its_reason_and_the_other_inverse_still_runs():
    """A model whose sampling zero came out at -1.029: the exact inverse refuses it (the row says why), ZPETC
    runs it."""
    item = {"row": {"case": "paper", "seed": 7}, "model": {"num": [7.97e-6, 8.2e-6], "den": [1.0, -1.992, 0.992]}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows, _ = sysid.control_runs([item], sysid.CASE_SPECS)
    exact = [r for r in rows if r["inverse"] == "exact"]
    assert exact and all(r["ratio"] == "" and "zeros -1.02886 lie on or outside" in r["note"] for r in exact)
    assert all(isinstance(r["ratio"], float) and r["note"] == "" for r in rows if r["inverse"] == "zpetc")


def test_the_study_writes_its_tables_and_manifest(results, tmp_path):
    sysid.write(results, tmp_path, sysid.Config(cases=("paper", "emps", "emps_standstill"), seeds=(0,)))
    text = (tmp_path / "table.md").read_text()
    assert "| emps |" in text and "## Control with the identified model" in text
    assert {p.name for p in tmp_path.iterdir()} >= {"table.csv", "table.md", "control.csv", "frf.png",
                                                     "manifest.json"}
    models = __import__("json").loads((tmp_path / "manifest.json").read_text())["models"]
    assert len(models) == 3 and all(np.all(np.isfinite(m["num"])) for m in models)


# ------------------------------------------------------------------------------------------ validation before runs
def test_validation_refuses_an_exact_inverse_of_a_model_with_a_zero_outside_before_any_run():
    from toolbox import paper

    sc = paper.scenario("fig5b").with_values({"model": {"num": [7.97e-6, 8.2e-6], "den": [1.0, -1.992, 0.992]}})
    with pytest.raises(UnstableModelError, match=r"model: zeros -1.02886 lie on or outside the unit circle"):
        validate(sc, ["fixed+dob"])
    validate(sc, ["none"])   # no inverse: nothing to refuse
    validate(sc.with_values({"method.inverse": "zpetc"}), ["fixed+dob"])


def test_validation_refuses_a_parallel_loop_qs_with_a_cascade_before_any_run():
    from toolbox import machines

    sc = machines.scenario("emps").with_values({"method.qs_input": "parallel_loop"})
    with pytest.raises(ScenarioKeyError, match=r"parallel_loop' copies a one-degree-of-freedom controller; the "
                                               r"scenario's is 'cascade'"):
        validate(sc, ["fixed+dob"])   # the scenario's estimator observes: its QS would be built


def test_a_manifest_records_the_checkouts_commit():
    """Every study's manifest.json names the commit it ran at (it named none after the run/ subpackage moved the
    module one folder down)."""
    import subprocess
    from pathlib import Path

    import toolbox
    from toolbox.run.output import manifest

    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists() or Path(toolbox.__file__).resolve().parents[1] != root:
        pytest.skip("the toolbox imported is not this checkout's")
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    assert manifest([])["git_commit"].removesuffix("-dirty") == head
