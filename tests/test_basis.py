"""Basis-function feedforward (issue 20, part 1): the kind ``bf`` on a plant whose inverse is exactly a combination
of the basis, against the exact inverse (``fixed``)."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.core.signals import reference_signal
from toolbox.errors import ModelError, ScenarioKeyError, ScenarioTypeError
from toolbox.parts.basis import BF_TERMS, basis_matrix
from toolbox.scenario import Scenario

TS, B = 0.004, 2.0


def _stencil_plant(values: dict | None = None) -> Scenario:
    """P(z) = Ts^2 / (z^2 + (b Ts - 2) z + 1 - b Ts): z^-2 P^-1 is acc + b vel exactly (toolbox.parts.basis)."""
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


# ---------------------------------------------------------------------------- ILC with basis functions (law bf)
from toolbox.errors import MethodError  # noqa: E402
from toolbox.parts.ilc import BasisConditionError, ILCConvergenceError, ILCSettings  # noqa: E402
from toolbox.run.basis_ilc import feedforward_loop  # noqa: E402
from toolbox.run.trials import run_trials  # noqa: E402

_MOVE = {"kind": "scurve", "distance": 0.5, "v_max": 1.0, "a_max": 5.0, "j_max": 100.0, "dwell": 0.5}


def _columns_by_simulation(sc, terms=("acc", "vel")):
    """J Psi and e_0 measured on the simulator, independently of toolbox.parts.ilc: e with theta_ff = 0, and e_0 - e
    with theta_ff the i-th unit vector (the loop is linear in theta_ff)."""
    def e_of(theta):
        return simulate(sc.with_values({"bf": {"terms": list(terms), "theta": list(theta)}}), "bf").e

    e0 = e_of([0.0] * len(terms))
    cols = [e0 - e_of([1.0 if i == j else 0.0 for j in range(len(terms))]) for i in range(len(terms))]
    return e0, np.column_stack(cols)


@pytest.mark.parametrize("method", ["bf+ilc:bf", "bf+dob+ilc:bf"])
def test_one_bf_ilc_trial_with_no_theta_penalty_reaches_the_least_squares_optimum(method):
    """ILC with basis functions (toolbox.parts.ilc, law bf), W_d = 0: from theta_ff = [0.5, 0] one update reaches
    argmin ||e||_2 over theta_ff, the least squares of e_0 on J Psi computed here from simulator runs (to 1e-7
    relative); a second trial then changes theta_ff by < 1e-9 relative and ||e|| by none.  On the sine (38), which
    starts moving at k = 0, the optimum is not the inverse [1, b] (measured: [1.0399, 2.2340]): it also trades the
    start-up error."""
    sc = _stencil_plant({"duration": 4.0, "bf": {"terms": ["acc", "vel"], "theta": [0.5, 0.0]}})
    e0, jpsi = _columns_by_simulation(sc)
    optimum = np.linalg.lstsq(jpsi, e0, rcond=None)[0]
    res = run_trials(sc, method, trials=3, settings=ILCSettings(law="bf", weight_dtheta=0.0))
    np.testing.assert_allclose(res.theta_ff[1], optimum, rtol=1e-7)
    np.testing.assert_allclose(res.theta_ff[2], res.theta_ff[1], rtol=1e-9)
    best = np.linalg.norm(e0 - jpsi @ optimum)
    assert res.metrics[1]["norm_e"] == pytest.approx(best, rel=1e-7)
    assert res.metrics[1]["norm_e"] < 0.5 * res.metrics[0]["norm_e"]
    assert res.bound["holds"] and res.bound["sup"] < 1e-9      # rho((A + W_d)^-1 W_d) = 0 at the model


def test_bf_ilc_with_a_theta_penalty_contracts_at_the_predicted_rate():
    """W_d = w diag(A) on the model (theta = 1): theta_j - theta* shrinks by rho((A + W_d)^-1 W_d) per trial,
    the rate the convergence check reports, here measured over 4 trials to 1e-6."""
    sc = _stencil_plant({"duration": 4.0, "bf": {"terms": ["acc", "vel"], "theta": [0.5, 0.0]}})
    res = run_trials(sc, "bf+ilc:bf", trials=5, settings=ILCSettings(law="bf", weight_dtheta=0.5))
    e0, jpsi = _columns_by_simulation(sc)
    optimum = np.linalg.lstsq(jpsi, e0, rcond=None)[0]
    A = jpsi.T @ jpsi
    Wd = 0.5 * np.diag(np.diag(A))
    M = np.linalg.solve(A + Wd, Wd)
    dev = res.theta_ff - optimum
    for j in range(4):
        np.testing.assert_allclose(dev[j + 1], M @ dev[j], rtol=1e-5, atol=1e-9 * np.linalg.norm(dev[0]))
    assert res.bound["sup"] == pytest.approx(max(abs(np.linalg.eigvals(M))), rel=1e-6)


def test_bf_ilc_learned_on_one_move_carries_over_to_another():
    """Learned on one s-curve move (which starts at rest), theta_ff is the inverse [1, b] to 1e-4, and on a move of
    three times the distance at twice the speed it tracks with no further learning: rms e 1e-5, < 1e-4 of the run
    without feedforward, and one more update on the new move changes theta_ff by < 1e-4 relative."""
    sc = _stencil_plant({"duration": 4.0, "reference": _MOVE, "bf": {"terms": ["acc", "vel"], "theta": [0.5, 0.0]}})
    learned = run_trials(sc, "bf+ilc:bf", trials=2).theta_ff[-1]
    np.testing.assert_allclose(learned, [1.0, B], rtol=1e-4)
    other = sc.with_values({"reference": dict(_MOVE, distance=1.5, v_max=2.0),
                            "bf.theta": [float(v) for v in learned]})
    carried = run_trials(other, "bf+ilc:bf", trials=2)
    assert carried.metrics[0]["rms_e"] < 1e-4 * simulate(other, "none").metrics["rms_e"]
    np.testing.assert_allclose(carried.theta_ff[1], learned, rtol=1e-4)


def test_the_bf_convergence_check_refuses_a_divergent_gain():
    """gamma = 2.5 with W_d = 0: rho = |1 - 2.5| = 1.5 at the model; with ``on_violation = "error"`` the run is
    refused before any trial, and when forced (``"ignore"``) theta_j - theta* grows by 1.5 per trial, as predicted."""
    sc = _stencil_plant({"duration": 4.0, "bf": {"terms": ["acc", "vel"], "theta": [0.5, 0.0]}})
    with pytest.raises(ILCConvergenceError, match=r"rho.*= 1\.5.*theta = 1"):
        run_trials(sc, "bf+ilc:bf", settings=ILCSettings(law="bf", gamma=2.5, on_violation="error"))
    res = run_trials(sc, "bf+ilc:bf", trials=3, settings=ILCSettings(law="bf", gamma=2.5, on_violation="ignore"))
    assert res.bound["sup"] == pytest.approx(1.5, rel=1e-9)
    e0, jpsi = _columns_by_simulation(sc)
    dev = res.theta_ff - np.linalg.lstsq(jpsi, e0, rcond=None)[0]
    np.testing.assert_allclose(dev[2], -1.5 * dev[1], rtol=1e-6)


def test_bf_convergence_is_checked_over_the_theta_bounds():
    """On the paper's plant (Fig. 5(b), bounds [0.8, 1.4]) the rate is computed on theta P for 9 frozen theta: 0 at
    theta = 1 would be the model's; off the model it is not (0.0399 at 0.8 without the DOB, measured), and the DOB,
    which holds the loop near the model, brings it to < 1e-3."""
    sc = paper.scenario("fig5b").with_values({"duration": 4.0})
    plain = run_trials(sc, "bf+ilc:bf", trials=1).bound
    dob = run_trials(sc, "bf+dob+ilc:bf", trials=1).bound
    assert len(plain["rho"]) == 9 and min(plain["rho"]) == pytest.approx(0.8)
    assert 0.01 < plain["sup"] < 0.2 and plain["theta_at_sup"] in (0.8, 1.4)
    assert dob["sup"] < 1e-3 < plain["sup"]


def test_an_ill_conditioned_basis_is_refused_by_name():
    """On a single sine, jerk = -w^2 vel exactly (also for the finite differences): Psi^T J^T J Psi is singular,
    and the law refuses it naming the terms; a move, which tells them apart, is accepted."""
    sc = _stencil_plant({"duration": 4.0, "bf": {"terms": ["acc", "vel", "jerk"]}})
    with pytest.raises(BasisConditionError, match=r"acc, vel, jerk.*condition number.*max_condition"):
        run_trials(sc, "bf+ilc:bf", trials=1)
    run_trials(sc.with_values({"reference": _MOVE}), "bf+ilc:bf", trials=1)


def test_the_bf_law_belongs_to_the_bf_feedforward():
    for bad in ("fixed+ilc:bf", "ilc:bf", "vpm+dob+ilc:bf"):
        with pytest.raises(MethodError, match="learns the parameters of the 'bf' feedforward"):
            run_trials(_stencil_plant(), bad)
    with pytest.raises(Exception, match="weight_e = 0"):
        ILCSettings(law="bf", weight_e=0.0)
    with pytest.raises(ModelError, match="learns one theta_ff per trial.*choose one"):
        run_trials(_stencil_plant({"bf.adapt": "rls"}), "bf+ilc:bf")


def test_the_dob_leaves_the_feedforward_alone_on_the_model():
    """The claim behind J (toolbox.run.basis_ilc.feedforward_loop and toolbox.assembly.assemble.feedforward_model_loop):
    at theta = 1 the loop from u_ff to y with the DOB, interconnected from the blocks, has the impulse response of
    P / (1 + P C) (to 1e-9 of its peak), and off the model (theta = 0.6) it does not."""
    import control

    from toolbox.assembly.assemble import feedforward_model_loop

    sc = paper.scenario("fig5b")
    n = 400
    T = np.arange(n) * sc.Ts
    pulse = np.zeros(n)
    pulse[0] = 1.0

    def response(sys):
        return np.asarray(control.forced_response(sys, T, pulse).outputs).ravel()

    ref = response(control.ss(feedforward_model_loop(sc)))
    np.testing.assert_allclose(response(feedforward_loop(sc, dob=True)), ref, atol=1e-9 * np.max(np.abs(ref)))
    assert np.max(np.abs(response(feedforward_loop(sc, dob=True, theta=0.6)) - ref)) > 1e-3 * np.max(np.abs(ref))


# ---------------------------------------------------------------------------- online RLS ([bf] adapt = "rls")
def test_online_rls_with_no_forgetting_reaches_the_least_squares_optimum_within_one_run():
    """[bf] adapt = "rls", lambda = 1, on the stationary sine task: theta_ff(N - 1), the value the last sample uses,
    is the least squares of e_0 on J Psi over samples 0..N-2 (the simulator's columns, computed here), to 2e-3
    relative with the default prior p0 = 1e3 (the prior pulls by about 1/p0) and to 1e-7 with a weak one (p0 = 1e9),
    with and without the DOB.  That
    is the point one ILC-BF trial reaches over the whole run, within 3e-4 (the last sample's share).  With forgetting
    lambda = 0.999 it is the least squares weighted by lambda^(N-2-k), to 1e-6."""
    sc = _stencil_plant({"duration": 4.0, "bf": {"terms": ["acc", "vel"], "theta": [0.5, 0.0]}})
    e0, jpsi = _columns_by_simulation(sc)
    optimum = np.linalg.lstsq(jpsi[:-1], e0[:-1], rcond=None)[0]
    trial = run_trials(sc, "bf+ilc:bf", trials=2).theta_ff[1]
    np.testing.assert_allclose(trial, optimum, rtol=3e-4)
    for method in ("bf", "bf+dob"):
        for p0, tol in ((1e3, 2e-3), (1e9, 1e-7)):
            res = simulate(sc.with_values({"bf.adapt": "rls", "bf.p0": p0}), method)
            np.testing.assert_allclose([res.theta_ff_acc[-1], res.theta_ff_vel[-1]], optimum, rtol=tol)
    lam = 0.999
    w = np.sqrt(lam ** np.arange(jpsi.shape[0] - 2, -1, -1))
    weighted = np.linalg.lstsq(jpsi[:-1] * w[:, None], e0[:-1] * w, rcond=None)[0]
    forgetting = simulate(sc.with_values({"bf.adapt": "rls", "bf.forgetting": lam, "bf.p0": 1e9}), "bf")
    np.testing.assert_allclose([forgetting.theta_ff_acc[-1], forgetting.theta_ff_vel[-1]], weighted, rtol=1e-6)
    assert np.max(np.abs(weighted - optimum) / optimum) > 0.01   # forgetting weighs the start-up less: it moves


def test_rls_starts_from_the_given_theta_and_the_settings_are_checked():
    sc = _stencil_plant({"duration": 1.0, "bf": {"terms": ["acc", "vel"], "theta": [1.0, B], "adapt": "rls"}})
    res = simulate(sc, "bf")
    assert res.theta_ff_acc[0] == 1.0 and res.theta_ff_vel[0] == B
    for bad, match in (({"bf.adapt": "lms"}, "bf.adapt"), ({"bf.forgetting": 1.5}, "bf.forgetting"),
                       ({"bf.forgetting": 0.0}, "bf.forgetting"), ({"bf.p0": -1.0}, "bf.p0")):
        with pytest.raises((ScenarioKeyError, ScenarioTypeError, ValueError), match=match):
            sc.with_values(bad)


def test_on_the_paper_plant_the_zoh_half_sample_needs_the_jerk_term():
    """The paper's plant (36) is a ZOH plant: its sampling zero near -1 averages u(k) and u(k - 1), so the
    acceleration term lags half a sample and jerk carries the correction (acc(k + 1/2) = acc(k) + Ts/2 jerk(k)).
    On an s-curve move (from rest) at theta = 1, after ILC with basis functions: acc, vel leave 3.2e-4 rms, acc,
    vel, jerk 1.9e-5 (measured; asserted > 5x apart).  On a single sine jerk is collinear with vel (refused)."""
    sc = paper.scenario("fig5b").with_values({"duration": 4.0, "reference": _MOVE, "method.estimator": None,
                                               "plant.theta": {"kind": "constant", "value": 1.0}})
    two = run_trials(sc, "bf+ilc:bf", trials=3).rms_e[-1]
    three = run_trials(sc.with_values({"bf.terms": ["acc", "vel", "jerk"]}), "bf+ilc:bf", trials=3).rms_e[-1]
    assert two == pytest.approx(3.2e-4, rel=0.1) and three == pytest.approx(1.9e-5, rel=0.1)
    assert three < two / 5


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=8, deadline=None)
@given(b=st.floats(0.5, 8.0), theta0=st.tuples(st.floats(-1.0, 2.0), st.floats(-3.0, 3.0)),
       w=st.sampled_from([0.0, 0.3, 2.0]))
def test_property_one_bf_ilc_step_contracts_by_the_stated_operator(b, theta0, w):
    """For any damping b of the stencil plant, start theta_ff and W_d = w diag(A): theta_1 - theta* =
    (A + W_d)^-1 W_d (theta_0 - theta*), with A and theta* from the simulator's own columns (to 1e-6 of the start)."""
    sc = _stencil_plant({"duration": 2.0, "plant.den": [1.0, b * TS - 2.0, 1.0 - b * TS],
                         "bf": {"terms": ["acc", "vel"], "theta": list(theta0)}})
    e0, jpsi = _columns_by_simulation(sc)
    optimum = np.linalg.lstsq(jpsi, e0, rcond=None)[0]
    A = jpsi.T @ jpsi
    M = np.linalg.solve(A + w * np.diag(np.diag(A)), w * np.diag(np.diag(A)))
    res = run_trials(sc, "bf+ilc:bf", trials=1, settings=ILCSettings(law="bf", weight_dtheta=w))
    scale = max(np.linalg.norm(np.asarray(theta0) - optimum), 1e-3)
    np.testing.assert_allclose(res.theta_ff[1] - optimum, M @ (np.asarray(theta0) - optimum), rtol=0,
                               atol=1e-6 * scale)


def test_every_trial_operator_of_a_changing_task_is_checked_before_the_first_trial():
    """Non-repetitive: an operator per changed reference, each checked over the bounds before any trial runs (the
    rates per trial are reported; a trial that repeats the one before shares its operator and check)."""
    sc = paper.scenario("fig5b").with_values({"duration": 2.0, "method.estimator": None})
    values = [{}, {}, {"reference.amplitude": 0.8}, {"reference": dict(_MOVE)}]
    res = run_trials(sc, "bf+ilc:bf", trials=4, trial_values=values)
    assert sorted(res.bound["trials"]) == [1, 3, 4]
    assert res.bound["sup"] == max(res.bound["trials"].values()) == res.bound["trials"][res.bound["trial_at_sup"]]
    with pytest.raises(ILCConvergenceError, match=r"on trial \d's reference"):
        run_trials(sc, "bf+ilc:bf", trials=4, trial_values=values,
                   settings=ILCSettings(law="bf", gamma=2.5, on_violation="error"))
