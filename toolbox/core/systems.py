"""Discrete LTI helpers: validation, structure, and the exact CasADi realisation.

Models enter the toolbox as a ``control.TransferFunction`` or ``control.StateSpace`` (discrete time, SISO)
or as a tuple ``(num, den, dt)`` with coefficients in descending powers of z, as
python-control and scipy.signal use them.  :func:`as_tf` validates either form
and returns a ``control.TransferFunction``; every other function here takes one.
A scenario's model table (:class:`LTISpec`) also takes a continuous-time one, discretised at the scenario's Ts.

The realisation used inside the rolled loop is the *direct form I* difference
equation

    y(k) = -sum_{i=1..n} a_i y(k-i) + sum_{l=0..n} b_l u(k-l),

with ``a`` and the lag-padded numerator ``b`` normalised by ``den[0]``.  Its
state is the window of past inputs and outputs, ``x = [y(k-1..k-n), u(k-1..k-n)]``.
This is the realisation the paper's plant switch (Section V-B) calls for: when
P -> P' the new coefficients act on the kept past inputs and outputs, so y stays
continuous.  It is also exact: no similarity transform, no rounding beyond the
normalisation by ``den[0]``.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import control
import numpy as np

from ..errors import (
    ImproperModelError,
    ModelError,
    SamplingTimeError,
    ScenarioKeyError,
    ScenarioTypeError,
    UnstableModelError,
)
from .schema import check_numbers, check_string, check_table
from .sections import KeyRow

__all__ = [
    "DT_RTOL",
    "UNSTABLE_POLE_TOL",
    "CIRCLE_TOL",
    "REPEATED_POLE_TOL",
    "INTEGRATOR_TOL",
    "MAX_INTEGRATORS",
    "DISCRETIZE_METHODS",
    "LTI_TYPES",
    "as_tf",
    "siso_tf",
    "is_continuous",
    "coefficients",
    "check_dt",
    "relative_degree",
    "integrators",
    "stability",
    "check_stable",
    "split_zeros",
    "discretize",
    "DirectForm",
    "shift_window",
    "casadi_step",
    "LTISpec",
    "LTI_KEYS",
]

#: Two sampling times are the same when they agree to this relative tolerance.
DT_RTOL = 1e-12
#: A pole is unstable when ``|p|`` > 1 + UNSTABLE_POLE_TOL.  numpy places the paper's
#: integrator of eq. (36) at 1.000000000000002, so the tolerance must exceed ~1e-15.
UNSTABLE_POLE_TOL = 1e-9
#: A pole with | ``|p|`` - 1 | <= CIRCLE_TOL lies on the unit circle.
CIRCLE_TOL = 1e-6
#: Two poles on the unit circle closer than this count as one repeated pole.
#: numpy's roots of a double root split by ~sqrt(machine eps) ~ 1.5e-8 (times the
#: coefficient scale), so 1e-5 catches them with room to spare.
REPEATED_POLE_TOL = 1e-5
#: The denominator has a pole at z = 1 of multiplicity m when its first m Taylor coefficients about z = 1
#: (den(z) = sum_j c_j (z - 1)^j, c_j = den^(j)(1) / j!) satisfy ``|c_j|`` <= INTEGRATOR_TOL * sum|den|.  Decided on
#: the coefficients, not on the roots: numpy splits a double root at 1 into 1 +- ~1e-8..1e-6 (a root of
#: (z - 1)^2 (z + 1) lands at 1 + 5e-9, past UNSTABLE_POLE_TOL), while c_0 and c_1 come out of exact synthetic
#: division below 1e-16 for every ZOH of 1/s^2 (times a lag or a resonance) measured.
INTEGRATOR_TOL = 1e-9
#: Poles at z = 1 accepted as integrators without ``allow_unstable``: a motion axis from force to position is
#: the double integrator 1/(m s^2), whose ZOH has a double pole at z = 1.
MAX_INTEGRATORS = 2

#: Continuous-to-discrete methods accepted by :func:`discretize` (python-control names).
DISCRETIZE_METHODS = ("zoh", "foh", "tustin", "bilinear", "matched", "impulse", "euler", "backward_diff")


def _finite_1d(values: Any, what: str) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{what}: expected a list of numbers, got {values!r}") from exc
    if arr.size == 0:
        raise ModelError(f"{what}: expected at least one coefficient, got an empty list")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{what}: coefficients must be finite, got {arr.tolist()}")
    return arr


def _strip(arr: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(arr)
    return arr[nz[0]:] if nz.size else arr[-1:]


def check_dt(dt: Any, name: str, expected: float | None = None) -> float:
    """Validate a sampling time and, if given, that it equals ``expected``.

    Raises
    ------
    SamplingTimeError
        ``dt`` is not a positive finite number (python-control's ``True``, "discrete
        with unspecified period", is refused), or differs from ``expected`` by more
        than :data:`DT_RTOL` relative.
    """
    if isinstance(dt, bool) or dt is None:
        raise SamplingTimeError(
            f"{name}: sampling time dt={dt!r}; expected a positive number of seconds "
            "(a discrete-time model with a known period)"
        )
    try:
        val = float(dt)
    except (TypeError, ValueError) as exc:
        raise SamplingTimeError(f"{name}: sampling time dt={dt!r} is not a number") from exc
    if not math.isfinite(val) or val <= 0.0:
        raise SamplingTimeError(f"{name}: sampling time dt={dt!r}; expected dt > 0")
    if expected is not None and abs(val - expected) > DT_RTOL * abs(expected):
        raise SamplingTimeError(
            f"{name}: sampling time dt={val!r} does not match the loop's Ts={expected!r}; "
            "every model of one loop must share one sampling time"
        )
    return val


#: The python-control models accepted wherever a model is (a StateSpace through python-control's ss2tf).
LTI_TYPES = (control.TransferFunction, control.StateSpace)


def siso_tf(model: control.TransferFunction | control.StateSpace, name: str) -> control.TransferFunction:
    """A SISO ``TransferFunction`` or ``StateSpace`` as a ``TransferFunction`` (python-control's ss2tf), its dt kept.

    Raises
    ------
    ModelError
        Not a python-control LTI model, or not SISO (named with its outputs x inputs).
    """
    if not isinstance(model, LTI_TYPES):
        raise ModelError(f"{name}: expected a control.TransferFunction or StateSpace, got {type(model).__name__}")
    if model.ninputs != 1 or model.noutputs != 1:
        raise ModelError(f"{name}: expected a SISO model, got a {type(model).__name__} with {model.noutputs} "
                         f"outputs x {model.ninputs} inputs")
    return control.ss2tf(model) if isinstance(model, control.StateSpace) else model


def is_continuous(model: Any) -> bool:
    """Whether ``model`` is a continuous-time python-control model (dt = 0)."""
    return isinstance(model, LTI_TYPES) and bool(control.isctime(model, strict=True))


def as_tf(model: Any, name: str = "model", dt: float | None = None) -> control.TransferFunction:
    """Validate a discrete SISO model and return it as a ``control.TransferFunction``.

    Parameters
    ----------
    model : control.TransferFunction, control.StateSpace or tuple
        A discrete-time SISO model, or ``(num, den, dt)``, or
        ``(num, den)`` when ``dt`` is given.  Coefficients in descending powers of z.
    name : str
        What the model is (``"plant"``, ``"controller"``...), used in error messages.
    dt : float, optional
        The loop's sampling time.  When given, the model's own dt must equal it.

    Returns
    -------
    control.TransferFunction
        Discrete (``dt > 0``), SISO, proper, with finite coefficients and a
        denominator whose leading coefficient is non-zero.

    Raises
    ------
    ModelError, ImproperModelError, SamplingTimeError
    """
    if isinstance(model, LTI_TYPES):
        model = siso_tf(model, name)
        if is_continuous(model):
            raise SamplingTimeError(
                f"{name}: continuous-time model (dt=0); expected a discrete-time model here. In a scenario give it "
                "as it is, with the scenario's Ts (it is discretised at Ts: zoh for plants and models, tustin for "
                "controllers, or the table's discretize = ...), or discretise it first "
                "(toolbox.core.systems.discretize)"
            )
        num, den, mdt = model.num[0][0], model.den[0][0], model.dt
    elif isinstance(model, (tuple, list)) and len(model) in (2, 3):
        num, den = model[0], model[1]
        if len(model) == 3:
            mdt = model[2]
        elif dt is not None:
            mdt = dt
        else:
            raise SamplingTimeError(f"{name}: (num, den) given without a sampling time; pass (num, den, dt)")
    else:
        raise ModelError(
            f"{name}: expected a control.TransferFunction or (num, den, dt), got {type(model).__name__}"
        )
    mdt = check_dt(mdt, name, dt)
    num = _strip(_finite_1d(num, f"{name} numerator"))
    den = _strip(_finite_1d(den, f"{name} denominator"))
    if den[0] == 0.0:
        raise ModelError(f"{name}: denominator is identically zero")
    if num.size > den.size:
        raise ImproperModelError(
            f"{name}: improper (non-causal) transfer function, numerator degree {num.size - 1} > "
            f"denominator degree {den.size - 1}; expected a proper model (deg num <= deg den)"
        )
    return control.tf(num, den, mdt)


def coefficients(tf: control.TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of a SISO transfer function (descending powers, leading zeros removed)."""
    return _strip(np.asarray(tf.num[0][0], dtype=float)), _strip(np.asarray(tf.den[0][0], dtype=float))


def relative_degree(tf: control.TransferFunction) -> int:
    """deg den - deg num: the number of samples of delay of the model (d in eq. (6))."""
    num, den = coefficients(tf)
    return den.size - num.size


def _den(tf_or_den: control.TransferFunction | Sequence[float]) -> np.ndarray:
    if isinstance(tf_or_den, control.TransferFunction):
        return coefficients(tf_or_den)[1]
    return np.asarray(tf_or_den, float)


def integrators(tf_or_den: control.TransferFunction | Sequence[float]) -> tuple[int, np.ndarray]:
    """The multiplicity of the pole at z = 1 and the denominator with it divided out.

    Synthetic division by (z - 1), repeated while its remainder (the next Taylor coefficient of den about
    z = 1) is below :data:`INTEGRATOR_TOL` times sum|den|.

    Returns
    -------
    m : int
        How many poles the denominator has at z = 1 (0: none).
    rest : ndarray
        den / (z - 1)^m, descending powers of z.
    """
    den = _den(tf_or_den)
    scale = float(np.sum(np.abs(den)))
    m, rest = 0, den
    while rest.size > 1:
        q = np.zeros(rest.size - 1)
        acc = 0.0
        for i, c in enumerate(rest[:-1]):   # Horner at z = 1: q holds the quotient, acc the running value
            acc = acc + c
            q[i] = acc
        if abs(acc + rest[-1]) > INTEGRATOR_TOL * scale:
            break
        m, rest = m + 1, q
    return m, rest


def _classify(poles: np.ndarray) -> tuple[str, np.ndarray]:
    """The poles' classification without integrators set apart (:func:`stability`)."""
    mags = np.abs(poles)
    outside = poles[mags > 1.0 + UNSTABLE_POLE_TOL]
    on_circle = poles[np.abs(mags - 1.0) <= CIRCLE_TOL]
    repeated = [p for i, p in enumerate(on_circle)
                if np.any(np.abs(np.delete(on_circle, i) - p) < REPEATED_POLE_TOL)]
    if outside.size or repeated:
        return "unstable", np.concatenate([outside, np.asarray(repeated, complex)])
    if on_circle.size:
        return "marginal", on_circle
    return "stable", np.zeros(0, complex)


def stability(tf_or_den: control.TransferFunction | Sequence[float],
              max_integrators: int = MAX_INTEGRATORS) -> tuple[str, np.ndarray]:
    """Classify the poles of a discrete model.

    A pole at z = 1 of multiplicity up to :data:`MAX_INTEGRATORS` (found on the coefficients,
    :func:`integrators`) is an integrator and counts as marginal: a motion axis's plant from force to position
    is a double integrator 1/(m s^2), whose ZOH has a double pole at z = 1, and a stabilising controller closes
    the loop around it (the closed loop is checked on its own).  Elsewhere on the circle only simple poles are
    marginal: a repeated pole at z = -1 or a repeated complex pair grows like k (-1)^k or k cos(w k) under no
    input, and the ZOH of no rigid body puts one there.

    Parameters
    ----------
    tf_or_den : control.TransferFunction or sequence of float
        The model, or its denominator in descending powers of z.
    max_integrators : int
        Poles at z = 1 that count as marginal (a closed loop's check passes 1: a closed loop that keeps a
        double integrator does not stabilise the plant).

    Returns
    -------
    kind : {"stable", "marginal", "unstable"}
        ``unstable``: a pole with ``|p|`` > 1 + UNSTABLE_POLE_TOL, a repeated pole on the unit circle (within
        CIRCLE_TOL) other than z = 1, or more than ``max_integrators`` poles at z = 1 (a triple integrator).
        ``marginal``: simple poles on the circle and up to a double pole at z = 1 (integrators, as in the
        paper's plant (36) or a double integrator).  ``stable``: all ``|p|`` < 1.
    culprits : ndarray
        The poles that decided the classification (empty for ``stable``; a pole at z = 1 as 1.0 exactly).
    """
    m, rest = integrators(tf_or_den)
    poles = np.roots(rest) if rest.size > 1 else np.zeros(0, complex)
    if m == 0:
        return _classify(poles)
    kind, culprits = _classify(poles)
    # a pole of the rest within REPEATED_POLE_TOL of 1 is one more integrator, split off by rounding
    near_one = poles[np.abs(poles - 1.0) < REPEATED_POLE_TOL]
    ones = np.ones(m, complex)
    if m + near_one.size > max_integrators:
        return "unstable", np.concatenate([ones, near_one, culprits if kind == "unstable" else []])
    if kind == "unstable":
        return kind, culprits
    return "marginal", np.concatenate([ones, culprits])


def _fmt_poles(poles: np.ndarray) -> str:
    return ", ".join(f"{p.real:.6g}{p.imag:+.6g}j" if abs(p.imag) > 0 else f"{p.real:.16g}" for p in poles)


def check_stable(tf: control.TransferFunction, name: str, allow_unstable: bool = False,
                 allow_marginal: bool = True, hint: str = "") -> str:
    """Raise :class:`UnstableModelError` unless the model's poles are acceptable.

    Simple poles on the unit circle and up to a double pole at z = 1 (integrators, :func:`stability`) pass
    when ``allow_marginal``; anything unstable passes only with ``allow_unstable``.  Returns the
    classification.
    """
    kind, culprits = stability(tf)
    if kind == "unstable" and not allow_unstable:
        m = int(np.sum(np.abs(culprits - 1.0) < REPEATED_POLE_TOL))
        why = (f"{m} poles at z = 1, more than the {MAX_INTEGRATORS} of a double integrator" if m > MAX_INTEGRATORS
               else "|p| > 1 or repeated on the unit circle away from z = 1")
        raise UnstableModelError(
            f"{name}: unstable model, poles {_fmt_poles(culprits)} ({why}); expected poles inside the unit "
            f"circle, simple poles on it, or up to a double pole at z = 1 (a double integrator){hint}"
        )
    if kind == "marginal" and not allow_marginal:
        raise UnstableModelError(
            f"{name}: poles on the unit circle {_fmt_poles(culprits)}; expected all poles strictly inside{hint}"
        )
    return kind


def split_zeros(tf: control.TransferFunction, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Split the zeros into cancelable (``|z|`` < radius) and uncancelable (``|z|`` >= radius).

    With ``radius = 1`` the uncancelable zeros are those on or outside the unit
    circle, which an exact inverse (eqs. (4), (7)) would turn into unstable or
    marginal poles; ZPETC (eq. (8)) handles them.  A smaller radius also keeps
    lightly damped zeros (such as the paper's z = -0.997) out of the inverse.
    """
    if not (0.0 < radius):
        raise ModelError(f"zero-split radius {radius!r}; expected a positive number")
    num, _ = coefficients(tf)
    zeros = np.roots(num) if num.size > 1 else np.zeros(0, complex)
    inside = np.abs(zeros) < radius
    return zeros[inside], zeros[~inside]


def discretize(num: Sequence[float], den: Sequence[float], Ts: float, method: str = "zoh",
               name: str = "plant") -> control.TransferFunction:
    """Discretise a continuous-time ``num(s)/den(s)`` with python-control's ``sample_system``.

    The result is validated by :func:`as_tf`; methods that fail on the model (e.g.
    ``matched`` with an integrator) give non-finite coefficients and a clear error.
    """
    if method not in DISCRETIZE_METHODS:
        raise ModelError(f"{name}: discretize = {method!r}; expected one of {', '.join(DISCRETIZE_METHODS)}")
    check_dt(Ts, name)
    num_c = _strip(_finite_1d(num, f"{name} continuous numerator"))
    den_c = _strip(_finite_1d(den, f"{name} continuous denominator"))
    if num_c.size > den_c.size:
        raise ImproperModelError(
            f"{name}: improper continuous-time model, numerator degree {num_c.size - 1} > "
            f"denominator degree {den_c.size - 1}; expected a proper model"
        )
    sysc = control.tf(num_c, den_c)
    with np.errstate(all="ignore"):
        sysd = control.sample_system(sysc, Ts, method="bilinear" if method == "tustin" else method)
    return as_tf(sysd, f"{name} (discretised with {method!r})", Ts)


#: id(tf) -> (weak reference to tf, its DirectForm)
_DF_CACHE: dict[int, tuple[Any, Any]] = {}


@dataclass(frozen=True)
class DirectForm:
    """Direct-form-I realisation of a proper SISO transfer function (module docstring).

    Attributes
    ----------
    n : int
        Denominator degree; the state has ``2 n`` entries, past outputs then past inputs.
    b : ndarray, shape (n + 1,)
        Numerator normalised by ``den[0]`` and padded in front to lags 0..n
        (``b[0] != 0`` only for a biproper model with direct feedthrough).
    a : ndarray, shape (n,)
        ``den[1:] / den[0]``.
    """

    n: int
    b: np.ndarray
    a: np.ndarray

    @classmethod
    def from_tf(cls, tf: control.TransferFunction) -> DirectForm:
        """The realisation of ``tf``, remembered for as long as ``tf`` lives (blocks ask for it on every
        call of state_layout, params and structure; the toolbox never changes a model in place)."""
        hit = _DF_CACHE.get(id(tf))
        if hit is not None and hit[0]() is tf:
            return hit[1]
        num, den = coefficients(tf)
        n = den.size - 1
        b = np.zeros(n + 1)
        b[n + 1 - num.size:] = num / den[0]
        b.flags.writeable = False
        a = den[1:] / den[0]
        a.flags.writeable = False
        df = cls(n=n, b=b, a=a)
        key = id(tf)
        _DF_CACHE[key] = (weakref.ref(tf, lambda _, key=key: _DF_CACHE.pop(key, None)), df)
        return df

    @property
    def nx(self) -> int:
        return 2 * self.n

    @property
    def feedthrough(self) -> bool:
        return bool(self.b[0] != 0.0)

    @staticmethod
    def output(x: Any, u: Any, b: Any, a: Any, n: int) -> Any:
        """y(k) from the state window ``x`` and the input u(k), with (possibly symbolic) b, a."""
        if n == 0:
            return b[0] * u
        return -ca.dot(a, x[:n]) + b[0] * u + ca.dot(b[1:], x[n:])

    @staticmethod
    def update(x: Any, u: Any, y: Any, n: int) -> Any:
        """Shift the window: newest output and input in front."""
        if n == 0:
            return ca.SX(0, 1) if isinstance(u, ca.SX) else ca.DM(0, 1)
        return ca.vertcat(y, x[: n - 1], u, x[n: 2 * n - 1])


def shift_window(hist: Any, new: Any) -> Any:
    """A delay line: ``[new, hist[0], ..., hist[-2]]`` (CasADi SX or numpy)."""
    if isinstance(hist, ca.SX) or isinstance(new, ca.SX):
        hist = ca.SX(hist)
        return ca.vertcat(new, hist[:-1]) if hist.numel() > 1 else ca.SX(new)
    return np.concatenate([[new], np.atleast_1d(np.asarray(hist))[:-1]])


def casadi_step(tf: control.TransferFunction, name: str = "lti") -> ca.Function:
    """An exact one-sample CasADi Function ``(x, u) -> (x_next, y)`` of ``tf``.

    The realisation is :class:`DirectForm` with the coefficients embedded as
    constants; the initial state of a model at rest is ``zeros(2 n)``.
    """
    df = DirectForm.from_tf(tf)
    x = ca.SX.sym("x", df.nx)
    u = ca.SX.sym("u")
    y = DirectForm.output(x, u, ca.DM(df.b), ca.DM(df.a), df.n)
    return ca.Function(name, [x, u], [DirectForm.update(x, u, y, df.n), y], ["x", "u"], ["x_next", "y"])


# ---------------------------------------------------------------------------- a model as a table
#: The keys of a model table: ``num``/``den`` (descending powers of z), or ``continuous = {num, den}`` with
#: ``discretize``, or (in Python) ``tf``, a ``control.TransferFunction`` or ``StateSpace`` (a continuous one with
#: ``discretize`` too).
LTI_KEYS = ("num", "den", "continuous", "discretize", "tf")


def _coeffs(value: Any, where: str) -> tuple[float, ...]:
    out = check_numbers(value, where)
    if not out:
        raise ScenarioTypeError(f"{where}: expected at least one coefficient, got an empty list")
    return out


@functools.lru_cache(maxsize=512)
def _lti_tf(spec: LTISpec, Ts: float) -> control.TransferFunction:
    return control.tf(list(spec.num), list(spec.den), Ts)


@dataclass(frozen=True)
class LTISpec:
    """A discrete model by its coefficients, optionally remembering the continuous model it came from (the
    model tables of a scenario: ``[plant]``, ``[model]``, a ``tf`` controller, a switch)."""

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
    def read(cls, table: Mapping[str, Any], where: str, Ts: float, default_discretize: str = "zoh") -> LTISpec:
        """Read the model keys of ``table`` (num/den, continuous/discretize, or tf).

        A continuous-time ``tf`` (TransferFunction or SISO StateSpace) is read as ``continuous = {num, den}`` with
        its coefficients (a StateSpace's by python-control's ss2tf): discretised at ``Ts`` by ``discretize``
        (default ``default_discretize``: zoh for plants and models, tustin for controllers), and remembered so,
        so the scenario writes it back as a file would give it.
        """
        given = [k for k in ("num", "continuous", "tf") if k in table]
        if len(given) != 1:
            if not given:
                raise ScenarioKeyError(
                    f"{where}: missing required key 'num' and 'den' (or continuous = {{num, den}})"
                )
            raise ScenarioKeyError(f"{where}: give one of num/den, continuous, tf; got {', '.join(given)}")
        sampled = "continuous" in table or is_continuous(table.get("tf"))
        if "discretize" in table and not sampled:
            raise ScenarioKeyError(f"{where}.discretize: only valid together with {where}.continuous or a "
                                   f"continuous-time {where}.tf")
        if "tf" in table and not sampled:
            return cls.from_tf(as_tf(table["tf"], where, Ts))
        if "num" in table:
            if "den" not in table:
                raise ScenarioKeyError(f"{where}: missing required key 'den' (num is given)")
            num, den = _coeffs(table["num"], f"{where}.num"), _coeffs(table["den"], f"{where}.den")
            return cls.from_tf(as_tf((num, den, Ts), where))
        if "den" in table:
            raise ScenarioKeyError(f"{where}: unknown key 'den' beside {given[0]}")
        if "tf" in table:
            cnum, cden = (tuple(float(v) for v in c) for c in coefficients(siso_tf(table["tf"], where)))
        else:
            cont = check_table(table["continuous"], f"{where}.continuous")
            check_table(cont, f"{where}.continuous", ("num", "den"))
            for k in ("num", "den"):
                if k not in cont:
                    raise ScenarioKeyError(f"{where}.continuous: missing required key {k!r}")
            cnum = _coeffs(cont["num"], f"{where}.continuous.num")
            cden = _coeffs(cont["den"], f"{where}.continuous.den")
        method = check_string(table.get("discretize", default_discretize), f"{where}.discretize", DISCRETIZE_METHODS)
        spec = cls.from_tf(discretize(cnum, cden, Ts, method, where))
        return cls(spec.num, spec.den, (cnum, cden), method)

    @classmethod
    def key_rows(cls, default_discretize: str = "zoh") -> list:
        """The keys of a model table, for the schema reference (``default_discretize``: as :meth:`read`)."""
        return [KeyRow("num", "list of float", "required", "numerator, descending powers of z"),
                KeyRow("den", "list of float", "required", "denominator, descending powers of z"),
                KeyRow("continuous", "{num, den}", "none", "instead of num/den: a continuous model in s"),
                KeyRow("discretize", "str", repr(default_discretize), "how continuous (or, in Python, a "
                       f"continuous-time tf) is sampled at Ts: {', '.join(DISCRETIZE_METHODS)}")]
