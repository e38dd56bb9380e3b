"""Design parameters are declared by the blocks that own them (issue 27, item 4).

Each block's declared transform is checked against the mapping it replaces (the PD's numerator of (37), the
Butterworth design of scipy, rho as itself); a name a loop does not offer is refused with the ones it does; the
AD gradient matches finite differences for every declared parameter; and the cost the declarations give is the
cost of the scenario that ``apply_design`` writes (the keys and the transforms agree).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.signal

from toolbox import build_loop, design, paper, simulate
from toolbox.errors import ModelError, ScenarioError, ScenarioKeyError, ScenarioTypeError
from toolbox.parts.controllers import PDController

#: eq. (44) as the design it is: the 62.5 Hz 2nd-order Butterworth at Ts = 4 ms
Q_62_5 = {"kind": "butterworth", "order": 2, "cutoff_hz": 62.5}
#: Every built-in design parameter is in this loop: vpm+dob with the qp estimator (rho > 0: a smooth path) and
#: both filters as Butterworth designs, on Fig. 5(d) (the disturbance (43) gives Q_d something to reject).
ALL = {"duration": 8.0, "method.estimator": "qp", "estimator": {"qp": {"rho": 0.05}}, "method.q_filter": Q_62_5,
       "method.q_d_filter": Q_62_5}
#: |FD - AD| <= GRAD_RTOL |AD| per component, FD by Richardson-extrapolated central differences of relative steps
#: 2 % and 1 % (as tests/test_design.py); measured on this loop: at most 3e-7.
GRAD_RTOL = 1e-5
#: The cost by the declarations (butter2's closed form) against the simulated run of the scenario apply_design
#: writes (scipy's design of the same filter): the same to rounding; measured: 3e-10.
COST_RTOL = 1e-9


def _all_loop_scenario(**extra):
    return paper.scenario("fig5d").with_values({**ALL, **extra})


def _block(loop, name):
    return next(b for b in loop.blocks if b.name == name)


def _param(loop, key):
    return loop.pack_params()[loop.param_index[key]]


def test_the_documented_set_is_derived_from_the_declarations():
    assert design.SMOOTH_PARAMETERS == ("kp", "kd", "q_cutoff_hz", "q_d_cutoff_hz", "rho")
    assert design.smooth_parameters()["rho"] == "the qp estimator's rho"
    offered = design.design_parameters(_all_loop_scenario(), "vpm+dob")
    assert set(offered) == set(design.SMOOTH_PARAMETERS)
    assert {n: p.key for n, p in offered.items()} == {
        "kp": "controller.kp", "kd": "controller.kd", "q_cutoff_hz": "method.q_filter",
        "q_d_cutoff_hz": "method.q_d_filter", "rho": "estimator.qp.rho"}
    assert {n: p.value for n, p in offered.items()} == {"kp": paper.KP, "kd": paper.KD, "q_cutoff_hz": 62.5,
                                                         "q_d_cutoff_hz": 62.5, "rho": 0.05}


def test_the_pd_block_maps_kp_kd_to_the_numerator_of_eq37():
    """At the scenario's gains the transform is the loop's own numerator bit for bit, and at other gains it is
    [kp + kd / Ts, -kd / Ts], the tf of (37) the scenario builds."""
    sc = paper.scenario("fig5b")
    loop = build_loop(sc, "fixed+dob")
    pd = _block(loop, "controller")
    assert isinstance(pd, PDController)
    b = np.asarray(ca.DM(pd.design({"kp": paper.KP, "kd": paper.KD})["b"])).ravel()
    np.testing.assert_array_equal(b, _param(loop, "controller.b"))
    for kp, kd in ((3.0, 7.0), (12.5, 0.0)):
        b = np.asarray(ca.DM(pd.design({"kp": kp, "kd": kd})["b"])).ravel()
        np.testing.assert_array_equal(b, [kp + kd / sc.Ts, -kd / sc.Ts])
        other = build_loop(sc.with_values({"controller.kp": kp, "controller.kd": kd}), "fixed+dob")
        np.testing.assert_array_equal(b, _param(other, "controller.b"))


@pytest.mark.parametrize("block, name, b_key, a_key, key", [
    ("theta_model", "q_cutoff_hz", "b", "a", "method.q_filter"),
    ("dob", "q_d_cutoff_hz", "qd_b", "qd_a", "method.q_d_filter"),
])
def test_a_cutoff_maps_to_scipys_butterworth(block, name, b_key, a_key, key):
    """Q's and Q_d's blocks map a cutoff to scipy.signal.butter(2, fc, fs)'s (b, a) (normalised, a without its 1),
    and at the declared value to the block's own parameters, to rounding."""
    for fc in (2.0, 20.0, 62.5, 110.0):
        sc = paper.scenario("fig5b").with_values({key: {**Q_62_5, "cutoff_hz": fc}})
        loop = build_loop(sc, "vpm+dob")
        blk = _block(loop, block)
        (decl,) = blk.designables()
        assert (decl.name, decl.key, decl.value) == (name, key, fc)
        out = blk.design({name: decl.value})
        bs, as_ = scipy.signal.butter(2, fc, fs=1.0 / sc.Ts)
        np.testing.assert_allclose(np.asarray(ca.DM(out[b_key])).ravel(), bs, rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.asarray(ca.DM(out[a_key])).ravel(), as_[1:] / as_[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.asarray(ca.DM(out[b_key])).ravel(), _param(loop, f"{block}.{b_key}"), atol=1e-14)
        np.testing.assert_allclose(np.asarray(ca.DM(out[a_key])).ravel(), _param(loop, f"{block}.{a_key}"), atol=1e-14)


def test_rho_maps_to_itself():
    loop = build_loop(_all_loop_scenario(), "vpm+dob")
    est = _block(loop, "estimator")
    (decl,) = est.designables()
    assert (decl.name, decl.key, decl.value) == ("rho", "estimator.qp.rho", 0.05)
    assert est.design({"rho": 0.3}) == {"rho": 0.3}
    assert _param(loop, "estimator.rho")[0] == 0.05


def test_a_name_the_loop_does_not_offer_is_refused_with_the_ones_it_does():
    sc = paper.scenario("fig5b").with_values({"method.q_d_filter": Q_62_5})
    with pytest.raises(ScenarioKeyError, match=r"design: 'q_cutoff_hz': the cutoff of Q on theta \(22\) is not part "
                                               r"of this loop \(fixed\+dob, estimator 'seek'; it offers kp, kd, "
                                               r"q_d_cutoff_hz\)"):
        design.cost_function(sc, "fixed+dob", ["kd", "q_cutoff_hz"])
    with pytest.raises(ScenarioKeyError, match=r"'rho': the qp estimator's rho is not part of this loop "
                                               r"\(vpm\+dob, estimator 'rls'"):
        design.gradient(sc, "vpm+dob", ["rho"], estimator="rls")
    with pytest.raises(ScenarioKeyError, match=r"'kappa' is not a smooth parameter of this loop .*grid_search"):
        design.design_parameters(sc, "vpm+dob", ["kappa"])
    with pytest.raises(ScenarioKeyError, match=r"named twice"):
        design.design_parameters(sc, "vpm+dob", ["kd", "kd"])


def test_a_coefficient_filter_has_no_cutoff_and_another_controller_no_pd_gains():
    """The paper's (44) as printed is the 62.5 Hz design, but it is given by coefficients: no cutoff to design,
    and the refusal says what to write instead (the old special case Ts = 4 ms -> 62.5 Hz is gone)."""
    sc = paper.scenario("fig5b")
    with pytest.raises(ScenarioKeyError, match=r"'q_d_cutoff_hz' does not apply to this loop \(fixed\+dob.*\): "
                                               r"method.q_d_filter is a coefficient filter, which has no cutoff"
                                               r".*kind = 'butterworth', order = 2"):
        design.design_parameters(sc, "fixed+dob", ["q_d_cutoff_hz"])
    cascade = sc.with_values({"controller": {"kind": "cascade", "kp": 20.0, "kv": 0.5}})
    with pytest.raises(ScenarioKeyError, match=r"'kd': the PD controller's kd \(37\) is not part of this loop"):
        design.design_parameters(cascade, "fixed", ["kd"])
    zero = sc.with_values({"controller.kp": 0.0, "controller.kd": 0.0, "controller.allow_unstable_loop": True})
    with pytest.raises(ScenarioKeyError, match=r"'kd' does not apply .*: the PD is zero \(kp = kd = 0\)"):
        design.design_parameters(zero, "fixed", ["kd"])


def test_values_outside_a_parameters_range_are_refused_by_name():
    sc = paper.scenario("fig5b").with_values({"method.q_d_filter": Q_62_5})
    with pytest.raises(ScenarioTypeError, match=r"design: q_d_cutoff_hz = 130.0: expected a number in \(0, 125\)"):
        design.apply_design(sc, ["q_d_cutoff_hz"], [130.0], "fixed+dob")
    with pytest.raises(ScenarioTypeError, match=r"design.box.q_d_cutoff_hz\[1\] = 130.0: expected a number in "
                                                r"\(0, 125\)"):
        design.read_spec({"method": "fixed+dob", "parameters": ["q_d_cutoff_hz"], "train": ["fig5b"],
                          "box": {"q_d_cutoff_hz": [2.0, 130.0]}, "values": {"method.q_d_filter": Q_62_5}})
    qp = _all_loop_scenario()
    with pytest.raises(ScenarioTypeError, match=r"estimator.qp.rho = -0.1: expected a number >= 0"):
        design.apply_design(qp, ["rho"], [-0.1], "vpm+dob")
    with pytest.raises(ScenarioError, match=r"2 values for 1 parameters"):
        design.apply_design(qp, ["rho"], [0.1, 0.2], "vpm+dob")


def test_a_designable_estimator_setting_must_be_a_parameter_of_the_loop():
    from toolbox.core import registry
    from toolbox.parts.estimators import QPSettings

    kind = registry.EstimatorKind("qp_frozen", registry.estimator_kind("qp").step, QPSettings,
                                  continuous=(), designable=("rho",))
    registry.register_estimator(kind)
    try:
        with pytest.raises(ModelError, match=r"designable setting 'rho' is not continuous"):
            design.design_parameters(_all_loop_scenario(), "vpm+dob", estimator="qp_frozen")
    finally:
        registry.unregister(kind)


def _richardson(f, x, i, h):
    def central(step):
        e = np.zeros_like(x)
        e[i] = step * x[i]
        return (f(x + e) - f(x - e)) / (2 * e[i])
    return (4 * central(h / 2) - central(h)) / 3


def test_the_ad_gradient_matches_finite_differences_for_every_declared_parameter():
    sc = _all_loop_scenario()
    names = list(design.SMOOTH_PARAMETERS)
    res = design.gradient(sc, "vpm+dob", names)
    J = design.cost_function(sc, "vpm+dob", names)
    for i, n in enumerate(names):
        fd = _richardson(lambda v: float(J(v)[0]), res["values"], i, 0.02)
        assert res["gradient"][i] != 0.0, n
        assert abs(fd - res["gradient"][i]) <= GRAD_RTOL * abs(res["gradient"][i]), (n, res["gradient"][i], fd)


@pytest.mark.parametrize("qs_input", ["u", "parallel_loop"])
def test_the_declared_cost_is_the_cost_of_the_scenario_apply_design_writes(qs_input):
    """At the scenario's values and at moved ones, the cost through the declared transforms equals the simulated
    RMS error of the scenario apply_design writes to the declared keys.  With the parallel loop of Fig. 2, QS's
    copy of the PD declares kp and kd too, so it moves with the controller (else the two would disagree)."""
    sc = _all_loop_scenario(**{"method.qs_input": qs_input})
    names = list(design.SMOOTH_PARAMETERS)
    J = design.cost_function(sc, "vpm+dob", names)
    x0 = np.array([p.value for p in design.design_parameters(sc, "vpm+dob", names).values()])
    for x in (x0, x0 * np.array([1.3, 0.8, 0.7, 1.2, 2.0])):
        run = simulate(design.apply_design(sc, names, x, "vpm+dob"), "vpm+dob")
        assert float(J(x)[0]) == pytest.approx(run.metrics["rms_e"], rel=COST_RTOL, abs=0)
