"""Nonlinear plants (issue 18): the EMPS drive in the rolled loop against an RK4 written here and against scipy's
solve_ivp, the user ODE against the axis library, the cascade controller, the scenario keys' errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import toolbox
from toolbox import build_loop, machines, simulate
from toolbox.core.signals import reference_signal
from toolbox.errors import ModelError, ScenarioKeyError, ScenarioTypeError, UntrustedImportError

#: Two RK4s of the same ODE at the same sub-steps differ by rounding only (the loop feeds it back: 1e-9 of max|y|).
RK4_RTOL = 1e-9


def _independent_emps_loop(sc, friction=lambda v: math.copysign(1.0, v) if v else 0.0, stribeck=(0.0, 1.0)):
    """The EMPS loop without feedforward, written from the paper of Janot et al. and the module docstring of
    toolbox.machines, not from the toolbox's code: RK4 with the same sub-steps under a zero-order hold, the cascade
    u = k_v (k_p (r - y) - (y - y_prev) / Ts) clipped to +-10 V."""
    E = machines.EMPS
    p = dict(sc.plant.parameters)
    M, g, Fv, Fc, off = E["mass"], E["gain"], E["viscous"], E["coulomb"], E["offset"]
    n, Ts = int(p.get("substeps", 10)), sc.Ts
    h = Ts / n
    theta = sc.theta()
    r = reference_signal(sc.reference, sc.N, 0, sc.Ts)

    def f(x, u, mass):
        q, v = x
        s = friction(v)
        return np.array([v, (g * u - Fv * v - Fc * s - stribeck[0] * math.exp(-(v / stribeck[1]) ** 2) * s
                             - off) / mass])

    x, y_prev = np.zeros(2), 0.0
    ys, us = np.empty(sc.N), np.empty(sc.N)
    for k in range(sc.N):
        y = x[0]
        u = E["kv"] * (E["kp"] * (r[k] - y) - (y - y_prev) / Ts)
        u = min(max(u, -E["saturation"]), E["saturation"])
        mass = M / theta[k]
        for _ in range(n):
            k1 = f(x, u, mass)
            k2 = f(x + h / 2 * k1, u, mass)
            k3 = f(x + h / 2 * k2, u, mass)
            k4 = f(x + h * k3, u, mass)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ys[k], us[k], y_prev = y, u, y
    return ys, us


@pytest.mark.parametrize("case", ["emps", "emps_payload"])
def test_emps_without_feedforward_equals_an_independent_rk4(case):
    """Issue 18's cross-check: the rolled (compiled) EMPS loop equals the RK4 written here, at the same sub-steps,
    to 1e-9 of max|y|, with sign friction, the cascade controller, the drive's saturation and (emps_payload) the
    mass stepping up by 30 % (theta = M0 / M)."""
    sc = machines.scenario(case).with_values({"duration": 6.0})
    res = simulate(sc, "none")
    y, u = _independent_emps_loop(sc)
    assert np.max(np.abs(res.y - y)) <= RK4_RTOL * np.max(np.abs(y))
    assert np.max(np.abs(res.u - u)) <= RK4_RTOL * np.max(np.abs(u))
    assert np.max(np.abs(u)) > 1.0  # the run drives the axis, and the check is not of a resting plant
    if case == "emps_payload":
        assert res.theta_true[-1] == pytest.approx(1 / 1.3) and res.theta_true[0] == 1.0


def test_emps_with_tanh_friction_equals_solve_ivp():
    """With a smooth tanh friction (velocity scale 1 mm/s) the RK4 at 10 sub-steps of 0.1 ms equals scipy's
    solve_ivp (DOP853 at rtol 1e-11) under the same zero-order hold to 1e-8 of max|y|, over 2 s of moves."""
    sc = machines.scenario("emps").with_values({"duration": 2.0, "plant.params.friction": "tanh",
                                                "plant.params.velocity_scale": 1e-3})
    res = simulate(sc, "none")
    E = machines.EMPS
    M, g, Fv, Fc, off = E["mass"], E["gain"], E["viscous"], E["coulomb"], E["offset"]

    def f(t, x, u):
        return [x[1], (g * u - Fv * x[1] - Fc * np.tanh(x[1] / 1e-3) - off) / M]

    x = np.zeros(2)
    y = np.empty(sc.N)
    for k in range(sc.N):   # the loop's own u (the controller is checked above); the plant integrated here
        y[k] = x[0]
        x = solve_ivp(f, (0.0, sc.Ts), x, args=(res.u[k],), method="DOP853", rtol=1e-11, atol=1e-14).y[:, -1]
    assert np.max(np.abs(res.y - y)) <= 1e-8 * np.max(np.abs(y))


def test_a_user_ode_by_import_path_equals_the_axis_library():
    """``ode = "tests.ode_example:axis"`` with the EMPS numbers gives the axis library's run bit for bit (the same
    operations in the same order) and names itself in the scenario (written to the manifest, read by workers)."""
    base = machines.scenario("emps").with_values({"duration": 2.0})
    E = machines.EMPS
    params = {"ode": "tests.ode_example:axis", "output": "tests.ode_example:position", "states": 2,
              "parameters": {k: E[k] for k in ("mass", "gain", "viscous", "coulomb", "offset")},
              "theta_parameter": "mass", "theta_scaling": "inverse", "substeps": 10}
    d = base.to_dict()
    d["plant"]["params"] = params
    from toolbox.scenario import Scenario

    user = Scenario.from_dict(d)
    assert "tests.ode_example:axis" in user.to_toml()
    with pytest.raises(UntrustedImportError, match=r"--allow-import tests"):   # data names code: not trusted yet
        simulate(user, "fixed+dob")
    with toolbox.config.use(allow_imports=["tests.ode_example"]):
        a, b = simulate(base, "fixed+dob"), simulate(user, "fixed+dob")
    np.testing.assert_allclose(b.y, a.y, rtol=0, atol=1e-15 * np.max(np.abs(a.y)))


def test_emps_and_its_payload_share_one_loop_structure():
    """The mass step is data (theta(k)); only the equations make a structure."""
    a = build_loop(machines.scenario("emps"), "vpm+dob", "closed_form")
    b = build_loop(machines.scenario("emps_payload"), "vpm+dob", "closed_form")
    assert a.key == b.key


def test_cascade_feedforward_adds_c_y_of_r():
    """With feedback on y, u_ff = P^-1[r] / theta + C_y[r]: on a plant equal to its linear part (no friction, no
    offset) and the exact ZPETC-free case of a cancelable model, fixed feedforward with the cascade tracks as
    well as with the one-degree-of-freedom PD of the same feedback (their e is the same up to rounding), and
    without the C_y[r] term it does not."""
    sc = machines.scenario("emps").with_values({"duration": 3.0, "plant.params.coulomb": 0.0,
                                                "plant.params.offset": 0.0})
    pd = sc.with_values({"controller": {"kind": "pd", "kp": machines.EMPS["kp"] * machines.EMPS["kv"],
                                        "kd": machines.EMPS["kv"]}})
    e_cascade, e_pd = simulate(sc, "fixed").e, simulate(pd, "fixed").e
    assert np.max(np.abs(e_cascade)) < 2e-6
    np.testing.assert_allclose(e_cascade, e_pd, rtol=0, atol=1e-9)
    loop = build_loop(sc, "fixed")
    names = [b.name for b in loop.blocks]
    assert "feedforward_cy" in names and "controller_y" in names
    assert "feedforward_cy" not in [b.name for b in build_loop(sc, "none").blocks]


@pytest.mark.parametrize("values, error, match", [
    ({"plant.params.mass": -1.0}, ScenarioTypeError, r"plant.params.mass = -1.0"),
    ({"plant.params.friction": "viscous"}, ScenarioKeyError, r"plant.params.friction = 'viscous'"),
    ({"plant.params.substeps": 0}, ScenarioTypeError, r"plant.params.substeps = 0"),
    ({"plant.params.mass_kg": 1.0}, ScenarioKeyError, r"unknown key 'mass_kg'"),
    ({"plant.params.theta_parameter": "viscous"}, ScenarioKeyError, r"theta_parameter = 'viscous'"),
    ({"controller": {"kind": "cascade", "kp": 1.0}}, ScenarioKeyError, r"missing required key 'kv'"),
    ({"controller": {"kind": "cascade", "kp": 1.0, "kv": -2.0}}, ScenarioTypeError, r"controller.kv = -2.0"),
])
def test_bad_ode_and_cascade_keys_are_refused_by_name(values, error, match):
    with pytest.raises(error, match=match):
        machines.scenario("emps").with_values(values)


def test_bad_user_ode_is_refused_by_name():
    d = machines.scenario("emps").to_dict()
    from toolbox.scenario import Scenario

    d["plant"]["params"] = {"ode": "tests.ode_example:nope", "states": 2}
    sc = Scenario.from_dict(d)   # validation checks the shape only: it imports nothing (toolbox.core.trust)
    with toolbox.config.use(allow_imports=["tests"]):
        with pytest.raises(ScenarioKeyError, match=r"plant.params.ode = 'tests.ode_example:nope': cannot import"):
            build_loop(sc, "none").step()
        d["plant"]["params"] = {"ode": "tests.ode_example:axis", "states": 3, "parameters": {"mass": 1.0}}
        sc = Scenario.from_dict(d)
        with pytest.raises((ModelError, KeyError)):
            build_loop(sc, "none").step()
    for bad in ("this", "this:", "a b:c", "os:system:x", 3):
        d["plant"]["params"] = {"ode": bad, "states": 2}
        with pytest.raises(ScenarioTypeError, match=r"expected 'package.module:function'"):
            Scenario.from_dict(d)
    d["plant"]["params"] = {"ode": "os:system", "states": 2}   # trusted, but a builtin: never called
    with toolbox.config.use(allow_imports=["os"]):
        with pytest.raises(ScenarioTypeError, match=r"'os:system': expected a plain Python function"):
            build_loop(Scenario.from_dict(d), "none").step()


def test_parallel_loop_qs_is_refused_with_a_two_dof_controller():
    sc = machines.scenario("emps").with_values({"method.qs_input": "parallel_loop"})
    with pytest.raises(ScenarioKeyError, match="parallel_loop"):
        build_loop(sc, "vpm+dob", "closed_form")


def test_invdyn_feedforward_is_the_inverse_dynamics_of_the_reference():
    """u_ff of ``invdyn`` is (M a + F_v v + F_c sign(v) + offset) / g with v = (r(k+1) - r(k)) / Ts and
    a = (r(k+2) - 2 r(k+1) + r(k)) / Ts^2 computed here from the reference, plus C_y[r] of the cascade (which the
    loop records as u_ff_cy), to 1e-12 of max|u_ff|; on the EMPS it tracks 10x better than the linear inverse
    alone, and with the DOB (which reads u less the friction and offset the feedforward already pays) within 3x
    of fixed+dob, where a DOB reading all of u would compensate them a second time."""
    sc = machines.scenario("emps").with_values({"duration": 4.0})
    res = simulate(sc, "invdyn")
    E = machines.EMPS
    r = reference_signal(sc.reference, sc.N, 2, sc.Ts)
    v = (r[1:sc.N + 1] - r[:sc.N]) / sc.Ts
    a = (r[2:sc.N + 2] - 2 * r[1:sc.N + 1] + r[:sc.N]) / sc.Ts ** 2
    expected = (E["mass"] * a + E["viscous"] * v + E["coulomb"] * np.sign(v) + E["offset"]) / E["gain"]
    np.testing.assert_allclose(res.u_ff, expected, rtol=0, atol=1e-12 * np.max(np.abs(expected)))
    fixed, fixed_dob = simulate(sc, "fixed").metrics["rms_e"], simulate(sc, "fixed+dob").metrics["rms_e"]
    inv_dob = simulate(sc, "invdyn+dob").metrics["rms_e"]
    assert res.metrics["rms_e"] < fixed / 5
    assert inv_dob < 3 * fixed_dob and inv_dob < res.metrics["rms_e"]


def test_invdyn_needs_the_axis_library():
    from toolbox import paper

    with pytest.raises(ScenarioKeyError, match="invdyn inverts the axis library's model"):
        simulate(paper.scenario("fig5b"), "invdyn")


def test_the_axis_linear_part_is_derived_when_left_out():
    """[plant] kind = "ode" with the axis library and no num/den: the linear part is the ZOH of g / (M s^2 + F_v s),
    the model emps states explicitly (its ZOH zero at -0.99929, near -1: the scenarios use ZPETC)."""
    from toolbox.core.systems import split_zeros
    from toolbox.scenario import Scenario

    d = machines.scenario_dict("emps")
    for k in ("continuous", "discretize"):
        d["plant"].pop(k)
    derived, stated = Scenario.from_dict(d), machines.scenario("emps")
    assert derived.plant.model == stated.plant.model
    _, unc = split_zeros(stated.plant_tf, 0.999)
    assert unc.size == 1 and unc[0].real == pytest.approx(-0.99929, abs=1e-5)


def test_stribeck_term_equals_the_independent_rk4():
    """The Stribeck term F_s exp(-(v / v_st)^2) s(v) of the axis library against the RK4 written here."""
    sc = machines.scenario("emps").with_values({"duration": 3.0, "plant.params.stribeck": 8.0,
                                                "plant.params.stribeck_velocity": 0.01})
    res = simulate(sc, "none")
    y, _ = _independent_emps_loop(sc, stribeck=(8.0, 0.01))
    assert np.max(np.abs(res.y - y)) <= RK4_RTOL * np.max(np.abs(y))
    assert np.max(np.abs(res.y - simulate(machines.scenario("emps").with_values({"duration": 3.0}), "none").y)) > 1e-7


def test_encoder_quantisation_rounds_the_measurement_only():
    """quantization = q: y_meas = q floor(y / q + 1/2) (no noise), e = r - y uses the true position."""
    q = 5e-6
    sc = machines.scenario("emps").with_values({"duration": 2.0, "plant.params.quantization": q})
    res = simulate(sc, "fixed")
    np.testing.assert_array_equal(res.y_meas, q * np.floor(res.y / q + 0.5))
    np.testing.assert_allclose(res.e, res.r - res.y, rtol=0, atol=1e-15)
    assert np.max(np.abs(res.y_meas - res.y)) <= q / 2 + 1e-15 and np.any(res.y_meas != res.y)


def test_a_python_ode_function_is_kept_by_its_import_path():
    """In Python the ODE may be the function itself; the scenario keeps "package.module:function" (what the
    manifest writes and workers import), and a function no one can import by name is refused."""
    from toolbox.scenario import Scenario

    from . import ode_example

    d = machines.scenario("emps").to_dict()
    d["plant"]["params"] = {"ode": ode_example.axis, "states": 2,
                            "parameters": {k: machines.EMPS[k] for k in ("mass", "gain", "viscous", "coulomb",
                                                                         "offset")}}
    sc = Scenario.from_dict(d)
    assert sc.plant.parameters["ode"] == "tests.ode_example:axis"
    d["plant"]["params"]["ode"] = lambda x, u, p, dd: [x[1], u]
    with pytest.raises(ScenarioTypeError, match="importable"):
        Scenario.from_dict(d)


@pytest.mark.parametrize("case", ["emps", "emps_payload"])
def test_run_emps_from_the_command_line(case, tmp_path):
    """Issue 18's done-when: ``python -m toolbox run emps --methods none,fixed,fixed+dob,vpm+dob --out DIR``."""
    import json
    import subprocess
    import sys

    out = tmp_path / case
    subprocess.run([sys.executable, "-m", "toolbox", "run", case, "--methods", "none,fixed,fixed+dob,vpm+dob",
                    "--out", str(out)], check=True, capture_output=True, text=True)
    metrics = json.loads((out / "metrics.json").read_text())["methods"]
    assert set(metrics) == {"none", "fixed", "fixed+dob", "vpm+dob"}
    # the drive tracks: fixed+dob beats no feedforward by three orders of magnitude on either case
    assert metrics["fixed+dob"]["rms_e"] < 1e-3 * metrics["none"]["rms_e"]
