"""The ``machines`` study (issue 19): its table recomputed from independent simulate() calls on a short run."""

from __future__ import annotations

import csv

import pytest

from toolbox import machines, simulate
from toolbox.studies import machines as study

CONFIG = study.Config(cases=("emps", "integrating_switch"), duration=8.0, ilc=False)


@pytest.fixture(scope="module")
def results():
    return study.run(CONFIG)


def test_machines_study_rows_equal_simulate(results):
    """Every method x identification the study lists, on both cases; a few rows recomputed here."""
    rows = {(r["case"], r["method"], r["estimator"], r["identification"]): r for r in results["rows"]}
    assert ("emps", "invdyn+dob", "", "") in rows and ("integrating_switch", "invdyn", "", "") not in rows
    for ident in ("level", "differenced", "bias"):
        assert ("emps", "vpm+dob", "rls", ident) in rows
    sc = machines.scenario("emps").with_values({"duration": 8.0})
    assert rows[("emps", "fixed+dob", "", "")]["rms_e"] == simulate(
        sc.with_values({"method.estimator": None}), "fixed+dob").metrics["rms_e"]
    bias = sc.with_values({"method.identification": "bias", "method.estimator": "rls",
                           "estimator.rls.forgetting": CONFIG.forgetting})
    got = simulate(bias, "vpm+dob", estimator="rls").metrics
    assert rows[("emps", "vpm+dob", "rls", "bias")]["rms_e"] == got["rms_e"]
    assert rows[("emps", "vpm+dob", "rls", "bias")]["at_bound_fraction"] == got["at_bound_fraction"]


def test_machines_study_writes_its_files(results, tmp_path):
    study.write(results, tmp_path, CONFIG)
    for name in ("table.csv", "table.md", "errors.png", "theta.png", "manifest.json"):
        assert (tmp_path / name).is_file(), name
    with open(tmp_path / "table.csv") as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == study.COLUMNS
