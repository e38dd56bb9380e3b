"""Basis-function feedforward (issue 20, part 1): the kind ``bf`` on a plant whose inverse is exactly a combination
of the basis, against the exact inverse (``fixed``)."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.basis import BF_TERMS, basis_matrix
from toolbox.errors import ScenarioKeyError, ScenarioTypeError
from toolbox.scenario import Scenario
from toolbox.signals import reference_signal

TS, B = 0.004, 2.0


def _stencil_plant(values: dict | None = None) -> Scenario:
    """P(z) = Ts^2 / (z^2 + (b Ts - 2) z + 1 - b Ts): z^-2 P^-1 is acc + b vel exactly (toolbox.basis)."""
    d = paper.scenario_dict("fig5b")
    d.update({"name": "stencil_plant", "duration": 8.0})
    d["plant"] = {"num": [TS ** 2], "den": [1.0, B * TS - 2.0, 1.0 - B * TS],
                  "theta": {"kind": "constant", "value": 1.0}}
    d["controller"] = {"kind": "pd", "kp": 20.0, "kd": 2.0}
    d["method"] = {"feedforward": "fixed"}
    sc = Scenario.from_dict(d)
    return sc.with_values(values) if values else sc


def test_the_basis_stencils_are_the_exact_finite_differences():
    """Each psi against the differences computed here from a cubic, where the third difference is exact."""
    t = np.arange(20) * TS
    r = 1.0 + 2.0 * t + 3.0 * t ** 2 + 4.0 * t ** 3
    psi = basis_matrix(r, 16, TS, ("vel", "acc", "jerk", "snap", "const"))
    np.testing.assert_allclose(psi[:, 0], (r[1:17] - r[:16]) / TS)
    np.testing.assert_allclose(psi[:, 1], (r[2:18] - 2 * r[1:17] + r[:16]) / TS ** 2, rtol=1e-9)
    np.testing.assert_allclose(psi[:, 2], 24.0, rtol=1e-6)           # the cubic's third derivative
    np.testing.assert_allclose(psi[:, 3], 0.0, atol=1e-2)            # and its fourth
    assert BF_TERMS["snap"] == 4


def test_bf_from_the_model_is_the_exact_inverse_on_a_stencil_plant():
    """Fitted to the model's inverse, theta_ff is [1, b], and bf's u_ff is the exact inverse's from k = 2 on (to 1e-9
    of its peak).  At k = 0, 1 they differ, measured: the exact inverse's filter starts from a history of zeros, so
    it gives the kick that puts a plant at rest onto a reference already moving (u_ff(0) = 700 on the sine (38));
    the stencil reads r(0), r(1) and assumes the plant on the reference (2.8).  bf then carries a start-up error
    that the loop removes slowly (max |e| 0.18 in the first second, 8e-5 after 4 s, against fixed's 6e-3)."""
    sc = _stencil_plant()
    fixed = simulate(sc, "fixed")
    bf = simulate(sc, "bf")
    ff = next(b for b in bf.loop.blocks if b.name == "feedforward")
    np.testing.assert_allclose(ff.theta, [1.0, B], rtol=1e-9)
    np.testing.assert_allclose(bf.u_ff[2:], fixed.u_ff[2:], rtol=0, atol=1e-9 * np.max(np.abs(bf.u_ff)))
    assert abs(bf.u_ff[0]) < 0.01 * abs(fixed.u_ff[0])
    assert np.max(np.abs(bf.e[:250])) > 10 * np.max(np.abs(fixed.e[:250]))
    given = simulate(sc.with_values({"bf": {"terms": ["acc", "vel"], "theta": [1.0, B]}}), "bf")
    np.testing.assert_allclose(given.e, bf.e, rtol=0, atol=1e-9 * max(np.max(np.abs(bf.e)), 1e-12))


def test_bf_fitted_on_one_reference_carries_over_to_another():
    """theta_ff fitted on the sine of (38) and given to an s-curve move: the same feedforward as the exact inverse on
    the move from k = 2 on (the basis holds the plant's inverse, not the reference), with no refit."""
    sc = _stencil_plant()
    theta = next(b for b in simulate(sc, "bf").loop.blocks if b.name == "feedforward").theta
    move = sc.with_values({"reference": {"kind": "scurve", "distance": 0.5, "v_max": 1.0, "a_max": 5.0,
                                         "j_max": 100.0, "dwell": 0.5},
                           "bf": {"terms": ["acc", "vel"], "theta": [float(v) for v in theta]}})
    bf, fixed = simulate(move, "bf"), simulate(move, "fixed")
    np.testing.assert_allclose(bf.u_ff[2:], fixed.u_ff[2:], rtol=0, atol=1e-9 * np.max(np.abs(fixed.u_ff)))


def test_bf_with_the_dob_and_on_the_paper_plant():
    """bf and bf+dob on the paper's plant (36), not a stencil plant: its inverse has a pole at the zero -0.99724
    that rings, the fit of acc and vel to it is an approximation, and the run measures it: rms_e 0.048 (bf) and
    0.052 (bf+dob) against 0.18 with no feedforward and 0.0127 with the exact inverse.  The DOB does not help: an
    imperfect feedforward is no input disturbance to it (y = P u still holds)."""
    sc = paper.scenario("fig5b").with_values({"duration": 8.0})
    none = simulate(sc, "none").metrics["rms_e"]
    assert simulate(sc, "bf").metrics["rms_e"] < 0.5 * none
    assert simulate(sc, "bf+dob").metrics["rms_e"] < 0.5 * none
    r = reference_signal(sc.reference, sc.N, 2, sc.Ts)
    assert basis_matrix(r, sc.N, sc.Ts, ("acc", "vel")).shape == (sc.N, 2)


@pytest.mark.parametrize("table, error, match", [
    ({"terms": ["acc", "position"]}, ScenarioKeyError, "unknown term 'position'"),
    ({"terms": []}, ScenarioKeyError, r"bf.terms = \[\]"),
    ({"terms": ["acc", "acc"]}, ScenarioKeyError, "repeated"),
    ({"terms": ["acc", "vel"], "theta": [1.0]}, ScenarioTypeError, "1 values for 2 terms"),
    ({"terms": "acc"}, ScenarioTypeError, "expected a list of term names"),
])
def test_bad_bf_tables_are_refused_by_name(table, error, match):
    with pytest.raises(error, match=match):
        paper.scenario("fig5b").with_values({"bf": table})
