"""A controller kind as a user would write one, in one file (``--plugin tests.plugin_pid``): a PID.

    [controller]
    kind = "pid"
    kp = 4.0
    ki = 2.0      # on Ts z / (z - 1), the backward-rectangle integral
    kd = 10.0     # on (z - 1) / (Ts z), as eq. (37)

Its LTI pair (C, None) is what the frozen-theta analysis, the stability checks, the ILC's sensitivity, the DOB
and codegen read; its block declares kp, ki and kd as design parameters (``toolbox.core.blocks.Designable``), so
``python -m toolbox design`` tunes them like the built-in PD's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import control

from toolbox.core.blocks import Designable, LTIBlock
from toolbox.core.registry import ControllerKind, register_controller
from toolbox.core.schema import check_number
from toolbox.core.sections import key
from toolbox.parts.controllers import ControllerSettings

#: What each gain is, for design specs and the docs.
DESIGN_NAMES = {"kp": "the PID's proportional gain", "ki": "the PID's integral gain", "kd": "the PID's derivative gain"}


def pid_numerator(kp, ki, kd, Ts: float):
    """C = kp + ki Ts z / (z - 1) + kd (z - 1) / (Ts z) over the denominator z (z - 1): its numerator, descending
    powers of z (numbers or CasADi symbols)."""
    return [kp + ki * Ts + kd / Ts, -kp - 2.0 * kd / Ts, kd / Ts]


@dataclass(frozen=True, kw_only=True)
class PID(ControllerSettings):
    """``kind = "pid"``: C = kp + ki Ts z / (z - 1) + kd (z - 1) / (Ts z)."""

    kind: ClassVar[str] = "pid"
    KEYS: ClassVar[tuple[str, ...]] = ("kp", "ki", "kd")
    kp: float = key(doc="proportional gain")
    ki: float = key(doc="integral gain [1/s], >= 0")
    kd: float = key(doc="derivative gain [s]")

    def two_dof(self, Ts: float):
        return control.tf(pid_numerator(self.kp, self.ki, self.kd, Ts), [1.0, -1.0, 0.0], Ts), None

    @classmethod
    def _read(cls, table, where, Ts):
        return {"kp": check_number(table["kp"], f"{where}.kp"),
                "ki": check_number(table["ki"], f"{where}.ki", nonnegative=True),
                "kd": check_number(table["kd"], f"{where}.kd")}


@dataclass(frozen=True)
class PIDController(LTIBlock):
    """The PID's block: an LTI block of C that declares its three gains and maps them to its numerator."""

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    Ts: float = 1.0

    def designables(self) -> tuple[Designable, ...]:
        return tuple(Designable(n, f"controller.{n}", DESIGN_NAMES[n], float(getattr(self, n)),
                                (0.0, math.inf, "()" if n == "kp" else "[)")) for n in ("kp", "ki", "kd"))

    def design(self, values):
        return {"b": ca.vertcat(*pid_numerator(values["kp"], values["ki"], values["kd"], self.Ts))}


def _pid_blocks(scenario) -> tuple:
    c = scenario.controller
    return (PIDController("controller", scenario.controller_parts[0], "e_meas", "u_fb", kp=c.kp, ki=c.ki, kd=c.kd,
                          Ts=float(scenario.Ts)),)


PID_KIND = register_controller(ControllerKind("pid", PID, "kp + ki Ts z / (z - 1) + kd (z - 1) / (Ts z) (a plugin)",
                                              build=_pid_blocks, design_names=DESIGN_NAMES))
