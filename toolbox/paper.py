"""Every constant of Section V of Zhang, Wang & Tomizuka (2020), with its equation number,
and the cases of Figs. 4 and 5 as named built-in scenarios.

Observation, checked in ``tests/test_systems.py::test_paper_plant_is_zoh_of_motor_model``: P(z) of eq. (36) is the
zero-order-hold discretisation at Ts = 4 ms of ``1 / (s (s + 2))`` to the four
digits printed (a motor with an integrator and a 0.5 s mechanical time constant).

The Fig. 5 caption and the text of Section V-B disagree on cases (c) and (d).
The text: (c) is the sine over the seeking range (42), (d) is rule (41) with the
disturbance (43) (it "uses the obtained parameters in Fig. 4(d)").  The caption:
(c) is "constant 1 with the disturbance", (d) "a sine over the set seeking range".
Both readings are provided: ``fig5c``/``fig5d`` follow the text,
``fig5c_caption`` (theta = 1 with (43)) and ``fig5d_caption`` (the same as
``fig5c``) follow the caption.
"""

from __future__ import annotations

import copy
from typing import Any

from .errors import ScenarioKeyError
from .scenario import Scenario, register_builtin_scenarios

__all__ = [
    "P_NUM", "P_DEN", "TS", "KP", "KD", "R_AMPLITUDE", "R_OMEGA",
    "THETA_LINE", "THETA_SINE", "THETA_SINE_OVER_RANGE", "D_AMPLITUDE", "D_GAIN",
    "Q_NUM", "Q_DEN", "P_PRIME_NUM", "P_PRIME_DEN", "SWITCH_TIME", "THETA_BOUNDS", "DURATION",
    "SCENARIOS", "scenario", "scenario_dict",
]

#: eq. (36): P(z) = (0.7979e-5 z + 0.7957e-5) / (z^2 - 1.992 z + 0.992), its numerator
P_NUM = (0.7979e-5, 0.7957e-5)
#: eq. (36): P's denominator
P_DEN = (1.0, -1.992, 0.992)
#: below eq. (37): "Ts is the sampling period and set for 0.004 s"
TS = 0.004
#: eq. (37): C(z) = 4 + 10 (z - 1) / (Ts z), its proportional gain
KP = 4.0
#: eq. (37): C's derivative gain
KD = 10.0
#: eq. (38): r(k) = 1.4 sin(k Ts), its amplitude
R_AMPLITUDE = 1.4
#: eq. (38): r's frequency [rad/s]
R_OMEGA = 1.0
#: eq. (40): theta_1 = 1.0 + 0.01 k Ts
THETA_LINE = {"kind": "line", "offset": 1.0, "slope": 0.01}
#: eq. (41): theta_1 = 1.0 + 0.1 sin(k Ts)
THETA_SINE = {"kind": "sine", "offset": 1.0, "amplitude": 0.1, "omega": 1.0}
#: eq. (42): theta_1 = 1.0 + 0.4 sin(k Ts), beyond the seeking range [0.8, 1.4]
THETA_SINE_OVER_RANGE = {"kind": "sine", "offset": 1.0, "amplitude": 0.4, "omega": 1.0}
#: eq. (43): d(k) = 0.01 cos(0.2 y(k-1)), its amplitude
D_AMPLITUDE = 0.01
#: eq. (43): the gain on y(k-1)
D_GAIN = 0.2
#: eq. (44): Q_d(z) = Q(z) = (0.2929 z^2 + 0.5858 z + 0.2929) / (z^2 - 1.301e-16 z + 0.1716),
#: a 2nd-order Butterworth low-pass at fs/4 = 62.5 Hz; its numerator
Q_NUM = (0.2929, 0.5858, 0.2929)
#: eq. (44): Q's denominator
Q_DEN = (1.0, -1.301e-16, 0.1716)
#: eq. (45): P'(z) = (0.85e-5 z + 0.4e-5) / (z^2 - 1.992 z + 0.992), from the 6th second; its numerator
P_PRIME_NUM = (0.85e-5, 0.4e-5)
#: eq. (45): P's denominator, unchanged
P_PRIME_DEN = P_DEN
#: eq. (45): the time of the switch from P to P' [s]
SWITCH_TIME = 6.0
#: Section V-A: "the set seeking range theta_1 in [0.8, 1.4]"
THETA_BOUNDS = (0.8, 1.4)
#: Figs. 4 and 5: time axes to 40 s
DURATION = 40.0


def _base(name: str, description: str, theta: dict[str, Any], disturbance: dict[str, Any] | None = None,
          switch: bool = False) -> dict[str, Any]:
    plant: dict[str, Any] = {"num": list(P_NUM), "den": list(P_DEN), "theta_acts_on": "output",
                             "theta": dict(theta)}
    if switch:
        plant["switch"] = {"at": SWITCH_TIME, "num": list(P_PRIME_NUM), "den": list(P_PRIME_DEN)}
    return {
        "name": name,
        "description": description,
        "Ts": TS,
        "duration": DURATION,
        "plant": plant,
        "disturbance": disturbance or {"kind": "none"},
        "reference": {"kind": "sine", "amplitude": R_AMPLITUDE, "omega": R_OMEGA},
        "controller": {"kind": "pd", "kp": KP, "kd": KD},
        # the paper's proposed method: VPM feedforward with the DOB (Fig. 3), theta by the seek
        "method": {"feedforward": "vpm", "dob": True, "inverse": "exact", "estimator": "seek",
                   "bounds": list(THETA_BOUNDS)},
    }


_D43 = {"kind": "output_cosine", "amplitude": D_AMPLITUDE, "gain": D_GAIN}
_THETA_ONE = {"kind": "constant", "value": 1.0}

_SCENARIOS: dict[str, dict[str, Any]] = {
    d["name"]: d
    for d in (
        _base("fig4a", "Fig. 4(a): identification, theta line (40)", THETA_LINE),
        _base("fig4b", "Fig. 4(b): identification, theta sine (41)", THETA_SINE),
        _base("fig4c", "Fig. 4(c): identification, theta sine over the seeking range (42)", THETA_SINE_OVER_RANGE),
        _base("fig4d", "Fig. 4(d): identification, theta sine (41) with disturbance (43)", THETA_SINE, _D43),
        _base("fig5a", "Fig. 5(a): tracking, theta line (40)", THETA_LINE),
        _base("fig5b", "Fig. 5(b): tracking, theta sine (41)", THETA_SINE),
        _base("fig5c", "Fig. 5(c) per the text: theta sine over the seeking range (42)", THETA_SINE_OVER_RANGE),
        _base("fig5d", "Fig. 5(d) per the text: theta sine (41) with disturbance (43)", THETA_SINE, _D43),
        _base("fig5e", "Fig. 5(e): theta sine (41), plant switch P -> P' (45) at 6 s", THETA_SINE, switch=True),
        _base("fig5c_caption", "Fig. 5(c) per the caption: theta = 1 with disturbance (43)", _THETA_ONE, _D43),
        _base("fig5d_caption", "Fig. 5(d) per the caption: sine over the seeking range (42), = fig5c",
              THETA_SINE_OVER_RANGE),
    )
}

#: Names of the built-in scenarios, in the paper's order.
SCENARIOS: tuple[str, ...] = tuple(_SCENARIOS)


def scenario_dict(name: str) -> dict[str, Any]:
    """The TOML-shaped dict of a built-in scenario (a copy, safe to edit)."""
    if name not in _SCENARIOS:
        raise ScenarioKeyError(f"unknown built-in scenario {name!r}; expected one of {', '.join(SCENARIOS)}")
    return copy.deepcopy(_SCENARIOS[name])


def scenario(name: str) -> Scenario:
    """A built-in scenario as a validated :class:`~toolbox.scenario.Scenario`."""
    return Scenario.from_dict(scenario_dict(name))


register_builtin_scenarios(SCENARIOS, scenario)
