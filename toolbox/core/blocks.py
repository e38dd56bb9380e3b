"""One protocol for every block of Figs. 1-3.

A block is a small immutable object that knows

* its **state**: named slices with an initial value (``state_layout``, ``x0``);
* its **parameters**: named numeric arrays (``params``) that enter the sample
  function as symbolic inputs, so a sweep over their values reuses one compiled
  Function (and, later, gradients with respect to them come for free);
* its **exogenous signals**: arrays known before the run (``signals(N)``), such as
  theta_true(k) or the reference window, which enter the sample function as inputs
  at k;
* its **metrics** of a finished run (``metrics(signals, scenario)``, optional);
* two symbolic methods, called once when the loop is built:
  ``output(x, s, p)`` returns the block's outputs at k from its state and the
  signals computed so far (``s``), and ``update(x, s, p)`` returns its next state
  once every signal of sample k exists.  Splitting the two is what lets a strictly
  proper plant give y(k) before the controller computes u(k).

A block may also declare its **design parameters** (``designables``, each a :class:`Designable`: the
name users write, the scenario key, the current value, the valid values) and map their values to its
parameters symbolically (``design(values)``: e.g. (kp, kd) -> the PD's numerator of eq. (37), a
Butterworth cutoff -> Q's (b, a)), so :mod:`toolbox.design` differentiates a run's cost with
respect to them without knowing which block owns what.

``structure()`` returns everything that changes the *shape* of the symbolic graph
(orders, switches, kinds), never a numeric value: the loop caches its CasADi
Function by the blocks' structures.  Blocks must therefore use only ``p`` and
``x``, never their own numeric attributes, inside ``output`` and ``update``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import control
import numpy as np

from .schema import check_number
from .systems import DirectForm

__all__ = ["Designable", "Block", "LTIBlock", "Sum", "Reference", "ExogenousInput", "ILCInput"]

Sym = Any  # casadi.SX


@dataclass(frozen=True)
class Designable:
    """A parameter of a block that design by optimisation tunes (:mod:`toolbox.design`), as the block declares it.

    Parameters
    ----------
    name : str
        The design name users write (``kd``, ``q_d_cutoff_hz``).
    key : str
        The scenario key :func:`toolbox.design.apply_design` writes (``controller.kd``, ``method.q_d_filter``).
    owner : str
        What it is, for messages and the docs ("the PD controller's kd (37)").
    value : float or None
        Its value in the scenario the block was built from; None where the block cannot offer it (``why``).
    interval : (lo, hi, brackets)
        The values it may take, as :func:`toolbox.core.schema.check_number` reads an interval.
    scenario_value : callable
        ``scenario_value(v)``: what is written at ``key`` (the value itself, or a filter's table).
    validate : callable or None
        ``validate(v)``: a further check that raises on a value the block cannot take (a settings class's own).
    why : str or None
        Why the block, as built, cannot offer it (a coefficient filter has no cutoff); None where it can.
    """

    name: str
    key: str
    owner: str
    value: float | None = None
    interval: tuple[float, float, str] = (-math.inf, math.inf, "()")
    scenario_value: Callable[[float], Any] = field(default=float, repr=False)
    validate: Callable[[float], Any] | None = field(default=None, repr=False)
    why: str | None = None

    def check(self, value: Any, where: str) -> float:
        """``value`` as a float if the parameter may take it; else the error of :func:`check_number` at ``where``."""
        v = check_number(value, where, interval=self.interval)
        if self.validate is not None:
            self.validate(v)
        return v


class Block:
    """Base class; see the module docstring for the protocol."""

    name: str

    def state_layout(self) -> tuple[tuple[str, int], ...]:
        return ()

    def x0(self) -> dict[str, np.ndarray]:
        return {k: np.zeros(n) for k, n in self.state_layout()}

    def params(self) -> dict[str, np.ndarray]:
        return {}

    def exogenous(self) -> dict[str, int]:
        """Names and sizes of the exogenous signals this block reads."""
        return {}

    def signals(self, N: int) -> dict[str, np.ndarray]:
        """Values of the exogenous signals this block provides, each of shape (size, N)."""
        return {}

    def output(self, x: Mapping[str, Sym], s: Mapping[str, Sym], p: Mapping[str, Sym]) -> dict[str, Sym]:
        return {}

    def update(self, x: Mapping[str, Sym], s: Mapping[str, Sym], p: Mapping[str, Sym]) -> dict[str, Sym]:
        return {}

    def structure(self) -> tuple:
        return (type(self).__name__, self.name)

    def metrics(self, signals: Mapping[str, np.ndarray], scenario: Any) -> dict[str, float]:
        """The block's own metrics of a finished run (``Result.metrics`` gathers every block's): an
        estimator reports its identification metrics, the multi-parameter VPM its diagnostics."""
        return {}

    def metrics_batch(self, signals: Mapping[str, np.ndarray], scenario: Any) -> list[dict[str, float]]:
        """:meth:`metrics` of R runs of this block at once: ``signals`` name -> (R, N); one dict per run, each equal
        to what :meth:`metrics` gives for that run (override it to reduce the batch in numpy: the estimator's)."""
        R = next(iter(signals.values())).shape[0] if signals else 0
        return [self.metrics({k: v[r] for k, v in signals.items()}, scenario) for r in range(R)]

    #: The design names instances of the class can offer, with what each is (the documented set of toolbox.design);
    #: ``designables()`` says which one instance offers and with which value.
    design_names: ClassVar[Mapping[str, str]] = {}

    def designables(self) -> tuple[Designable, ...]:
        """The design parameters this block declares (module docstring); none by default."""
        return ()

    def design(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """This block's parameters (names of ``params()``) as symbolic functions of its design parameters:
        ``values`` holds a number or a CasADi symbol for every one of ``designables()``; the result holds each
        parameter that depends on them, with as many entries as ``params()`` gives it."""
        return {}

    def nominal_feedforward(self) -> tuple[Any, int] | None:
        """(F, p) if this block is a feedforward u_ff = F[r(k + p)] scaled by theta at most (fixed, VPM, oracle):
        the filter whose start-up and level the ringing check reads (:mod:`toolbox.run.diagnostics`); None
        otherwise."""
        return None

    def lti_key(self) -> tuple | None:
        """What this block's ``lti`` reads (its structure and coefficients), or None if it has no LTI form:
        the frequency-domain checks are cached by the keys of a loop's blocks."""
        if type(self).lti is Block.lti:
            return None
        return (self.structure(), tuple(np.asarray(v, float).tobytes() for v in self.params().values()))

    def lti(self, op: Mapping[str, Any]) -> list:
        """python-control systems of this block with theta frozen at ``op``, named by the loop's
        signal names, for ``control.interconnect`` (:mod:`toolbox.analysis`).  ``[]`` for blocks
        outside the linear disturbance path (the reference, the estimator, the feedforward)."""
        return []


@dataclass(frozen=True)
class LTIBlock(Block):
    """A discrete LTI block ``output = tf[input]`` in :class:`~toolbox.core.systems.DirectForm`.

    ``input`` names a signal; ``index`` picks one entry of a vector signal (the
    reference window uses it for preview).  Parameters ``b`` and ``a`` are the
    normalised coefficients, so one Function serves every model of the same order.
    """

    name: str
    tf: control.TransferFunction = field(repr=False)
    input: str
    output_name: str
    index: int = 0

    @property
    def df(self) -> DirectForm:
        return DirectForm.from_tf(self.tf)

    def state_layout(self) -> tuple[tuple[str, int], ...]:
        return (("x", self.df.nx),)

    def params(self) -> dict[str, np.ndarray]:
        df = self.df
        return {"b": df.b, "a": df.a}

    def _u(self, s: Mapping[str, Sym]) -> Sym:
        sig = s[self.input]
        return sig[self.index] if sig.numel() > 1 or self.index else sig

    def output(self, x, s, p):
        return {self.output_name: DirectForm.output(x["x"], self._u(s), p["b"], p["a"], self.df.n)}

    def update(self, x, s, p):
        return {"x": DirectForm.update(x["x"], self._u(s), s[self.output_name], self.df.n)}

    def structure(self) -> tuple:
        return ("LTIBlock", self.name, self.df.n, self.input, self.index, self.output_name)

    def lti_key(self):
        return None if self.index else super().lti_key()

    def lti(self, op):
        if self.index:  # a previewed reference input: not on the disturbance path
            return []
        return [control.ss(self.tf, inputs=self.input, outputs=self.output_name, name=self.name)]


@dataclass(frozen=True)
class Sum(Block):
    """``output = sum(sign * signal)``: the summing junctions of Figs. 1 and 3."""

    name: str
    output_name: str
    terms: tuple[tuple[float, str], ...]

    def output(self, x, s, p):
        return {self.output_name: sum((sign * s[sig] for sign, sig in self.terms), ca.SX(0))}

    def structure(self) -> tuple:
        return ("Sum", self.name, self.output_name, self.terms)

    def lti(self, op):
        names = []
        for sign, sig in self.terms:
            if sign not in (1.0, -1.0):
                raise ValueError(f"{self.name}: only +-1 terms have an LTI form, got {sign}")
            names.append(sig if sign > 0 else f"-{sig}")
        return [control.summing_junction(names, self.output_name, name=self.name)]


@dataclass(frozen=True)
class Reference(Block):
    """The reference r(k) with a preview window r(k..k+preview) (Solution 2, eq. (6)).

    ``values`` holds r(0..N+preview-1); the exogenous signal ``r_window`` at k is
    the column r(k), ..., r(k+preview).
    """

    name: str
    values: np.ndarray = field(repr=False)
    preview: int = 0

    def exogenous(self) -> dict[str, int]:
        return {"r_window": self.preview + 1}

    def signals(self, N: int) -> dict[str, np.ndarray]:
        need = N + self.preview
        if self.values.size < need:
            raise ValueError(f"reference: {self.values.size} samples given, {need} needed")
        win = np.lib.stride_tricks.sliding_window_view(self.values[:need], self.preview + 1)
        return {"r_window": np.ascontiguousarray(win[:N].T)}

    def output(self, x, s, p):
        return {"r": s["r_window"][0]}

    def structure(self) -> tuple:
        return ("Reference", self.name, self.preview)


@dataclass(frozen=True)
class ExogenousInput(Block):
    """One given signal, one value a sample: the exogenous input ``signal`` (``values[:N]``), passed on as the
    loop signal ``output`` (or read under its own name where ``output`` is None)."""

    values: np.ndarray = field(repr=False)
    signal: str = "w"
    output_name: str | None = None
    name: str = "exogenous"

    def exogenous(self) -> dict[str, int]:
        return {self.signal: 1}

    def signals(self, N: int) -> dict[str, np.ndarray]:
        return {self.signal: np.asarray(self.values[:N], float)[None, :]}

    def output(self, x, s, p):
        return {self.output_name: s[self.signal]} if self.output_name is not None else {}


@dataclass(frozen=True)
class ILCInput(ExogenousInput):
    """A learned feedforward input u_ilc(k), added to the plant input (toolbox.parts.ilc)."""

    signal: str = "u_ilc"
    name: str = "ilc"

    def lti(self, op):
        return []
