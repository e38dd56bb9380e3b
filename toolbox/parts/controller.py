"""The feedback controller C of Fig. 1 as a loop block.

Every controller is an LTI block on the measured error (:class:`toolbox.core.blocks.LTIBlock`; the two-degree-of-
freedom ones are two, :mod:`toolbox.assembly.assemble`).  The PD of eq. (37),
``C = kp + kd (z - 1) / (Ts z)``, is the one whose gains design by optimisation tunes (:mod:`toolbox.design`):
its block declares kp and kd and maps them to its numerator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..core.blocks import Designable, LTIBlock
from ..errors import ModelError

__all__ = ["PDController", "pd_numerator"]


def pd_numerator(kp: Any, kd: Any, Ts: float) -> Any:
    """The numerator b of eq. (37) over the denominator z, as the DirectForm layout holds it:
    ``[kp + kd / Ts, -kd / Ts]`` (numbers or CasADi symbols)."""
    return ca.vertcat(kp + kd / Ts, -kd / Ts)


@dataclass(frozen=True)
class PDController(LTIBlock):
    """The PD controller of eq. (37) on ``input``: an :class:`LTIBlock` of ``tf`` (the scenario's C) that declares
    ``kp`` and ``kd`` as design parameters (keys ``controller.kp``, ``controller.kd``) and maps them to its
    numerator by :func:`pd_numerator` (its denominator, z, does not depend on them)."""

    kp: float = 0.0
    kd: float = 0.0
    Ts: float = 1.0

    design_names = {"kp": "the PD controller's kp (37)", "kd": "the PD controller's kd (37)"}

    def _zero(self) -> bool:
        """kp = kd = 0: the tf reduces to 0, a realisation without the numerator of (37)."""
        return self.df.n == 0

    def __post_init__(self) -> None:
        # the gains must be the tf's: a mismatch would make the design start from another controller than runs
        b = np.asarray(ca.DM(pd_numerator(float(self.kp), float(self.kd), float(self.Ts)))).ravel()
        same = np.all(b == 0.0) if self._zero() else (
            self.df.n == 1 and np.allclose(self.df.b, b, rtol=1e-12, atol=0.0) and self.df.a[0] == 0.0)
        if not same:
            raise ModelError(f"{self.name}: the PD's tf is not kp + kd (z - 1) / (Ts z) with kp = {self.kp!r}, "
                             f"kd = {self.kd!r}, Ts = {self.Ts!r}")

    def designables(self) -> tuple[Designable, ...]:
        why = "the PD is zero (kp = kd = 0) and its tf reduces to 0; start from a nonzero kp" if self._zero() else None
        # kp > 0: the proportional action the integrating plants of the paper need; kd = 0 is a P controller
        return (Designable("kp", "controller.kp", self.design_names["kp"], float(self.kp), (0.0, math.inf, "()"),
                           why=why),
                Designable("kd", "controller.kd", self.design_names["kd"], float(self.kd), (0.0, math.inf, "[)"),
                           why=why))

    def design(self, values):
        """``b`` of (37) from ``values["kp"]``, ``values["kd"]`` (:func:`pd_numerator`)."""
        return {"b": pd_numerator(values["kp"], values["kd"], self.Ts)}
