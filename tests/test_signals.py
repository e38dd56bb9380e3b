"""toolbox.core.signals: theta rules (40)-(42), disturbances, references (including the S-curve)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolbox import paper
from toolbox.core.signals import REFERENCE_KINDS, THETA_KINDS, Rule, reference_signal, scurve_move, theta_signal

TS = paper.TS


def _rule(table, kinds=THETA_KINDS, family="theta"):
    return Rule.from_table(table, "x", family, kinds)


def test_theta_rules_of_the_paper():
    N = 2000
    t = np.arange(N) * TS
    np.testing.assert_allclose(theta_signal(_rule(paper.THETA_LINE), N, TS), 1.0 + 0.01 * t)           # (40)
    np.testing.assert_allclose(theta_signal(_rule(paper.THETA_SINE), N, TS), 1.0 + 0.1 * np.sin(t))    # (41)
    np.testing.assert_allclose(theta_signal(_rule(paper.THETA_SINE_OVER_RANGE), N, TS), 1 + 0.4 * np.sin(t))  # (42)
    step = theta_signal(_rule({"kind": "step", "before": 1.0, "after": 1.2, "at": 2.0}), N, TS)
    assert step[499] == 1.0 and step[500] == 1.2


def test_reference_of_the_paper_and_preview():
    r = reference_signal(_rule({"kind": "sine", "amplitude": 1.4, "omega": 1.0}, REFERENCE_KINDS, "reference"),
                         100, 3, TS)
    assert r.size == 103
    np.testing.assert_allclose(r, 1.4 * np.sin(np.arange(103) * TS))  # (38)


@settings(max_examples=40, deadline=None)
@given(D=st.floats(0.01, 5.0), V=st.floats(0.05, 3.0), A=st.floats(0.1, 10.0), J=st.floats(1.0, 500.0),
       dwell=st.floats(0.0, 0.5))
def test_scurve_respects_limits_and_reaches_the_target(D, V, A, J, dwell):
    """The jerk-limited move: starts at rest at 0, reaches D, and |v|, |a|, |j| stay within the limits."""
    from toolbox.core.signals import _scurve_segments

    segs = _scurve_segments(D, V, A, J)
    T_move = sum(d for _, d in segs)
    dt = T_move / 4000
    t = np.arange(0, 2 * (T_move + dwell) + 10 * dt, dt)
    p = scurve_move(t, D, V, A, J, dwell)
    assert p[0] == 0.0
    assert scurve_move(np.array([T_move]), D, V, A, J, dwell)[0] == pytest.approx(D, rel=1e-9)
    v = np.diff(p) / dt
    a = np.diff(v) / dt
    assert np.max(np.abs(v)) <= V * (1 + 1e-3) + 1e-9
    assert np.max(np.abs(a)) <= A * (1 + 1e-2) + J * dt
    assert np.max(p) <= D * (1 + 1e-9)
    assert np.min(p) >= -1e-9 * D  # returns to 0 without undershoot
    # the acceleration is continuous (jerk-limited): successive changes bounded by J dt (plus rounding)
    assert np.max(np.abs(np.diff(a))) <= J * dt * 1.05 + 1e-6 * A


def test_rule_refuses_bad_tables():
    from toolbox.errors import ScenarioKeyError, ScenarioTypeError

    with pytest.raises(ScenarioKeyError, match="unknown key 'amplitdue'"):
        _rule({"kind": "sine", "offset": 1, "amplitdue": 0.1, "omega": 1})
    with pytest.raises(ScenarioTypeError, match="expected a table"):
        _rule(3.0)
    with pytest.raises(ScenarioTypeError, match="expected a list of numbers"):
        Rule.from_table({"kind": "multisine", "amplitudes": 1.0, "omegas": [1.0]}, "reference", "reference",
                        REFERENCE_KINDS)
