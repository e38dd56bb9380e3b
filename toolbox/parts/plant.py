"""The variable-gain plant P1(z, theta) of Fig. 1, with plant switch, input disturbance and sensor noise.

Modelling choices the paper leaves open, made here:

* **Where theta acts** (``theta_acts_on``).  ``"output"`` (default, the paper's
  "a variable gain is used to tune the output", Section III-A):
  ``y(k) = theta(k) * P[u + d](k)``.  ``"input"``: ``y = P[theta (u + d)]``.  The
  two differ only while theta varies; for a constant theta both equal theta*P.
* **The plant switch P -> P'** (Section V-B, eq. (45)): from sample
  ``k_s = round(t_s / Ts)`` on.  ``[plant.switch] form`` says how:
  ``"difference_equation"`` (default): the difference equation uses the new coefficients
  on the *kept* past inputs and outputs, so y stays continuous; P' must have the
  same denominator degree.  The mismatch of the kept outputs excites the homogeneous
  solution of A', and an integrator keeps it: y = P'[u] + an offset from then on.
  ``"output_map"``: the internal dynamics run on, v = (1/A)[u + d] (the controllable
  canonical state), and only the output map changes, y = B'(q) v: y = P'[u] as if P'
  had acted from k = 0 (y may jump at k_s).  A numerator change of a servo (a sensor or
  a zero that moves, the inertia unchanged) is this; it needs P' with P's denominator.
* **The disturbance** is a torque, added to the plant input: ``u + d``.  The
  output-dependent disturbance (43) uses the *true* previous output
  ``y(k-1)`` (zero before the run), not the noisy measurement.
* **Noise** is measurement noise: the loop feeds back ``y_meas = y + n``; the
  tracking error reported as ``e`` is ``r - y`` with the true output.
* The plant must be strictly proper: a direct feedthrough would close an
  algebraic loop with the controller's own feedthrough (a PD controller has one).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import control
import numpy as np

from ..core.blocks import Block
from ..core.registry import plant_kind, plant_names
from ..core.schema import check_bool, check_number, check_string, check_table
from ..core.sections import KeyRow, ReadContext, Section, WriteContext, register_section
from ..core.signals import THETA_KINDS, Rule, kind_rows, rule_table
from ..core.systems import LTI_KEYS, LTI_TYPES, DirectForm, LTISpec, relative_degree, shift_window
from ..errors import AlgebraicLoopError, ModelError, ScenarioKeyError, ScenarioTypeError

__all__ = ["THETA_ACTS_ON", "SWITCH_FORMS", "VariableGainPlant", "Actuator", "check_plant_models", "gain_plant_lti",
           "PlantSpec", "SwitchSpec", "ActuatorSpec", "NoiseSpec"]

#: Where theta scales P (``[plant] theta_acts_on``).
THETA_ACTS_ON = ("output", "input")
#: How the plant switches from P to P' (``[plant.switch] form``).
SWITCH_FORMS = ("difference_equation", "output_map")


def check_plant_models(model: control.TransferFunction, switch_model: control.TransferFunction | None = None,
                       form: str | None = None) -> None:
    """The plant and P' must be strictly proper, and P' of the same denominator degree as P (with
    ``form = "output_map"``, the same denominator).

    Raises
    ------
    AlgebraicLoopError
        A plant with direct feedthrough.
    ModelError
        P' of another order (the switch keeps the past inputs and outputs of the difference equation).
    """
    for what, tf in (("plant", model), ("plant.switch", switch_model)):
        if tf is not None and relative_degree(tf) < 1:
            raise AlgebraicLoopError(
                f"{what}: relative degree {relative_degree(tf)}; expected a strictly proper plant "
                "(a direct feedthrough closes an algebraic loop with the controller)"
            )
    if switch_model is not None:
        n0, n1 = DirectForm.from_tf(model).n, DirectForm.from_tf(switch_model).n
        if n0 != n1:
            raise ModelError(
                f"plant.switch: P' has denominator degree {n1}, P has {n0}; expected the same order "
                "(the switch keeps the past inputs and outputs of the difference equation)"
            )
        if form is not None and form not in SWITCH_FORMS:
            raise ModelError(f"plant.switch.form = {form!r}: expected one of {', '.join(SWITCH_FORMS)}")
        if form == "output_map":
            a0, a1 = DirectForm.from_tf(model).a, DirectForm.from_tf(switch_model).a
            if not np.allclose(a0, a1, rtol=1e-9, atol=1e-12):
                raise ModelError(
                    f"plant.switch: form = 'output_map' changes only the numerator, but P' has denominator "
                    f"coefficients {np.round(a1, 9).tolist()} and P {np.round(a0, 9).tolist()}; expected the same "
                    "(or form = 'difference_equation')"
                )


def gain_plant_lti(P: control.TransferFunction, theta: float, name: str = "plant") -> list:
    """The python-control systems of y = theta P (u + d_ext), y_meas = y, named by the loop's signals (the LTI
    form of a plant block at a frozen gain; the nonlinear plants give their linear part this way too)."""
    return [control.summing_junction(["u", "d_ext"], "_plant_v", name=f"{name}_input"),
            control.ss(theta * P, inputs="_plant_v", outputs="y", name=name),
            control.summing_junction(["y"], "y_meas", name=f"{name}_sensor")]


@dataclass(frozen=True)
class VariableGainPlant(Block):
    """The plant block: reads ``u``, provides ``theta_true``, ``d_ext`` (and ``noise``, ``switch``).

    Parameters
    ----------
    model : control.TransferFunction
        P(z), strictly proper.
    theta : ndarray, shape (N,)
        theta_true(k).
    theta_acts_on : {"output", "input"}
    disturbance : ndarray, shape (N,)
        The exogenous part of d(k).
    feedback_disturbance : (amplitude, gain), optional
        Adds ``amplitude * cos(gain * y(k-1))`` to d(k) (eq. (43)).
    noise : ndarray, shape (N,), optional
        Measurement noise added to y.
    switch_model : control.TransferFunction, optional
        P'(z), used from sample ``switch_k`` on.
    switch_form : str
        ``"difference_equation"`` or ``"output_map"`` (module docstring).

    Notes
    -----
    One structure serves every scenario of a ``theta_acts_on`` and a switch form (issue 17: cases that
    differ only in data share one built and compiled loop).  The noise, the switch and the output
    feedback of (43) are always in the loop: absent, they are data that change nothing, and change no
    bit, of what is computed: y_meas = y + 0, d = d_ext + 0 cos(0 y(k-1)), and a switch signal that
    stays 0 selects (b, a) with ``b_switch, a_switch = b, a``.  (The one exception, IEEE's -0 + 0 = +0,
    cannot change a sum or a product.)  Only the difference-equation form can share: the output map
    has a different state.
    """

    model: control.TransferFunction = field(repr=False)
    theta: np.ndarray = field(repr=False)
    theta_acts_on: str = "output"
    disturbance: np.ndarray | None = field(default=None, repr=False)
    feedback_disturbance: tuple[float, float] | None = None
    noise: np.ndarray | None = field(default=None, repr=False)
    switch_model: control.TransferFunction | None = field(default=None, repr=False)
    switch_k: int | None = None
    switch_form: str = "difference_equation"
    name: str = "plant"

    def __post_init__(self) -> None:
        if self.theta_acts_on not in THETA_ACTS_ON:
            raise ModelError(f"plant: theta_acts_on = {self.theta_acts_on!r}; expected 'output' or 'input'")
        check_plant_models(self.model, self.switch_model, self.switch_form)
        if self.switch_model is not None and self.switch_k is None:
            raise ModelError("plant.switch: switch_k (the sample of the switch) is required")

    @property
    def n(self) -> int:
        return DirectForm.from_tf(self.model).n

    @property
    def _output_map(self) -> bool:
        return self.switch_model is not None and self.switch_form == "output_map"

    def state_layout(self):
        # y_prev: y(k-1) for the output feedback of (43), kept (and multiplied by 0) when there is none
        return (("v", self.n) if self._output_map else ("lti", 2 * self.n), ("y_prev", 1))

    def params(self):
        df = DirectForm.from_tf(self.model)
        df2 = DirectForm.from_tf(self.switch_model) if self.switch_model is not None else df
        amplitude, gain = self.feedback_disturbance if self.feedback_disturbance is not None else (0.0, 0.0)
        return {"b": df.b, "a": df.a, "b_switch": df2.b, "a_switch": df2.a,
                "d_amplitude": np.array([amplitude]), "d_gain": np.array([gain])}

    def exogenous(self):
        return {"theta_true": 1, "d_ext": 1, "noise": 1, "switch": 1}

    def signals(self, N: int):
        def row(v: np.ndarray | None, what: str) -> np.ndarray:
            arr = np.zeros(N) if v is None else np.asarray(v, dtype=float)
            if arr.shape != (N,):
                raise ModelError(f"plant: {what} has shape {arr.shape}; expected ({N},)")
            return arr[None, :]

        switch = (np.arange(N) >= self.switch_k).astype(float) if self.switch_model is not None else None
        return {"theta_true": row(self.theta, "theta"), "d_ext": row(self.disturbance, "disturbance"),
                "noise": row(self.noise, "noise"), "switch": row(switch, "switch")}

    def _coeffs(self, s, p):
        on = s["switch"] > 0.5
        return ca.if_else(on, p["b_switch"], p["b"]), ca.if_else(on, p["a_switch"], p["a"])

    def output(self, x, s, p):
        b, a = self._coeffs(s, p)
        if self._output_map:   # y = B(q) v with v = (1/A)[u + d] (the state): only B switches
            w = ca.dot(b[1:], x["v"])
        else:
            w = DirectForm.output(x["lti"], 0.0, b, a, self.n)   # strictly proper: u(k) not needed
        y = s["theta_true"] * w if self.theta_acts_on == "output" else w
        d = s["d_ext"] + p["d_amplitude"] * ca.cos(p["d_gain"] * x["y_prev"])
        y_meas = y + s["noise"]
        return {"plant_w": w, "y": y, "y_meas": y_meas, "d": d}

    def update(self, x, s, p):
        v = s["u"] + s["d"]
        if self.theta_acts_on == "input":
            v = s["theta_true"] * v
        if self._output_map:
            out = {"v": shift_window(x["v"], v - ca.dot(p["a"], x["v"]))}
        else:
            out = {"lti": DirectForm.update(x["lti"], v, s["plant_w"], self.n)}
        out["y_prev"] = s["y"]
        return out

    def lti_key(self):
        # the LTI form reads P and P' only: noise and (43) are outside it
        dfs = [DirectForm.from_tf(m) for m in (self.model, self.switch_model) if m is not None]
        return ("VariableGainPlant", self.theta_acts_on, tuple((df.b.tobytes(), df.a.tobytes()) for df in dfs))

    def lti(self, op):
        """y = theta P (u + d_ext) at frozen ``op["theta"]`` (P' if ``op["switched"]``); y_meas = y.
        The output-dependent part of (43) and the noise are outside the LTI model."""
        P = self.switch_model if op.get("switched") and self.switch_model is not None else self.model
        return gain_plant_lti(P, float(op.get("theta", 1.0)), self.name)

    def structure(self):
        return ("VariableGainPlant", self.name, self.n, self.theta_acts_on, self._output_map)


@dataclass(frozen=True)
class Actuator(Block):
    """Optional actuator limits (``[actuator] limit, rate_limit``): u = sat(u_cmd).

    ``limit`` bounds ``|u|``; ``rate_limit`` bounds ``|u(k) - u(k-1)|`` / Ts (units per second,
    u(-1) = 0).  Everything downstream (the plant, QS, the DOB) sees the applied u, which
    is the DOB's anti-windup: it never mistakes the saturation for a disturbance.
    """

    Ts: float
    limit: float | None = None
    rate_limit: float | None = None
    name: str = "actuator"

    def __post_init__(self) -> None:
        for what, v in (("limit", self.limit), ("rate_limit", self.rate_limit)):
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ModelError(f"actuator.{what} = {v!r}: expected a number > 0")

    def state_layout(self):
        return (("u_prev", 1),) if self.rate_limit is not None else ()

    def params(self):
        out = {}
        if self.limit is not None:
            out["limit"] = np.array([self.limit])
        if self.rate_limit is not None:
            out["max_step"] = np.array([self.rate_limit * self.Ts])
        return out

    def output(self, x, s, p):
        u = s["u_cmd"]
        if self.rate_limit is not None:
            u = ca.fmin(ca.fmax(u, x["u_prev"] - p["max_step"]), x["u_prev"] + p["max_step"])
        if self.limit is not None:
            u = ca.fmin(ca.fmax(u, -p["limit"]), p["limit"])
        return {"u": u}

    def update(self, x, s, p):
        return {"u_prev": s["u"]} if self.rate_limit is not None else {}

    def lti_key(self):
        return ("Actuator",)  # unsaturated: the limits play no part

    def lti(self, op):  # unsaturated
        return [control.summing_junction(["u_cmd"], "u", name=self.name)]

    def structure(self):
        return ("Actuator", self.name, self.limit is not None, self.rate_limit is not None)


# ---------------------------------------------------------------------------- the [plant], [actuator], [noise] tables
@dataclass(frozen=True)
class SwitchSpec:
    """P -> P' at ``at`` seconds (Section V-B, eq. (45)); ``form`` is how (:class:`VariableGainPlant`)."""

    at: float
    model: LTISpec
    form: str = "difference_equation"


@dataclass(frozen=True)
class PlantSpec:
    """``[plant]``: the nominal model P (also the default model of the feedforward), theta, the switch, and
    the plant kind that turns them into a block (:mod:`toolbox.core.registry`; ``variable_gain`` by default,
    a plugin's kind with its ``[plant.params]``)."""

    model: LTISpec
    theta: Rule
    theta_acts_on: str = "output"
    switch: SwitchSpec | None = None
    allow_unstable: bool = False
    kind: str = "variable_gain"
    params: tuple[tuple[str, Any], ...] = ()

    @property
    def parameters(self) -> dict[str, Any]:
        return dict(self.params)


_PLANT_KEYS = (*LTI_KEYS, "theta_acts_on", "allow_unstable", "theta", "switch", "kind", "params")


def _read_switch(sw: Any, Ts: float) -> SwitchSpec:
    if isinstance(sw, LTI_TYPES):
        raise ScenarioTypeError("plant.switch: expected a table with 'at' and the model P'")
    sw = check_table(sw, "plant.switch")
    check_table(sw, "plant.switch", ("at", "form", *LTI_KEYS))
    if "at" not in sw:
        raise ScenarioKeyError("plant.switch: missing required key 'at' (the switch time in seconds)")
    return SwitchSpec(check_number(sw["at"], "plant.switch.at", nonnegative=True),
                      LTISpec.read({k: v for k, v in sw.items() if k != "form"}, "plant.switch", Ts),
                      check_string(sw.get("form", "difference_equation"), "plant.switch.form", SWITCH_FORMS))


def read_plant(table: Any, ctx: ReadContext) -> PlantSpec:
    """The ``[plant]`` table (a ``control.TransferFunction`` in Python is its model); the kind's parameters are
    prepared and checked by the kind (:class:`toolbox.core.registry.PlantKind`), which may also give the model
    where the table states none."""
    t = check_table({"tf": table} if isinstance(table, LTI_TYPES) else table, "plant")
    check_table(t, "plant", _PLANT_KEYS)
    name = check_string(t.get("kind", PlantSpec.kind), "plant.kind")
    params = dict(check_table(t.get("params", {}), "plant.params"))
    kind = plant_kind(name)
    if kind.prepare is not None:
        params = kind.prepare(params, "plant.params")
    kind.check(params, "plant.params")
    if kind.linear_part is not None and not any(k in t for k in ("num", "continuous", "tf")):
        t = {**t, **(kind.linear_part(params) or {})}
    theta = Rule.from_table(t.get("theta", {"kind": "constant", "value": 1.0}), "plant.theta", "theta", THETA_KINDS,
                            ctx.base_dir)
    return PlantSpec(LTISpec.read(t, "plant", ctx.Ts), theta,
                     check_string(t.get("theta_acts_on", "output"), "plant.theta_acts_on", THETA_ACTS_ON),
                     _read_switch(t["switch"], ctx.Ts) if "switch" in t else None,
                     check_bool(t.get("allow_unstable", False), "plant.allow_unstable"), name,
                     tuple(sorted(params.items())))


def write_plant(plant: PlantSpec, wctx: WriteContext) -> dict[str, Any]:
    out: dict[str, Any] = {**plant.model.to_table(), "theta_acts_on": plant.theta_acts_on}
    if plant.kind != PlantSpec.kind:
        out["kind"] = plant.kind
    if plant.params:
        out["params"] = dict(plant.params)
    if plant.allow_unstable:
        out["allow_unstable"] = True
    out["theta"] = rule_table(plant.theta, "plant.theta", wctx)
    if plant.switch is not None:
        out["switch"] = {"at": plant.switch.at, **plant.switch.model.to_table()}
        if plant.switch.form != "difference_equation":
            out["switch"]["form"] = plant.switch.form
    return out


def _plant_kinds() -> dict[str, tuple[str, list[KeyRow]]]:
    common = [*LTISpec.key_rows(),
              KeyRow("theta_acts_on", "str", "'output'", f"where theta scales P: {', '.join(THETA_ACTS_ON)}"),
              KeyRow("allow_unstable", "bool", "false", "simulate an unstable P anyway"),
              KeyRow("theta", "table", "constant 1", "the theta rule [plant.theta], chosen by kind (below)"),
              KeyRow("switch", "table", "none", "P -> P' at `at` seconds: at, the model, form = "
                     f"{' | '.join(SWITCH_FORMS)}")]
    out = {}
    for name in plant_names():
        k = plant_kind(name)
        out[name] = (k.summary, common + (k.params_doc() if k.params_doc is not None else []))
    for kind, (summary, rows) in kind_rows("theta", THETA_KINDS).items():
        out[f'[plant.theta] kind = "{kind}"'] = (summary, rows)
    return out


@dataclass(frozen=True)
class ActuatorSpec:
    """``[actuator]``: optional ``|u|`` <= limit and ``|du/dt|`` <= rate_limit (:class:`Actuator`)."""

    limit: float | None = None
    rate_limit: float | None = None


def read_actuator(table: Any, ctx: ReadContext) -> ActuatorSpec | None:
    if table is None:
        return None
    at = check_table(table, "actuator")
    check_table(at, "actuator", ("limit", "rate_limit"))
    return ActuatorSpec(*(check_number(at[k], f"actuator.{k}", positive=True) if k in at else None
                          for k in ("limit", "rate_limit")))


@dataclass(frozen=True)
class NoiseSpec:
    """Gaussian measurement noise N(0, sigma^2) on y, from ``numpy.random.default_rng(seed)``."""

    sigma: float
    seed: int = 0

    def sample(self, N: int) -> np.ndarray:
        return self.sigma * np.random.default_rng(self.seed).standard_normal(N)


def read_noise(table: Any, ctx: ReadContext) -> NoiseSpec | None:
    if table is None:
        return None
    nt = check_table(table, "noise")
    check_table(nt, "noise", ("sigma", "seed"))
    if "sigma" not in nt:
        raise ScenarioKeyError("noise: missing required key 'sigma'")
    seed = nt.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ScenarioTypeError(f"noise.seed: expected an integer >= 0, got {seed!r}")
    return NoiseSpec(check_number(nt["sigma"], "noise.sigma", nonnegative=True), int(seed))


register_section(Section("plant", read_plant, write_plant, "the plant P1(z, theta) of Fig. 1, chosen by kind",
                         order=10, required=True, kinds=_plant_kinds))
register_section(Section(
    "actuator", read_actuator,
    lambda a, wctx: None if a is None else {k: v for k, v in (("limit", a.limit), ("rate_limit", a.rate_limit))
                                            if v is not None},
    "optional saturation of u with the DOB's anti-windup", order=110,
    keys=lambda: [KeyRow("limit", "float", "none", "|u| <= limit, > 0"),
                  KeyRow("rate_limit", "float", "none", "|du/dt| <= rate_limit [1/s], > 0")]))
register_section(Section(
    "noise", read_noise, lambda n, wctx: None if n is None else {"sigma": n.sigma, "seed": n.seed},
    "optional measurement noise on y", order=120,
    keys=lambda: [KeyRow("sigma", "float", "required", "standard deviation, >= 0"),
                  KeyRow("seed", "int", "0", "seed of numpy.random.default_rng")]))
