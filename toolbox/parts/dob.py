"""The disturbance observer of Fig. 3, eqs. (26)-(27), built on the variable parameter model Pv = theta P.

What is implemented (the paper's (26)-(27) resolved):

    u_d(k) = Q_d[ u(k - d) - (z^-d Pv^-1)[y](k) ]                      (26)
    u(k)   = C[e](k) + F(z, theta)[r](k) + u_d(k)                      (27)

* ``u`` is the **total plant input**, including u_d, as (27) writes it.  The text says
  u* is the sum of the controller and feedforward outputs only; with that u* the loop
  gives u_d = -Q_d z^-d d / (1 + Q_d z^-d), which removes only half of a constant
  disturbance.  With the total input, ``z^-d Pv^-1 y = z^-d (u + d)`` and
  ``u_d = -Q_d z^-d d``: a constant d is removed at steady state (tested).
* The second line of (26) carries a stray factor F(z, theta): dropped (it would make
  the observer's output depend on the feedforward filter, with no role in the
  derivation of (28)).
* **Sign**: u_d is *added* to the plant input; it estimates minus the input
  disturbance (d_hat = -u_d).
* **Relative degree** d: z^-d Pv^-1 is proper; z^-1 in (26) is the case d = 1.
* **Where theta enters** Pv^-1 follows ``inverse_order`` (:mod:`toolbox.parts.feedforward`):
  ``"pre"`` (theta on the output, y = theta P[u]) uses ``z^-d P^-1 [y / theta_m](k)``;
  ``"post"`` (theta on the input) uses ``z^-d P^-1[y](k) / theta_m(k - d)``.
* With actuator limits, ``u`` is the *applied* (saturated) input: the observer then
  never sees the saturation as a disturbance and does not wind up.

A DOB needs a stable z^-d Pv^-1: on a plant with zeros on or outside the unit circle
construction fails unless an approximate inverse is supplied (``inverse=``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np

from ..core.blocks import Block
from ..core.filters import CutoffDesign, FilterSpec
from ..core.systems import DirectForm, shift_window
from ..errors import ModelError, UnstableModelError
from .feedforward import DEFAULT_INVERSE_ORDER, INVERSE_ORDERS, exact_inverse

__all__ = ["DisturbanceObserver", "dob_lti", "Q_D_CUTOFF", "Q_D_DESIGN_NAMES"]

#: The DOB's design parameter, Q_d's cutoff: (design name, scenario key, b parameter, a parameter) (CutoffDesign).
Q_D_CUTOFF = ("q_d_cutoff_hz", "method.q_d_filter", "qd_b", "qd_a")
#: What it is, for messages and the documented set of toolbox.design.
Q_D_DESIGN_NAMES = {"q_d_cutoff_hz": "the cutoff of the DOB's Q_d"}


def dob_lti(inverse: control.TransferFunction, delay: int, q_d: control.TransferFunction, theta_m: float,
            name: str = "dob", u_signal: str = "u") -> list:
    """The DOB of (26)-(27) at a frozen model gain, as python-control systems named by the loop's signals:
    u_d = Q_d [z^-p u - (G_c / theta_m) y_meas], with G_c the (approximate) inverse and p its delay
    (the single-gain DOB and, at equal gains, the multi-parameter one)."""
    z_p = control.tf([1.0], [1.0] + [0.0] * delay, inverse.dt)
    return [control.ss(inverse * (1.0 / theta_m), inputs="y_meas", outputs="_dob_est", name=f"{name}_inverse"),
            control.ss(z_p, inputs=u_signal, outputs="_dob_u_delayed", name=f"{name}_delay"),
            control.summing_junction(["_dob_u_delayed", "-_dob_est"], "_dob_w", name=f"{name}_w"),
            control.ss(q_d, inputs="_dob_w", outputs="u_d", name=f"{name}_q_d")]


@dataclass(frozen=True)
class DisturbanceObserver(CutoffDesign, Block):
    """The DOB block: reads ``y_meas``, ``theta_m`` and (in its update) the applied input ``u``;
    provides ``u_d``.  Declares Q_d's cutoff ``q_d_cutoff_hz`` (key ``method.q_d_filter``) as a design
    parameter when ``filter_spec`` is a 2nd-order Butterworth (:class:`toolbox.core.filters.CutoffDesign`)."""

    model: control.TransferFunction = field(repr=False)
    q_d: control.TransferFunction = field(repr=False)
    order: str = DEFAULT_INVERSE_ORDER
    inverse: control.TransferFunction | None = field(default=None, repr=False)
    inverse_delay: int | None = None
    zero_radius: float = 1.0
    theta_signal: str = "theta_m"   # the model gain of y(k): theta_m, or the oracle's unpreviewed theta_now
    # a part of u that a feedforward spends on what the model leaves out (invdyn's friction and offset): the DOB
    # reads u minus it, else it would estimate that part as a disturbance too and compensate it a second time
    compensated: str | None = None
    name: str = "dob"
    filter_spec: FilterSpec | None = field(default=None, repr=False)   # what Q_d was designed from (its cutoff)
    Ts: float | None = None

    cutoff = Q_D_CUTOFF
    design_names = Q_D_DESIGN_NAMES

    def __post_init__(self) -> None:
        if self.order not in INVERSE_ORDERS:
            raise ModelError(f"inverse_order = {self.order!r}: expected one of {', '.join(INVERSE_ORDERS)}")
        if self.inverse is None:
            try:
                inv, d = exact_inverse(self.model, "model", self.zero_radius)
            except UnstableModelError as exc:
                raise UnstableModelError(
                    f"DOB: {exc}; a DOB needs a stable z^-d Pv^-1: supply an approximate inverse (inverse=..., "
                    "or [method] inverse = 'zpetc')"
                ) from None
            object.__setattr__(self, "inverse", inv)
            object.__setattr__(self, "inverse_delay", d)
        elif self.inverse_delay is None:
            raise ModelError("DOB: an approximate inverse needs inverse_delay (its delay d in samples)")
        if self.inverse_delay < 1:
            raise ModelError(f"DOB: delay d = {self.inverse_delay}; expected d >= 1 (a strictly proper model)")

    @property
    def _dfs(self):
        return DirectForm.from_tf(self.inverse), DirectForm.from_tf(self.q_d)

    def state_layout(self):
        di, dq = self._dfs
        d = self.inverse_delay
        layout = [("inverse", di.nx), ("u_delay", d), ("q_d", dq.nx)]
        if self.order == "post":
            layout.append(("theta_delay", d))
        return tuple(layout)

    def x0(self):
        x = {k: np.zeros(n) for k, n in self.state_layout()}
        if self.order == "post":
            x["theta_delay"] = np.ones(self.inverse_delay)
        return x

    def params(self):
        di, dq = self._dfs
        return {"inv_b": di.b, "inv_a": di.a, "qd_b": dq.b, "qd_a": dq.a}

    def output(self, x, s, p):
        di, dq = self._dfs
        y_in = s["y_meas"] / s[self.theta_signal] if self.order == "pre" else s["y_meas"]
        pinv = DirectForm.output(x["inverse"], y_in, p["inv_b"], p["inv_a"], di.n)
        est = pinv if self.order == "pre" else pinv / x["theta_delay"][self.inverse_delay - 1]
        w = x["u_delay"][self.inverse_delay - 1] - est
        u_d = DirectForm.output(x["q_d"], w, p["qd_b"], p["qd_a"], dq.n)
        return {"u_d": u_d, "_dob_y_in": y_in, "_dob_pinv": pinv, "_dob_w": w}

    def update(self, x, s, p):
        di, dq = self._dfs
        out = {
            "inverse": DirectForm.update(x["inverse"], s["_dob_y_in"], s["_dob_pinv"], di.n),
            "u_delay": shift_window(x["u_delay"], s["u"] - s[self.compensated] if self.compensated else s["u"]),
            "q_d": DirectForm.update(x["q_d"], s["_dob_w"], s["u_d"], dq.n),
        }
        if self.order == "post":
            out["theta_delay"] = shift_window(x["theta_delay"], s[self.theta_signal])
        return out

    def lti(self, op):
        """u_d = Q_d [z^-p u - G_c y_meas / theta_m] at frozen ``op["theta_m"]``."""
        systems = dob_lti(self.inverse, self.inverse_delay, self.q_d, float(op.get("theta_m", 1.0)), self.name,
                          "_dob_u" if self.compensated else "u")
        if self.compensated:   # the compensated part is a reference-path signal: an exogenous input here
            systems.append(control.summing_junction(["u", f"-{self.compensated}"], "_dob_u", name=f"{self.name}_u"))
        return systems

    def structure(self):
        di, dq = self._dfs
        return ("DisturbanceObserver", self.name, di.n, dq.n, self.inverse_delay, self.order, self.theta_signal,
                self.compensated)
