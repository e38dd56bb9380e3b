"""Scenarios: a run described as data, frozen and validated, loaded from TOML or built in Python.

The schema (a public contract: keys may be added, these keep working)::

    name = "fig5b"                   # optional in a file (defaults to the file's stem)
    description = "..."              # optional, shown by `python -m toolbox list`
    Ts = 0.004                       # sampling period [s], > 0
    duration = 40.0                  # [s]; duration / Ts must be an integer N (to 1e-9)
    [plant]                          # P(z), descending powers of z ...
    num = [0.7979e-5, 0.7957e-5]
    den = [1.0, -1.992, 0.992]
    # ... or continuous = {num = [1.0], den = [1.0, 2.0, 0.0]} with discretize = "zoh"
    theta_acts_on = "output"         # or "input" (toolbox.parts.plant)
    allow_unstable = false           # an unstable P is refused unless true
    [plant.theta]                    # constant | line | sine | step | table (toolbox.core.signals); default constant 1
    [plant.switch]                   # optional: P -> P' at `at` seconds (num/den or continuous);
                                     #   form = "difference_equation" | "output_map" (toolbox.parts.plant)
    kind = "variable_gain"           # or "ode": a nonlinear plant integrated by RK4 (toolbox.parts.nonlinear), whose
                                     #   [plant.params] are the axis library (mass, gain, viscous, coulomb,
                                     #   friction = "sign" | "tanh", velocity_scale, stribeck, stribeck_velocity,
                                     #   offset, saturation, quantization, substeps, theta_parameter = "mass" |
                                     #   "gain") or ode = "package.module:function" with states, parameters,
                                     #   output, theta_parameter, theta_scaling; the num/den above are then its
                                     #   linear part (for the axis library derived if left out)
    [model]                          # optional: the model the feedforward inverts (default: the nominal P)
    [disturbance]                    # optional; none | constant | sine | output_cosine | table
    [reference]                      # sine | multisine | scurve | table
    [controller]                     # pd (kp, kd; eq. (37)) | tf (num, den) | cascade (kp [1/s], kv: u = kv (kp
                                     #   (r - y) - v_hat)) | two_dof (e = {num, den}, y = {num, den}: u = C_e[e]
                                     #   - C_y[y]); with C_y a feedforward adds C_y[r] (toolbox.assembly.assemble)
    [method]                         # feedforward = none | fixed | vpm | mvpm | oracle | oracle_raw | invdyn | bf
                                     #   (default fixed; invdyn: the ode axis's inverse dynamics,
                                     #   toolbox.parts.nonlinear;
                                     #   bf: basis functions of the reference, toolbox.parts.basis)
                                     # inverse = "exact" | "zpetc" | "zmetc" | "npz_ignore" | "fir"; zero_radius
                                     #   (zeros with |z| < radius are cancelable, default 1.0)
                                     # fir = {taps, preview, w_max, w_min, grid, n_freq, u_max} (the
                                     #   optimal FIR inverse, toolbox.parts.feedforward.FIRSettings)
                                     # dob = true | false (Fig. 3's DOB)
                                     # q_filter, q_d_filter = {num, den} | {kind = "butterworth", order,
                                     #   cutoff_hz} (default eq. (44)); q_on = "theta" | "u_ff"
                                     # inverse_order = "pre" | "post"; oracle_preview = 0 (samples)
                                     # estimator = "seek" | "closed_form" | "qp" | "rls" (optional)
                                     # bounds = [lo, hi] (required with an estimator; 0 < lo < hi)
                                     # qs_input = "u" | "u_minus_ud" | "parallel_loop" (toolbox.parts.vpm)
                                     # identification = "level" | "differenced" | "bias": what theta is fitted
                                     #   to (toolbox.parts.vpm.EstimatorBlock); bias_terms = ["output", "force",
                                     #   "coulomb"] (bias: recursive least squares, estimator = "rls")
    [estimator]                      # optional: guard, and [estimator.seek] / .qp / .rls settings
                                     # (toolbox.parts.estimators; defaults documented there)
    [actuator]                       # optional: limit, rate_limit (> 0): saturation with DOB anti-windup
    [ilc]                            # optional: law, trials, gamma, lead, q_filter, ... (toolbox.parts.ilc); for the
                                     #   law bf: weight_e, weight_dtheta, max_condition
    [mvpm]                           # optional: basis = "delta" | "z", parameters = ["beta0", "beta1"],
                                     #   bounds = [[lo, hi], ...], window, rho, shape_rho, zero_radius
                                     #   (the multi-parameter VPM, toolbox.parts.mvpm.MVPMSettings)
    [noise]                          # optional: sigma >= 0, seed (int, default 0): measurement noise on y
    [bf]                             # optional: terms = ["acc", "vel", ...], theta = [...] (else fitted to the
                                     #   model's inverse): the basis-function feedforward (toolbox.parts.basis);
                                     #   adapt = "none" | "rls", forgetting in (0, 1], p0 > 0 (online RLS)

Table files (``file = "theta.csv"``) are one numeric column with an optional header
line, with a path relative to the TOML file.  In Python, wherever a model table is
expected a ``control.TransferFunction`` may be given instead (its dt must equal Ts;
``Ts`` may then be omitted and is taken from the plant).
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np

from .analysis.frequency import check_loop_stability
from .assembly.methods import ILC, parse_method, scenario_method_name
from .core import memory
from .core.filters import PAPER_Q, FilterSpec
from .core.registry import estimator_names, feedforward_kind, feedforward_names, plant_kind
from .core.schema import check_bool, check_number, check_numbers, check_string, check_table
from .core.signals import DISTURBANCE_KINDS, REFERENCE_KINDS, THETA_KINDS, Rule, disturbance_signal, theta_signal
from .core.systems import DISCRETIZE_METHODS, as_tf, check_dt, check_stable, coefficients, discretize
from .core.trust import check_path, fragment
from .errors import (
    ScenarioError,
    ScenarioFileNotFoundError,
    ScenarioKeyError,
    ScenarioTypeError,
)
from .parts.basis import BFSettings
from .parts.estimators import Bounds, EstimatorSettings
from .parts.feedforward import (
    DEFAULT_INVERSE_ORDER,
    DEFAULT_ZERO_RADIUS,
    INVERSE_ORDERS,
    INVERSES,
    Q_PLACEMENTS,
    FIRSettings,
)
from .parts.ilc import ILCSettings
from .parts.mvpm import MultiParameterModel, MVPMSettings
from .parts.nonlinear import FUNCTION_KEYS
from .parts.plant import SWITCH_FORMS, THETA_ACTS_ON, check_plant_models
from .parts.vpm import BIAS_TERMS, DEFAULT_QS_INPUT, IDENTIFICATIONS, QS_INPUTS

__all__ = [
    "GRID_TOL",
    "MAX_SAMPLES",
    "LTISpec",
    "SwitchSpec",
    "PlantSpec",
    "ControllerSpec",
    "MethodConfig",
    "ActuatorSpec",
    "NoiseSpec",
    "Scenario",
    "load_scenario",
    "read_toml",
    "register_builtin_scenarios",
    "builtin_scenario_names",
]

#: duration / Ts must be within GRID_TOL of an integer.
GRID_TOL = 1e-9
#: At most this many samples a run (N = duration / Ts), refused at construction before any signal is allocated:
#: it admits the 10^7-sample streamed run and keeps a typo (duration = 1e300) from asking for the machine's memory.
MAX_SAMPLES = 10 ** 8

_TOP_KEYS = ("name", "description", "Ts", "duration", "plant", "model", "disturbance", "reference",
             "controller", "method", "estimator", "actuator", "ilc", "noise", "mvpm", "bf")
_LTI_KEYS = ("num", "den", "continuous", "discretize", "tf")


# ---------------------------------------------------------------------------- helpers
def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _coeffs(value: Any, where: str) -> tuple[float, ...]:
    out = check_numbers(value, where)
    if not out:
        raise ScenarioTypeError(f"{where}: expected at least one coefficient, got an empty list")
    return out


#: ``[controller] kind``: eq. (37), any C(z) on e, the position/velocity cascade, a general 2-DOF controller.
CONTROLLER_KINDS = ("pd", "tf", "cascade", "two_dof")


def _string_list(v: Any, where: str) -> list:
    if isinstance(v, (str, bytes)) or not isinstance(v, (list, tuple)):
        raise ScenarioTypeError(f"{where} = {v!r}: expected a list of names")
    return list(v)


# ---------------------------------------------------------------------------- specs
@functools.lru_cache(maxsize=512)
def _lti_tf(spec: LTISpec, Ts: float) -> control.TransferFunction:
    return control.tf(list(spec.num), list(spec.den), Ts)


@functools.lru_cache(maxsize=512)
def _pd_tf(kp: float, kd: float, Ts: float) -> control.TransferFunction:
    """C of eq. (37)."""
    return control.tf([kp + kd / Ts, -kd / Ts], [1.0, 0.0], Ts)


@dataclass(frozen=True)
class LTISpec:
    """A discrete model by its coefficients, optionally remembering the continuous model it came from."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    continuous: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    discretize: str | None = None

    def tf(self, Ts: float) -> control.TransferFunction:
        """The model at Ts (one object per (model, Ts): scenarios of a sweep share it; never changed in place)."""
        return _lti_tf(self, float(Ts))

    def to_table(self) -> dict[str, Any]:
        if self.continuous is not None:
            return {"continuous": {"num": list(self.continuous[0]), "den": list(self.continuous[1])},
                    "discretize": self.discretize}
        return {"num": list(self.num), "den": list(self.den)}

    @classmethod
    def from_tf(cls, tf: control.TransferFunction) -> LTISpec:
        num, den = coefficients(tf)
        return cls(tuple(float(v) for v in num), tuple(float(v) for v in den))

    @classmethod
    def read(cls, table: Mapping[str, Any], where: str, Ts: float) -> LTISpec:
        """Read the model keys of ``table`` (num/den, continuous/discretize, or tf)."""
        given = [k for k in ("num", "continuous", "tf") if k in table]
        if len(given) != 1:
            if not given:
                raise ScenarioKeyError(
                    f"{where}: missing required key 'num' and 'den' (or continuous = {{num, den}})"
                )
            raise ScenarioKeyError(f"{where}: give one of num/den, continuous, tf; got {', '.join(given)}")
        if "discretize" in table and "continuous" not in table:
            raise ScenarioKeyError(f"{where}.discretize: only valid together with {where}.continuous")
        if "tf" in table:
            return cls.from_tf(as_tf(table["tf"], where, Ts))
        if "num" in table:
            if "den" not in table:
                raise ScenarioKeyError(f"{where}: missing required key 'den' (num is given)")
            num, den = _coeffs(table["num"], f"{where}.num"), _coeffs(table["den"], f"{where}.den")
            return cls.from_tf(as_tf((num, den, Ts), where))
        if "den" in table:
            raise ScenarioKeyError(f"{where}: unknown key 'den' beside continuous")
        cont = check_table(table["continuous"], f"{where}.continuous")
        check_table(cont, f"{where}.continuous", ("num", "den"))
        for k in ("num", "den"):
            if k not in cont:
                raise ScenarioKeyError(f"{where}.continuous: missing required key {k!r}")
        cnum, cden = _coeffs(cont["num"], f"{where}.continuous.num"), _coeffs(cont["den"], f"{where}.continuous.den")
        method = check_string(table.get("discretize", "zoh"), f"{where}.discretize", DISCRETIZE_METHODS)
        spec = cls.from_tf(discretize(cnum, cden, Ts, method, where))
        return cls(spec.num, spec.den, (cnum, cden), method)


@dataclass(frozen=True)
class SwitchSpec:
    """P -> P' at ``at`` seconds (Section V-B, eq. (45)); ``form`` is how (:mod:`toolbox.parts.plant`)."""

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


@dataclass(frozen=True)
class ControllerSpec:
    """C(z): ``pd`` is eq. (37), ``C = kp + kd (z - 1) / (Ts z)``; ``tf`` any proper model.

    ``allow_unstable_loop``: simulate even if the nominal closed loop (theta = 1) is unstable.
    """

    kind: str
    kp: float | None = None
    kd: float | None = None
    model: LTISpec | None = None
    allow_unstable_loop: bool = False
    kv: float | None = None             # cascade: the velocity gain (kp is then the position loop's, 1/s)
    model_y: LTISpec | None = None      # two_dof: C_y (``model`` is C_e)

    def tf(self, Ts: float) -> control.TransferFunction:
        """The feedback C of the loop, as y sees it: C_e + C_y for a 2-DOF controller (the loop's stability,
        the QS model's loop and ILC's sensitivity read this)."""
        if self.kind == "pd":
            return _pd_tf(self.kp, self.kd, float(Ts))
        if self.kind == "tf":
            return self.model.tf(Ts)
        ce, cy = self.two_dof(Ts)
        return ce + cy

    def two_dof(self, Ts: float) -> tuple[control.TransferFunction, control.TransferFunction | None]:
        """(C_e, C_y) of u_fb = C_e[e_meas] - C_y[y_meas]; C_y is None for the one-degree-of-freedom kinds.

        ``cascade`` (the EMPS's structure): u = k_v (k_p (r - y) - v_hat), v_hat(k) = (y(k) - y(k-1)) / Ts, so
        C_e = k_v k_p and C_y = k_v (1 - z^-1) / Ts, both on the measured position."""
        if self.kind in ("pd", "tf"):
            return self.tf(Ts), None
        if self.kind == "cascade":
            return (_lti_tf(LTISpec((self.kv * self.kp,), (1.0,)), float(Ts)),
                    _lti_tf(LTISpec((self.kv / Ts, -self.kv / Ts), (1.0, 0.0)), float(Ts)))
        return self.model.tf(Ts), self.model_y.tf(Ts)

    def to_table(self) -> dict[str, Any]:
        extra = {"allow_unstable_loop": True} if self.allow_unstable_loop else {}
        if self.kind == "pd":
            return {"kind": "pd", "kp": self.kp, "kd": self.kd, **extra}
        if self.kind == "cascade":
            return {"kind": "cascade", "kp": self.kp, "kv": self.kv, **extra}
        if self.kind == "two_dof":
            return {"kind": "two_dof", "e": self.model.to_table(), "y": self.model_y.to_table(), **extra}
        return {"kind": "tf", **self.model.to_table(), **extra}


@dataclass(frozen=True)
class MethodConfig:
    """The ``[method]`` table: the scenario's own method, how theta is estimated, the filters.

    ``feedforward`` and ``dob`` make the default method name (``vpm+dob``...).
    ``estimator`` (seek | closed_form | qp | rls, or None) with ``bounds`` (Assumption 1)
    and ``qs_input`` (:mod:`toolbox.parts.vpm`).  ``q_filter`` (Q of (22)) and ``q_d_filter``
    (Q_d of Fig. 3) default to eq. (44); ``q_on`` puts Q on theta (default) or on u_ff;
    ``inverse_order`` is where 1/theta enters F and the DOB's Pv^-1 (:mod:`toolbox.parts.feedforward`);
    ``oracle_preview`` is how many samples ahead the ``oracle`` reads theta.
    """

    feedforward: str = "fixed"
    inverse: str = "exact"
    dob: bool = False
    estimator: str | None = None
    bounds: Bounds | None = None
    qs_input: str = DEFAULT_QS_INPUT
    q_filter: FilterSpec = PAPER_Q
    q_d_filter: FilterSpec = PAPER_Q
    q_on: str = "theta"
    inverse_order: str = DEFAULT_INVERSE_ORDER
    oracle_preview: int = 0
    zero_radius: float = DEFAULT_ZERO_RADIUS
    fir: FIRSettings = FIRSettings()
    identification: str = "level"
    bias_terms: tuple[str, ...] = BIAS_TERMS

    def __post_init__(self) -> None:
        bad = [t for t in self.bias_terms if t not in BIAS_TERMS]
        if bad or not self.bias_terms or len(set(self.bias_terms)) != len(self.bias_terms):
            raise ScenarioKeyError(f"method.bias_terms = {list(self.bias_terms)!r}: expected distinct entries of "
                                   f"{', '.join(BIAS_TERMS)}")
        if self.identification == "bias" and self.estimator not in (None, "rls", "qp"):
            raise ScenarioKeyError(f"method.identification = 'bias' fits theta and the offset terms by least squares: "
                                   f"it needs estimator = 'rls' or 'qp', not {self.estimator!r}")
        if self.identification not in IDENTIFICATIONS:
            raise ScenarioKeyError(f"method.identification = {self.identification!r}: expected one of "
                                   f"{', '.join(IDENTIFICATIONS)}")
        if self.inverse not in INVERSES:
            raise ScenarioKeyError(f"method.inverse = {self.inverse!r}: expected one of {', '.join(INVERSES)}")
        if not (isinstance(self.zero_radius, (int, float)) and not isinstance(self.zero_radius, bool)
                and 0 < self.zero_radius <= 1.0):
            raise ScenarioTypeError(f"method.zero_radius = {self.zero_radius!r}: expected a number in (0, 1]")
        if self.estimator is not None:
            if self.estimator not in estimator_names():
                raise ScenarioKeyError(
                    f"method.estimator = {self.estimator!r}: expected one of {', '.join(estimator_names())}")
            if self.bounds is None:
                raise ScenarioKeyError("method: an estimator needs bounds = [lo, hi] (Assumption 1)")
        if self.qs_input not in QS_INPUTS:
            raise ScenarioKeyError(f"method.qs_input = {self.qs_input!r}: expected one of {', '.join(QS_INPUTS)}")
        if self.q_on not in Q_PLACEMENTS:
            raise ScenarioKeyError(f"method.q_on = {self.q_on!r}: expected one of {', '.join(Q_PLACEMENTS)}")
        if self.fir.w_max is not None and self.fir.w_min is not None and not self.fir.w_min < self.fir.w_max:
            raise ScenarioTypeError(f"method.fir.w_min = {self.fir.w_min!r}: expected < w_max = {self.fir.w_max!r}")
        if self.inverse_order not in INVERSE_ORDERS:
            raise ScenarioKeyError(
                f"method.inverse_order = {self.inverse_order!r}: expected one of {', '.join(INVERSE_ORDERS)}")
        if isinstance(self.oracle_preview, bool) or not isinstance(self.oracle_preview, int) or self.oracle_preview < 0:
            raise ScenarioTypeError(f"method.oracle_preview = {self.oracle_preview!r}: expected an integer >= 0")

    @property
    def method_name(self) -> str:
        return self.feedforward + ("+dob" if self.dob else "")

    def to_table(self) -> dict[str, Any]:
        out: dict[str, Any] = {"feedforward": self.feedforward, "inverse": self.inverse, "dob": self.dob}
        if self.estimator is not None:
            out["estimator"] = self.estimator
        if self.bounds is not None:
            out["bounds"] = [self.bounds.lo, self.bounds.hi]
        out.update({"qs_input": self.qs_input, "q_filter": self.q_filter.to_table(),
                    "q_d_filter": self.q_d_filter.to_table(), "q_on": self.q_on,
                    "inverse_order": self.inverse_order, "oracle_preview": self.oracle_preview,
                    "zero_radius": self.zero_radius, "fir": self.fir.to_table()})
        if self.identification != "level":   # written only when set: the hashes of earlier scenarios hold
            out["identification"] = self.identification
        if tuple(self.bias_terms) != BIAS_TERMS:
            out["bias_terms"] = list(self.bias_terms)
        return out


@dataclass(frozen=True)
class ActuatorSpec:
    """``[actuator]``: optional |u| <= limit and |du/dt| <= rate_limit (toolbox.parts.plant.Actuator)."""

    limit: float | None = None
    rate_limit: float | None = None


@dataclass(frozen=True)
class NoiseSpec:
    """Gaussian measurement noise N(0, sigma^2) on y, from ``numpy.random.default_rng(seed)``."""

    sigma: float
    seed: int = 0

    def sample(self, N: int) -> np.ndarray:
        return self.sigma * np.random.default_rng(self.seed).standard_normal(N)


# ---------------------------------------------------------------------------- scenario
@dataclass(frozen=True)
class Scenario:
    """A validated, immutable scenario (module docstring for the schema).

    Build it with :meth:`from_dict`, :meth:`from_toml` or :func:`load_scenario`;
    derive variants with :meth:`with_values`.
    """

    name: str
    Ts: float
    duration: float
    plant: PlantSpec
    reference: Rule
    controller: ControllerSpec
    disturbance: Rule = field(default_factory=lambda: Rule("disturbance", "none", ()))
    method: MethodConfig = field(default_factory=MethodConfig)
    noise: NoiseSpec | None = None
    model: LTISpec | None = None
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    actuator: ActuatorSpec | None = None
    ilc: ILCSettings = field(default_factory=ILCSettings)
    mvpm: MVPMSettings = field(default_factory=MVPMSettings)
    bf: BFSettings = field(default_factory=BFSettings)
    description: str = ""
    base_dir: Path | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_dt(self.Ts, "Ts")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ScenarioTypeError(f"duration = {self.duration!r}: expected a number of seconds > 0")
        ratio = self.duration / self.Ts
        if not ratio <= MAX_SAMPLES + GRID_TOL:
            count = f"{round(ratio)}" if ratio < 2 ** 63 else f"{ratio:.6g}"   # exact where it is an integer
            raise ScenarioError(f"duration = {self.duration!r} at Ts = {self.Ts!r} is {count} samples; expected at "
                                f"most MAX_SAMPLES = {MAX_SAMPLES} a run")
        if abs(ratio - round(ratio)) > GRID_TOL:
            raise ScenarioError(
                f"duration = {self.duration!r} is not a whole number of samples of Ts = {self.Ts!r} "
                f"(duration/Ts = {ratio!r}); expected an integer within {GRID_TOL}"
            )
        check_plant_models(self.plant_tf, self.switch_tf, self.plant.switch.form if self.plant.switch else None)
        w_max = self.method.fir.w_max
        if w_max is not None and w_max > math.pi / self.Ts:
            raise ScenarioTypeError(f"method.fir.w_max = {w_max!r} rad/s: expected at most pi/Ts = "
                                    f"{math.pi / self.Ts:.6g} (the Nyquist frequency)")
        if self.mvpm != MVPMSettings():
            self.mvpm_model()  # parameter names, bounds and zeros checked against the model now
        if self.method.feedforward != ILC and feedforward_kind(self.method.feedforward).check_scenario is not None:
            feedforward_kind(self.method.feedforward).check_scenario(self)
        check_stable(self.plant_tf, "plant", self.plant.allow_unstable,
                     hint=" (set [plant] allow_unstable = true to simulate it anyway)")
        if self.plant.switch is not None:
            at = self.plant.switch.at
            if not (0.0 <= at < self.duration):
                raise ScenarioError(f"plant.switch.at = {at!r}: expected a time in [0, duration = {self.duration!r})")
            check_stable(self.switch_tf, "plant.switch", self.plant.allow_unstable,
                         hint=" (set [plant] allow_unstable = true to simulate it anyway)")
        # the signals this scenario holds must fit before any is made (a table is then read streamed)
        memory.check(memory.SCENARIO_ARRAYS * 8 * self.N, f"scenario {self.name!r}",
                     f"{memory.SCENARIO_ARRAYS} signals of N = {self.N} samples")
        # tables are read (and their lengths checked) now, not half-way through a batch
        theta = self.theta()
        if np.any(theta <= 0):
            k = int(np.flatnonzero(theta <= 0)[0])
            raise ScenarioError(
                f"plant.theta = {theta[k]:.6g} at t = {k * self.Ts:.6g} s (sample {k}); expected theta > 0 "
                "throughout the run (theta is the plant's gain: at 0 the plant vanishes, below it the loop's sign "
                "flips)")
        self.disturbance_exogenous()
        check_loop_stability(self)

    # -- derived ---------------------------------------------------------------------
    # The models and signals below are computed once per scenario, when first asked for, and kept on the
    # instance (a frozen dataclass holds data; with_values builds a new scenario, with its own).
    @property
    def N(self) -> int:
        """Number of samples, k = 0..N-1."""
        return int(round(self.duration / self.Ts))

    @functools.cached_property
    def t(self) -> np.ndarray:
        return _readonly(np.arange(self.N) * self.Ts)

    @functools.cached_property
    def plant_tf(self) -> control.TransferFunction:
        return self.plant.model.tf(self.Ts)

    @functools.cached_property
    def switch_tf(self) -> control.TransferFunction | None:
        return None if self.plant.switch is None else self.plant.switch.model.tf(self.Ts)

    @property
    def switch_k(self) -> int | None:
        return None if self.plant.switch is None else int(round(self.plant.switch.at / self.Ts))

    @functools.cached_property
    def model_tf(self) -> control.TransferFunction:
        """The model the feedforward inverts: ``[model]``, or else the nominal plant P."""
        return (self.model or self.plant.model).tf(self.Ts)

    @functools.cached_property
    def controller_tf(self) -> control.TransferFunction:
        """The loop's feedback C as y sees it (C_e + C_y for a 2-DOF controller)."""
        return self.controller.tf(self.Ts)

    @functools.cached_property
    def controller_parts(self) -> tuple[control.TransferFunction, control.TransferFunction | None]:
        """(C_e, C_y) of u_fb = C_e[e_meas] - C_y[y_meas] (C_y None for one degree of freedom)."""
        return self.controller.two_dof(self.Ts)

    @functools.cached_property
    def q_tf(self) -> control.TransferFunction:
        """Q of eq. (22) (default (44))."""
        return self.method.q_filter.tf(self.Ts, "method.q_filter")

    @functools.cached_property
    def q_d_tf(self) -> control.TransferFunction:
        """Q_d of the DOB (default (44))."""
        return self.method.q_d_filter.tf(self.Ts, "method.q_d_filter")

    @functools.cached_property
    def _theta(self) -> np.ndarray:
        return _readonly(theta_signal(self.plant.theta, self.N, self.Ts))

    @functools.cached_property
    def _disturbance(self) -> np.ndarray:
        return _readonly(disturbance_signal(self.disturbance, self.N, self.Ts))

    def theta(self) -> np.ndarray:
        """theta(k), k = 0..N-1 (read once: a table file is read when the scenario is built; read-only)."""
        return self._theta

    def disturbance_exogenous(self) -> np.ndarray:
        """The exogenous part of d(k) (read-only)."""
        return self._disturbance

    # -- dict / TOML -------------------------------------------------------------------
    def to_dict(self, file_hashes: bool = False, *, resolve_files: bool | None = None) -> dict[str, Any]:
        """The TOML-shaped dict.  ``file_hashes``: each table file as its path relative to the scenario's folder
        (as written) with its ``sha256`` (what outputs and the scenario hash record: the files' content, not where
        the checkout lives; reading such a scenario checks the hash).  ``resolve_files`` is the earlier name of
        ``file_hashes`` (it made the paths absolute, which recorded where the checkout lived)."""
        if resolve_files is not None:
            file_hashes = resolve_files

        def rule(r: Rule, where: str) -> dict[str, Any]:
            tab = r.to_table()
            if file_hashes and r.kind == "table":
                tab.update(r.file_record(where))
            return tab

        plant: dict[str, Any] = {**self.plant.model.to_table(), "theta_acts_on": self.plant.theta_acts_on}
        if self.plant.kind != PlantSpec.kind:
            plant["kind"] = self.plant.kind
        if self.plant.params:
            plant["params"] = dict(self.plant.params)
        if self.plant.allow_unstable:
            plant["allow_unstable"] = True
        plant["theta"] = rule(self.plant.theta, "plant.theta")
        if self.plant.switch is not None:
            plant["switch"] = {"at": self.plant.switch.at, **self.plant.switch.model.to_table()}
            if self.plant.switch.form != "difference_equation":
                plant["switch"]["form"] = self.plant.switch.form
        d: dict[str, Any] = {"name": self.name}
        if self.description:
            d["description"] = self.description
        d.update({"Ts": self.Ts, "duration": self.duration, "plant": plant})
        if self.model is not None:
            d["model"] = self.model.to_table()
        d["disturbance"] = rule(self.disturbance, "disturbance")
        d["reference"] = rule(self.reference, "reference")
        d["controller"] = self.controller.to_table()
        d["method"] = self.method.to_table()
        if self.estimator != EstimatorSettings():
            d["estimator"] = self.estimator.to_table()
        if self.ilc != ILCSettings():
            d["ilc"] = self.ilc.to_table()
        if self.mvpm != MVPMSettings():
            d["mvpm"] = self.mvpm.to_table()
        if self.bf != BFSettings():
            d["bf"] = self.bf.to_table()
        if self.actuator is not None:
            d["actuator"] = {k: v for k, v in (("limit", self.actuator.limit),
                                               ("rate_limit", self.actuator.rate_limit)) if v is not None}
        if self.noise is not None:
            d["noise"] = {"sigma": self.noise.sigma, "seed": self.noise.seed}
        return d

    def to_toml(self, file_hashes: bool = False, *, resolve_files: bool | None = None) -> str:
        """:meth:`to_dict` as TOML."""
        import tomli_w

        return tomli_w.dumps(self.to_dict(file_hashes, resolve_files=resolve_files))

    def imports(self) -> list[tuple[str, str]]:
        """The code this scenario names, as (key, ``"module:function"``) pairs (:mod:`toolbox.core.trust` decides
        whether it may be imported; nothing is imported here)."""
        if self.plant.kind != "ode":
            return []
        params = dict(self.plant.params)
        return [(f"plant.params.{k}", params[k]) for k in FUNCTION_KEYS if isinstance(params.get(k), str)]

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        path = Path(path)
        data = read_toml(path, "scenario file")
        data.setdefault("name", path.stem)
        return cls.from_dict(data, base_dir=path.parent.resolve())

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: str | Path | None = None) -> Scenario:
        """Build a scenario from a TOML-shaped mapping (module docstring)."""
        data = check_table(data, "scenario")
        check_table(data, "scenario", _TOP_KEYS)
        base = Path(base_dir).resolve() if base_dir is not None else None
        for key in ("duration", "plant", "reference", "controller"):
            if key not in data:
                raise ScenarioKeyError(f"scenario: missing required key {key!r}")
        plant_t = data["plant"]
        if isinstance(plant_t, control.TransferFunction):
            plant_t = {"tf": plant_t}
        plant_t = check_table(plant_t, "plant")
        if "Ts" in data:
            Ts = check_number(data["Ts"], "Ts", positive=True)
        elif "tf" in plant_t:
            Ts = check_dt(getattr(plant_t["tf"], "dt", None), "plant")
        else:
            raise ScenarioKeyError("scenario: missing required key 'Ts'")
        duration = check_number(data["duration"], "duration", positive=True)
        name = check_string(data.get("name", "scenario"), "name")
        description = check_string(data.get("description", ""), "description")

        check_table(plant_t, "plant", (*_LTI_KEYS, "theta_acts_on", "allow_unstable", "theta", "switch", "kind",
                                       "params"))
        p_kind = check_string(plant_t.get("kind", PlantSpec.kind), "plant.kind")
        p_params = dict(check_table(plant_t.get("params", {}), "plant.params"))
        if p_kind == "ode":   # a Python ODE given as a function: kept as its import path (the manifest, workers)
            from .parts.nonlinear import function_path

            for key in ("ode", "output"):
                if callable(p_params.get(key)):
                    p_params[key] = function_path(p_params[key], f"plant.params.{key}")
        plant_kind(p_kind).check(p_params, "plant.params")
        if p_kind == "ode" and "ode" not in p_params and not any(k in plant_t for k in ("num", "continuous", "tf")):
            # the axis library's linear part, derived: the ZOH of g / (M s^2 + F_v s) (toolbox.parts.nonlinear)
            from .parts.nonlinear import axis_linear_part

            num, den = axis_linear_part(p_params)
            plant_t = {**plant_t, "continuous": {"num": num, "den": den},
                       "discretize": plant_t.get("discretize", "zoh")}
        p_model = LTISpec.read(plant_t, "plant", Ts)
        theta = Rule.from_table(plant_t.get("theta", {"kind": "constant", "value": 1.0}), "plant.theta",
                                "theta", THETA_KINDS, base)
        acts = check_string(plant_t.get("theta_acts_on", "output"), "plant.theta_acts_on", THETA_ACTS_ON)
        allow = check_bool(plant_t.get("allow_unstable", False), "plant.allow_unstable")
        switch = None
        if "switch" in plant_t:
            sw = plant_t["switch"]
            if isinstance(sw, control.TransferFunction):
                raise ScenarioTypeError("plant.switch: expected a table with 'at' and the model P'")
            sw = check_table(sw, "plant.switch")
            check_table(sw, "plant.switch", ("at", "form", *_LTI_KEYS))
            if "at" not in sw:
                raise ScenarioKeyError("plant.switch: missing required key 'at' (the switch time in seconds)")
            switch = SwitchSpec(check_number(sw["at"], "plant.switch.at", nonnegative=True),
                                LTISpec.read({k: v for k, v in sw.items() if k != "form"}, "plant.switch", Ts),
                                check_string(sw.get("form", "difference_equation"), "plant.switch.form", SWITCH_FORMS))
        plant = PlantSpec(p_model, theta, acts, switch, allow, p_kind, tuple(sorted(p_params.items())))

        model = None
        if "model" in data:
            m = data["model"]
            m = {"tf": m} if isinstance(m, control.TransferFunction) else check_table(m, "model")
            check_table(m, "model", _LTI_KEYS)
            model = LTISpec.read(m, "model", Ts)

        dist = Rule.from_table(data.get("disturbance", {"kind": "none"}), "disturbance", "disturbance",
                               DISTURBANCE_KINDS, base)
        ref = Rule.from_table(data["reference"], "reference", "reference", REFERENCE_KINDS, base)

        c = data["controller"]
        c = {"kind": "tf", "tf": c} if isinstance(c, control.TransferFunction) else check_table(c, "controller")
        if "kind" not in c:
            raise ScenarioKeyError("controller: missing required key 'kind' (pd or tf)")
        ckind = check_string(c["kind"], "controller.kind", CONTROLLER_KINDS)
        allow_loop = check_bool(c.get("allow_unstable_loop", False), "controller.allow_unstable_loop")
        if ckind == "cascade":
            check_table(c, "controller", ("kind", "kp", "kv", "allow_unstable_loop"))
            for k in ("kp", "kv"):
                if k not in c:
                    raise ScenarioKeyError(f"controller: missing required key {k!r} for kind 'cascade' (u = kv (kp "
                                           "(r - y) - v_hat))")
            controller = ControllerSpec("cascade", kp=check_number(c["kp"], "controller.kp", positive=True),
                                        kv=check_number(c["kv"], "controller.kv", positive=True),
                                        allow_unstable_loop=allow_loop)
        elif ckind == "two_dof":
            check_table(c, "controller", ("kind", "e", "y", "allow_unstable_loop"))
            for k in ("e", "y"):
                if k not in c:
                    raise ScenarioKeyError(f"controller: missing required table {k!r} for kind 'two_dof' (u = C_e[e] "
                                           "- C_y[y])")
            controller = ControllerSpec("two_dof", model=LTISpec.read(check_table(c["e"], "controller.e"),
                                                                      "controller.e", Ts),
                                        model_y=LTISpec.read(check_table(c["y"], "controller.y"), "controller.y", Ts),
                                        allow_unstable_loop=allow_loop)
        elif ckind == "pd":
            check_table(c, "controller", ("kind", "kp", "kd", "allow_unstable_loop"))
            for k in ("kp", "kd"):
                if k not in c:
                    raise ScenarioKeyError(f"controller: missing required key {k!r} for kind 'pd'")
            controller = ControllerSpec("pd", check_number(c["kp"], "controller.kp"),
                                        check_number(c["kd"], "controller.kd"), allow_unstable_loop=allow_loop)
        else:
            check_table(c, "controller", ("kind", *_LTI_KEYS, "allow_unstable_loop"))
            cspec = {k: v for k, v in c.items() if k != "allow_unstable_loop"}
            controller = ControllerSpec("tf", model=LTISpec.read(cspec, "controller", Ts),
                                        allow_unstable_loop=allow_loop)

        mt = check_table(data.get("method", {}), "method")
        check_table(mt, "method", ("feedforward", "inverse", "dob", "estimator", "bounds", "qs_input", "q_filter",
                                   "q_d_filter", "q_on", "inverse_order", "oracle_preview", "zero_radius", "fir",
                                   "identification", "bias_terms"))
        ff = check_string(mt.get("feedforward", "fixed"), "method.feedforward", (*feedforward_names(), ILC))
        inv = check_string(mt.get("inverse", "exact"), "method.inverse", INVERSES)
        parse_method(scenario_method_name(ff, inv))  # refuses what this version cannot run
        est = mt.get("estimator")
        if est is not None:
            est = check_string(est, "method.estimator", estimator_names())
        bounds = None
        if "bounds" in mt:
            b = mt["bounds"]
            if isinstance(b, (str, bytes, Mapping)) or not hasattr(b, "__len__") or len(b) != 2:
                raise ScenarioTypeError(f"method.bounds: expected [lo, hi], got {b!r}")
            bounds = Bounds(check_number(b[0], "method.bounds[0]"), check_number(b[1], "method.bounds[1]"))
        qs = check_string(mt.get("qs_input", DEFAULT_QS_INPUT), "method.qs_input", QS_INPUTS)
        filters = {}
        for key in ("q_filter", "q_d_filter"):
            if key in mt:
                filters[key] = FilterSpec.from_table(mt[key], f"method.{key}")
                filters[key].tf(Ts, f"method.{key}")  # proper, stable, unit DC gain: checked now
        method = MethodConfig(
            ff, inv, check_bool(mt.get("dob", False), "method.dob"), est, bounds, qs, **filters,
            q_on=check_string(mt.get("q_on", "theta"), "method.q_on", Q_PLACEMENTS),
            inverse_order=check_string(mt.get("inverse_order", DEFAULT_INVERSE_ORDER), "method.inverse_order",
                                  INVERSE_ORDERS),
            oracle_preview=mt.get("oracle_preview", 0),
            zero_radius=check_number(mt.get("zero_radius", DEFAULT_ZERO_RADIUS), "method.zero_radius"),
            fir=FIRSettings.from_table(mt.get("fir", {})),
            identification=check_string(mt.get("identification", "level"), "method.identification", IDENTIFICATIONS),
            bias_terms=tuple(check_string(t, "method.bias_terms[]", BIAS_TERMS)
                             for t in _string_list(mt.get("bias_terms", list(BIAS_TERMS)), "method.bias_terms")))
        actuator = None
        if "actuator" in data:
            at = check_table(data["actuator"], "actuator")
            check_table(at, "actuator", ("limit", "rate_limit"))
            actuator = ActuatorSpec(*(check_number(at[k], f"actuator.{k}", positive=True) if k in at else None
                                      for k in ("limit", "rate_limit")))
        est_settings = EstimatorSettings.from_table(data.get("estimator", {}))

        noise = None
        if "noise" in data:
            nt = check_table(data["noise"], "noise")
            check_table(nt, "noise", ("sigma", "seed"))
            if "sigma" not in nt:
                raise ScenarioKeyError("noise: missing required key 'sigma'")
            seed = nt.get("seed", 0)
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ScenarioTypeError(f"noise.seed: expected an integer >= 0, got {seed!r}")
            noise = NoiseSpec(check_number(nt["sigma"], "noise.sigma", nonnegative=True), int(seed))

        return cls(name=name, Ts=Ts, duration=duration, plant=plant, reference=ref, controller=controller,
                   disturbance=dist, method=method, noise=noise, model=model, estimator=est_settings,
                   actuator=actuator, ilc=ILCSettings.from_table(data.get("ilc", {})),
                   mvpm=MVPMSettings.from_table(data.get("mvpm", {})), bf=BFSettings.from_table(data.get("bf", {})),
                   description=description,
                   base_dir=base)

    def mvpm_model(self):
        """The :class:`toolbox.parts.mvpm.MultiParameterModel` of ``[mvpm]`` on the model the feedforward inverts
        (built once per scenario)."""
        return self._mvpm_model

    @functools.cached_property
    def _mvpm_model(self):
        return MultiParameterModel.from_settings(self.model_tf, self.mvpm, self.method.bounds)

    @functools.cached_property
    def memo(self) -> dict:
        """Results of pure checks on this scenario (:mod:`toolbox.analysis` keeps its frozen-point checks
        here): the scenario is immutable, so they hold for its life.  Not data: not in :meth:`to_dict`,
        equality or the hash of the manifest."""
        return {}

    def with_values(self, values: Mapping[str, Any]) -> Scenario:
        """A copy with dotted keys set, e.g. ``{"plant.theta.amplitude": 0.2}``; validated again."""
        d = self.to_dict()
        for dotted, val in values.items():
            parts = str(dotted).split(".")
            node = d
            for part in parts[:-1]:
                nxt = node.setdefault(part, {})
                if not isinstance(nxt, dict):
                    raise ScenarioKeyError(f"{dotted}: {part!r} is a value, not a table")
                node = nxt
            node[parts[-1]] = val
        return Scenario.from_dict(d, base_dir=self.base_dir)


#: Bytes of a scenario, sweep or design file read at most (the largest shipped is about 2 KB): a data file is
#: settings, not data, and a huge one is refused before it is read.
MAX_TOML_BYTES = 2 ** 20


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """A TOML file as a dict: ScenarioFileNotFoundError if missing, ScenarioError if malformed, not UTF-8 or over
    :data:`MAX_TOML_BYTES` (one reader for scenario, sweep and design files).  A parse error names the file, line
    and column and quotes at most a short, escaped fragment of the line."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioFileNotFoundError(f"{what} {str(path)!r} not found")
    size = path.stat().st_size
    if size > MAX_TOML_BYTES:
        raise ScenarioError(f"{path}: {what} of {size} bytes; expected at most {MAX_TOML_BYTES} (MAX_TOML_BYTES)")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ScenarioError(f"{path}: malformed TOML: bytes that are not UTF-8 at line {line}, column {column} "
                            f"({fragment(raw[exc.start:exc.start + 8])})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        found = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        near = ""
        if found:
            lines = text.splitlines()
            k, col = int(found.group(1)), int(found.group(2))
            if 1 <= k <= len(lines):
                near = f" near {fragment(lines[k - 1][max(0, col - 11):col + 10])}"
        raise ScenarioError(f"{path}: malformed TOML: {msg}{near}") from None


#: Built-in scenarios by name: name -> factory (toolbox.paper registers the paper's cases).
_BUILTIN: dict[str, Any] = {}


def register_builtin_scenarios(names, factory) -> None:
    """Make ``factory(name)`` the built-in scenario ``name`` for each of ``names`` (``load_scenario``,
    the CLI); the paper's cases are registered by :mod:`toolbox.paper`."""
    for name in names:
        _BUILTIN[str(name)] = factory


def builtin_scenario_names() -> tuple[str, ...]:
    return tuple(_BUILTIN)


def load_scenario(spec: str | Path | Scenario, base_dir: str | Path | None = None, where: str = "scenario"
                  ) -> Scenario:
    """A built-in scenario name (see ``python -m toolbox list``), a ``.toml`` path (relative to ``base_dir``
    if given, e.g. the folder of the sweep or design file that names it), or a Scenario: the one place a
    name or a file is resolved (the CLI, sweeps and design specs all come here)."""
    if isinstance(spec, Scenario):
        return spec
    if not isinstance(spec, (str, Path)):
        raise ScenarioTypeError(f"{where}: expected a built-in name or a .toml path, got {spec!r}")
    text = str(spec)
    if text in _BUILTIN:
        return _BUILTIN[text](text)
    # named by a data file (a sweep's base, a design spec's scenarios): inside that file's folder (toolbox.core.trust)
    path = check_path(text, Path(base_dir), where) if base_dir is not None else Path(text)
    if path.is_file():
        return Scenario.from_toml(path)
    if path.suffix == ".toml":
        raise ScenarioFileNotFoundError(f"{where}: {text!r} is neither a built-in name ({', '.join(_BUILTIN)}) nor "
                                        f"a file ({path} not found)")
    raise ScenarioKeyError(
        f"{where}: unknown scenario {text!r}; expected a built-in name ({', '.join(_BUILTIN)}) or a .toml file"
    )
