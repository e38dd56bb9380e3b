"""Runtime guards, invariants, determinism and the long run (issue: reliability)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toolbox import paper, simulate
from toolbox.errors import SimulationError, StabilityWarning


def test_a_non_finite_signal_stops_the_run_naming_the_sample_and_signal():
    sc = paper.scenario("fig5b").with_values({
        "plant.den": [1.0, -2.5, 1.5], "plant.allow_unstable": True, "controller.kp": 0.0, "controller.kd": 0.0,
        "controller.allow_unstable_loop": True, "method.estimator": None})
    with pytest.raises(SimulationError, match=r"signal '\w+' became (inf|-inf|nan) at sample k = \d+ \(t = [\d.]+ s\)"):
        simulate(sc, "fixed")


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lo=st.floats(0.3, 1.3), width=st.floats(0.05, 1.0), amp=st.floats(0.0, 0.8), omega=st.floats(0.1, 20.0),
       est=st.sampled_from(["seek", "closed_form", "qp", "rls"]), sigma=st.sampled_from([0.0, 1e-4]),
       dist=st.sampled_from([0.0, 0.02]))
def test_theta_hat_always_stays_inside_the_bounds(lo, width, amp, omega, est, sigma, dist):
    sc = paper.scenario("fig5b").with_values({
        "duration": 2.0, "method.bounds": [lo, lo + width],
        "plant.theta": {"kind": "sine", "offset": 1.0, "amplitude": amp, "omega": omega},
        "noise": {"sigma": sigma, "seed": 3}, "disturbance": {"kind": "constant", "value": dist}})
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)
        res = simulate(sc, "vpm+dob", estimator=est)
    assert np.all(res.theta_hat >= lo) and np.all(res.theta_hat <= lo + width)
    assert np.all(np.isfinite(res.e))


def test_phi_near_zero_holds_theta():
    """At the zero crossings of the output (|phi| < guard) every estimator holds theta(k-1)."""
    sc = paper.scenario("fig5b")
    for est in ("seek", "closed_form", "qp", "rls"):
        res = simulate(sc, "vpm+dob", estimator=est)
        guard = sc.estimator.guard_for(res.r)
        small = np.flatnonzero(np.abs(res.phi) < guard)
        small = small[small > 0]
        assert small.size > 0
        np.testing.assert_array_equal(res.theta_hat[small], res.theta_hat[small - 1])
        assert np.all(res.estimator_steps[small] == 0)


def test_same_scenario_and_seed_give_bit_identical_metrics():
    sc = paper.scenario("fig5d").with_values({"noise": {"sigma": 1e-5, "seed": 11},
                                              "estimator": {"seek": {"h": 50, "seed": 5}}})
    a, b = simulate(sc, "vpm+dob").metrics, simulate(sc, "vpm+dob").metrics
    assert a == b
    c = simulate(sc.with_values({"noise.seed": 12}), "vpm+dob").metrics
    assert c["rms_e"] != a["rms_e"]  # the seed matters


#: Prose numbers (docs/guide/validation.md), 2 (3, 4) significant digits: half a unit of the last digit is at most
#: 5 % (0.5 %, 0.05 %) of the value
README_2SIG_RTOL = 0.05
README_3SIG_RTOL = 5e-3
README_4SIG_RTOL = 5e-4
#: no drift of the RMS error between the second and the last 10^5 samples: measured 2.4e-3 relative apart
#: (was 0.05; 4x margin, room for a seek decision that rounds the other way on another platform)
LONG_RUN_E_DRIFT_RTOL = 1e-2
#: the same for the RMS theta error: measured 1.2e-4 relative apart (was 0.05)
LONG_RUN_THETA_DRIFT_RTOL = 1e-3


@pytest.mark.slow
def test_long_run_of_a_million_samples():
    """10^6 samples of fig5b (4000 s) with vpm+dob and the seek, by the long_run study's own code (long_run.run):
    no NaN, theta within the bounds, the error bounded, and no drift of the metrics between the second and the
    last 10^5 samples; and fig5d extended per qs_input: phi = P[u] drifts from y / theta without bound, u_minus_ud
    and parallel_loop stay bounded.  The numbers are docs/guide/validation.md's (Long run), to the digits
    printed."""
    from toolbox.studies import long_run

    res = long_run.run(long_run.Config())
    inv = res["invariants"]
    assert inv["samples"] == 1_000_000
    assert inv["non_finite"] == 0 and inv["theta_outside_bounds"] == 0  # e and u finite; theta in [0.8, 1.4]
    # max |e|: was < 0.01, measured 8.844e-4 with the seek_tuning defaults (the page: 8.8e-4; 7.1e-4 with m = 7)
    assert inv["max_abs_e"] == pytest.approx(8.8e-4, rel=README_2SIG_RTOL)
    rf, rl = inv["rms_e_second_window"], inv["rms_e_last_window"]  # the first window holds the start-up
    assert rf == pytest.approx(1.776e-4, rel=README_4SIG_RTOL) and rl == pytest.approx(1.771e-4, rel=README_4SIG_RTOL)
    assert rl == pytest.approx(rf, rel=LONG_RUN_E_DRIFT_RTOL)
    tf, tl = inv["rms_theta_error_second_window"], inv["rms_theta_error_last_window"]
    assert tl == pytest.approx(tf, rel=LONG_RUN_THETA_DRIFT_RTOL)
    # under (43): max |y / theta - phi| per 10^5 samples, 1.95 -> 19.5 with qs_input = "u" (RMS e 0.014 over
    # 4000 s); u_minus_ud (0.030) and parallel_loop (0.18) bounded, read in the last 10^5 samples
    d = res["phi_drift"]
    gap = d["u"]["max_abs_gap_per_window"]
    assert len(gap) == 10 and np.all(np.diff(gap) > 0) and not d["u"]["bounded"]
    assert gap[0] == pytest.approx(1.95, rel=README_3SIG_RTOL) and gap[-1] == pytest.approx(19.5, rel=README_3SIG_RTOL)
    assert d["u"]["rms_e"] == pytest.approx(0.014, rel=README_2SIG_RTOL)
    for qs, shown in (("u_minus_ud", 0.030), ("parallel_loop", 0.18)):
        assert d[qs]["bounded"], qs
        assert d[qs]["max_abs_gap_per_window"][-1] == pytest.approx(shown, rel=README_2SIG_RTOL), qs


@st.composite
def _loops(draw):
    n = draw(st.integers(1, 3))
    poles = [draw(st.floats(-0.9, 0.99)) for _ in range(n)]
    m = draw(st.integers(0, n - 1))
    zeros = [draw(st.floats(-0.9, 0.9)) for _ in range(m)]
    num = list(draw(st.floats(0.05, 2.0)) * (np.poly(zeros) if m else np.array([1.0])))
    # gains are 0 or at least 1e-6: python-control's transfer-function arithmetic drops coefficients near 1e-16
    # (the randomized pass found kp = 6e-16, where forced_response gives exactly 0 and the loop 1e-16)
    kp = draw(st.one_of(st.just(0.0), st.floats(1e-6, 1.0)))
    kd = draw(st.one_of(st.just(0.0), st.floats(1e-6, 0.2)))
    return num, list(np.poly(poles)), kp, kd


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_loops(), st.floats(0.5, 1.5))
def test_random_lti_loops_match_python_control(loop, theta):
    """Random stable plants and PD controllers, frozen theta, no feedforward: the rolled loop equals
    python-control's forced_response of theta P C / (1 + theta P C)."""
    import control
    from hypothesis import assume

    from toolbox import Scenario

    num, den, kp, kd = loop
    Ts = 0.01
    P = control.tf(num, den, Ts)
    C = control.tf([kp + kd / Ts, -kd / Ts], [1.0, 0.0], Ts)
    T = control.feedback(theta * P * C, 1)
    assume(np.max(np.abs(T.poles()), initial=0.0) < 0.995)
    # the nominal loop (theta = 1) must be stable too, or the scenario is refused (tested elsewhere)
    assume(np.max(np.abs(control.feedback(P * C, 1).poles()), initial=0.0) < 1.0)
    sc = Scenario.from_dict({"Ts": Ts, "duration": 3.0, "plant": {"num": num, "den": den,
                                                                    "theta": {"kind": "constant", "value": theta}},
                             "reference": {"kind": "multisine", "amplitudes": [1.0, 0.3], "omegas": [2.0, 9.0]},
                             "controller": {"kind": "pd", "kp": kp, "kd": kd}})
    res = simulate(sc, "none")
    ref = control.forced_response(T, T=res.t, U=res.r).outputs
    assert np.max(np.abs(res.y - ref)) <= 1e-9 * max(np.max(np.abs(ref)), 1e-12)


def test_a_loop_unstable_inside_the_bounds_warns_naming_theta_and_the_pole():
    """Issue 9 item 2, without the DOB: a PD that is stable at theta = 1 but not at theta = 1.4 (the top
    of the bounds) gives a StabilityWarning at validation naming that theta and the pole, checked here
    against the pole python-control finds at theta = 1.4 (the frozen loop 1 + theta P C)."""
    import control

    from toolbox import Scenario, validate

    d = paper.scenario_dict("fig5b")
    d["controller"] = {"kind": "pd", "kp": 145.0, "kd": 362.5}
    with pytest.warns(StabilityWarning, match=r"unstable at theta = 1\.4 inside the bounds: pole") as rec:
        sc = validate(Scenario.from_dict(d))
    msg = str(rec[0].message)
    poles = control.feedback(1.4 * sc.plant_tf * sc.controller_tf, 1).poles()
    worst = poles[np.argmax(np.abs(poles))]
    assert abs(worst) > 1.0 and f"|p| = {abs(worst):.6g}" in msg


def test_a_dob_loop_unstable_inside_the_bounds_warns_when_it_runs():
    """Issue 9 item 2, with the DOB: the design study's tuned fixed+dob (kd = 20, Q_d at 110 Hz) on Fig. 5(e)
    is unstable with P' at frozen theta near the top of the bounds; simulate warns naming theta and the pole."""
    sc = paper.scenario("fig5e").with_values({
        "duration": 8.0, "controller.kd": 20.0,
        "method.q_d_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": 110.0}})
    with pytest.warns(StabilityWarning,
                      match=r"with the DOB \(fixed\+dob\)( with P')? is unstable at theta = [\d.]+, theta_m = 1: pole"):
        simulate(sc.with_values({"method.estimator": None}), "fixed+dob")


def test_an_unstable_nominal_loop_runs_when_allowed():
    """[controller] allow_unstable_loop = true: the refused nominal loop (kp = -10) is built and simulated."""
    import warnings

    sc = paper.scenario("fig5b").with_values({"duration": 0.2, "controller.kp": -10.0,
                                              "controller.allow_unstable_loop": True, "method.estimator": None})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)
        res = simulate(sc, "fixed")
    assert res.e.size == sc.N
