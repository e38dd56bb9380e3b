"""The feedback controller C(z) of Fig. 1: the controller kinds and the ``[controller]`` table.

Each kind is a settings class (its keys, documented) registered with
:func:`toolbox.core.registry.register_controller`; ``scenario.controller`` is an instance.  Every built-in kind is
LTI and gives the pair (C_e, C_y) of u_fb = C_e[e_meas] - C_y[y_meas] (``two_dof``), from which the loop's controller
blocks, the frozen-theta analysis, the ILC's process sensitivity, the QS loop and codegen all follow:

* ``pd``: eq. (37), C = kp + kd (z - 1) / (Ts z);
* ``tf``: any proper C(z) on e (a model table: num/den or continuous/discretize);
* ``cascade``: the EMPS drive's position/velocity loops, u = kv (kp (r - y) - v_hat) with the backward-difference
  velocity v_hat(k) = (y(k) - y(k-1)) / Ts: C_e = kv kp, C_y = kv (1 - z^-1) / Ts;
* ``two_dof``: C_e and C_y given as model tables (``e`` and ``y``).

With C_y, a feedforward adds C_y[r] to its u_ff (:mod:`toolbox.assembly.assemble`), so that the controller's own
feedback of the reference is undone.

The loop's controller blocks are LTI blocks of that pair, unless the kind builds its own (``ControllerKind.build``):
the PD of eq. (37) does, :class:`PDController`, whose gains are design parameters (:mod:`toolbox.design`): it
declares kp and kd and maps them to its numerator.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import control
import numpy as np

from ..core.blocks import Designable, LTIBlock
from ..core.registry import ControllerKind, controller_kind, controller_names, register_controller
from ..core.schema import check_bool, check_number, check_table
from ..core.sections import KeyRow, ReadContext, Section, key, key_rows, register_section
from ..core.systems import LTI_KEYS, LTI_TYPES, LTISpec
from ..errors import ModelError, ScenarioKeyError

__all__ = ["CONTROLLER_DISCRETIZE", "Cascade", "ControllerSettings", "PD", "PDController", "TF", "TwoDOF",
           "pd_numerator", "read_controller"]

#: How a continuous-time controller (a ``continuous = {num, den}`` table or, in Python, a continuous
#: ``control.TransferFunction``/``StateSpace``) is sampled unless its table says ``discretize``: Tustin, which keeps
#: a controller's stability and its frequency response near crossover; plants and models default to ZOH, the
#: exact sample of a plant behind a DAC's hold.
CONTROLLER_DISCRETIZE = "tustin"

_ALLOW_DOC = "simulate even if the nominal closed loop (theta = 1) is unstable"


@functools.lru_cache(maxsize=512)
def _pd_tf(kp: float, kd: float, Ts: float) -> control.TransferFunction:
    """C of eq. (37)."""
    return control.tf([kp + kd / Ts, -kd / Ts], [1.0, 0.0], Ts)


@dataclass(frozen=True, kw_only=True)
class ControllerSettings:
    """A controller kind's settings (module docstring); subclasses add their keys."""

    kind: ClassVar[str] = ""
    #: The keys a subclass reads (besides kind and allow_unstable_loop), in the order its table writes them.
    KEYS: ClassVar[tuple[str, ...]] = ()
    #: What a missing one is called in the message ("key", or "table" for model tables).
    MISSING: ClassVar[str] = "key"
    allow_unstable_loop: bool = key(False, _ALLOW_DOC)

    def tf(self, Ts: float) -> control.TransferFunction:
        """The feedback C of the loop as y sees it, C_e + C_y (the loop's stability, the QS model's loop and
        ILC's sensitivity read this)."""
        ce, cy = self.two_dof(Ts)
        return ce if cy is None else ce + cy

    def two_dof(self, Ts: float) -> tuple[control.TransferFunction, control.TransferFunction | None]:
        """(C_e, C_y) of u_fb = C_e[e_meas] - C_y[y_meas]; C_y is None for one degree of freedom."""
        raise NotImplementedError

    def to_table(self) -> dict[str, Any]:
        extra = {"allow_unstable_loop": True} if self.allow_unstable_loop else {}
        return {"kind": self.kind, **self._table(), **extra}

    def _table(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.KEYS}

    @classmethod
    def from_table(cls, table: dict[str, Any], where: str, Ts: float) -> ControllerSettings:
        check_table(table, where, ("kind", *cls.KEYS, "allow_unstable_loop"))
        for k in cls.KEYS:
            if k not in table:
                raise ScenarioKeyError(f"{where}: missing required {cls.MISSING} {k!r} for kind {cls.kind!r}"
                                       f"{cls._hint()}")
        allow = check_bool(table.get("allow_unstable_loop", False), f"{where}.allow_unstable_loop")
        return cls(allow_unstable_loop=allow, **cls._read(table, where, Ts))

    @classmethod
    def _hint(cls) -> str:
        return ""

    @classmethod
    def _read(cls, table: dict[str, Any], where: str, Ts: float) -> dict[str, Any]:
        return {k: check_number(table[k], f"{where}.{k}") for k in cls.KEYS}


@dataclass(frozen=True, kw_only=True)
class PD(ControllerSettings):
    """``kind = "pd"``: eq. (37)."""

    kind: ClassVar[str] = "pd"
    KEYS: ClassVar[tuple[str, ...]] = ("kp", "kd")
    kp: float = key(doc="proportional gain (the paper's 4)")
    kd: float = key(doc="derivative gain (the paper's 10), on (z - 1) / (Ts z)")

    def two_dof(self, Ts: float):
        return _pd_tf(self.kp, self.kd, float(Ts)), None


@dataclass(frozen=True, kw_only=True)
class TF(ControllerSettings):
    """``kind = "tf"``: any proper C(z) on e."""

    kind: ClassVar[str] = "tf"
    model: LTISpec = key(doc="C(z): num/den (descending powers of z) or continuous/discretize",
                         type_text="model table")

    def two_dof(self, Ts: float):
        return self.model.tf(Ts), None

    def _table(self) -> dict[str, Any]:
        return self.model.to_table()

    @classmethod
    def from_table(cls, table: dict[str, Any], where: str, Ts: float) -> TF:
        check_table(table, where, ("kind", *LTI_KEYS, "allow_unstable_loop"))
        allow = check_bool(table.get("allow_unstable_loop", False), f"{where}.allow_unstable_loop")
        spec = {k: v for k, v in table.items() if k not in ("kind", "allow_unstable_loop")}
        return cls(allow_unstable_loop=allow, model=LTISpec.read(spec, where, Ts, CONTROLLER_DISCRETIZE))


@dataclass(frozen=True, kw_only=True)
class Cascade(ControllerSettings):
    """``kind = "cascade"``: u = kv (kp (r - y) - v_hat), the EMPS drive's loops."""

    kind: ClassVar[str] = "cascade"
    KEYS: ClassVar[tuple[str, ...]] = ("kp", "kv")
    kp: float = key(doc="position loop gain [1/s], > 0")
    kv: float = key(doc="velocity loop gain, > 0")

    def two_dof(self, Ts: float):
        Ts = float(Ts)
        return (LTISpec((self.kv * self.kp,), (1.0,)).tf(Ts), LTISpec((self.kv / Ts, -self.kv / Ts), (1.0, 0.0)).tf(Ts))

    @classmethod
    def _hint(cls) -> str:
        return " (u = kv (kp (r - y) - v_hat))"

    @classmethod
    def _read(cls, table, where, Ts):
        return {k: check_number(table[k], f"{where}.{k}", positive=True) for k in cls.KEYS}


@dataclass(frozen=True, kw_only=True)
class TwoDOF(ControllerSettings):
    """``kind = "two_dof"``: u = C_e[e] - C_y[y], both model tables."""

    kind: ClassVar[str] = "two_dof"
    KEYS: ClassVar[tuple[str, ...]] = ("e", "y")
    MISSING: ClassVar[str] = "table"
    e: LTISpec = key(doc="C_e on the error e_meas", type_text="model table")
    y: LTISpec = key(doc="C_y on the measured output y_meas", type_text="model table")

    def two_dof(self, Ts: float):
        return self.e.tf(Ts), self.y.tf(Ts)

    def _table(self) -> dict[str, Any]:
        return {"e": self.e.to_table(), "y": self.y.to_table()}

    @classmethod
    def _hint(cls) -> str:
        return " (u = C_e[e] - C_y[y])"

    @classmethod
    def _read(cls, table, where, Ts):
        return {k: LTISpec.read(check_table(table[k], f"{where}.{k}"), f"{where}.{k}", Ts, CONTROLLER_DISCRETIZE)
                for k in cls.KEYS}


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


def _pd_blocks(scenario) -> tuple:
    """The PD's block: its gains declared as design parameters (:class:`PDController`)."""
    c = scenario.controller
    return (PDController("controller", scenario.controller_parts[0], "e_meas", "u_fb", kp=c.kp, kd=c.kd,
                         Ts=float(scenario.Ts)),)


register_controller(ControllerKind("pd", PD, "C = kp + kd (z - 1) / (Ts z), eq. (37)", build=_pd_blocks,
                                   design_names=PDController.design_names))
for _cls, _summary in ((TF, "any proper C(z) on e"),
                       (Cascade, "u = kv (kp (r - y) - v_hat), position and velocity loops"),
                       (TwoDOF, "u = C_e[e] - C_y[y]")):
    register_controller(ControllerKind(_cls.kind, _cls, _summary))


def read_controller(table: Any, ctx: ReadContext) -> ControllerSettings:
    """The ``[controller]`` table: a ``control.TransferFunction`` (Python) is kind ``tf``."""
    where = "controller"
    if isinstance(table, LTI_TYPES):
        table = {"kind": "tf", "tf": table}
    t = check_table(table, where)
    if "kind" not in t:
        raise ScenarioKeyError(f"{where}: missing required key 'kind' (pd or tf)")
    kind = controller_kind(t["kind"], f"{where}.kind")
    return kind.settings.from_table(dict(t), where, ctx.Ts)


def _kinds() -> dict[str, tuple[str, list[KeyRow]]]:
    out = {}
    for name in controller_names():
        k = controller_kind(name)
        rows = key_rows(k.settings) if not issubclass(k.settings, TF) else LTISpec.key_rows(CONTROLLER_DISCRETIZE) + \
            [r for r in key_rows(k.settings) if r.name == "allow_unstable_loop"]
        out[name] = (k.summary, rows)
    return out


register_section(Section("controller", read_controller, lambda c, wctx: c.to_table(),
                         "the feedback controller C(z) of Fig. 1, chosen by kind", order=50, required=True,
                         kinds=_kinds))
