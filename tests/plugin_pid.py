"""A controller kind as a user would write one, in one file (``--plugin tests.plugin_pid``): a PID.

    [controller]
    kind = "pid"
    kp = 4.0
    ki = 2.0      # on Ts z / (z - 1), the backward-rectangle integral
    kd = 10.0     # on (z - 1) / (Ts z), as eq. (37)

Its LTI pair (C, None) is all the toolbox needs: the loop's controller block, the frozen-theta analysis and the
stability checks, the ILC's sensitivity, the DOB and codegen follow from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import control

from toolbox.core.registry import ControllerKind, register_controller
from toolbox.core.schema import check_number
from toolbox.core.sections import key
from toolbox.parts.controllers import ControllerSettings


@dataclass(frozen=True, kw_only=True)
class PID(ControllerSettings):
    """``kind = "pid"``: C = kp + ki Ts z / (z - 1) + kd (z - 1) / (Ts z)."""

    kind: ClassVar[str] = "pid"
    KEYS: ClassVar[tuple[str, ...]] = ("kp", "ki", "kd")
    kp: float = key(doc="proportional gain")
    ki: float = key(doc="integral gain [1/s], >= 0")
    kd: float = key(doc="derivative gain [s]")

    def two_dof(self, Ts: float):
        z = control.tf([1.0, 0.0], [1.0], Ts)
        return self.kp + self.ki * Ts * z / (z - 1) + self.kd * (z - 1) / (Ts * z), None

    @classmethod
    def _read(cls, table, where, Ts):
        return {"kp": check_number(table["kp"], f"{where}.kp"),
                "ki": check_number(table["ki"], f"{where}.ki", nonnegative=True),
                "kd": check_number(table["kd"], f"{where}.kd")}


PID_KIND = register_controller(ControllerKind("pid", PID, "kp + ki Ts z / (z - 1) + kd (z - 1) / (Ts z) (a plugin)"))
