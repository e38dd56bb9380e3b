"""Learning on your own machine (issue 29, item 5): an EMPS with 20 % more mass, 50 % more viscous friction and the
Coulomb friction and offset the learner's linear model lacks, noise on y drawn afresh every trial, trial 0 with
u_ff = 0.  For the default law (the learner's [ilc]: inverse, Q at 100 Hz) and for bf with the terms the physics
has, the last of 8 trials leaves at most 5 % of trial 0's RMS e and at most 1/5 of what the model's own fixed
feedforward leaves on that machine (both RMS of r - y as measured, computed by separate runs)."""

from __future__ import annotations

import pytest

from toolbox.studies import learning

#: Issue 29's bounds (measured: inverse 0.17 % and 5.7 %, bf 0.27 % and 9.0 %).
TRIAL0_FRACTION, FIXED_FRACTION = 0.05, 0.2


@pytest.fixture(scope="module")
def results():
    return learning.run(learning.Config(models=("published",), laws=("inverse, Q 100 Hz",
                                                                    "bf (acc, vel, coulomb, const)")))


@pytest.mark.parametrize("law", ["inverse, Q 100 Hz", "bf (acc, vel, coulomb, const)"])
def test_the_last_trial_meets_the_bounds_on_a_machine_that_is_not_the_model(results, law):
    row = next(r for r in results["rows"] if r["law"] == law)
    assert row["rms_trial0"] == pytest.approx(row["rms_none"], rel=0.05)   # trial 0 is the machine without u_ff
    assert row["last_over_trial0"] <= TRIAL0_FRACTION and row["last_over_fixed"] <= FIXED_FRACTION, row
    assert row["condition_sup"] < 1.0


def test_the_study_writes_its_table(results, tmp_path):
    learning.write(results, tmp_path, learning.Config(models=("published",)))
    assert {p.name for p in tmp_path.iterdir()} >= {"table.csv", "table.md", "trials.png", "manifest.json"}
    assert "inverse, Q 100 Hz" in (tmp_path / "table.md").read_text()
