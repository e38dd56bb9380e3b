"""A motion axis: the double integrator 1/(m s^2) from force to position (issue 28, item 5).

Its ZOH has a double pole at z = 1 (accepted without allow_unstable, tests/test_bad_inputs.py) and a zero at
z = -1.  Each method either runs on it, or is refused or warned about by name, with what to use instead
(:func:`toolbox.assembly.validate.check_identification`, :func:`toolbox.parts.feedforward.exact_inverse`).
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from toolbox import Scenario, paper, simulate, validate
from toolbox.errors import IdentificationWarning, ModelError, StabilityWarning, UnstableModelError

#: A constant input force: phi = P[u] misses P[d] = d t^2 / 2 on 1/s^2.
D = 0.01


def _axis(duration: float = 4.0, inverse: str = "zpetc", **method) -> dict:
    """fig5b with P = ZOH of 1/s^2 (the PD of (37) stabilises it at every theta of the bounds)."""
    d = paper.scenario_dict("fig5b")
    d["plant"] = {"continuous": {"num": [1.0], "den": [1.0, 0.0, 0.0]}, "discretize": "zoh",
                  "theta": d["plant"]["theta"]}
    d["duration"] = duration
    d["method"] = {**d["method"], "inverse": inverse, **method}
    return d


def _no_identification_warning(sc, method):
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentificationWarning)
        validate(sc, [method])


def test_its_zoh_has_a_double_pole_at_one_and_a_zero_at_minus_one():
    sc = Scenario.from_dict(_axis())
    np.testing.assert_array_equal(sc.plant_tf.den[0][0], [1.0, -2.0, 1.0])
    assert np.roots(sc.plant_tf.num[0][0]) == pytest.approx([-1.0], abs=1e-9)


@pytest.mark.parametrize("qs, method", [("u", "vpm:zpetc"), ("u", "vpm:zpetc+dob"), ("u_minus_ud", "vpm:zpetc")])
def test_an_open_loop_qs_on_a_double_integrator_warns(qs, method):
    sc = Scenario.from_dict(_axis(qs_input=qs))
    pattern = (re.escape(f"{method} identifies theta with qs_input = '{qs}'") +
               r".* on a double integrator.*grows as d t\^2 / 2.*Use qs_input = 'parallel_loop'")
    with pytest.warns(IdentificationWarning, match=pattern):
        validate(sc, [method])


@pytest.mark.parametrize("qs, method, extra", [
    ("parallel_loop", "vpm:zpetc+dob", {}), ("parallel_loop", "vpm:zpetc", {}), ("u_minus_ud", "vpm:zpetc+dob", {}),
    ("u", "vpm:zpetc+dob", {"identification": "bias", "estimator": "rls"}),   # fits P[d] by its force term
    ("u", "fixed:zpetc", {}), ("u", "oracle:zpetc+dob", {}),   # the estimate does not feed the loop
])
def test_what_stays_bounded_does_not_warn(qs, method, extra):
    _no_identification_warning(Scenario.from_dict(_axis(qs_input=qs, **extra)), method)


def test_the_paper_single_integrator_does_not_warn():
    _no_identification_warning(Scenario.from_dict(paper.scenario_dict("fig5b")), "vpm+dob")


def test_the_warning_is_measured_phi_drifts_quadratically():
    """The measurement behind the warning, at 10 s: with d constant, |y/theta - phi| = d t^2 / 2 under qs_input
    'u' (the paper's single integrator: about d t / 2), bounded under parallel_loop."""
    def gap(d, qs):
        d = {**d, "disturbance": {"kind": "constant", "value": D}}
        d["method"] = {**d["method"], "qs_input": qs}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IdentificationWarning)
            r = simulate(Scenario.from_dict(d), "vpm:zpetc+dob", estimator="closed_form")
        g = np.abs(r.y / r.theta_true - r.phi)
        return g[: g.size // 2].max(), g.max()

    half, full = gap(_axis(10.0), "u")   # measured: 0.1248 at 5 s, 0.4996 at 10 s
    assert full == pytest.approx(D * 10.0 ** 2 / 2, rel=1e-2) and full / half == pytest.approx(4.0, rel=2e-2)
    single = paper.scenario_dict("fig5b")
    single.update(duration=10.0, method={**single["method"], "inverse": "zpetc"})
    s_half, s_full = gap(single, "u")   # 0.0224, 0.0473: linear
    assert s_full / s_half == pytest.approx(2.0, rel=0.1) and s_full < 0.1 * full
    p_half, p_full = gap(_axis(10.0), "parallel_loop")   # 0.483, 0.508 (0.556 from 40 s to 160 s)
    assert p_full < 1.1 * p_half


def test_the_exact_inverse_is_refused_naming_what_runs():
    sc = Scenario.from_dict(_axis(inverse="exact"))
    pattern = (r"zeros -1 lie on or outside the unit circle.*inverse = 'zpetc' or 'npz_ignore' \(zmetc cannot "
               r"mirror a zero on the unit circle")
    for method in ("fixed", "fixed+dob", "vpm+dob", "fixed+ilc"):
        with warnings.catch_warnings(), pytest.raises(UnstableModelError, match=pattern):
            warnings.simplefilter("ignore", IdentificationWarning)   # vpm+dob: validated before it is built
            simulate(sc, method)
    with pytest.raises(UnstableModelError, match=r"ZMETC mirrors uncancelable zeros.*use zpetc or npz_ignore"):
        simulate(sc, "fixed:zmetc")


def test_the_multi_parameter_vpm_is_refused_naming_what_runs():
    with pytest.raises(ModelError, match=r"mvpm: .*minimum-phase model.*use vpm with an approximate inverse"):
        simulate(Scenario.from_dict(_axis()), "mvpm+dob")


@pytest.mark.parametrize("method", ["fixed:zpetc+dob", "fixed:npz_ignore+dob", "fixed:fir+dob"])
def test_the_dob_runs_with_an_approximate_inverse(method):
    """Its z^-d Pv^-1 is the approximate inverse; the frozen-theta DOB loop is stable at every point."""
    sc = Scenario.from_dict(_axis())
    with warnings.catch_warnings():
        warnings.simplefilter("error", StabilityWarning)
        dob, plain = simulate(sc, method), simulate(sc, method.replace("+dob", ""))
    assert dob.metrics["rms_e"] < plain.metrics["rms_e"]


@pytest.mark.parametrize("controller, ok", [
    ({"kind": "pd", "kp": 4.0, "kd": 10.0}, True),
    ({"kind": "pd", "kp": 4.0, "kd": 0.0}, False),   # P alone: poles 0.999984 +- 0.008j
    ({"kind": "tf", "num": [0.0], "den": [1.0]}, False),   # no feedback: the loop keeps the double pole at 1
])
def test_the_loop_check_needs_a_stabilising_controller(controller, ok):
    sc = Scenario.from_dict({**_axis(), "controller": controller})
    if ok:
        validate(sc)
    else:
        with pytest.raises(UnstableModelError, match=r"nominal closed loop with P \(theta = 1\) is unstable"):
            validate(sc)


@pytest.mark.parametrize("method", ["ilc:ptype", "fixed:zpetc+ilc:inverse"])
def test_ilc_converges_through_the_process_sensitivity(method):
    res = simulate(Scenario.from_dict(_axis(4.0)), method)
    rms = [t["rms_e"] for t in res.trials]   # ptype 0.088 -> 0.031; the inverse 9.0e-3 -> 1.1e-4
    assert rms[-1] < 0.5 * rms[0] and max(rms) == rms[0]
