"""Built-in machines beyond the paper (issue 18): the EMPS benchmark drive.

The EMPS (electro-mechanical positioning system; Janot, Gautier, Brunot, "Data set and reference models of
EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019) is a prismatic joint driven by a DC motor
under a 1 kHz position loop.  Its published reference model is the axis library of :mod:`toolbox.parts.nonlinear`::

    M q'' = g_tau u - F_v q' - F_c sign(q') - offset

with g_tau = 35.15 N/V, M = 95.1089 kg, F_v = 203.5034 N s/m, F_c = 20.3935 N, offset = -3.1648 N, the drive
voltage saturated at +-10 V (the loop's ``[actuator] limit``, so that the DOB and the identification see the
applied voltage; ``plant.params.saturation`` would hide it inside the plant), and an encoder of 0.05 um
(not quantised by default: ``plant.params.quantization = 5e-8`` turns it on).  The data set's controller is
the cascade u = k_v (k_p (r - q) - v_hat) with k_p = 160.18 1/s, k_v = 243.45 V s/m and v_hat the backward
difference of the measured position (``[controller] kind = "cascade"``).

The reference is a trapezoidal-velocity program like the data set's (accelerations of about +-0.83 m/s^2, top
speed about 0.13 m/s): the ``scurve`` move out by 0.2 m and back, dwelling 0.5 s at each end, with a jerk
limit of 100 m/s^3 (the acceleration ramps in 8 ms: a trapezoid to the eye, and C^2 so that the model-based
feedforward's r'' exists), over 10 s (10,000 samples).

The linear part the feedforward, the VPM and the DOB invert is the ZOH of g_tau / (M s^2 + F_v s)
(:func:`toolbox.parts.nonlinear.axis_linear_part`).  Its sampling zero is at -0.99929, so the exact inverse would
ring for seconds: the scenarios use ``method.inverse = "zpetc"``.  theta bounds [0.6, 1.2] hold the payload
case's theta = 1 / 1.3 = 0.77 with margin.

``method.inverse_order = "post"`` here, not the paper's "pre": "pre" divides the reference by theta_m before
the inverse, whose gain on second differences is M / (g Ts^2) = 2.7e6 V/m, so a change of theta_m by 1e-3 from
one sample to the next on r = 0.2 m asks for about 500 V; the drive saturates and the loop loses the reference
(vpm+dob rms_e 5.3e-2 m with the closed form, 2.7e-2 m with RLS, against 6.8e-7 m with "post", on ``emps``).

``emps_payload`` is ``emps`` with the mass stepping up by 30 % at 5 s (``[plant.theta]`` a step from 1 to
1 / 1.3 on ``theta_parameter = "mass"``: theta = M0 / M).

**gILC's pendulum** (Volckaert et al. 2013, the tutorial ``b_tutorial1`` of meco-group/gilc): a pendulum driven
by a torque, open loop, stated as a discrete-time model by forward Euler at 500 Hz::

    x1(k+1) = x1(k) + Ts x2(k),
    x2(k+1) = x2(k) + Ts / (I + m L^2) (-c x2(k) - 9.81 m L sin x1(k) + u(k) + d(k)),    y(k) = x1(k),

(:func:`pendulum_ode` with ``integrator = "euler"``, ``substeps = 1``), I = 0.006, L = 0.3, the plant m = 0.5,
c = 0.1 and gILC's model m = 0.495, c = 0.105; the reference swings it to 180 degrees and back over N = 2000
samples (:func:`pendulum_reference`, gILC's ``a_create_reference``).  :func:`pendulum_scenario_dict` poses that
problem to the law ``nlp`` (no controller: kp = kd = 0).
"""

from __future__ import annotations

import copy
from typing import Any

import casadi as ca
import numpy as np

from .parts.nonlinear import axis_linear_part
from .scenario import Scenario, register_builtin_scenarios

__all__ = ["EMPS", "PENDULUM", "SCENARIOS", "pendulum_ode", "pendulum_reference", "pendulum_scenario_dict",
           "scenario", "scenario_dict"]

#: The published EMPS reference model and controller (module docstring).
EMPS: dict[str, float] = {"mass": 95.1089, "gain": 35.15, "viscous": 203.5034, "coulomb": 20.3935,
                          "offset": -3.1648, "saturation": 10.0, "encoder": 5e-8, "kp": 160.18, "kv": 243.45}
PAYLOAD_STEP = 1.3       #: the mass after the payload step, relative to M0
PAYLOAD_AT = 5.0         #: the time of the payload step [s]


def _emps() -> dict[str, Any]:
    params = {k: EMPS[k] for k in ("mass", "gain", "viscous", "coulomb", "offset")}
    params.update({"friction": "sign", "substeps": 10, "theta_parameter": "mass"})
    num, den = axis_linear_part(params)
    return {
        "name": "emps", "Ts": 1e-3, "duration": 10.0,
        "description": "EMPS drive (Janot et al. 2019): M q'' = g u - F_v q' - F_c sign(q') - offset, cascade "
                       "controller, trapezoidal-velocity moves",
        "plant": {"kind": "ode", "continuous": {"num": num, "den": den}, "discretize": "zoh", "params": params,
                  "theta": {"kind": "constant", "value": 1.0}},
        "controller": {"kind": "cascade", "kp": EMPS["kp"], "kv": EMPS["kv"]},
        # the drive's +-10 V as the loop's actuator, so that the DOB and QS see the applied voltage (anti-windup)
        "actuator": {"limit": EMPS["saturation"]},
        "reference": {"kind": "scurve", "distance": 0.2, "v_max": 0.13, "a_max": 0.83, "j_max": 100.0,
                      "dwell": 0.5},
        "method": {"feedforward": "fixed", "inverse": "zpetc", "estimator": "closed_form", "bounds": [0.6, 1.2],
                   "inverse_order": "post"},
    }


def _emps_payload() -> dict[str, Any]:
    d = _emps()
    d["name"] = "emps_payload"
    d["description"] = f"EMPS with the mass stepping up by {PAYLOAD_STEP - 1:.0%} at {PAYLOAD_AT:g} s (theta = M0 / M)"
    d["plant"]["theta"] = {"kind": "step", "at": PAYLOAD_AT, "before": 1.0, "after": 1.0 / PAYLOAD_STEP}
    return d


#: gILC's pendulum (module docstring): the plant's parameters, and the model's that differ.
PENDULUM: dict[str, Any] = {"I": 0.006, "m": 0.5, "L": 0.3, "c": 0.1, "Ts": 1 / 500.0,
                            "model": {"m": 0.495, "c": 0.105}}


def pendulum_ode(x, u, p, d):
    """x' of gILC's pendulum (module docstring): ``p`` holds I, m, L, c; u and d torques."""
    J = p["I"] + p["m"] * p["L"] ** 2
    return [x[1], (-p["c"] * x[1] - 9.81 * p["m"] * p["L"] * ca.sin(x[0]) + u + d) / J]


def pendulum_reference(newpos_deg: float = 180.0) -> np.ndarray:
    """gILC's reference (``a_create_reference.py``, N = 2000): a trapezoidal velocity out to ``newpos_deg``,
    a hold, and back; its float slice indices ported to integers, the one change it needs on today's numpy."""
    twait, tac, tvel, thold = 190, 30, 500, 500
    N = 2 * twait + 4 * tac + 2 * tvel + thold
    v = np.zeros(N)
    v[twait:twait + tac] = np.linspace(0, tac, tac)
    v[twait + tac:twait + tac + tvel] = tac
    v[twait + tac + tvel:twait + 2 * tac + tvel] = np.linspace(tac, 0, tac)
    v[twait + 2 * tac + tvel + thold:twait + 3 * tac + tvel + thold] = np.linspace(0, -tac, tac)
    v[twait + 3 * tac + tvel + thold:twait + 3 * tac + 2 * tvel + thold] = -tac
    v[twait + 3 * tac + 2 * tvel + thold:twait + 4 * tac + 2 * tvel + thold] = np.linspace(-tac, 0, tac)
    ref = np.cumsum(v)
    return newpos_deg * (np.pi / 180) * ref / np.amax(ref)


def pendulum_scenario_dict(reference_file: str, trials: int = 5) -> dict[str, Any]:
    """gILC's tutorial posed to ``ilc:nlp`` (module docstring): the reference from ``reference_file`` (one value a
    sample, :func:`pendulum_reference` written out), the model's parameters in ``[ilc.nlp.model_params]``, an
    input correction without regularisation and no input weights, as gILC's; first = "plan" (gILC's first trial
    is its plan on the model); IPOPT's tol 1e-10 as gILC's, with ``scaling = "gradient"`` (its stop then means
    what gILC's means).  The ODE is named ``toolbox.machines:pendulum_ode``: trust ``toolbox.machines``
    (``--allow-import toolbox.machines``) to run it."""
    P = PENDULUM
    J = P["I"] + P["m"] * P["L"] ** 2
    params = {"ode": "toolbox.machines:pendulum_ode", "states": 2, "integrator": "euler", "substeps": 1,
              "parameters": {k: P[k] for k in ("I", "m", "L", "c")}}
    return {
        "name": "gilc_pendulum", "Ts": P["Ts"], "duration": 2000 * P["Ts"],
        "description": "gILC's tutorial pendulum (Volckaert et al. 2013): open loop, forward Euler at 500 Hz",
        "plant": {"kind": "ode", "params": params,
                  "continuous": {"num": [1.0], "den": [J, P["c"], 9.81 * P["m"] * P["L"]]},
                  "discretize": "zoh", "theta": {"kind": "constant", "value": 1.0}},
        "controller": {"kind": "pd", "kp": 0.0, "kd": 0.0},
        "reference": {"kind": "table", "file": reference_file},
        "method": {"feedforward": "none"},
        "ilc": {"law": "nlp", "trials": trials, "nlp": {
            "correction": "input", "regularization": 0.0, "weight_dt": 0.0, "weight_s": 0.0, "first": "plan",
            "tol": 1e-10, "scaling": "gradient", "model_params": {"parameters": dict(P["model"])}}},
    }


_SCENARIOS = {"emps": _emps, "emps_payload": _emps_payload}
#: The built-in scenarios this module registers.
SCENARIOS = tuple(_SCENARIOS)


def scenario_dict(name: str) -> dict[str, Any]:
    """The TOML-shaped dict of a built-in machine scenario (a copy, safe to edit)."""
    return copy.deepcopy(_SCENARIOS[name]())


def scenario(name: str) -> Scenario:
    return Scenario.from_dict(scenario_dict(name))


register_builtin_scenarios(SCENARIOS, scenario)
