"""The paper's analytic claims about the loop of Fig. 1, each checked by two independent computations.

Tolerances have names and reasons (DESIGN.md, example 4).
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.analysis import fit_alternating_decay, pole_info
from toolbox.parts.feedforward import exact_inverse

#: Rolled CasADi loop vs python-control forced_response: both are exact realisations of one
#: LTI loop; they differ by rounding only (different state coordinates), ~1e-13 relative here.
LTI_MATCH_RTOL = 1e-9
#: Claim (5)/(7): exact model + preview inverse gives e = 0; rounding leaves ~1e-12 of max|r|.
EXACT_INVERSE_RTOL = 1e-8
#: Model mismatch of rule (41) must show: the fixed inverse leaves max|e| above this (measured 0.0215; was 1e-3).
MISMATCH_MIN_ERROR = 1e-2
#: Measured decay of the start-up mode vs the time constant of the inverse's pole: the envelope fit over 0-5 s
#: lands 1.36e-7 relative from the pole's tau (was 1e-3; 3x margin).
DECAY_RTOL = 4e-7


def _theta_one(name="fig5b", **extra):
    return paper.scenario(name).with_values({"plant.theta": {"kind": "constant", "value": 1.0}, **extra})


def test_eq1_rolled_loop_matches_python_control_forced_response():
    """theta = 1, no feedforward: y = PC/(1+PC) r (eq. (1) with u_ff = d = 0), via python-control."""
    sc = _theta_one()
    res = simulate(sc, "none")
    T = control.feedback(sc.plant_tf * sc.controller_tf, 1)
    ref = control.forced_response(T, T=res.t, U=res.r).outputs
    assert np.max(np.abs(res.y - ref)) <= LTI_MATCH_RTOL * np.max(np.abs(ref))
    # and the error signal is r - y
    np.testing.assert_array_equal(res.e, res.r - res.y)


def test_eq1_disturbance_path_matches_python_control():
    """theta = 1, constant input disturbance, no feedforward: e = -P/(1+PC) d (eq. (1)/(32))."""
    sc = _theta_one(**{"disturbance": {"kind": "sine", "amplitude": 0.05, "omega": 3.0}, "duration": 10.0})
    res = simulate(sc, "none")
    S = control.feedback(sc.plant_tf, sc.controller_tf)
    T = control.feedback(sc.plant_tf * sc.controller_tf, 1)
    y_ref = (control.forced_response(T, T=res.t, U=res.r).outputs
             + control.forced_response(S, T=res.t, U=res.d).outputs)
    assert np.max(np.abs(res.y - y_ref)) <= LTI_MATCH_RTOL * np.max(np.abs(y_ref))


def test_eq5_eq7_exact_preview_inverse_gives_zero_error():
    """Solution 2 (eqs. (6)-(7)): with the exact model and F = z^-d P^-1 driven by r(k+d), e(k) = 0 for
    every k >= 0 when r(0) = 0; the start-up transient lives in u_ff, not in e."""
    sc = _theta_one()
    res = simulate(sc, "fixed")
    assert res.r[0] == 0.0
    assert np.max(np.abs(res.e)) <= EXACT_INVERSE_RTOL * np.max(np.abs(res.r))
    # the feedback contributes nothing: the whole input is feedforward
    assert np.max(np.abs(res.u_fb)) <= EXACT_INVERSE_RTOL * np.max(np.abs(res.u))


def test_eq7_startup_transient_in_u_ff_and_its_decay():
    """The start-up peak of u_ff is r(d)/b_0 (first sample of z^-d P^-1 [r(k+d)]), and it decays through
    the lightly damped pole of P^-1 at the plant zero (z = -0.99724): measured time constant = pole's."""
    sc = _theta_one()
    res = simulate(sc, "fixed")
    num, den = paper.P_NUM, paper.P_DEN
    d = len(den) - len(num)
    assert res.u_ff[0] == pytest.approx(res.r[d] * den[0] / num[0], rel=1e-12)
    assert np.argmax(np.abs(res.u_ff)) == 0
    zero = np.roots(num)[0]
    info = pole_info(zero, sc.Ts)
    assert info["zeta"] < 1e-3  # lightly damped: the mode alternates sign for seconds
    fit = fit_alternating_decay(res.u_ff, sc.Ts, 0.0, 5.0)
    assert fit["tau"] == pytest.approx(info["tau"], rel=DECAY_RTOL)
    F, _ = exact_inverse(sc.plant_tf)
    assert np.min(np.abs(F.poles() - zero)) < 1e-9  # the inverse's pole is the plant's zero


def test_eq3_rule41_fixed_feedforward_shows_model_mismatch():
    """With theta varying by rule (41) the fixed model P no longer equals P1(z, theta), so the last term
    of (3) is not 1 and the fixed inverse leaves a visible error."""
    res = simulate(paper.scenario("fig5b"), "fixed")
    assert np.max(np.abs(res.e)) > MISMATCH_MIN_ERROR
    none = simulate(paper.scenario("fig5b"), "none")
    assert res.metrics["rms_e"] < none.metrics["rms_e"]  # still better than no feedforward


def test_constant_theta_acts_the_same_on_input_and_output():
    """For a constant theta, theta*P[u] = P[theta*u]: the two placements of theta coincide."""
    base = paper.scenario("fig5b").with_values({"plant.theta": {"kind": "constant", "value": 1.3},
                                                "duration": 5.0})
    out = simulate(base, "fixed")
    inp = simulate(base.with_values({"plant.theta_acts_on": "input"}), "fixed")
    assert np.max(np.abs(out.y - inp.y)) <= LTI_MATCH_RTOL * np.max(np.abs(out.y))
    # and with a varying theta they do differ
    v_out = simulate(paper.scenario("fig5b").with_values({"duration": 5.0}), "fixed")
    v_in = simulate(paper.scenario("fig5b").with_values({"duration": 5.0, "plant.theta_acts_on": "input"}), "fixed")
    assert np.max(np.abs(v_out.y - v_in.y)) > 1e-2  # was 1e-6; measured 0.0267
