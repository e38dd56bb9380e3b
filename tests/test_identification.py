"""theta identification beyond y = theta P[u] (issue 19): ``[method] identification``.

``differenced``: the regression delta y = theta delta phi cancels what is constant over a sample (an output
offset) and a persistent plant offset that no gain describes (the numerator change of an integrating plant
under the difference-equation switch); with theta itself varying as fast as phi it adds a bias of its own
(delta theta phi / delta phi), measured below.  ``bias``: theta is fitted together with an output offset, a
force offset (P[1]) and Coulomb friction (P[sign(v_hat)]) by RLS, which removes the input-side offsets too.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from toolbox import build_loop, paper, simulate
from toolbox.errors import ScenarioKeyError
from toolbox.scenario import Scenario

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests import plugin_example  # noqa: E402,F401  (registers the offset_plant kind: y = theta P[u] + b)


def _integrating_servo(identification: str) -> Scenario:
    """The ZOH of 10 / (s (0.05 s + 1)) at Ts = 4 ms whose numerator is scaled by 1.2 at 6 s (the difference-
    equation switch: the plant then carries a persistent offset no gain describes); theta = 1, so the true gain
    after the switch is 1.2."""
    d = paper.scenario_dict("fig5b")
    d.update({"name": "integrating_switch", "duration": 20.0})
    d["plant"] = {"continuous": {"num": [10.0], "den": [0.05, 1.0, 0.0]}, "discretize": "zoh",
                  "theta": {"kind": "constant", "value": 1.0},
                  "switch": {"at": 6.0, "continuous": {"num": [12.0], "den": [0.05, 1.0, 0.0]}}}
    d["controller"] = {"kind": "pd", "kp": 20.0, "kd": 0.5}
    d["method"] = {"feedforward": "fixed", "inverse": "zpetc", "estimator": "rls", "bounds": [0.8, 1.4],
                   "identification": identification}
    return Scenario.from_dict(d)


def test_differenced_identification_tracks_the_numerator_change_of_an_integrating_plant():
    """After the switch the true gain is 1.2: over the last 2 s the differenced RLS estimate is within 1e-3 of it
    (RMS) and never sits at a bound, where the level estimate swings by the offset the switch leaves (1.13 to
    1.27)."""
    level = simulate(_integrating_servo("level"), "vpm+dob", estimator="rls")
    diff = simulate(_integrating_servo("differenced"), "vpm+dob", estimator="rls")
    end = slice(-500, None)   # the last 2 s

    def rms_off(res):
        return float(np.sqrt(np.mean((res.theta_hat[end] - 1.2) ** 2)))

    assert rms_off(diff) < 1e-3
    assert diff.metrics["at_bound_fraction"] == 0.0
    assert rms_off(level) > 0.03
    # and the loop tracks better for it (rms_e 8.2e-5 against 3.4e-4), though fixed+dob (8.7e-6) does better still
    assert diff.metrics["rms_e"] < 0.5 * level.metrics["rms_e"]


@pytest.mark.parametrize("estimator", ["closed_form", "rls", "qp", "seek"])
def test_differenced_identification_removes_a_constant_output_offset(estimator):
    """y = theta P[u] + b with theta = 1.1 constant and b = 0.05: every estimator's differenced theta_hat stays
    within 2 % of 1.1 on 95 % of the samples after 2 s, where the level regression is off by more than 10 % on
    some."""
    base = paper.scenario("fig5b").with_values({"plant.kind": "offset_plant", "plant.params": {"offset": 0.05},
                                                "plant.theta": {"kind": "constant", "value": 1.1},
                                                "duration": 20.0})
    runs = {ident: simulate(base.with_values({"method.identification": ident}), "vpm+dob", estimator=estimator)
            for ident in ("level", "differenced")}
    after = slice(500, None)
    err = {k: np.abs(r.theta_hat[after] - 1.1) for k, r in runs.items()}
    assert np.percentile(err["differenced"], 95) < 0.02 * 1.1
    assert np.max(err["level"]) > 0.1 * 1.1


def test_differencing_is_biased_when_theta_varies_as_fast_as_phi():
    """The limit, measured: on Fig. 5(b) (theta a sine at the reference's frequency) delta y = theta(k) delta phi +
    delta theta phi(k-1), so the differenced estimate carries delta theta phi / delta phi, of the order of the
    theta swing itself; with an output offset it halves the error of the level estimate (0.053 against 0.114
    RMS with RLS) but does not remove it."""
    sc = paper.scenario("fig5b").with_values({"plant.kind": "offset_plant", "plant.params": {"offset": 0.05},
                                              "duration": 20.0})
    level = simulate(sc, "vpm+dob", estimator="rls").metrics["rms_theta_error"]
    diff = simulate(sc.with_values({"method.identification": "differenced"}), "vpm+dob",
                    estimator="rls").metrics["rms_theta_error"]
    assert diff < 0.7 * level and diff > 0.02


def test_identification_is_a_structure_and_is_validated():
    a = build_loop(paper.scenario("fig5b"), "vpm+dob", "closed_form")
    b = build_loop(paper.scenario("fig5b").with_values({"method.identification": "differenced"}), "vpm+dob",
                   "closed_form")
    assert a.key != b.key and "estimator.y_prev" in b.state_index
    with pytest.raises(ScenarioKeyError, match=r"method.identification = 'levels'"):
        paper.scenario("fig5b").with_values({"method.identification": "levels"})
    # the default is not written, so the hashes of earlier scenarios (and verdict.csv's column) stay
    assert "identification" not in paper.scenario("fig5b").to_toml()


def _bias(sc: Scenario, identification: str = "bias", forgetting: float = 0.995, estimator: str = "rls"):
    """RLS at lambda 0.995, or the QP on weighted normal equations with the same memory (window 200)."""
    return sc.with_values({"method.identification": identification, "method.estimator": estimator,
                           "estimator.rls.forgetting": forgetting,
                           "estimator.qp.window": int(round(1 / (1 - forgetting)))})


CONSTANT_THETA = {"plant.theta": {"kind": "constant", "value": 1.1}, "duration": 20.0}


@pytest.mark.parametrize("estimator", ["rls", "qp"])
@pytest.mark.parametrize("case, values", [
    ("output offset", {"plant.kind": "offset_plant", "plant.params": {"offset": 0.05}}),
    ("force offset", {"disturbance": {"kind": "constant", "value": 0.01}}),
])
def test_bias_identification_removes_offsets_at_constant_theta(case, values, estimator):
    """``identification = "bias"`` fits y = theta phi + b + c_f P[1] + c_c P[sign(v_hat)] by RLS (lambda 0.995):
    with theta = 1.1 and a constant output offset, or a constant force at the plant input (d = 0.01, whose
    response through the integrating plant is a ramp), theta_hat is within 1e-3 of 1.1 on 95 % of the samples
    after 2 s and at a bound on at most the first samples, where the level regression is off by more than 4 %
    on 5 % of them (measured, RLS: p95 7e-6 and 1.2e-5 against 0.054 and 0.085; the QP: 2e-6)."""
    sc = paper.scenario("fig5b").with_values({**values, **CONSTANT_THETA})
    after = slice(500, None)
    bias = simulate(_bias(sc, estimator=estimator), "vpm+dob", estimator=estimator)
    level = simulate(_bias(sc, "level"), "vpm+dob", estimator="rls")
    assert np.percentile(np.abs(bias.theta_hat[after] - 1.1), 95) < 1e-3
    assert bias.metrics["at_bound_fraction"] <= 1e-3
    assert np.percentile(np.abs(level.theta_hat[after] - 1.1), 95) > 0.04


@pytest.mark.parametrize("estimator", ["rls", "qp"])
def test_bias_identification_survives_coulomb_friction_on_the_emps(estimator):
    """On the EMPS (sign friction and the offset, theta = 1) the level estimate sits at a bound for 45 % of the
    run; with the bias terms under 1 % (RLS: never) and its RMS error falls from 0.31 to 0.033 (RLS) or 0.044
    (the QP), and vpm+dob then tracks within 1.5x of fixed+dob (1.5e-7 and 2.1e-7 m rms against 1.5e-7; the
    DOB carries the rest)."""
    from toolbox import machines

    sc = machines.scenario("emps")
    level = simulate(_bias(sc, "level"), "vpm+dob", estimator="rls")
    bias = simulate(_bias(sc, estimator=estimator), "vpm+dob", estimator=estimator)
    assert level.metrics["at_bound_fraction"] > 0.3
    assert bias.metrics["at_bound_fraction"] < 0.01 and bias.metrics["rms_theta_error"] < 0.05
    assert bias.metrics["rms_e"] < 1.5 * simulate(sc, "fixed+dob").metrics["rms_e"]


def test_bias_identification_is_validated():
    sc = paper.scenario("fig5b")
    with pytest.raises(ScenarioKeyError, match=r"estimator = 'seek' does not run it; the estimators that do: qp, rls"):
        sc.with_values({"method.identification": "bias"})
    with pytest.raises(ScenarioKeyError, match=r"method.bias_terms\[\] = 'viscous'"):
        sc.with_values({"method.bias_terms": ["output", "viscous"]})
    only = _bias(sc).with_values({"method.bias_terms": ["output"]})
    loop = build_loop(only, "vpm+dob", "rls")
    assert loop.state_index["estimator.cov"].stop - loop.state_index["estimator.cov"].start == 4


def test_the_dob_check_of_a_bias_scenario_builds_its_analysis_loop():
    """The frozen-point check builds the vpm loop with an estimator that can run the scenario's identification
    (the closed form cannot run the bias mode): a first check, with nothing cached, succeeds."""
    from toolbox.analysis import frequency as analysis

    analysis._DOB_CHECKED.clear()
    sc = _bias(paper.scenario("fig5b").with_values({"duration": 2.0, "method.q_d_filter": {
        "kind": "butterworth", "order": 2, "cutoff_hz": 40.0}}))
    assert analysis.unstable_frozen_points(sc, "vpm+dob") == []
    simulate(sc, "vpm+dob", estimator="rls")
