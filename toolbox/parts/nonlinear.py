"""Nonlinear plants built in CasADi (issue 18): a continuous-time ODE integrated between samples by RK4.

``[plant] kind = "ode"`` runs :class:`ODEPlant` in the same rolled (and compiled) loop as the LTI plants.
The plant is x' = f(x, u, p, d), y = h(x), integrated over each sample period by ``substeps`` fixed RK4
steps (default 10; ``integrator = "euler"`` takes forward Euler steps instead, so that ``substeps = 1`` states a
discrete-time model x(k+1) = x(k) + Ts f(x(k), u(k)) exactly) under a zero-order hold: u(k) and d(k) are held
over [k Ts, (k + 1) Ts).  y(k) = h(x(k)) is read before u(k) is applied (the plant is strictly proper, as the
LTI plants are).

Two ways to give f:

* **the axis library** (``[plant.params]`` without ``ode``): a mass M driven through a gain g, with viscous
  friction F_v, Coulomb friction F_c (``friction = "sign"``, or ``"tanh"`` with ``velocity_scale`` v_s:
  F_c tanh(v / v_s)), an optional Stribeck term F_s exp(-(v / v_st)^2) with the same sign function, a
  constant force ``offset`` and a drive ``saturation`` ``|u|`` <= u_max::

      q' = v,   M v' = g (sat(u) + d) - F_v v - F_c s(v) - F_s exp(-(v / v_st)^2) s(v) - offset

  This is the EMPS reference model (Janot, Gautier, Brunot 2019) with ``offset`` as published (the model
  subtracts it).  d is an input disturbance in the units of u, added after the drive's saturation.
  ``saturation`` clips u inside the plant, where the controller cannot see it; a drive whose applied input the
  DOB and the identification should see (their anti-windup) is the loop's ``[actuator] limit`` instead.
* **your own ODE** (``ode = "package.module:function"``, or in Python the function itself, which must be
  importable under that name): ``function(x, u, p, d)`` returns x' as a list
  or CasADi column; ``x`` is a CasADi SX column of ``states`` entries, ``u`` and ``d`` SX scalars, ``p`` a
  dict of the SX scalars of ``[plant.params.parameters]``.  Use CasADi operations only (arithmetic,
  ``ca.sin``, ``ca.exp``, ``ca.tanh``, ``ca.sign``, ``ca.fabs``, ``ca.fmin``/``fmax``, ``ca.if_else``), never
  Python ``if`` on a symbol.  ``output = "package.module:function"`` gives h(x) (default: x[0]).  The names
  are written to the manifest and imported by sweep workers.  A name in a data file is imported only if its
  module is trusted (``--allow-import MODULE``, a plugin, or a function passed in Python: :mod:`toolbox.core.trust`);
  validating the scenario checks the name's shape only.

The theta rule (``[plant.theta]``) acts on one physical parameter, and theta_true is the ratio of the varying
gain to the nominal one: ``theta_parameter = "mass"`` sets M(k) = M0 / theta(k) (theta = M0 / M), ``"gain"``
sets g(k) = g0 theta(k); for your own ODE, ``theta_parameter`` names an entry of ``parameters`` and
``theta_scaling = "gain" | "inverse"`` says which.

Encoder quantisation (``quantization`` q > 0) rounds the measured y to q floor(y / q + 1/2); the tracking
error e = r - y uses the true position.

The linear part: the feedforward, the VPM, the DOB, the analysis, ILC and codegen use the ``[plant]`` LTI
model, which for an ODE plant is stated by the scenario (num/den, or ``continuous`` with ``discretize``).
:func:`axis_linear_part` derives it for the axis library: the ZOH of the linear terms g / (M s^2 + F_v s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import control
import numpy as np

from ..core.blocks import Block
from ..core.schema import check_number
from ..core.sections import KeyRow
from ..core.trust import check_function_path, import_function, trust_callable
from ..errors import ModelError, ScenarioKeyError, ScenarioTypeError
from .plant import gain_plant_lti

__all__ = ["AXIS_KEYS", "FRICTION_KINDS", "FUNCTION_KEYS", "InverseDynamicsFeedforward", "ODEPlant", "axis_linear_part",
           "axis_dynamics", "check_ode_params", "INTEGRATORS", "function_path", "import_function", "rk4_step"]

#: The Coulomb friction models of the axis library (``[plant.params] friction``).
FRICTION_KINDS = ("sign", "tanh")
#: ``[plant.params]`` keys of the axis library, with their defaults (None: required).
AXIS_KEYS: dict[str, Any] = {"mass": None, "gain": None, "viscous": 0.0, "coulomb": 0.0, "friction": "sign",
                             "velocity_scale": 1e-3, "stribeck": 0.0, "stribeck_velocity": 1e-2, "offset": 0.0,
                             "saturation": None, "quantization": 0.0, "substeps": 10, "integrator": "rk4",
                             "theta_parameter": "mass"}
#: ``[plant.params]`` keys of a user ODE that name code (``"package.module:function"``: :mod:`toolbox.core.trust`).
FUNCTION_KEYS = ("ode", "output")
#: ``[plant.params]`` keys of a user ODE.
ODE_KEYS = ("ode", "states", "output", "parameters", "theta_parameter", "theta_scaling", "saturation",
            "quantization", "substeps", "integrator")
#: The one-step rules between samples: classical RK4, or forward Euler (a discrete-time model x(k+1) = x(k) +
#: Ts f(x(k), u(k)) with ``substeps = 1``, as gILC's examples state theirs).
INTEGRATORS = ("rk4", "euler")
#: One line per ``[plant.params]`` key (the schema reference).
PARAM_DOCS: dict[str, str] = {
    "mass": "moving mass M (axis library), > 0", "gain": "drive gain g (force per unit u), > 0",
    "viscous": "viscous friction F_v, >= 0", "coulomb": "Coulomb friction F_c, >= 0",
    "friction": "the sign function of the friction: sign, or tanh(v / velocity_scale)",
    "velocity_scale": "v_s of the tanh friction, > 0", "stribeck": "Stribeck term F_s, >= 0",
    "stribeck_velocity": "v_st of the Stribeck term, > 0", "offset": "constant force the model subtracts",
    "saturation": "|u| <= saturation inside the plant (unseen by the controller)",
    "quantization": "encoder step q of the measured y (0: none)", "substeps": "integrator steps a sample, >= 1",
    "integrator": "the step between samples: rk4, or euler (x + h f(x); with substeps = 1 a discrete-time map)",
    "theta_parameter": "the parameter theta scales: mass (M0 / theta) or gain (g0 theta); your ODE: a name of "
                       "parameters",
    "ode": "your ODE as 'package.module:function' (trusted modules only: docs/trust.md)",
    "states": "the number of states of your ODE", "output": "h(x) as 'package.module:function' (default x[0])",
    "parameters": "a table of the numbers your ODE reads as p",
    "theta_scaling": "your ODE: theta scales its parameter as gain (p theta) or inverse (p / theta)",
}
#: Fewer RK4 sub-steps than this are refused (the issue's floor; the error of RK4 falls as h^4).
MIN_SUBSTEPS = 1


def function_path(fn: Callable, where: str) -> str:
    """The ``"package.module:function"`` that names ``fn`` (a Python ODE given as a function object): it must be
    importable under that name, so that the manifest can write it and sweep workers can import it."""
    module, name = getattr(fn, "__module__", None), getattr(fn, "__qualname__", "")
    path = f"{module}:{name}"
    trust_callable(fn)   # the caller holds the function: its module is trusted (here and in sweep workers)
    try:
        ok = module not in (None, "__main__") and "<" not in name and import_function(path, where) is fn
    except (ScenarioKeyError, ScenarioTypeError):
        ok = False
    if not ok:
        raise ScenarioTypeError(f"{where} = {fn!r}: expected a function importable as 'package.module:function' "
                                "(define it in a module, not in __main__, a notebook cell or a lambda), so that the "
                                "manifest can name it and sweep workers can import it")
    return path


def check_ode_params(params: Mapping[str, Any], where: str) -> None:
    """Validate ``[plant.params]`` of ``kind = "ode"`` (the axis library, or ``ode = "module:function"``)."""
    if "ode" in params:
        unknown = [k for k in params if k not in ODE_KEYS]
        if unknown:
            raise ScenarioKeyError(f"{where}: unknown key {unknown[0]!r}; expected one of {', '.join(ODE_KEYS)}")
        # the shape only: validation never imports user code (toolbox.core.trust); the loop's build imports it
        check_function_path(params["ode"], f"{where}.ode")
        if "output" in params:
            check_function_path(params["output"], f"{where}.output")
        n = params.get("states")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ScenarioTypeError(f"{where}.states = {n!r}: expected the number of states, an integer >= 1")
        pars = params.get("parameters", {})
        if not isinstance(pars, Mapping):
            raise ScenarioTypeError(f"{where}.parameters = {pars!r}: expected a table of numbers")
        for k, v in pars.items():
            check_number(v, f"{where}.parameters.{k}")
        tp = params.get("theta_parameter")
        if tp is not None and tp not in pars:
            raise ScenarioKeyError(f"{where}.theta_parameter = {tp!r}: expected one of parameters "
                                   f"({', '.join(pars) or 'none given'})")
        scaling = params.get("theta_scaling", "gain")
        if scaling not in ("gain", "inverse"):
            raise ScenarioKeyError(f"{where}.theta_scaling = {scaling!r}: expected 'gain' or 'inverse'")
    else:
        unknown = [k for k in params if k not in AXIS_KEYS]
        if unknown:
            raise ScenarioKeyError(f"{where}: unknown key {unknown[0]!r}; expected one of {', '.join(AXIS_KEYS)} "
                                   "(or ode = 'package.module:function')")
        for k in ("mass", "gain"):
            if k not in params:
                raise ScenarioKeyError(f"{where}: missing required key {k!r} (the axis library needs mass and gain)")
            check_number(params[k], f"{where}.{k}", positive=True)
        for k in ("viscous", "coulomb", "stribeck"):
            check_number(params.get(k, 0.0), f"{where}.{k}", nonnegative=True)
        for k in ("velocity_scale", "stribeck_velocity"):
            check_number(params.get(k, AXIS_KEYS[k]), f"{where}.{k}", positive=True)
        check_number(params.get("offset", 0.0), f"{where}.offset")
        if params.get("friction", "sign") not in FRICTION_KINDS:
            raise ScenarioKeyError(f"{where}.friction = {params['friction']!r}: expected one of "
                                   f"{', '.join(FRICTION_KINDS)}")
        if params.get("theta_parameter", "mass") not in ("mass", "gain"):
            raise ScenarioKeyError(f"{where}.theta_parameter = {params['theta_parameter']!r}: expected 'mass' "
                                   "(M = M0 / theta) or 'gain' (g = g0 theta)")
    if params.get("saturation") is not None:
        check_number(params["saturation"], f"{where}.saturation", positive=True)
    check_number(params.get("quantization", 0.0), f"{where}.quantization", nonnegative=True)
    s = params.get("substeps", 10)
    if isinstance(s, bool) or not isinstance(s, int) or s < MIN_SUBSTEPS:
        raise ScenarioTypeError(f"{where}.substeps = {s!r}: expected an integer >= {MIN_SUBSTEPS} (RK4 steps a sample)")
    if params.get("integrator", "rk4") not in INTEGRATORS:
        raise ScenarioKeyError(f"{where}.integrator = {params['integrator']!r}: expected one of "
                               f"{', '.join(INTEGRATORS)}")


def axis_linear_part(params: Mapping[str, Any]) -> tuple[list[float], list[float]]:
    """The continuous linear terms of the axis library, (num, den) of g / (M s^2 + F_v s): with ``discretize =
    "zoh"`` at Ts, the model the feedforward, the VPM and the DOB invert (its ZOH zero sits near -1: use
    ``method.inverse = "zpetc"``, ``"zmetc"`` or ``"fir"``, the exact inverse rings)."""
    return [float(params["gain"])], [float(params["mass"]), float(params.get("viscous", 0.0)), 0.0]


def _sign(v, kind: str, scale):
    return ca.sign(v) if kind == "sign" else ca.tanh(v / scale)


def axis_dynamics(x, u, p: Mapping[str, Any], d, friction: str = "sign", stribeck: bool = False):
    """x' of the axis library (module docstring) on CasADi symbols; ``p`` holds mass, gain, viscous, coulomb,
    velocity_scale, stribeck, stribeck_velocity, offset (the mass and gain at this sample)."""
    v = x[1]
    s = _sign(v, friction, p["velocity_scale"])
    force = p["gain"] * (u + d) - p["viscous"] * v - p["coulomb"] * s - p["offset"]
    if stribeck:
        force = force - p["stribeck"] * ca.exp(-(v / p["stribeck_velocity"]) ** 2) * s
    return ca.vertcat(v, force / p["mass"])


def rk4_step(f: Callable, x, h, substeps: int, integrator: str = "rk4"):
    """``substeps`` classical RK4 (or forward Euler) steps of x' = f(x) of length h each (the input held)."""
    if integrator == "euler":
        for _ in range(substeps):
            x = x + h * f(x)
        return x
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + (h / 2) * k1)
        k3 = f(x + (h / 2) * k2)
        k4 = f(x + h * k3)
        x = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@dataclass(frozen=True)
class ODEPlant(Block):
    """The plant block of ``[plant] kind = "ode"`` (module docstring): reads ``u``, provides ``y``, ``y_meas``,
    ``d``, ``theta_true`` (and ``q_dot``, the velocity state of the axis library).

    Parameters
    ----------
    model : control.TransferFunction
        The linear part (the analysis's LTI form, y = theta P[u + d]).
    params : mapping
        ``[plant.params]`` (validated by :func:`check_ode_params`).
    theta, disturbance, noise : ndarray (N,)
        theta(k) of ``[plant.theta]``, d_ext(k) and the measurement noise (zeros when absent: data).
    feedback_disturbance : (amplitude, gain), optional
        d(k) += amplitude cos(gain y(k-1)) (eq. (43)).
    Ts : float
    """

    model: control.TransferFunction = field(repr=False)
    params_table: tuple = ()
    theta: np.ndarray = field(default=None, repr=False)
    disturbance: np.ndarray | None = field(default=None, repr=False)
    feedback_disturbance: tuple[float, float] | None = None
    noise: np.ndarray | None = field(default=None, repr=False)
    Ts: float = 1.0
    name: str = "plant"

    def __post_init__(self) -> None:
        check_ode_params(self.table, "plant.params")
        if not (isinstance(self.Ts, float) and math.isfinite(self.Ts) and self.Ts > 0):
            raise ModelError(f"plant: Ts = {self.Ts!r}; expected a number > 0")

    @property
    def table(self) -> dict[str, Any]:
        return dict(self.params_table)

    @property
    def user(self) -> bool:
        return "ode" in self.table

    @property
    def n_states(self) -> int:
        return int(self.table["states"]) if self.user else 2

    def state_layout(self):
        return (("x", self.n_states), ("y_prev", 1))

    def _numbers(self) -> dict[str, float]:
        t = self.table
        if self.user:
            return {k: float(v) for k, v in sorted(t.get("parameters", {}).items())}
        return {k: float(t.get(k, AXIS_KEYS[k])) for k in ("mass", "gain", "viscous", "coulomb", "velocity_scale",
                                                            "stribeck", "stribeck_velocity", "offset")}

    def params(self):
        t = self.table
        amplitude, gain = self.feedback_disturbance or (0.0, 0.0)
        out = {f"phys_{k}": np.array([v]) for k, v in self._numbers().items()}
        out.update({"d_amplitude": np.array([amplitude]), "d_gain": np.array([gain]),
                    "u_max": np.array([float(t["saturation"]) if t.get("saturation") is not None else 0.0]),
                    "q_step": np.array([float(t.get("quantization", 0.0))]),
                    "rk4_h": np.array([self.Ts / int(t.get("substeps", 10))])})
        return out

    def exogenous(self):
        return {"theta_true": 1, "d_ext": 1, "noise": 1}

    def signals(self, N: int):
        def row(v, what):
            arr = np.zeros(N) if v is None else np.asarray(v, dtype=float)
            if arr.shape != (N,):
                raise ModelError(f"plant: {what} has shape {arr.shape}; expected ({N},)")
            return arr[None, :]

        return {"theta_true": row(self.theta, "theta"), "d_ext": row(self.disturbance, "disturbance"),
                "noise": row(self.noise, "noise")}

    def _h(self, x):
        t = self.table
        return import_function(t["output"], "plant.params.output")(x) if self.user and "output" in t else x[0]

    def output(self, x, s, p):
        y = self._h(x["x"])
        t = self.table
        if t.get("quantization", 0.0) > 0:
            y_enc = p["q_step"] * ca.floor(y / p["q_step"] + 0.5)
        else:
            y_enc = y
        d = s["d_ext"] + p["d_amplitude"] * ca.cos(p["d_gain"] * x["y_prev"])
        out = {"y": y, "y_meas": y_enc + s["noise"], "d": d}
        if not self.user:
            out["q_dot"] = x["x"][1]
        return out

    def _varied(self, p, theta) -> dict[str, Any]:
        """The physical parameters at this sample: the theta rule's one scaled (module docstring)."""
        t = self.table
        phys = {k: p[f"phys_{k}"] for k in self._numbers()}
        tp = t.get("theta_parameter", None if self.user else "mass")
        if tp is not None:
            inverse = (t.get("theta_scaling", "gain") == "inverse") if self.user else tp == "mass"
            phys[tp] = phys[tp] / theta if inverse else phys[tp] * theta
        return phys

    def update(self, x, s, p):
        t = self.table
        u = s["u"]
        if t.get("saturation") is not None:
            u = ca.fmin(ca.fmax(u, -p["u_max"]), p["u_max"])
        phys = self._varied(p, s["theta_true"])
        d = s["d"]
        if self.user:
            fn = import_function(t["ode"], "plant.params.ode")

            def f(xx):
                xd = fn(xx, u, phys, d)
                xd = ca.vertcat(*xd) if isinstance(xd, (list, tuple)) else ca.SX(xd)
                if xd.numel() != self.n_states:
                    raise ModelError(f"plant.params.ode = {t['ode']!r} returned {xd.numel()} derivatives; "
                                     f"expected states = {self.n_states}")
                return xd
        else:
            friction, stribeck = t.get("friction", "sign"), float(t.get("stribeck", 0.0)) > 0

            def f(xx):
                return axis_dynamics(xx, u, phys, d, friction, stribeck)

        return {"x": rk4_step(f, x["x"], p["rk4_h"], int(t.get("substeps", 10)), t.get("integrator", "rk4")),
                "y_prev": s["y"]}

    def lti_key(self):
        num, den = control.tfdata(self.model)
        return ("ODEPlant-linear-part", np.asarray(num, float).tobytes(), np.asarray(den, float).tobytes())

    def lti(self, op):
        """y = theta P (u + d_ext) at frozen ``op["theta"]``: the stated linear part (the friction, the offset,
        the saturation and the quantisation are outside it)."""
        return gain_plant_lti(self.model, float(op.get("theta", 1.0)), self.name)

    def structure(self):
        t = self.table
        shape = ("user", t["ode"], t.get("output"), self.n_states, tuple(sorted(t.get("parameters", {}))),
                 t.get("theta_parameter"), t.get("theta_scaling", "gain")) if self.user else \
            ("axis", t.get("friction", "sign"), float(t.get("stribeck", 0.0)) > 0, t.get("theta_parameter", "mass"))
        return ("ODEPlant", self.name, *shape, t.get("saturation") is not None,
                float(t.get("quantization", 0.0)) > 0, int(t.get("substeps", 10)),
                *((t["integrator"],) if t.get("integrator", "rk4") != "rk4" else ()))


@dataclass(frozen=True)
class InverseDynamicsFeedforward(Block):
    """The model-based nonlinear feedforward of the axis library (method ``invdyn``, issue 18): the inverse
    dynamics with friction from the model's nominal parameters,

        u_ff(k) = (M a(k) + F_v v(k) + F_c s(v(k)) + F_s exp(-(v / v_st)^2) s(v) + offset) / g,

    the first thing a motion engineer tries on such a machine.  v and a are exact finite differences of the
    reference at Ts over the interval the held u(k) acts on: v(k) = (r(k+1) - r(k)) / Ts, the mean velocity
    over [k, k+1], and a(k) = (r(k+2) - 2 r(k+1) + r(k)) / Ts^2, the second difference centred on k + 1 (what a
    zero-order-hold double integrator needs: r(k+2) - 2 r(k+1) + r(k) = Ts^2 (a(k) + a(k+1)) / 2), so the block
    previews 2 samples; for a C^2 reference the stencil's offset is O(Ts ``|r'''|``).  s is the plant's sign
    function (sign, or tanh with its velocity scale).  A 2-DOF controller's C_y[r] is added by the loop
    (toolbox.assembly.assemble), as for every feedforward."""

    params_table: tuple = ()
    Ts: float = 1.0
    name: str = "feedforward"

    @property
    def preview(self) -> int:
        return 2

    def params(self):
        t = dict(self.params_table)
        keys = ("mass", "gain", "viscous", "coulomb", "velocity_scale", "stribeck", "stribeck_velocity", "offset")
        out = {f"m_{k}": np.array([float(t.get(k, AXIS_KEYS[k]))]) for k in keys}
        out["inv_Ts"] = np.array([1.0 / self.Ts])
        return out

    def output(self, x, s, p):
        t = dict(self.params_table)
        r = s["r_window"]
        v = (r[1] - r[0]) * p["inv_Ts"]
        a = (r[2] - 2 * r[1] + r[0]) * (p["inv_Ts"] * p["inv_Ts"])
        sv = _sign(v, t.get("friction", "sign"), p["m_velocity_scale"])
        nonlinear = p["m_coulomb"] * sv + p["m_offset"]
        if float(t.get("stribeck", 0.0)) > 0:
            nonlinear = nonlinear + p["m_stribeck"] * ca.exp(-(v / p["m_stribeck_velocity"]) ** 2) * sv
        linear = p["m_mass"] * a + p["m_viscous"] * v
        # u_ff_nl: the part beyond the linear model (friction, offset), which the DOB must not estimate again
        return {"u_ff": (linear + nonlinear) / p["m_gain"], "u_ff_nl": nonlinear / p["m_gain"]}

    def structure(self):
        t = dict(self.params_table)
        return ("InverseDynamicsFeedforward", self.name, t.get("friction", "sign"), float(t.get("stribeck", 0.0)) > 0)


# ---------------------------------------------------------------------------- the ode kind's hooks of [plant]
def prepare_ode_params(params: dict, where: str) -> dict:
    """A Python function given as ``ode`` or ``output`` becomes its import path (what the manifest writes and
    sweep workers import); the caller holds it, so its module is trusted (:func:`function_path`)."""
    out = dict(params)
    for key in FUNCTION_KEYS:
        if callable(out.get(key)):
            out[key] = function_path(out[key], f"{where}.{key}")
    return out


def ode_linear_part(params: Mapping[str, Any]) -> dict[str, Any] | None:
    """The ``[plant]`` model the axis library implies where the file states none (:func:`axis_linear_part`,
    sampled by ``discretize``, default ZOH); None for your own ODE, whose linear part the file must state."""
    if "ode" in params:
        return None
    num, den = axis_linear_part(params)
    return {"continuous": {"num": num, "den": den}}


def ode_params_doc() -> list:
    """The documented keys of ``[plant.params]`` of ``kind = "ode"``: the axis library's, then your ODE's."""
    rows = [KeyRow(f"params.{k}", type(d).__name__ if d is not None else "float",
                   "required" if d is None and k in ("mass", "gain") else "none" if d is None else repr(d),
                   PARAM_DOCS[k]) for k, d in AXIS_KEYS.items()]
    return rows + [KeyRow(f"params.{k}", "str" if k in FUNCTION_KEYS else "table" if k == "parameters" else
                          "int" if k == "states" else "str", "required" if k in ("ode", "states") else "none",
                          PARAM_DOCS[k]) for k in ODE_KEYS if k not in AXIS_KEYS]
