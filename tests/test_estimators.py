"""The theta estimators (Section III, Algorithm 1): certificates, the seek's precision, the in-loop
CasADi graphs against the numpy code, and the identification system QS (Fig. 2)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache

import control
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from toolbox import Scenario, paper, simulate
from toolbox.core.blocks import Block
from toolbox.core.loop import Loop
from toolbox.errors import ScenarioError, ScenarioTypeError
from toolbox.parts.estimators import (
    NUMPY,
    Bounds,
    CvxpyQP,
    EstimatorSettings,
    OsqpQP,
    QPSettings,
    SeekSettings,
    estimator_step,
    qp_kkt_residual,
    run_numpy,
)
from toolbox.parts.vpm import EstimatorBlock

#: QP solvers at eps_abs = eps_rel = 1e-10 with polishing vs the exact clipped minimiser.
QP_MATCH_TOL = 1e-7
#: KKT residuals of the polished OSQP solution (stationarity is scaled by the problem's size).
KKT_TOL = 1e-7
#: numpy and in-loop CasADi run the same operations: rounding only.
BACKEND_MATCH_TOL = 1e-12
#: guard used for random problems
GUARD = 1e-3
#: Prose numbers of docs/paper.md with 2 significant digits: half a unit of the 2nd digit is at most 5 % of the value
README_2SIG_RTOL = 0.05

# The full windowed qp objective J(theta) = 1/2 sum_i (y_i - theta phi_i)^2 + rho/2 (theta - theta_prev)^2 on
# [lo, hi], checked without the reduced sums the in-loop formula uses (the in-loop qp tests below).  The
# certificate is the KKT check at rounding level (J is convex: KKT is optimality); the solvers cross-check it.
#: KKT of the full objective at the in-loop theta, the multiplier read off the gradient at an active bound,
#: relative to the size of the gradient's terms (sum_i |phi_i y_i| + phi_i^2 |theta| + rho (|theta| +
#: |theta_prev|)): rounding of <= 8 + 2 products and sums, measured 1.9e-16
FULL_QP_KKT_RTOL = 1e-12
#: the in-loop theta against cvxpy on that objective (sum_squares over the window; OSQP at eps 1e-10, polished):
#: measured 6.7e-16 worst where the polish succeeds; an unpolished 'optimal_inaccurate' iterate was seen 1.0e-9
#: off on a nearby problem, so the solver bound QP_MATCH_TOL (smaller errors of the formula fail the KKT check)
FULL_QP_CVXPY_TOL = QP_MATCH_TOL
#: stationarity and complementarity with cvxpy's constraint duals, and those duals against the gradient's
#: multiplier (relative, same scale): measured 1.6e-15; the same allowance for an unpolished iterate
FULL_QP_DUAL_RTOL = QP_MATCH_TOL
#: the in-loop theta against scipy's bounded Brent search on J written out elementwise: Brent stops with the
#: minimiser within 2 (sqrt(eps) |theta| + xatol/3) <= 6.6e-8 of its iterate for |theta| <= 2.2, plus what the
#: rounding of J hides on a flat minimum (sqrt(2 eps J / J'')); measured 5.0e-8 worst
FULL_QP_BRENT_TOL = 2e-7
#: xatol given to that search (below its sqrt(eps) |theta| floor, which decides)
BRENT_XATOL = 1e-12
#: J at the in-loop theta against J at either solver's point (neither may find a lower cost), relative to
#: max(1, J): rounding of J, measured 1.3e-15
FULL_QP_COST_RTOL = 1e-12


def _random_problems(n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        lo = rng.uniform(0.05, 2.0)
        hi = lo + rng.uniform(1e-3, 2.0)
        phi = rng.choice([-1, 1]) * 10 ** rng.uniform(-2.5, 1.0)
        theta = rng.uniform(lo - 1.0, hi + 1.0)  # the ratio y/phi may lie outside the bounds
        y = theta * phi + rng.normal(0, 1e-3)
        out.append((y, phi, Bounds(lo, hi), rng.uniform(lo, hi)))
    return out


def _closed_form(y, phi, b):
    return min(max(y / phi, b.lo), b.hi)


def test_qp_rho0_equals_bounded_closed_form_with_kkt_certificate():
    """qp with rho = 0: cvxpy (DPP, OSQP) and OSQP direct give clip(y/phi, lo, hi) on 1000 random
    problems, and OSQP's primal-dual pair satisfies the KKT conditions."""
    problems = _random_problems(1000)
    cv = CvxpyQP(problems[0][2])
    os_ = OsqpQP(problems[0][2])
    for y, phi, b, prev in problems:
        assert abs(phi) > GUARD
        exact = _closed_form(y, phi, b)
        th_in_loop, _, _ = estimator_step(NUMPY, "qp", EstimatorSettings(), y, phi, prev, b.lo, b.hi, GUARD, {}, [])
        assert th_in_loop == pytest.approx(exact, abs=1e-14)
        cv.set_bounds(b)
        os_.set_bounds(b)
        assert abs(cv.solve([y], [phi], prev) - exact) <= QP_MATCH_TOL
        th = os_.solve([y], [phi], prev)
        assert abs(th - exact) <= QP_MATCH_TOL
        kkt = qp_kkt_residual(th, os_.dual, [y], [phi], prev, b, 0.0)
        scale = max(1.0, phi * phi)
        assert kkt["stationarity"] <= KKT_TOL * scale, kkt
        assert kkt["primal"] <= KKT_TOL and kkt["complementarity"] <= KKT_TOL * scale, kkt


@dataclass(frozen=True)
class _Samples(Block):
    """Feeds recorded y(k), phi(k) to the estimator block of the rolled loop (y_meas, phi as QS would)."""

    name: str
    y: np.ndarray = field(repr=False)
    phi: np.ndarray = field(repr=False)

    def exogenous(self):
        return {"samples_y": 1, "samples_phi": 1}

    def signals(self, N):
        return {"samples_y": np.asarray(self.y, float)[None, :N], "samples_phi": np.asarray(self.phi, float)[None, :N]}

    def output(self, x, s, p):
        return {"y_meas": s["samples_y"][0], "phi": s["samples_phi"][0]}


def _in_loop_qp(ys, phis, rho, window, b, theta0):
    """theta(k) of the qp estimator over the samples, the window state carried sample by sample as the loop does:
    the numpy step (estimator_step(NUMPY, ...)) and the rolled CasADi loop (EstimatorBlock under mapaccum)."""
    s = EstimatorSettings(qp=QPSettings(rho=rho, window=window))
    hist = {"py": np.zeros(window - 1), "pp": np.zeros(window - 1)} if window > 1 else {}
    prev, out = theta0, []
    for y, phi in zip(ys, phis):
        prev, hist, _ = estimator_step(NUMPY, "qp", s, y, phi, prev, b.lo, b.hi, 0.0, hist, [])
        out.append(prev)
    loop = Loop((_Samples("samples", np.array(ys), np.array(phis)),
                 EstimatorBlock(kind="qp", settings=s, bounds=b, guard=0.0)), ("theta_hat",))
    rolled = loop.run(len(ys), x0={"estimator.theta": [theta0]}, compiled=False).signals["theta_hat"]
    return np.array(out), rolled


@cache
def _cvxpy_qp(window, rho):
    return CvxpyQP(Bounds(0.5, 1.5), rho=rho, window=window)


def _certify_full_qp(theta, ys, phis, rho, window, prev, b):
    """theta is the optimum of the full windowed objective over the newest ``window`` samples of ys, phis
    (newest last): KKT with the gradient written elementwise, cvxpy's solution and duals, scipy's bounded search
    on J written elementwise, and no lower cost at either solver's point.  Returns the active bound or None."""
    wy, wp = ys[-window:][::-1], phis[-window:][::-1]  # newest first, as the window is stored

    def J(t):
        return 0.5 * sum((y - t * p) ** 2 for y, p in zip(wy, wp)) + 0.5 * rho * (t - prev) ** 2

    def dJ(t):
        return sum(-p * (y - t * p) for y, p in zip(wy, wp)) + rho * (t - prev)

    scale = sum(abs(p * y) + p * p * abs(theta) for y, p in zip(wy, wp)) + rho * (abs(theta) + abs(prev))
    scale = max(scale, 1e-300)
    # primal feasibility: exact (the in-loop value is clipped)
    assert b.lo <= theta <= b.hi
    # KKT: dJ - mu_lo + mu_hi = 0, mu >= 0, mu_lo (theta - lo) = mu_hi (hi - theta) = 0; multipliers from the
    # gradient at an active bound, zero elsewhere
    g = dJ(theta)
    mu_lo = g if theta == b.lo else 0.0
    mu_hi = -g if theta == b.hi else 0.0
    assert abs(g - mu_lo + mu_hi) <= FULL_QP_KKT_RTOL * scale, (g, theta, b)
    assert mu_lo >= -FULL_QP_KKT_RTOL * scale and mu_hi >= -FULL_QP_KKT_RTOL * scale, (mu_lo, mu_hi)
    # cvxpy on 1/2 sum_squares(y - theta phi) + rho/2 (theta - prev)^2 over the window (zeros pad the first
    # samples, as the loop's history starts at zero), its duals of theta >= lo and theta <= hi
    cv = _cvxpy_qp(window, rho)
    cv.set_bounds(b)
    pad = window - len(wy)
    th_cv = cv.solve(list(wy) + [0.0] * pad, list(wp) + [0.0] * pad, prev)
    lam_lo, lam_hi = (float(c.dual_value) for c in cv.problem.constraints)
    assert abs(theta - th_cv) <= FULL_QP_CVXPY_TOL, (theta, th_cv)
    assert abs(g - lam_lo + lam_hi) <= FULL_QP_DUAL_RTOL * scale, (g, lam_lo, lam_hi)
    assert min(lam_lo, lam_hi) >= -FULL_QP_DUAL_RTOL * scale, (lam_lo, lam_hi)
    assert max(lam_lo * (theta - b.lo), lam_hi * (b.hi - theta)) <= FULL_QP_DUAL_RTOL * scale, (lam_lo, lam_hi)
    assert abs(lam_lo - mu_lo) + abs(lam_hi - mu_hi) <= FULL_QP_DUAL_RTOL * scale, (lam_lo, mu_lo, lam_hi, mu_hi)
    # a derivative-free search on J itself
    br = minimize_scalar(J, bounds=(b.lo, b.hi), method="bounded", options={"xatol": BRENT_XATOL})
    assert br.success and abs(theta - br.x) <= FULL_QP_BRENT_TOL, (theta, br.x)
    assert J(theta) <= min(J(th_cv), br.fun) + FULL_QP_COST_RTOL * max(1.0, J(theta))
    return "lo" if theta == b.lo else "hi" if theta == b.hi else None


@pytest.mark.parametrize("rho, window", [(0.5, 1), (0.0, 4), (0.01, 6), (0.2, 3)])
def test_qp_with_weight_and_window_is_the_optimum_of_the_full_windowed_objective(rho, window):
    """200 samples through the in-loop qp step with its window state carried sample by sample (the numpy step and
    the rolled CasADi loop, which agree to rounding): at every sample theta(k) solves
    min 1/2 sum_i (y_i - theta phi_i)^2 + rho/2 (theta - theta(k-1))^2 on [lo, hi] over the last ``window``
    samples, checked by cvxpy and by a bounded scalar search on that objective and by its KKT conditions; both
    bounds and the interior occur.  OSQP direct (the per-call cost comparison) gives the same theta."""
    rng = np.random.default_rng(1)
    b = Bounds(0.8, 1.4)
    phis = list(rng.uniform(-2, 2, 200))
    ys = [rng.uniform(0.4, 2.0) * p for p in phis]  # y/phi in and out of the bounds
    theta0 = 1.0
    th, rolled = _in_loop_qp(ys, phis, rho, window, b, theta0)
    assert np.max(np.abs(th - rolled)) <= BACKEND_MATCH_TOL
    os_ = OsqpQP(b, rho=rho)
    active = []
    for k in range(len(ys)):
        prev = th[k - 1] if k else theta0
        active.append(_certify_full_qp(th[k], ys[: k + 1], phis[: k + 1], rho, window, prev, b))
        n = min(window, k + 1)
        assert abs(os_.solve(ys[k + 1 - n: k + 1][::-1], phis[k + 1 - n: k + 1][::-1], prev) - th[k]) <= QP_MATCH_TOL
    assert min(active.count("lo"), active.count("hi"), active.count(None)) >= 10, active


@settings(max_examples=300, deadline=None)
@given(y=st.floats(-5, 5), phi=st.floats(0.01, 3.0), sign=st.sampled_from([-1.0, 1.0]),
       lo=st.floats(0.1, 1.0), width=st.floats(0.05, 1.0), prev_frac=st.floats(0, 1),
       kappa=st.floats(1e-4, 2e-2), n_max=st.integers(1, 40), xi_max=st.floats(1e-3, 0.5),
       delta=st.sampled_from([0.0, 1e-9, 1e-4]))
def test_seek_lands_near_closed_form(y, phi, sign, lo, width, prev_frac, kappa, n_max, xi_max, delta):
    """Algorithm 1 (default reading of (19)): with iterates projected on [lo, hi], the seek lands within
    max(delta/|phi|, kappa/2) of the bounded closed form whenever |theta_cf - theta_0| <=
    min((N_max - 1) kappa, xi_max), N_max counting evaluations of J."""
    phi = sign * phi
    b = Bounds(lo, lo + width)
    prev = lo + prev_frac * width
    cf = _closed_form(y, phi, b)
    assume(abs(cf - prev) <= min((n_max - 1) * kappa, xi_max))
    s = EstimatorSettings(seek=SeekSettings(n_max=n_max, kappa=kappa, xi_max=xi_max, delta=delta, m=0))
    th, _, diag = estimator_step(NUMPY, "seek", s, y, phi, prev, b.lo, b.hi, 0.0, {}, [])
    assert abs(th - cf) <= max(delta / abs(phi), kappa / 2) * (1 + 1e-9) + 1e-12
    assert 1 <= diag["steps"] <= n_max
    assert b.lo <= th <= b.hi


@pytest.mark.parametrize("update", ["gradient_sign", "difference_sign"])
@pytest.mark.parametrize("target", [1.3, 0.7])
def test_eq19_reading_descends_J(update, target):
    """Our reading of (19) descends J = eps^2/2 (12): allowing one more evaluation never raises J and lowers
    it while the iterate is farther than kappa from the minimiser.  The law as printed, with
    deps = d eps / d theta = -phi and kappa > 0, climbs J."""
    phi, b, kappa, prev = -0.7, Bounds(0.5, 2.0), 0.01, 1.0
    y = target * phi
    J = lambda th: 0.5 * (y - th * phi) ** 2  # noqa: E731
    # difference_sign probes upwards first: a target below costs it two evaluations (up, then back)
    lost = 2 if (update == "difference_sign" and target < prev) else 0
    last = J(prev)
    for n in range(1, 60):
        s = EstimatorSettings(seek=SeekSettings(n_max=n, kappa=kappa, m=0, xi_max=1.0, delta=0.0, update=update))
        th, _, _ = estimator_step(NUMPY, "seek", s, y, phi, prev, b.lo, b.hi, 0.0, {}, [])
        assert J(th) <= last + 1e-15
        reach = (n - 1 - lost) * kappa  # distance covered by the last new iterate
        if n > 1 + lost and reach <= abs(target - prev) + 1e-12:
            assert J(th) < last, n  # still approaching: strictly better with each evaluation
        last = J(th)
    assert abs(th - target) <= kappa / 2 + 1e-12
    eps = y - prev * phi
    literal = prev + kappa * math.copysign(1.0, eps * (-phi))  # kappa * sign(eps * d eps/d theta)
    assert J(literal) > J(prev)


def test_seek_random_restarts_are_seeded_and_kept_only_when_better():
    sc = paper.scenario("fig4b").with_values({"duration": 4.0, "estimator": {"seek": {"h": 10, "seed": 3}}})
    a = simulate(sc, "none")
    b = simulate(sc, "none")
    np.testing.assert_array_equal(a.theta_hat, b.theta_hat)
    c = simulate(sc.with_values({"estimator": {"seek": {"h": 10, "seed": 4}}}), "none")
    # (18): a random start is used only when it beats theta(k-1); on the exact model that changes little
    assert np.max(np.abs(c.theta_hat - a.theta_hat)) < 1e-3


def test_rule42_theta_outside_range_is_held_at_the_bound():
    """Fig. 4(c): where theta (42) leaves [0.8, 1.4] the identified theta sits at the bound."""
    for est in ("seek", "closed_form", "qp", "rls"):
        res = simulate(paper.scenario("fig4c"), "fixed", estimator=est)
        below = (res.theta_true < 0.8 - 0.01) & (np.abs(res.phi) > 0.05)
        assert below.sum() > 2000
        if est == "rls":  # lags by its memory 1/(1 - lambda) on entering the region, then sits at the bound
            assert np.mean(res.theta_hat[below] == 0.8) > 0.995  # was 0.95; measured 0.9987
        else:
            assert np.all(res.theta_hat[below] == 0.8), est
        assert np.all((res.theta_hat >= 0.8) & (res.theta_hat <= 1.4))
        m = res.metrics
        # the seek also sits at 1.4 near the peaks of (42), where theta_true is within kappa/2 of the bound
        # (|t - pi/2| < 0.05 rad of each period: 1.6 % of the samples; measured 0.0181); RLS's lag, measured 0.0047;
        # closed form and qp sit at the bound exactly where theta leaves it (measured 0; was 0.005): two samples
        tol = {"seek": 0.02, "rls": 0.005}.get(est, 2e-4)
        assert m["at_bound_fraction"] == pytest.approx(np.mean(res.theta_true < 0.8), abs=tol)
        assert m["rms_theta_error_vs_clipped"] < m["rms_theta_error"]


@pytest.mark.parametrize("case", ["fig4a", "fig4b", "fig4c", "fig4d"])
@pytest.mark.parametrize("est, extra", [
    ("seek", {}), ("seek", {"estimator": {"seek": {"update": "difference_sign", "h": 7}}}),
    ("closed_form", {}), ("qp", {"estimator": {"qp": {"rho": 0.05, "window": 5}}}), ("rls", {}),
])
def test_in_loop_casadi_estimators_reproduce_numpy_over_a_fig4_run(case, est, extra):
    sc = paper.scenario(case).with_values(extra)
    res = simulate(sc, "fixed", estimator=est)
    ref = run_numpy(est, sc.estimator, res.y_meas, res.phi, sc.method.bounds, sc.estimator.guard_for(res.r))
    assert np.max(np.abs(ref["theta_hat"] - res.theta_hat)) <= BACKEND_MATCH_TOL
    np.testing.assert_array_equal(ref["steps"], res.estimator_steps)


def test_fig4ab_identified_theta_follows_the_actual_one():
    """Fig. 4(a)-(b): the seek identifies theta to about kappa/2 (default kappa = 1e-3): docs/paper.md's RMS of
    2.9e-4 ('What the runs show', Identification; was < 1e-3, measured 2.88e-4 and 2.85e-4)."""
    for case in ("fig4a", "fig4b"):
        m = simulate(paper.scenario(case), "fixed").metrics
        assert m["rms_theta_error"] == pytest.approx(2.9e-4, rel=README_2SIG_RTOL), (case, m)
        # (40) reaches the upper bound 1.4 at t = 40 s: the last samples are within kappa/2 of it
        assert m["at_bound_fraction"] <= (0.002 if case == "fig4a" else 0.0)


def test_rls_recovers_a_constant_theta():
    """With lambda = 1 RLS is least squares: a constant theta is recovered from noise-free data."""
    sc = paper.scenario("fig4b").with_values({
        "duration": 4.0, "plant.theta": {"kind": "constant", "value": 1.2},
        "estimator": {"rls": {"forgetting": 1.0, "p0": 1e4}}})
    res = simulate(sc, "none", estimator="rls")
    assert abs(res.theta_hat[-1] - 1.2) < 1e-7  # was 1e-6; measured 4.2e-8 (the 1/(p0 sum phi^2) memory of p0)


def test_qs_input_u_drifts_under_a_constant_disturbance():
    """Integrating plant, constant input disturbance, theta = 1: phi = P[u] misses P[d], which grows like
    d (t/2 - (1 - exp(-2t))/4) for P = 1/(s(s+2)) (P (36) is its ZOH), so theta_hat = y/phi drifts ever
    further.  The parallel loop of Fig. 2 does not remove the bias: a closed-form estimate makes
    y_a = y, so it reproduces u until theta_hat hits a bound; its error stops growing there but stays
    large.  (With the DOB at constant theta, ``parallel_loop`` removes it: tests/test_dob.py; and over
    10^6 samples ``u_minus_ud`` keeps the gap bounded: study ``long_run``.)"""
    base = paper.scenario("fig4b").with_values({
        "plant.theta": {"kind": "constant", "value": 1.0},
        "disturbance": {"kind": "constant", "value": 0.01}, "duration": 40.0})
    quarters = {}
    for qs in ("u", "parallel_loop"):
        res = simulate(base.with_values({"method.qs_input": qs}), "fixed", estimator="closed_form")
        if qs == "u":  # the missing P[d], computed independently with python-control
            expected = control.forced_response(base.plant_tf, T=base.t, U=res.d).outputs
            assert np.max(np.abs((res.y - res.phi) - expected)) < 1e-9 * np.max(expected)
        err = (res.theta_hat - 1.0) ** 2
        quarters[qs] = np.sqrt(err.reshape(4, -1).mean(axis=1))
    assert np.all(np.diff(quarters["u"]) > 0.02)  # keeps growing
    assert quarters["parallel_loop"][-1] < quarters["u"][-1]
    assert quarters["parallel_loop"][-1] > 0.05  # but the bias is not removed


BAD_BOUNDS = [
    ((1.4, 0.8), ScenarioError, r"lower 1.4 must be < upper 0.8"),
    ((1.0, 1.0), ScenarioError, r"lower 1.0 must be < upper 1.0"),
    ((0.0, 1.4), ScenarioError, r"lower 0.0 must be > 0"),
    ((-0.5, 1.4), ScenarioError, r"lower -0.5 must be > 0"),
    ((float("nan"), 1.4), ScenarioTypeError, r"lower bound nan is not a finite number"),
]


@pytest.mark.parametrize("bounds, exc, pattern", BAD_BOUNDS)
def test_bad_bounds(bounds, exc, pattern):
    with pytest.raises(exc, match=pattern):
        Bounds(*bounds)
    if math.isfinite(bounds[0]):
        with pytest.raises(exc, match=pattern):
            paper.scenario("fig4b").with_values({"method.bounds": list(bounds)})


@pytest.mark.parametrize("table, pattern", [
    ({"seek": {"n_max": 0}}, r"estimator.seek.n_max = 0: expected an integer >= 1"),
    ({"seek": {"kappa": -1.0}}, r"estimator.seek.kappa = -1.0"),
    ({"seek": {"update": "guess"}}, r"estimator.seek.update = 'guess'"),
    ({"seek": {"steps": 3}}, r"estimator.seek: unknown key 'steps'"),
    ({"rls": {"forgetting": 1.5}}, r"estimator.rls.forgetting = 1.5: expected a number in \(0, 1\]"),
    ({"qp": {"window": 0}}, r"estimator.qp.window = 0"),
    ({"guard": -1.0}, r"estimator.guard = -1.0"),
    ({"kalman": {}}, r"estimator: unknown key 'kalman'"),
])
def test_bad_estimator_settings(table, pattern):
    with pytest.raises(ScenarioError, match=pattern):
        paper.scenario("fig4b").with_values({"estimator": table})


def test_estimator_needs_bounds_and_a_known_name():
    d = paper.scenario_dict("fig4b")
    del d["method"]["bounds"]
    with pytest.raises(ScenarioError, match=r"an estimator needs bounds"):
        Scenario.from_dict(d)
    with pytest.raises(ScenarioError, match=r"method.estimator = 'kalman'"):
        paper.scenario("fig4b").with_values({"method.estimator": "kalman"})


@settings(max_examples=150, deadline=None)
@given(window=st.integers(1, 8), rho=st.sampled_from([0.0, 1e-3, 0.1, 2.0]), lo=st.floats(0.2, 1.2),
       width=st.floats(0.05, 1.0), extra=st.integers(0, 5), data=st.data())
def test_qp_in_loop_is_the_optimum_of_the_full_windowed_objective_with_a_kkt_certificate(window, rho, lo, width,
                                                                                         extra, data):
    """Property (issues 9, 13): for random windows, weights, bounds and sample sequences (window + extra samples,
    the ratio y/phi in and out of the bounds), the in-loop qp estimator with its window state carried sample by
    sample (numpy step and rolled CasADi loop, agreeing to rounding) gives at every sample the optimum of the full
    windowed objective 1/2 sum_i (y_i - theta phi_i)^2 + rho/2 (theta - theta(k-1))^2 on [lo, hi]: cvxpy's
    solution of it, scipy's bounded search on it, and its KKT conditions (the gradient summed elementwise over
    the window; the multiplier from the gradient at an active bound and from cvxpy's duals)."""
    b = Bounds(lo, lo + width)
    n = window + extra
    phis = data.draw(st.lists(st.floats(-2.0, 2.0).filter(lambda v: abs(v) > 0.05), min_size=n, max_size=n))
    ys = [p * data.draw(st.floats(0.0, 2.5)) for p in phis]
    theta0 = data.draw(st.floats(b.lo, b.hi))
    th, rolled = _in_loop_qp(ys, phis, rho, window, b, theta0)
    assert np.max(np.abs(th - rolled)) <= BACKEND_MATCH_TOL
    for k in range(n):
        _certify_full_qp(th[k], ys[: k + 1], phis[: k + 1], rho, window, th[k - 1] if k else theta0, b)
