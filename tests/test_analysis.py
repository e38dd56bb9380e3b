"""Frequency-domain claims: eq. (28) for the DOB, robust stability, and the analysis tied to simulation."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.analysis import (
    closed_loop_poles,
    disturbance_to_error,
    dob_inner_loop_poles,
    eq28_gap,
    freq_response,
    frequency_grid,
    stability_margin,
)

#: eq. (28) with model = plant holds exactly; the two sides differ by rounding (3.7e-11 measured).
EQ28_RTOL = 1e-9
#: simulated error amplitude vs |H'_DE|: the issue asked for 1 %; measured 3.2e-5 (2 rad/s), 2.4e-6 (20 rad/s),
#: 4.3e-7 (150 rad/s) relative, so 1e-4 (3x the worst).
SIM_VS_ANALYSIS_RTOL = 1e-4


def test_eq28_dob_error_transfer():
    """Eq. (28): with model = plant, H'_DE = H_DE (1 - z^-1 Q_d) on a log grid 1e-3 rad/s .. pi/Ts, to
    1e-9 of |H_DE| (both sides vanish at DC, so |H_DE| is the scale).  H_DE and H'_DE are assembled by
    control.interconnect from the simulator's own blocks; the prediction multiplies H_DE by Q_d."""
    sc = paper.scenario("fig5b")
    w = frequency_grid(sc.Ts, 400)
    g = eq28_gap(sc, w)
    assert np.max(g["complex_gap"]) <= EQ28_RTOL
    # and the DOB helps at low frequency: |1 - z^-1 Q_d| at 1 rad/s is about 1e-2
    assert np.abs(g["H_DE_dob"][np.argmin(np.abs(w - 1.0))]) < 0.02 * np.abs(g["H_DE"][np.argmin(np.abs(w - 1.0))])


def test_eq32_H_DE_is_Pv_over_1_plus_Pv_C():
    """The interconnected H_DE equals -P/(1 + P C) formed directly with python-control (e = -H_DE d)."""
    import control

    sc = paper.scenario("fig5b")
    w = frequency_grid(sc.Ts, 200)
    for theta in (0.8, 1.0, 1.3):
        H = freq_response(disturbance_to_error(sc, "fixed", theta=theta), w, sc.Ts)
        ref = -freq_response(control.feedback(theta * sc.plant_tf, sc.controller_tf), w, sc.Ts)
        assert np.max(np.abs(H - ref) / np.abs(ref)) < 1e-9


def test_eq28_under_model_mismatch_is_tight_at_low_frequency_only():
    """With theta / theta_m in [0.8, 1.4] the magnitude gap of (28) stays below 1e-2 under 10 rad/s but grows
    to tens of percent between fs/4 and fs/2 (the '~' of (28) is a low-frequency statement)."""
    sc = paper.scenario("fig5b")
    w = frequency_grid(sc.Ts, 400)
    for theta in (0.8, 1.2, 1.4):
        g = eq28_gap(sc, w, theta=theta)["magnitude_gap"]
        assert g[w < 10].max() < 1e-2
        assert g.max() > 0.1
        assert w[g.argmax()] > 0.25 * np.pi / sc.Ts  # above fs/8
    g = eq28_gap(paper.scenario("fig5e"), w, switched=True)["magnitude_gap"]  # P' (45) with model P
    assert g[w < 10].max() < 0.02 and g.max() > 0.1  # was 0.05; measured 0.0103 and 0.372


def test_robust_stability_over_the_theta_grid():
    """Closed loop with and without the DOB stable for theta in [0.8, 1.4] and for P'; the DOB inner loop
    adds only stable poles (it keeps the model's integrator, which the outer loop stabilises)."""
    sc, sce = paper.scenario("fig5b"), paper.scenario("fig5e")
    plant_marginal = [1.0]
    for theta in np.linspace(0.8, 1.4, 7):
        for m in ("fixed", "fixed+dob"):
            assert stability_margin(closed_loop_poles(sc, m, theta=theta)) > 1e-3
        assert stability_margin(dob_inner_loop_poles(sc, theta=theta), exclude=plant_marginal) > 1e-3
    assert stability_margin(closed_loop_poles(sce, "fixed+dob", switched=True)) > 1e-3
    # the lightly damped inverse mode at the plant zero is a pole of the DOB loop
    assert np.min(np.abs(closed_loop_poles(sc, "fixed+dob") + 0.99724276)) < 1e-6


@pytest.mark.parametrize("omega", [2.0, 20.0, 150.0])
def test_simulated_disturbance_response_matches_H_DE_dob(omega):
    """A sinusoidal input disturbance through the rolled loop (fixed+dob, theta = 1, exact model) gives an
    error amplitude within 1 % of |H'_DE(e^{j w Ts})|, fitted on whole periods after 10 s (the inverse's
    mode at z = -0.997 has decayed: tau = 1.45 s)."""
    sc = paper.scenario("fig5b").with_values({
        "plant.theta": {"kind": "constant", "value": 1.0}, "method.estimator": None,
        "disturbance": {"kind": "sine", "amplitude": 0.1, "omega": omega}})
    res = simulate(sc, "fixed+dob")
    t = res.t
    period = 2 * np.pi / omega
    n_periods = int((t[-1] - 10.0) // period)
    sel = (t >= t[-1] - n_periods * period)
    X = np.column_stack([np.sin(omega * t[sel]), np.cos(omega * t[sel])])
    coef, *_ = np.linalg.lstsq(X, res.e[sel], rcond=None)
    amp = np.hypot(*coef)
    H = freq_response(disturbance_to_error(sc, "fixed+dob"), np.array([omega]), sc.Ts)[0]
    assert amp == pytest.approx(0.1 * abs(H), rel=SIM_VS_ANALYSIS_RTOL)


def test_dob_stability_check_covers_model_gains_the_estimator_may_hold():
    """The frozen-theta check behind simulate()'s StabilityWarning: for an estimating method it tests theta_m =
    theta and every mismatched pair of a 3 x 3 grid.  On Fig. 5(e) with Q_d at 110 Hz every matched pair is
    stable while theta_m < theta with P' is not (measured |p| = 1.0662, 1.1487, 1.0462), and that is where
    theta_hat sits after the switch: the vpm+dob loop diverges there (the paper study's verdict table)."""
    from toolbox.analysis import check_dob_stability, unstable_frozen_points
    from toolbox.errors import StabilityWarning

    sc = paper.scenario("fig5e").with_values(
        {"method.q_d_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": 110.0}})
    bad = unstable_frozen_points(sc, "vpm+dob")
    assert [(th, tm, sw) for th, tm, sw, _ in bad] == [(1.1, 0.8, True), (1.4, 0.8, True), (1.4, 1.1, True)]
    assert abs(bad[0][3]) == pytest.approx(1.0662, abs=1e-4)
    with pytest.warns(StabilityWarning, match=r"\(vpm\+dob\) with P' is unstable at theta = 1.1, theta_m = 0.8"):
        check_dob_stability(sc, "vpm+dob")
    assert unstable_frozen_points(paper.scenario("fig5e"), "vpm+dob") == []  # the paper's Q_d: all stable
