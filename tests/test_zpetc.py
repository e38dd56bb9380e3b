"""ZPETC (Tomizuka 1987; the paper's eq. (8)), ZMETC and NPZ-ignore, checked by certificate."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from toolbox import paper, simulate
from toolbox.analysis import freq_response
from toolbox.core.systems import stability
from toolbox.errors import UnstableModelError
from toolbox.parts.feedforward import approximate_inverse

#: zero phase: |Im(z^p G P)| relative to max |G P|, and Re >= -tiny.
ZERO_PHASE_TOL = 1e-9
NONNEG_TOL = 1e-12
TS = 0.01
#: Prose numbers of docs/paper.md with 2 (3, 4) significant digits: half a unit of the last digit is at most 5 % (0.5 %,
#: 0.05 %) of the value
README_2SIG_RTOL = 0.05
README_3SIG_RTOL = 5e-3
README_4SIG_RTOL = 5e-4
#: ZPETC with zero_radius = 0.99 against the exact inverse on Fig. 5(b): the same tracking error, measured 1.2e-5
#: relative apart (4x margin)
ZPETC_SAME_ERROR_RTOL = 5e-5


def _GP(G, p, P, w):
    z = np.exp(1j * w * TS)
    return freq_response(G, w, TS) * freq_response(P, w, TS) * z ** p


def test_zpetc_one_zero_at_minus_one_gives_cos_squared():
    """One uncancelable zero at z = -1: z^p G P = |B^u|^2 / B^u(1)^2 = cos^2(w Ts / 2), real and >= 0."""
    P = control.tf([0.5, 0.5], [1.0, -1.5, 0.56, 0.0], TS)  # zero at -1, poles 0.8, 0.7, 0
    G, p = approximate_inverse(P, "zpetc")
    assert p == 2 + 1  # relative degree 2, one uncancelable zero
    w = np.linspace(1e-3, np.pi / TS, 500)
    GP = _GP(G, p, P, w)
    assert np.max(np.abs(GP.imag)) <= ZERO_PHASE_TOL * np.max(np.abs(GP))
    np.testing.assert_allclose(GP.real, np.cos(w * TS / 2) ** 2, atol=1e-12)
    assert abs(freq_response(G * P, np.array([0.0]), TS)[0] - 1.0) < 1e-12  # unit DC gain
    assert stability(G)[0] == "stable"


@st.composite
def _plants(draw):
    n = draw(st.integers(2, 5))
    poles = [draw(st.floats(-0.9, 0.95)) for _ in range(n)]
    m = draw(st.integers(1, n - 1))
    zeros: list = []
    if m >= 2 and draw(st.booleans()):  # a complex-conjugate pair, inside or outside the circle
        rad = draw(st.one_of(st.floats(0.3, 0.9), st.floats(1.1, 2.5)))
        ang = draw(st.floats(0.2, 2.9))
        zeros += [rad * np.exp(1j * ang), rad * np.exp(-1j * ang)]
    while len(zeros) < m:
        zeros.append(draw(st.one_of(st.floats(-0.9, 0.9), st.floats(1.1, 3.0), st.floats(-3.0, -1.1))))
    gain = draw(st.floats(0.1, 5.0))
    return control.tf(gain * np.real(np.poly(zeros)), np.poly(poles), TS), np.array(zeros)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_plants())
def test_zpetc_certificate_on_random_plants(plant):
    """For random stable plants with zeros inside and outside the circle: z^p G P is real and non-negative at
    every frequency, of unit DC gain, G is stable, and p = d + (number of uncancelable zeros)."""
    P, zeros = plant
    assume(np.min(np.abs(np.abs(zeros) - 1.0)) > 0.05)
    assume(np.min(np.abs(zeros - 1.0)) > 0.1)  # a zero near 1 kills the DC gain
    G, p = approximate_inverse(P, "zpetc")
    s = int(np.sum(np.abs(zeros) >= 1.0))
    assert p == (len(P.den[0][0]) - len(P.num[0][0])) + s
    w = np.linspace(0.0, np.pi / TS, 400)
    GP = _GP(G, p, P, w)
    scale = np.max(np.abs(GP))
    assert np.max(np.abs(GP.imag)) <= ZERO_PHASE_TOL * scale
    assert np.min(GP.real) >= -NONNEG_TOL * scale
    assert GP[0].real == pytest.approx(1.0, abs=1e-9)
    assert stability(G)[0] == "stable"
    # eq. (8)'s closed form, computed independently: z^p G P = |B^u(e^jw)|^2 / B^u(1)^2
    Bu = np.poly(zeros[np.abs(zeros) >= 1.0]) if s else np.array([1.0])
    z = np.exp(1j * w * TS)
    closed = np.abs(np.polyval(Bu, z)) ** 2 / np.abs(np.polyval(Bu, 1.0)) ** 2
    np.testing.assert_allclose(GP.real, closed, rtol=0, atol=1e-9 * scale)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_plants())
def test_zmetc_and_npz_ignore_certificates(plant):
    """ZMETC: |z^p G P| = 1 at every frequency (zero magnitude error). NPZ-ignore: z^p G P = B^u / B^u(1).
    Both of unit DC gain and stable."""
    P, zeros = plant
    assume(np.min(np.abs(np.abs(zeros) - 1.0)) > 0.05)
    assume(np.min(np.abs(zeros - 1.0)) > 0.1)
    w = np.linspace(0.0, np.pi / TS, 300)
    G, p = approximate_inverse(P, "zmetc")
    GP = _GP(G, p, P, w)
    np.testing.assert_allclose(np.abs(GP), 1.0, atol=1e-9)
    assert stability(G)[0] == "stable"
    G, p = approximate_inverse(P, "npz_ignore")
    unc = zeros[np.abs(zeros) >= 1.0]
    z = np.exp(1j * w * TS)
    Bu = np.prod([1 - zj / z for zj in unc], axis=0) if unc.size else np.ones_like(z)
    Bu1 = np.prod([1 - zj for zj in unc]) if unc.size else 1.0
    np.testing.assert_allclose(_GP(G, p, P, w), Bu / Bu1, atol=1e-9 * np.max(np.abs(Bu / Bu1)))


def test_exact_inverse_where_every_zero_is_cancelable_and_radius():
    P = paper.scenario("fig5b").plant_tf
    for kind in ("exact", "zpetc", "zmetc", "npz_ignore"):
        G, p = approximate_inverse(P, kind)  # zero -0.997 is cancelable at radius 1: all are the exact inverse
        np.testing.assert_allclose(freq_response(G * P, np.array([0.3, 3.0]), paper.TS),
                                   np.exp(-1j * np.array([0.3, 3.0]) * paper.TS * p), atol=1e-9)
    with pytest.raises(UnstableModelError, match=r"zeros -0.997243 lie at \|z\| >= zero_radius = 0.99"):
        approximate_inverse(P, "exact", radius=0.99)
    G, p = approximate_inverse(P, "zpetc", radius=0.99)  # the lightly damped zero is no longer cancelled
    assert p == 2 and np.max(np.abs(G.poles())) < 1e-12  # an FIR filter: no ringing mode
    with pytest.raises(UnstableModelError, match=r"ZMETC mirrors"):
        approximate_inverse(P, "zmetc", radius=0.99)


def test_fixed_and_vpm_with_zpetc_in_the_loop():
    """Solution 3 in the loop: with zero_radius below the paper's zero, ZPETC removes the ringing of the
    exact inverse (max |u_ff| after 1 s drops from about 350 to the steady 3.14) at the same tracking error
    (0.01197); vpm:zpetc+dob reaches 1.4e-4 with max |u_ff| after 1 s of 38 instead of vpm+dob's 385 (README,
    'ZPETC on the paper's own plant', each number to the digits printed)."""
    sc = paper.scenario("fig5b").with_values({"method.zero_radius": 0.99})
    exact = simulate(paper.scenario("fig5b"), "fixed").metrics
    z = simulate(sc, "fixed:zpetc").metrics
    assert z["max_abs_u_ff_after_1s"] < 3.2 < exact["max_abs_u_ff_after_1s"] / 50
    assert z["max_abs_u_ff_after_1s"] == pytest.approx(3.14, rel=README_3SIG_RTOL)
    assert exact["max_abs_u_ff_after_1s"] == pytest.approx(350, rel=README_2SIG_RTOL)
    # the same tracking error: old bound rel 0.01, measured 1.2e-5
    assert z["rms_e"] == pytest.approx(exact["rms_e"], rel=ZPETC_SAME_ERROR_RTOL)
    assert exact["rms_e"] == pytest.approx(0.01197, rel=README_4SIG_RTOL)
    v = simulate(sc, "vpm:zpetc+dob").metrics
    assert v["rms_e"] < 2e-4
    assert v["rms_e"] == pytest.approx(1.4e-4, rel=README_2SIG_RTOL)
    assert v["max_abs_u_ff_after_1s"] == pytest.approx(38, rel=README_2SIG_RTOL)
    ringing = simulate(paper.scenario("fig5b"), "vpm+dob").metrics["max_abs_u_ff_after_1s"]
    assert ringing == pytest.approx(385, rel=README_3SIG_RTOL)


def test_readme_unstable_zero_headline_numbers():
    """docs/paper.md, 'What the runs show', the unstable-zeros bullet, recomputed with the unstable_zero study's
    own code (unstable_zero.run on its theta-by-(41) case with every inverse, and on (41) + (43) with ZPETC, ZMETC and
    NPZ-ignore; 40 s as the study), each number to the digits printed."""
    from toolbox.studies import unstable_zero as uz

    three = ("zpetc", "zmetc", "npz_ignore")
    res = uz.run(uz.Config(cases=("sine (41)",)))
    zeros = sorted(z.real for z in res["zeros"])
    assert zeros[0] == pytest.approx(-3.38, rel=README_3SIG_RTOL)
    assert zeros[1] == pytest.approx(-0.24, rel=README_2SIG_RTOL)
    assert "outside the unit circle" in res["exact_inverse"]  # the exact inverse is refused
    rows = {(r["method"], r["inverse"]): r["rms_e"] for r in res["rows"]}
    for inv in three:  # fixed feedforward: 0.0120 with each (the paper's plant without the lag: 0.01197)
        assert rows[("fixed", inv)] == pytest.approx(0.0120, rel=README_3SIG_RTOL), inv
    paper_plant = paper.scenario("fig5b").with_values({"method.estimator": None})
    assert simulate(paper_plant, "fixed").metrics["rms_e"] == pytest.approx(0.01197, rel=README_4SIG_RTOL)
    # with the DOB: ZMETC and NPZ-ignore (1.7e-4, 1.8e-4) beat ZPETC (2.6e-4)
    for inv, shown in (("zmetc", 1.7e-4), ("npz_ignore", 1.8e-4), ("zpetc", 2.6e-4)):
        assert rows[("fixed+dob", inv)] == pytest.approx(shown, rel=README_2SIG_RTOL), inv
    assert max(rows[("fixed+dob", "zmetc")], rows[("fixed+dob", "npz_ignore")]) < rows[("fixed+dob", "zpetc")]
    # of the three, vpm+dob beats fixed+dob only with ZPETC (1.6e-4, the lowest of the (41) rows)
    assert rows[("vpm+dob", "zpetc")] == pytest.approx(1.6e-4, rel=README_2SIG_RTOL)
    for inv in three:
        assert (rows[("vpm+dob", inv)] < rows[("fixed+dob", inv)]) == (inv == "zpetc"), inv
    assert rows[("vpm+dob", "zpetc")] == min(rows.values())
    # with the disturbance (43): the VPM's u_ff spikes to 2e4-4e4 after 1 s, the fixed feedforward's stays at 3.1
    dist = uz.run(uz.Config(cases=("sine (41) + (43)",), inverses=three))["rows"]
    spikes = [r["max_abs_u_ff_after_1s"] for r in dist if r["method"] in ("vpm", "vpm+dob")]
    assert len(spikes) == 6 and round(min(spikes), -4) == 2e4 and round(max(spikes), -4) == 4e4
    for r in dist:
        if r["method"] in ("fixed", "fixed+dob"):
            assert r["max_abs_u_ff_after_1s"] == pytest.approx(3.1, rel=README_2SIG_RTOL), r


def test_dob_uses_the_same_approximate_inverse():
    """The DOB with a ZPETC inverse still rejects a constant input disturbance (G P has unit DC gain)."""
    sc = paper.scenario("fig5b").with_values({
        "method.zero_radius": 0.99, "method.estimator": None, "plant.theta": {"kind": "constant", "value": 1.0},
        "disturbance": {"kind": "constant", "value": 0.05}})
    res = simulate(sc, "fixed:zpetc+dob")
    assert np.max(np.abs(res.e[res.t > 30])) < 3e-8  # was 1e-6; measured 1.14e-8
    # u_d also carries a little of the reference path, since z^p G P is not 1 at 1 rad/s: average it out
    tail = res.t > res.t[-1] - 4 * 2 * np.pi
    assert np.mean(res.u_d[tail]) == pytest.approx(-0.05, rel=1e-7)  # was 1e-3; measured 3.0e-8


# ---------------------------------------------------------------------------- the optimal FIR inverse in the loop
def _uz(duration=4.0, **values):
    from toolbox.studies import unstable_zero as uz

    sc = uz.scenario(uz.Config(duration=duration), "theta = 1").with_values({"method.estimator": None})
    return sc.with_values(values) if values else sc


def test_fir_inverse_key_runs_the_filter_fir_inverse_designs():
    """``[method] inverse = "fir"``: the loop's u_ff is H[r](k + p) with H from fir_inverse (issue 10 item 3),
    computed here independently with scipy.signal.lfilter on the previewed reference r(k + p), k >= 0
    (the filter starts at rest: FixedFeedforward)."""
    import scipy.signal

    from toolbox.core.signals import reference_signal
    from toolbox.parts.feedforward import fir_inverse

    sc = _uz(**{"method.fir": {"taps": 24, "preview": 6}})
    res = simulate(sc, "fixed:fir")
    out = fir_inverse(sc.plant_tf, 24, 6)
    r = reference_signal(sc.reference, sc.N, 6, sc.Ts)
    u_ff = scipy.signal.lfilter(out["h"], [1.0], r[6:])
    assert np.max(np.abs(res.u_ff - u_ff)) <= 1e-9 * np.max(np.abs(u_ff))


def test_fir_inverse_beats_zpetc_at_low_frequency_on_the_log_grid():
    """The default log-spaced design grid weights the band where references live: at 1 rad/s the FIR
    inverse (30 taps, 10 of preview) leaves less of the reference than ZPETC, whose gain error grows
    as w^2 from DC (measured 9.9e-7 against 2.8e-6)."""
    sc = _uz()
    w = np.array([0.5, 1.0, 2.0])
    P = sc.plant_tf
    errs = {}
    for kind in ("fir", "zpetc"):
        G, p = approximate_inverse(P, kind, fir=sc.method.fir)
        z = np.exp(1j * w * sc.Ts)
        errs[kind] = np.abs(np.asarray(G(z)).ravel() * np.asarray(P(z)).ravel() * z ** p - 1)
    assert np.all(errs["fir"] < errs["zpetc"])


def test_fir_inverse_preview_is_the_dob_delay_and_zero_preview_is_refused_by_the_dob():
    """The DOB's z^-p Pv^-1 uses the same inverse: with the FIR, p = fir.preview (>= 1 required)."""
    from toolbox.errors import ModelError
    from toolbox.run.simulate import build_loop

    loop = build_loop(_uz(**{"method.fir": {"taps": 24, "preview": 6}}), "fixed:fir+dob")
    assert [b for b in loop.blocks if b.name == "dob"][0].inverse_delay == 6
    with pytest.raises(ModelError, match=r"DOB: delay d = 0"):
        build_loop(_uz(**{"method.fir": {"taps": 24, "preview": 0}}), "fixed:fir+dob")
