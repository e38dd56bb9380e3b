"""Iterative learning control (toolbox.parts.ilc): convergence claims, the condition, divergence detection."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.errors import MethodError, ScenarioError
from toolbox.parts.ilc import ILCConvergenceError, ILCConvergenceWarning, ILCSettings, convergence_bound
from toolbox.run.trials import run_trials

#: one-trial convergence of the exact model-inverse ILC: rounding only (2.6e-13 measured)
ONE_TRIAL_RTOL = 1e-8
#: Prose numbers of docs/paper.md with 2 (3) significant digits: half a unit of the last digit is at most 5 % (0.5 %) of
#: the value
README_2SIG_RTOL = 0.05
README_3SIG_RTOL = 5e-3


def _sc(**values):
    return paper.scenario("fig5b").with_values({"method.estimator": None, **values})


def test_model_inverse_ilc_converges_in_one_trial_with_the_exact_model():
    """L = T^-1 = P^-1 + C with preview, Q = 1, exact model: e_2(k) = 0 for k >= d (d = 1)."""
    sc = _sc(**{"plant.theta": {"kind": "constant", "value": 1.0}, "ilc": {"q_filter": "none"}})
    res = run_trials(sc, "ilc:inverse", trials=2)
    assert res.bound["sup"] < 1e-9 and res.bound["holds"]
    e2 = res.trials[1].e
    assert np.max(np.abs(e2[1:])) <= ONE_TRIAL_RTOL * np.max(np.abs(res.trials[0].e))


def test_ptype_meeting_the_condition_decreases_the_error_every_trial():
    sc = _sc()
    s = ILCSettings(law="ptype")
    b = convergence_bound(sc, s)
    assert b["holds"] and b["sup"] < 1.0
    res = run_trials(sc, "ilc:ptype", trials=8)
    norms = np.array([m["norm_e"] for m in res.metrics])
    assert np.all(np.diff(norms) < 0), norms
    assert not res.diverged


def test_a_one_step_shift_cannot_meet_the_condition():
    """The paper's loop lags about 109 degrees at 5 rad/s: L = gamma z^1 violates sup |Q (1 - L T)| < 1."""
    b = convergence_bound(_sc(), ILCSettings(law="ptype", lead=1))
    assert not b["holds"]


def test_violated_condition_warns_or_raises_and_divergence_is_reported():
    sc = _sc(**{"ilc": {"gamma": 3.0}})  # |1 - 3 L T| = 2 with L = T^-1: built to diverge
    with pytest.warns(ILCConvergenceWarning) as rec:
        res = run_trials(sc, "ilc:inverse", trials=10)
    msgs = [str(w.message) for w in rec]
    assert any("sup |Q (1 - L T)| = 2" in m for m in msgs) and any("diverging, stopped" in m for m in msgs)
    assert res.diverged
    assert len(res.metrics) < 10  # stopped
    assert res.metrics[-1]["norm_e"] > 10 * res.metrics[0]["norm_e"]
    with pytest.raises(ILCConvergenceError, match="monotonic convergence is not guaranteed"):
        run_trials(sc.with_values({"ilc.on_violation": "error"}), "ilc:inverse")


def test_ilc_on_top_of_fixed_feedforward_learns_the_model_mismatch():
    sc = _sc()
    res = run_trials(sc, "fixed+ilc:inverse", trials=4)
    assert res.rms_e[0] == pytest.approx(simulate(sc, "fixed").metrics["rms_e"], rel=1e-12)  # trial 1: no learning
    assert res.rms_e[-1] < 5e-3 * res.rms_e[0]  # was 0.01; measured 2.1e-3 (2.54e-5 against 1.20e-2)


def test_norm_optimal_ilc_as_a_qp_on_the_lifted_system():
    sc = _sc(duration=1.2, **{"plant.theta": {"kind": "constant", "value": 1.15},
                              "ilc": {"law": "norm_optimal", "u_max": 30.0}})
    res = run_trials(sc, "ilc", trials=4)
    norms = np.array([m["norm_e"] for m in res.metrics])
    assert np.all(np.diff(norms) <= 1e-12)  # monotone: the previous input is feasible
    assert norms[-1] < 0.06 * norms[0]  # was 0.5; measured 0.029
    assert np.max(np.abs(res.u_ilc)) <= 30.0 + 1e-6
    with pytest.raises(Exception, match=r"exceeds ilc.max_samples"):
        run_trials(_sc(**{"ilc": {"law": "norm_optimal"}}), "ilc", trials=2)


def test_trials_can_change_theta_and_the_reference():
    """Non-repetitive trials: what ILC learned for one theta rule is wrong for the next."""
    sc = _sc()
    vals = [{"plant.theta.phase": float(p)} for p in (0.0, 2.0, 4.0, 1.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ILCConvergenceWarning)
        res = run_trials(sc, "fixed+ilc:inverse", trials=4, trial_values=vals)
    rep = run_trials(sc, "fixed+ilc:inverse", trials=4)
    assert res.rms_e[-1] > 300 * rep.rms_e[-1]  # was 10; measured 930
    assert res.trials[1].theta_true[100] != res.trials[0].theta_true[100]


def test_ilc_method_names_and_per_trial_metrics(tmp_path):
    r = simulate(_sc(duration=8.0), "fixed+ilc:ptype")
    assert r.method.name == "fixed+ilc:ptype" and len(r.trials) == 10
    assert [t["trial"] for t in r.trials] == list(range(1, 11))
    with pytest.raises(MethodError, match="unknown ILC law"):
        simulate(_sc(), "ilc:magic")
    with pytest.raises(ScenarioError, match=r"ilc.law = 'magic'"):
        _sc(**{"ilc": {"law": "magic"}})
    p = subprocess.run([sys.executable, "-m", "toolbox", "run", "fig5b", "--methods", "fixed,fixed+ilc", "--out",
                        str(tmp_path), "--no-plot"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())["methods"]
    assert len(m["fixed+ilc"]["trials"]) == 10 and "trials" not in m["fixed"]
    assert m["fixed+ilc"]["rms_e"] < m["fixed"]["rms_e"]


def test_model_inverse_ilc_with_zpetc_where_the_plant_has_an_unstable_zero():
    """Issue 6: L = T^-1 realised with the ZPETC inverse where P has unstable zeros.  ILC from zero with the
    scenario's ZPETC and Q = none cuts the error by orders of magnitude in one trial; ``fixed:zpetc+ilc`` on a
    scenario whose own inverse is the exact one (refused on this plant) learns with the method's ZPETC."""
    from toolbox.run.trials import run_trials
    from toolbox.studies import unstable_zero as uz

    sc = uz.scenario(uz.Config(duration=4.0), "theta = 1").with_values(
        {"method.estimator": None, "ilc": {"q_filter": "none", "trials": 2}})
    rms = [t["rms_e"] for t in run_trials(sc, "ilc:inverse").metrics]
    assert rms[1] < 2e-3 * rms[0]  # was 1e-2; measured 7.0e-4 (1.20e-4 against 0.172)
    exact = sc.with_values({"method.inverse": "exact"})
    rms = [t["rms_e"] for t in run_trials(exact, "fixed:zpetc+ilc").metrics]
    assert rms[1] <= rms[0]


def test_readme_ilc_headline_numbers():
    """docs/paper.md, 'What the runs show', the ILC bullet, recomputed with the ilc study's own code (ilc.run, 10 trials
    of 40 s as the study; its Fig. 5(b) case and the five non-repetitive tasks on Fig. 5(b)), each number to
    the digits printed."""
    from dataclasses import replace

    from toolbox.parts.ilc import convergence_bound
    from toolbox.studies import ilc as study

    res = study.run(study.Config(cases=("fig5b",)))
    assert study.Config().trials == 10
    rep = res["repetitive"]["fig5b"]
    # model-inverse ILC on top of the fixed feedforward: down to 2.5e-5 (2.6e-5 at trial 3), 7x below vpm+dob (1.8e-4)
    fixed_ilc, vpm_dob = rep["fixed+ilc:inverse"], rep["vpm+dob"]
    assert fixed_ilc[-1] == pytest.approx(2.5e-5, rel=README_2SIG_RTOL)
    assert fixed_ilc[2] == pytest.approx(2.6e-5, rel=README_2SIG_RTOL)
    assert vpm_dob[-1] == pytest.approx(1.8e-4, rel=README_2SIG_RTOL)
    assert round(vpm_dob[-1] / fixed_ilc[-1]) == 7
    # ILC from zero stalls at 0.0115 (trials 2-10 within 1 % of each other: measured 0.6 %)
    assert rep["ilc:inverse"][-1] == pytest.approx(0.0115, rel=README_3SIG_RTOL)
    assert max(rep["ilc:inverse"][1:]) < 1.01 * min(rep["ilc:inverse"][1:])
    # P-type with lead: sup |Q (1 - L T)| = 0.988, only reaches 0.074
    sc = paper.scenario("fig5b").with_values({"method.estimator": None})
    assert convergence_bound(sc, replace(sc.ilc, law="ptype"))["sup"] == pytest.approx(0.988, rel=README_3SIG_RTOL)
    assert rep["ilc:ptype"][-1] == pytest.approx(0.074, rel=README_2SIG_RTOL)
    # the reference frequency cycling 1, 2, 0.5 rad/s: fixed+ilc ends at 0.017, ILC from zero at 0.23, vpm+dob
    # stays between 1.7e-4 and 1.9e-4, fixed+dob between 1.1e-4 and 3.1e-4
    freq = res["nonrepetitive"]["reference frequency"]
    assert [v["reference.omega"] for v in freq["_values"][:3]] == [1.0, 2.0, 0.5]
    assert freq["fixed+ilc:inverse"][-1] == pytest.approx(0.017, rel=README_2SIG_RTOL)
    assert freq["ilc:inverse"][-1] == pytest.approx(0.23, rel=README_2SIG_RTOL)
    for m, lo, hi in (("vpm+dob", 1.7e-4, 1.9e-4), ("fixed+dob", 1.1e-4, 3.1e-4)):
        assert min(freq[m]) == pytest.approx(lo, rel=README_2SIG_RTOL), m
        assert max(freq[m]) == pytest.approx(hi, rel=README_2SIG_RTOL), m
    # a random phase of theta per trial: fixed+ilc ends worse than fixed alone (0.022 vs 0.012)
    phase = res["nonrepetitive"]["theta random phase"]
    fixed_alone = simulate(sc, "fixed").metrics["rms_e"]
    assert phase["fixed+ilc:inverse"][-1] == pytest.approx(0.022, rel=README_2SIG_RTOL)
    assert fixed_alone == pytest.approx(0.012, rel=README_2SIG_RTOL)
    assert phase["fixed+ilc:inverse"][-1] > fixed_alone
