"""Fig. 3: the VPM feedforward F(z, theta) (21)-(22), the DOB (26)-(27), and the claims (24), (31)-(32)
and the paper's headline, each checked against an independent computation."""

from __future__ import annotations

import control
import numpy as np
import pytest

from toolbox import Scenario, paper, simulate, validate
from toolbox.core.filters import FilterSpec
from toolbox.errors import ModelError, ScenarioError, UnstableModelError
from toolbox.parts.dob import DisturbanceObserver

#: Exact inverse with the true theta: rounding only (measured 6.9e-13 of max|r| here).
EXACT_RTOL = 1e-10
#: Two exact computations of one LTI response (toolbox vs python-control).
LTI_RTOL = 1e-9


def _sc(name="fig5b", **values):
    return paper.scenario(name).with_values(values)


def test_dob_rejects_a_constant_input_disturbance_at_steady_state():
    """With u* = the total plant input ((27)), u_d -> -d and e -> 0; without the DOB e -> -d/kp."""
    sc = _sc(**{"plant.theta": {"kind": "constant", "value": 1.0}, "disturbance": {"kind": "constant", "value": 0.05},
                "method.estimator": None})
    late = sc.t > 30.0
    plain = simulate(sc, "fixed")
    dob = simulate(sc, "fixed+dob")
    # measured: rel 1.1e-6 from d/kp (the slow pole's tail after 30 s), 1.03e-9, u_d rel 2.2e-10
    assert np.max(np.abs(plain.e[late])) == pytest.approx(0.05 / paper.KP, rel=5e-6)
    assert np.max(np.abs(dob.e[late])) < 3e-9
    assert dob.u_d[-1] == pytest.approx(-0.05, rel=1e-9)  # sign: u_d is added, estimating -d


def test_eq24_constant_theta_oracle_is_exact_for_both_placements():
    """(24) assumes theta constant: with the true theta != 1 in F(z, theta) (``oracle_raw``: unfiltered) and
    no disturbance the error vanishes (for a constant theta both orders are exact, whichever side theta
    acts on)."""
    for acts in ("output", "input"):
        for order in ("pre", "post"):
            sc = _sc(**{"plant.theta": {"kind": "constant", "value": 1.25}, "plant.theta_acts_on": acts,
                        "method.inverse_order": order})
            res = simulate(sc, "oracle_raw")
            assert np.max(np.abs(res.e)) <= EXACT_RTOL * np.max(np.abs(res.r)), (acts, order)


def test_eq24_time_varying_theta_needs_the_matching_order_and_a_preview_on_the_output():
    """With a varying theta the cancellation of (24) needs F[r/theta] evaluated at the previewed sample when
    theta acts on the output (u_ff(k) feeds y(k+1) = theta(k+1) P[u](k+1)), and F[r]/theta(k) when it
    acts on the input.  Without the theta preview the output case keeps a residual of the order of
    the change of theta over one sample.  (``oracle_raw``: the true theta, unfiltered.)"""
    out_pre = simulate(_sc(**{"method.inverse_order": "pre"}), "oracle_raw")
    out_pre_preview = simulate(_sc(**{"method.inverse_order": "pre", "method.oracle_preview": 1}), "oracle_raw")
    in_post = simulate(_sc(**{"plant.theta_acts_on": "input", "method.inverse_order": "post"}), "oracle_raw")
    out_post = simulate(_sc(**{"method.inverse_order": "post"}), "oracle_raw")
    rmax = np.max(np.abs(out_pre.r))
    assert np.max(np.abs(out_pre_preview.e)) <= EXACT_RTOL * rmax
    assert np.max(np.abs(in_post.e)) <= EXACT_RTOL * rmax
    residual = np.max(np.abs(out_pre.e))
    dtheta = np.max(np.abs(np.diff(out_pre.theta_true)))  # 0.1 * Ts = 4e-4 per sample
    assert 1e-6 < residual < 10 * dtheta * rmax
    assert np.max(np.abs(out_post.e)) > 10 * residual  # the wrong order is much worse


def test_eq31_eq32_error_is_minus_H_DE_times_d():
    """(31)-(32): exact model (the oracle, constant theta), input disturbance, no DOB:
    e = -H_DE d with H_DE = Pv / (1 + Pv C), computed independently with python-control (``oracle_raw``: the
    true gain from the first sample; the filtered ``oracle`` would add Q's start-up from theta_m = 1)."""
    theta = 1.2
    sc = _sc(**{"plant.theta": {"kind": "constant", "value": theta},
                "disturbance": {"kind": "sine", "amplitude": 0.05, "omega": 7.0, "phase": 0.4},
                "duration": 10.0})
    res = simulate(sc, "oracle_raw")
    Pv = theta * sc.plant_tf
    H_DE = control.feedback(Pv, sc.controller_tf)
    e_ref = -control.forced_response(H_DE, T=res.t, U=res.d).outputs
    assert np.max(np.abs(res.e - e_ref)) <= LTI_RTOL * np.max(np.abs(e_ref))


def test_paper_headline_vpm_dob_beats_fixed_in_every_fig5_case():
    """Section V-B: the proposed method (vpm+dob, seek) has a lower RMS error than the traditional fixed
    feedforward in every Fig. 5 case.  Margin from the runs: the closest case is fig5c_caption
    (1.8e-3 against 2.3e-3), so vpm+dob <= 0.9 x fixed."""
    for case in ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e", "fig5c_caption", "fig5d_caption"):
        sc = paper.scenario(case)
        proposed = simulate(sc, "vpm+dob").metrics["rms_e"]
        traditional = simulate(sc, "fixed").metrics["rms_e"]
        assert proposed <= 0.9 * traditional, (case, proposed, traditional)


def test_fig4ab_identified_theta_follows_actual_in_the_vpm_dob_loop():
    for case in ("fig4a", "fig4b"):
        m = simulate(paper.scenario(case), "vpm+dob").metrics
        # the seek's quantisation: about kappa / sqrt(12) (measured 2.88e-4, 2.89e-4; docs/paper.md's 2.9e-4)
        assert m["rms_theta_error"] == pytest.approx(2.9e-4, rel=0.05), (case, m["rms_theta_error"])


def test_parallel_loop_with_dob_removes_the_constant_disturbance_bias_at_constant_theta():
    """The measurement behind the qs_input default (toolbox.parts.vpm): theta = 1 with the disturbance (43).
    With qs_input = u the estimate drifts with P[d]; the parallel loop of Fig. 2 with the DOB does not."""
    sc = paper.scenario("fig5c_caption")
    err = {qs: simulate(sc.with_values({"method.qs_input": qs}), "vpm+dob").metrics["rms_theta_error"]
           for qs in ("u", "parallel_loop")}
    assert err["u"] > 0.1             # measured 0.159
    assert err["parallel_loop"] < 5e-5  # measured 1.41e-5


def test_dob_on_a_plant_with_unstable_zeros_needs_an_approximate_inverse():
    P = control.tf([1.0, 1.5], [1.0, -1.5, 0.56], 0.01)  # zero at -1.5
    Qd = FilterSpec("butterworth", order=2, cutoff_hz=10.0).tf(0.01)
    with pytest.raises(UnstableModelError, match=r"DOB: .*zeros -1\.5 .*supply an approximate inverse"):
        DisturbanceObserver(model=P, q_d=Qd)
    # an approximate inverse (here: the zero reflected inside, the NPZ-ignore idea) is accepted
    approx = control.tf([1.0, -1.5, 0.56], [2.5, 0.0], 0.01)
    DisturbanceObserver(model=P, q_d=Qd, inverse=approx, inverse_delay=1)


def test_q_filters_butterworth_gives_eq44_and_bad_filters_are_refused():
    q = FilterSpec("butterworth", order=2, cutoff_hz=62.5).tf(paper.TS)
    np.testing.assert_allclose(q.num[0][0], paper.Q_NUM, atol=5e-5)
    np.testing.assert_allclose(q.den[0][0], paper.Q_DEN, atol=5e-5)
    sc = paper.scenario("fig5b")   # a filter's models are checked by the validation step, before any run
    with pytest.raises(ModelError, match=r"method.q_filter: DC gain Q\(1\) = 0.5"):
        validate(sc.with_values({"method.q_filter": {"num": [0.5], "den": [1.0]}}))
    with pytest.raises(ModelError, match=r"method.q_d_filter: .*unstable|method.q_d_filter: poles"):
        validate(sc.with_values({"method.q_d_filter": {"num": [-0.2], "den": [1.0, -1.2]}}))
    with pytest.raises(ModelError, match=r"cutoff_hz = 200.0 must be below the Nyquist"):
        validate(sc.with_values({"method.q_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": 200.0}}))
    with pytest.raises(ScenarioError, match=r"method.q_filter: unknown key 'cutoff'"):
        sc.with_values({"method.q_filter": {"kind": "butterworth", "order": 2, "cutoff": 20.0}})
    # a designed filter in the scenario runs
    res = simulate(sc.with_values({"duration": 2.0, "method.q_d_filter":
                                   {"kind": "butterworth", "order": 2, "cutoff_hz": 20.0}}), "vpm+dob")
    assert np.isfinite(res.metrics["rms_e"])


def test_q_on_u_ff_alternative_and_theta_m_starts_at_one():
    sc = _sc(duration=8.0)
    a = simulate(sc, "vpm")
    b = simulate(sc.with_values({"method.q_on": "u_ff"}), "vpm")
    assert a.theta_m[0] == pytest.approx(a.theta_hat[0] * paper.Q_NUM[0] / 1.0 + sum(paper.Q_NUM[1:]) -
                                         sum(paper.Q_DEN[1:]), abs=1e-12)  # measured 2e-16
    # measured 6.2e-4 over these 8 s, against 0.0127 for fixed feedforward alone
    assert np.isfinite(b.metrics["rms_e"]) and b.metrics["rms_e"] < 1.5e-3
    assert not np.allclose(a.u_ff, b.u_ff)


def test_actuator_limits_hold_and_the_dob_does_not_wind_up():
    """With |u| <= 20 the start-up demand of the inverse (~700) is cut; tracking recovers afterwards.
    (The seek is left out on purpose: its theta_hat moves in steps of kappa, which F = z^-1 P^-1 turns
    into a u_ff ringing of about 75 at the inverse's lightly damped mode near Nyquist, invisible in
    e but enough to keep a limit of 20 saturated: the paper study reports it.)"""
    sc = _sc(**{"actuator": {"limit": 20.0}, "method.estimator": "closed_form"})
    for m in ("fixed", "fixed+dob", "vpm+dob"):
        res = simulate(sc, m)
        assert np.max(np.abs(res.u)) <= 20.0 + 1e-12
        assert np.max(np.abs(res.u_cmd)) > 20.0  # the start-up demand of the inverse (~700) is cut
        # once the inverse's mode has decayed below the limit (~5 s) tracking recovers, through the slow
        # closed-loop pole of PD + integrator (s^2 + 12 s + 4: tau = 2.9 s): over t > 30 s the limited loop is
        # within 2.5x of the unlimited one on the same window (measured 1.00x, 1.09x, 2.15x), no windup
        late = res.t > 30.0
        unlimited = simulate(sc.with_values({"actuator": {}}), m).e[late]
        assert np.sqrt(np.mean(res.e[late] ** 2)) < 2.5 * np.sqrt(np.mean(unlimited ** 2)), m
    rate = simulate(_sc(**{"actuator": {"rate_limit": 5000.0}}), "fixed+dob")
    assert np.max(np.abs(np.diff(rate.u))) <= 5000.0 * paper.TS * (1 + 1e-12)
    with pytest.raises(ScenarioError, match=r"actuator.limit = -1.0"):
        _sc(**{"actuator": {"limit": -1.0}})


def test_vpm_needs_an_estimator():
    d = paper.scenario_dict("fig5b")
    del d["method"]["estimator"]
    sc = Scenario.from_dict(d)
    with pytest.raises(ScenarioError, match=r"vpm needs an estimator"):
        simulate(sc, "vpm")
    assert np.isfinite(simulate(sc, "vpm", estimator="closed_form").metrics["rms_e"])


def test_oracle_with_preview_and_the_dob_stays_exact():
    """The raw oracle with oracle_preview = d reads theta(k + d) for F (claim (24) under a varying theta), while
    the DOB's y(k) carries theta(k): the DOB gets the unpreviewed theta, and oracle_raw+dob stays exact
    (measured 1.0e-13; with the previewed theta in the DOB it was 4.75e-5)."""
    sc = paper.scenario("fig5b").with_values({"method.oracle_preview": 1, "method.estimator": None})
    r_max = float(np.max(np.abs(simulate(sc, "oracle_raw").r)))
    for m in ("oracle_raw", "oracle_raw+dob"):
        assert np.max(np.abs(simulate(sc, m).e)) <= 3e-12 * r_max, m  # measured 7.3e-13, 2.5e-13


def test_oracle_is_the_true_theta_clipped_and_filtered_by_q_a_reference_not_a_bound():
    """``oracle`` feeds theta_m = Q[clip(theta, lo, hi)], what a perfect estimator would give through the same
    Q; ``oracle_raw`` the raw theta.  Neither bounds what an estimator reaches: on Fig. 5(b) without the DOB Q's
    lag costs the oracle 8.11e-5 against the raw 4.75e-5, and on Fig. 5(e) (a wrong model after the switch)
    every estimator beats the oracle (the true theta is not the best gain for P' != theta P)."""
    from scipy.signal import lfilter, lfiltic

    sc = paper.scenario("fig5c").with_values({"method.estimator": None})
    res = simulate(sc, "oracle")
    b = sc.method.bounds
    clipped = np.clip(res.theta_true, b.lo, b.hi)
    num, den = paper.Q_NUM, paper.Q_DEN
    expected = lfilter(num, den, clipped, zi=lfiltic(num, den, [1.0, 1.0], [1.0, 1.0]))[0]  # Q at rest at 1
    np.testing.assert_allclose(res.theta_m, expected, rtol=0, atol=1e-12)
    raw = simulate(sc, "oracle_raw")
    np.testing.assert_array_equal(raw.theta_m, raw.theta_true)
    assert raw.theta_m.min() < b.lo - 0.1  # (42) leaves the bounds: theta down to 0.6
    # a reference, not a bound (numbers measured at 40 s; margins 2 % of each)
    b5 = paper.scenario("fig5b").with_values({"method.estimator": None})
    assert simulate(b5, "oracle").metrics["rms_e"] == pytest.approx(8.114e-5, rel=0.02)
    assert simulate(b5, "oracle_raw").metrics["rms_e"] == pytest.approx(4.753e-5, rel=0.02)
    e5 = paper.scenario("fig5e")
    oracle_e = simulate(e5.with_values({"method.estimator": None}), "oracle").metrics["rms_e"]
    assert oracle_e == pytest.approx(4.356e-2, rel=0.02)
    for est in ("closed_form", "qp", "seek"):
        assert simulate(e5, "vpm", estimator=est).metrics["rms_e"] < 0.5 * oracle_e, est


def test_oracle_needs_bounds_to_clip_to():
    d = paper.scenario_dict("fig5b")
    del d["method"]["estimator"], d["method"]["bounds"]
    sc = Scenario.from_dict(d)
    with pytest.raises(ScenarioError, match=r"'oracle': the oracle clips the true theta to \[method\] bounds .*"
                                            r"use 'oracle_raw'"):
        simulate(sc, "oracle")
    assert np.isfinite(simulate(sc, "oracle_raw").metrics["rms_e"])


def test_readme_control_effort_of_the_seek():
    """docs/paper.md, 'Control effort' (Fig. 5(b), after 10 s): the seek's kappa steps ring through the inverse's mode
    at -0.997, max|u_ff| 76 against 3.3 for the fixed inverse, RMS u_ff 11x and RMS u 12.9x; with |u| <= 20
    the seek's loop stays saturated (46 % of the samples after 10 s, RMS e 0.25 after 30 s) while the closed
    form and the QP track (1.0e-4).  Tolerances: the page's digits."""
    sc = _sc()
    v = simulate(sc, "vpm+dob", estimator="seek")
    f = simulate(sc.with_values({"method.estimator": None}), "fixed")
    late = v.t > 10.0

    def rms(x):
        return float(np.sqrt(np.mean(np.square(x))))

    assert np.max(np.abs(v.u_ff[late])) == pytest.approx(76, rel=0.01)
    assert np.max(np.abs(f.u_ff[late])) == pytest.approx(3.3, rel=0.02)
    assert rms(v.u_ff[late]) / rms(f.u_ff[late]) == pytest.approx(11, rel=0.05)
    assert rms(v.u[late]) / rms(f.u[late]) == pytest.approx(12.9, rel=0.005)
    limited = sc.with_values({"actuator": {"limit": 20.0}})
    seek = simulate(limited, "vpm+dob", estimator="seek")
    assert np.mean(np.abs(seek.u[late]) >= 20.0 - 1e-9) == pytest.approx(0.46, abs=0.01)
    assert rms(seek.e[seek.t > 30.0]) == pytest.approx(0.25, rel=0.02)
    for est in ("closed_form", "qp"):
        smooth = simulate(limited, "vpm+dob", estimator=est)
        assert rms(smooth.e[smooth.t > 30.0]) == pytest.approx(1.0e-4, rel=0.05), est


@pytest.mark.parametrize("case, method", [("fig5b", "fixed+dob"), ("fig5e", "vpm+dob"), ("fig5d", "fixed"),
                                          ("fig5c", "oracle+dob")])
def test_stability_check_poles_equal_control_interconnect(case, method):
    """The stability checks assemble the loop's state matrix by signal name (analysis.interconnected_a, ~0.1 ms)
    instead of control.interconnect (~10 ms, a numerical linearisation); every pole of the one is within 1e-9
    of a pole of the other, at matched and mismatched frozen gains, with P and with P'."""
    import control

    from toolbox.analysis import frequency as analysis

    sc = paper.scenario(case)
    loop = analysis.analysis_loop(sc, method)
    for theta, theta_m, switched in ((1.0, 1.0, False), (1.2, 0.8, True), (0.8, 1.2, False)):
        systems = analysis.loop_systems(loop, {"theta": theta, "theta_m": theta_m, "switched": switched})
        ours = analysis.closed_loop_poles(sc, method, theta, theta_m, switched, loop=loop)
        ref = control.interconnect(systems, inplist=["d_ext"], outlist=["e"], check_unused=False).poles()
        assert len(ours) == len(ref)
        assert max(np.min(np.abs(p - ref)) for p in ours) < 1e-9
        assert max(np.min(np.abs(p - ours)) for p in ref) < 1e-9


@pytest.mark.parametrize("method, estimator", [("vpm+dob", "seek"), ("vpm+dob", "rls"), ("fixed+dob", "seek"),
                                               ("oracle+dob", None), ("mvpm+dob", "closed_form")])
def test_the_simulation_loop_keys_the_dob_check_as_the_analysis_loop_does(method, estimator):
    """simulate() keys the frozen-point check by its own loop's LTI blocks (no second build): they must be the
    analysis loop's, or the cache would hold one design under two keys, or, worse, two designs under one."""
    from toolbox import build_loop
    from toolbox.analysis import frequency as analysis

    sc = paper.scenario("fig5e")
    keys = [[b.lti_key() for b in lp.blocks if b.lti_key() is not None]
            for lp in (build_loop(sc, method, estimator), analysis.analysis_loop(sc, method))]
    assert keys[0] == keys[1]
    assert analysis.unstable_frozen_points(sc, method, build_loop(sc, method, estimator)) == \
        analysis.unstable_frozen_points(paper.scenario("fig5e"), method)
