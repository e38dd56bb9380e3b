"""toolbox.core.systems: validation, structure, and the exact CasADi realisation."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolbox import paper
from toolbox.core.systems import (
    as_tf,
    casadi_step,
    check_stable,
    discretize,
    integrators,
    relative_degree,
    split_zeros,
    stability,
)
from toolbox.errors import ImproperModelError, ModelError, SamplingTimeError, UnstableModelError

#: A direct-form realisation vs python-control's state-space one: rounding only.
REALISATION_RTOL = 1e-10

P = (paper.P_NUM, paper.P_DEN, paper.TS)


def test_as_tf_accepts_transfer_function_and_tuple():
    a = as_tf(control.tf(list(paper.P_NUM), list(paper.P_DEN), paper.TS), "plant")
    b = as_tf(P, "plant")
    c = as_tf((paper.P_NUM, paper.P_DEN), "plant", dt=paper.TS)
    for tf in (a, b, c):
        assert isinstance(tf, control.TransferFunction)
        assert tf.dt == paper.TS
        np.testing.assert_array_equal(tf.num[0][0], paper.P_NUM)


@pytest.mark.parametrize(
    "model, kwargs, exc, pattern",
    [
        (([1, 2, 3], [1, 0.5], 0.01), {}, ImproperModelError, r"plant: improper \(non-causal\).*degree 2 > .*degree 1"),
        (control.tf([1], [1, 1]), {}, SamplingTimeError, r"plant: continuous-time model"),
        (([1], [1, -0.5], 0.0), {}, SamplingTimeError, r"dt=0.0; expected dt > 0"),
        (([1], [1, -0.5], -0.1), {}, SamplingTimeError, r"dt=-0.1; expected dt > 0"),
        (([1], [1, -0.5], True), {}, SamplingTimeError, r"dt=True"),
        (([1], [1, -0.5], 0.01), {"dt": 0.004}, SamplingTimeError, r"dt=0.01 does not match the loop's Ts=0.004"),
        (([np.nan], [1, -0.5], 0.01), {}, ModelError, r"plant numerator: coefficients must be finite"),
        (([1], [1, np.inf], 0.01), {}, ModelError, r"plant denominator: coefficients must be finite"),
        (([1], [0, 0], 0.01), {}, ModelError, r"denominator is identically zero"),
        (([], [1, 2], 0.01), {}, ModelError, r"empty list"),
        ("nope", {}, ModelError, r"expected a control.TransferFunction or \(num, den, dt\)"),
        (([1], [1, -0.5]), {}, SamplingTimeError, r"without a sampling time"),
    ],
)
def test_as_tf_refuses_bad_models(model, kwargs, exc, pattern):
    with pytest.raises(exc, match=pattern):
        as_tf(model, "plant", **kwargs)


def test_as_tf_refuses_mimo():
    with pytest.raises(ModelError, match="expected a SISO model"):
        as_tf(control.tf([[[1], [1]]], [[[1, 0.5], [1, 0.2]]], 0.1), "plant")


def test_stability_classification():
    # the paper's integrator: numpy puts it at 1.000000000000002, a simple pole on the circle
    assert stability(as_tf(P))[0] == "marginal"
    assert stability([1.0, -0.5])[0] == "stable"
    assert stability([1.0, -1.01])[0] == "unstable"
    # a double pole at z = 1 (a double integrator, a motion axis) is marginal; np.roots puts one root of
    # (z - 1)^2 (z + 1) at 1 + 5e-9, past UNSTABLE_POLE_TOL: the multiplicity is decided on the coefficients
    for den in (np.poly([1.0, 1.0, 0.3]), np.poly([1.0, 1.0, -1.0]), [1.0, -2.0, 1.0]):
        kind, culprits = stability(den)
        assert kind == "marginal" and np.sum(culprits == 1.0) == 2, (den, culprits)
    assert integrators(np.poly([1.0, 1.0, 0.3]))[0] == 2 and integrators(paper.P_DEN)[0] == 1
    assert stability(np.poly([1.0, 1.0, 1.0]))[0] == "unstable"   # a triple integrator
    assert stability(np.poly([1.0, 1.0, 1.2]))[0] == "unstable"   # a double integrator and a pole outside
    assert stability(np.poly([-1.0, -1.0, 0.2]))[0] == "unstable"   # repeated at z = -1
    with pytest.raises(UnstableModelError, match=r"poles 1, 1, 1 \(3 poles at z = 1, more than the 2"):
        check_stable(as_tf(([1], np.poly([1.0, 1.0, 1.0]), 0.1)), "plant")
    with pytest.raises(UnstableModelError, match=r"poles on the unit circle 1, 1"):   # a Q filter may not
        check_stable(as_tf(([1], [1.0, -2.0, 1.0], 0.1)), "Q", allow_marginal=False)
    assert stability(np.poly([np.exp(1j), np.exp(-1j)]).real)[0] == "marginal"
    assert stability(np.poly([np.exp(1j), np.exp(-1j), np.exp(1j), np.exp(-1j)]).real)[0] == "unstable"
    with pytest.raises(UnstableModelError, match=r"plant: unstable model, poles 1\.01"):
        check_stable(as_tf(([1], [1, -1.01], 0.1)), "plant")
    assert check_stable(as_tf(([1], [1, -1.01], 0.1)), "plant", allow_unstable=True) == "unstable"


def test_relative_degree_and_zero_split():
    tf = as_tf(P)
    assert relative_degree(tf) == 1
    canc, unc = split_zeros(tf, 1.0)
    assert canc.size == 1 and unc.size == 0
    assert canc[0].real == pytest.approx(-0.7957 / 0.7979, rel=1e-12)
    # a smaller radius moves the lightly damped zero at -0.997 to the uncancelable side
    canc, unc = split_zeros(tf, 0.99)
    assert canc.size == 0 and unc.size == 1
    nmp = as_tf(([1.0, -2.0, 0.5], [1.0, 0.0, 0.0, 0.0], 0.1))  # zeros at 1.707 and 0.293
    canc, unc = split_zeros(nmp)
    assert np.allclose(sorted(canc.real), [1 - np.sqrt(0.5)]) and np.allclose(unc.real, [1 + np.sqrt(0.5)])


def test_paper_plant_is_zoh_of_motor_model():
    """P(z) of eq. (36) is the ZOH discretisation of 1/(s(s+2)) at Ts = 4 ms, to the printed 4 digits."""
    tf = discretize([1.0], [1.0, 2.0, 0.0], paper.TS, "zoh")
    num, den = tf.num[0][0], tf.den[0][0]
    np.testing.assert_allclose(num, paper.P_NUM, rtol=5e-4)
    np.testing.assert_allclose(den, paper.P_DEN, rtol=5e-4)


def test_discretize_refuses_bad_input():
    with pytest.raises(ModelError, match="discretize = 'nope'"):
        discretize([1.0], [1.0, 1.0], 0.01, "nope")
    with pytest.raises(ImproperModelError, match="improper continuous-time"):
        discretize([1.0, 0.0, 0.0], [1.0, 1.0], 0.01)
    with pytest.raises(ModelError, match="finite"):  # 'matched' cannot handle the integrator
        discretize([1.0], [1.0, 2.0, 0.0], 0.01, "matched")


@st.composite
def _models(draw):
    n = draw(st.integers(0, 4))
    poles = [draw(st.floats(-0.98, 0.98)) for _ in range(n)]
    m = draw(st.integers(0, n))
    zeros = [draw(st.floats(-2.0, 2.0)) for _ in range(m)]
    gain = draw(st.floats(0.1, 10.0))
    num = gain * np.poly(zeros) if m else np.array([gain])
    den = np.poly(poles) * draw(st.floats(0.5, 2.0)) if n else np.array([1.0])
    return num, den


@settings(max_examples=60, deadline=None)
@given(_models())
def test_casadi_step_is_an_exact_realisation(model):
    """The one-sample CasADi Function rolled over a random input equals python-control's forced_response."""
    num, den = model
    tf = as_tf((num, den, 0.1), "model")
    rng = np.random.default_rng(0)
    u = rng.standard_normal(60)
    F = casadi_step(tf).mapaccum("roll", u.size)
    n = len(den) - 1
    _, Y = F(np.zeros(2 * n), u[None, :])
    y = np.asarray(Y).ravel()
    ref = control.forced_response(tf, T=np.arange(u.size) * 0.1, U=u).outputs
    assert np.max(np.abs(y - ref)) <= REALISATION_RTOL * max(np.max(np.abs(ref)), 1.0)
