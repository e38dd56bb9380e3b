"""The multi-parameter VPM (issue 10 item 4, toolbox.parts.mvpm): the in-loop QP against OSQP, the constraints,
the time-varying inverse, the output-map switch, and the claim that a single gain cannot describe a
numerator change."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import control
import numpy as np
import pytest
import scipy.signal

from toolbox import paper, simulate
from toolbox.core.blocks import Block, Reference
from toolbox.core.loop import Loop
from toolbox.parts.mvpm import (
    MultiParameterModel,
    MVPMFeedforward,
    MVPMSettings,
    model_of,
    osqp_reference,
    qp_matrices,
    true_parameters,
    zero_radius_of,
)
from toolbox.studies import multi_vpm as mv

#: OSQP (polished, eps 1e-10) against the exact enumeration: absolute on theta (order 1); measured 1.7e-9 worst
#: over the checked samples (was 1e-6)
OSQP_TOL = 1e-8


def _fig5e(**mvpm):
    return paper.scenario("fig5e").with_values(
        {"duration": 12.0, "mvpm": {"bounds": [[0.5, 1.6], [0.3, 1.6]], **mvpm}})


@pytest.fixture(scope="module")
def fig5e_run():
    return simulate(_fig5e(), "mvpm")


def test_in_loop_active_set_qp_matches_osqp_called_from_python(fig5e_run):
    """Every checked sample of the rolled loop's QP solve (an unrolled active-set enumeration in CasADi SX)
    equals OSQP's solution of the same QP, rebuilt in numpy from the recorded regressors, to 1e-8, on
    samples with and without active constraints."""
    r = fig5e_run
    sc = r.scenario
    mpm = model_of(sc)
    st = sc.mvpm
    W = st.window
    phi = np.column_stack([r.signals[f"phi_{nm}"] for nm in mpm.names])
    target = r.y_meas - r.mvpm_phi0
    th = np.column_stack([r.signals[f"theta_hat_{nm}"] for nm in mpm.names])
    ks = np.linspace(W + 5, sc.N - 1, 120).astype(int)
    active = r.mvpm_n_active[ks] > 0
    assert active.sum() >= 10 and (~active).sum() >= 10, "the check must cover both cases"
    worst = 0.0
    for k in ks:
        if r.mvpm_held[k]:
            continue
        rows = slice(k - W + 1, k + 1)
        H, g = qp_matrices(mpm, phi[rows][::-1], target[rows][::-1], th[k - 1], st.rho, st.shape_rho)
        ref = osqp_reference(mpm, H, g)
        worst = max(worst, float(np.max(np.abs(ref - th[k]))))
    assert worst <= OSQP_TOL


def test_theta_hat_stays_in_the_box_and_the_model_zeros_inside_the_radius(fig5e_run):
    """The box of Assumption 1 per parameter, and the zero-radius constraint (Rouche, exact for m = 1):
    every theta_hat and every (projected) theta_m gives model zeros with |z| <= zero_radius."""
    r = fig5e_run
    mpm = model_of(r.scenario)
    for kind in ("theta_hat", "theta_m"):
        T = np.column_stack([r.signals[f"{kind}_{nm}"] for nm in mpm.names])
        assert np.all(T >= np.array(mpm.lo) - 1e-12) and np.all(T <= np.array(mpm.hi) + 1e-12)
        radii = [zero_radius_of(mpm, t) for t in T[::7]]
        assert max(radii) <= mpm.zero_radius + 1e-9
    assert r.metrics["zero_constraint_fraction"] > 0.1   # the constraint was really active (measured 0.322; was 0.01)


def test_zero_constraint_is_sufficient_for_three_coefficients():
    """m = 2: the linear rows sgn(c0) c0 R^2 >= |c1| R + |c2| imply every zero inside R (checked on random
    feasible points against numpy's roots)."""
    from toolbox.parts.mvpm.qp import constraint_rows

    sc = mv.scenario(mv.Config(duration=4.0), "two coefficients and a sampling zero")
    mpm = model_of(sc)
    G, h = constraint_rows(mpm, mpm.df.b, mpm.lo, mpm.hi, mpm.zero_radius)
    G, h = np.array(G, float), np.array(h, float)
    rng = np.random.default_rng(0)
    pts = rng.uniform(mpm.lo, mpm.hi, size=(20000, 3))
    ok = np.all(pts @ G.T <= h + 1e-12, axis=1)
    assert ok.sum() > 100
    assert max(zero_radius_of(mpm, t) for t in pts[ok]) <= mpm.zero_radius


@dataclass(frozen=True)
class _ConstantTheta(Block):
    theta: tuple
    name: str = "theta"

    def output(self, x, s, p):
        return {"mvpm_theta_m": ca.SX(np.array(self.theta))}


def test_equal_gains_make_the_time_varying_inverse_the_single_gain_pre_inverse():
    """With every gain equal to theta, F(z, theta) is P^-1[r / theta] with preview d (the single gain's
    "pre" order, eq. (21)): the recursion against scipy.signal.lfilter of the exact inverse."""
    sc = paper.scenario("fig5b")
    mpm = MultiParameterModel.from_settings(sc.model_tf, MVPMSettings(bounds=((0.5, 1.6), (0.5, 1.6))))
    ff = MVPMFeedforward(mpm)
    N, theta = 3000, 1.23
    r = np.sin(0.004 * 3.0 * np.arange(N + ff.preview)) + 0.3 * np.sin(0.004 * 40.0 * np.arange(N + ff.preview))
    loop = Loop((Reference("reference", r, ff.preview), _ConstantTheta((theta, theta)), ff), ("u_ff",))
    u = loop.run(N).signals["u_ff"]
    num, den = control.tfdata(sc.model_tf)
    num, den = np.ravel(num[0][0]), np.ravel(den[0][0])
    d = den.size - num.size
    expect = scipy.signal.lfilter(den, num, r[d:d + N] / theta)   # A / B on r(k + d), from rest
    assert np.max(np.abs(u - expect)) <= 1e-9 * np.max(np.abs(expect))


def test_output_map_switch_is_p_prime_acting_from_the_start():
    """[plant.switch] form = "output_map": after the switch y = theta P'[u + d] as if P' had acted from
    k = 0 (only the output map changes); the difference-equation switch keeps the past outputs instead and
    leaves an offset (the integrator)."""
    sc = mv.scenario(mv.Config(duration=8.0), "lead zero moves").with_values({"method.estimator": None})
    res = simulate(sc, "fixed")
    k = sc.switch_k
    num, den = (np.ravel(v[0][0]) for v in control.tfdata(sc.switch_tf))
    d = den.size - num.size
    y_prime = scipy.signal.lfilter(np.concatenate([np.zeros(d), num]), den, res.u + res.d)
    assert np.max(np.abs(res.y[k:] - res.theta_true[k:] * y_prime[k:])) <= 1e-9 * np.max(np.abs(res.y))
    dfe = simulate(sc.with_values({"plant.switch.form": "difference_equation"}), "fixed")
    assert np.max(np.abs(dfe.y[k:] - dfe.theta_true[k:] * scipy.signal.lfilter(
        np.concatenate([np.zeros(d), num]), den, dfe.u + dfe.d)[k:])) > 0.2  # was 1e-4; measured 0.68


def test_issue10_a_single_gain_cannot_describe_a_numerator_change():
    """Issue 10 item 4: on a plant whose zero moves (the study's 'lead zero moves', output-map switch at
    10 s), the single-gain estimate sits at a bound on most samples after the switch and does no better than fixed
    feedforward, while the multi-parameter VPM (delta basis) identifies the new DC gain (its beta_m
    within 3 % RMS of theta(k) P'(1) / P(1) over the last 5 s; the high-frequency coefficient is weakly
    excited by a slow reference) and cuts the RMS error after the switch below a fifth of both
    (measured 3.2e-3 against 2.0e-2 (fixed) and 2.2e-2 (vpm) over the 10 s after the switch)."""
    sc = mv.scenario(mv.Config(duration=20.0), "lead zero moves")
    late = sc.t >= sc.plant.switch.at

    def after(res):
        return float(np.sqrt(np.mean(res.e[late] ** 2)))

    fixed = simulate(sc.with_values({"method.estimator": None}), "fixed")
    vpm = simulate(sc, "vpm", estimator="seek")
    multi = simulate(sc, "mvpm")
    b = sc.method.bounds
    at_bound = (np.abs(vpm.theta_hat - b.lo) < 1e-12) | (np.abs(vpm.theta_hat - b.hi) < 1e-12)
    assert np.mean(at_bound[late]) > 0.8
    assert after(vpm) > 0.8 * after(fixed)
    assert after(multi) < 0.2 * min(after(vpm), after(fixed))
    mpm = model_of(sc)
    true = true_parameters(sc, mpm, multi.theta_true)
    th = np.column_stack([multi.signals[f"theta_hat_{nm}"] for nm in mpm.names])
    tail = sc.t >= sc.t[-1] - 5.0
    dc = mpm.names.index(f"beta{mpm.m}")
    rel = (th[tail, dc] - true[tail, dc]) / true[tail, dc]
    assert np.sqrt(np.mean(rel ** 2)) < 0.03
    assert multi.metrics["at_bound_fraction"] < 2e-3  # was 0.01; measured 8e-4


def test_mvpm_with_the_dob_rejects_a_constant_input_disturbance():
    """The DOB on the time-varying Pv (eqs. (26)-(27) with the output-side inverse): a constant input
    disturbance leaves almost no steady error (theta constant, model exact).  QS on u - u_d: on u,
    phi = P[u] misses P[d], which the integrator grows, and the parameters run to a bound, as the single
    gain's do in Fig. 4(d) (measured: max |e| 0.57 over the last 5 s on u, 3.1e-4 on u - u_d)."""
    sc = paper.scenario("fig5b").with_values({
        "duration": 20.0, "plant.theta": {"kind": "constant", "value": 1.1}, "method.qs_input": "u_minus_ud",
        "disturbance": {"kind": "constant", "value": 0.05},
        "mvpm": {"bounds": [[0.5, 1.6], [0.5, 1.6]]}})
    with_dob = simulate(sc, "mvpm+dob")
    without = simulate(sc, "mvpm")
    tail = sc.t >= 15.0
    # was 0.05; measured 3.2e-4 (2.5e-4 against 0.77)
    assert np.max(np.abs(with_dob.e[tail])) < 1e-3 * np.max(np.abs(without.e[tail]))
