"""The low-pass filters Q (eq. (22)) and Q_d (Fig. 3): specification, design and validation.

A filter is given either by coefficients, ``{num = [...], den = [...]}`` in descending
powers of z, or by a design, ``{kind = "butterworth", order = 2, cutoff_hz = 62.5}``
(scipy.signal.butter at the loop's sampling rate; at Ts = 4 ms this gives eq. (44), the
paper's Q = Q_d, whose cutoff is fs/4).  Either way the filter must be proper, stable
(all poles strictly inside the unit circle) and of unit DC gain within
:data:`DC_GAIN_TOL`: Q multiplies theta, and Q_d's DC gain sets how much of a
constant disturbance the DOB removes.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import control
import numpy as np
import scipy.signal

from ..errors import ModelError, ScenarioKeyError, ScenarioTypeError
from .blocks import Designable
from .schema import check_int, check_number, check_numbers, check_table
from .systems import as_tf, check_stable, coefficients

__all__ = ["DC_GAIN_TOL", "FILTER_KINDS", "FilterSpec", "PAPER_Q", "butterworth_table", "butter2", "cutoff_designable",
           "CutoffDesign"]

#: ``|Q(1) - 1|`` must not exceed this (the paper's (44), printed to 4 digits, is at 0).
DC_GAIN_TOL = 1e-4
#: The ways a filter table gives Q: its coefficients, or a Butterworth design (``kind``).
FILTER_KINDS = ("coefficients", "butterworth")


@dataclass(frozen=True)
class FilterSpec:
    """A Q filter: by ``coefficients`` (num, den) or a ``butterworth`` design (order, cutoff_hz)."""

    kind: str = "coefficients"
    num: tuple[float, ...] = ()
    den: tuple[float, ...] = ()
    order: int | None = None
    cutoff_hz: float | None = None

    @classmethod
    def from_table(cls, table: Any, where: str) -> FilterSpec:
        if isinstance(table, control.TransferFunction):
            num, den = coefficients(as_tf(table, where))
            return cls("coefficients", tuple(map(float, num)), tuple(map(float, den)))
        if not isinstance(table, Mapping):
            raise ScenarioTypeError(f"{where}: expected {{num, den}} or {{kind = 'butterworth', order, cutoff_hz}}, "
                                    f"got {table!r}")
        kind = table.get("kind", "coefficients")
        if kind not in FILTER_KINDS:
            raise ScenarioKeyError(f"{where}.kind = {kind!r}: expected one of {', '.join(FILTER_KINDS)}")
        allowed = ("kind", "num", "den") if kind == "coefficients" else ("kind", "order", "cutoff_hz")
        check_table(table, where, allowed, required=allowed[1:])
        if kind == "coefficients":
            return cls("coefficients", check_numbers(table["num"], f"{where}.num"),
                       check_numbers(table["den"], f"{where}.den"))
        order = check_int(table["order"], f"{where}.order", minimum=1)
        cutoff = check_number(table["cutoff_hz"], f"{where}.cutoff_hz", positive=True)
        return cls("butterworth", order=order, cutoff_hz=cutoff)

    def to_table(self) -> dict[str, Any]:
        if self.kind == "coefficients":
            return {"num": list(self.num), "den": list(self.den)}
        return butterworth_table(self.cutoff_hz, self.order)

    def tf(self, Ts: float, where: str = "q_filter") -> control.TransferFunction:
        """The validated filter at sampling time Ts (proper, stable, unit DC gain); designed and checked once
        per (filter, Ts, where): a sweep builds thousands of scenarios over the same two filters."""
        return _filter_tf(self, float(Ts), where)

    def _design(self, Ts: float, where: str) -> control.TransferFunction:
        if self.kind == "butterworth":
            nyq = 0.5 / Ts
            if not self.cutoff_hz < nyq:
                raise ModelError(f"{where}: cutoff_hz = {self.cutoff_hz!r} must be below the Nyquist frequency "
                                 f"{nyq!r} Hz of Ts = {Ts!r}")
            b, a = scipy.signal.butter(self.order, self.cutoff_hz, fs=1.0 / Ts)
            tf = as_tf((b, a, Ts), where)
        else:
            tf = as_tf((self.num, self.den, Ts), where)
        check_stable(tf, where, allow_marginal=False, hint=" (a Q filter must be stable)")
        num, den = coefficients(tf)
        dc = float(np.sum(num) / np.sum(den)) if np.sum(den) != 0 else math.inf
        if not abs(dc - 1.0) <= DC_GAIN_TOL:
            raise ModelError(f"{where}: DC gain Q(1) = {dc!r}; expected 1 (within {DC_GAIN_TOL}): a Q filter "
                             "must pass constants unchanged")
        return tf


@functools.lru_cache(maxsize=256)
def _filter_tf(spec: FilterSpec, Ts: float, where: str) -> control.TransferFunction:
    return spec._design(Ts, where)


def butterworth_table(cutoff_hz: float, order: int = 2) -> dict[str, Any]:
    """The scenario table of a Butterworth Q filter (``{kind = "butterworth", order, cutoff_hz}``): the one place
    sweeps, design specs and studies write it."""
    return {"kind": "butterworth", "order": order, "cutoff_hz": cutoff_hz}


#: Q = Q_d of eq. (44) as printed.
PAPER_Q = FilterSpec("coefficients", (0.2929, 0.5858, 0.2929), (1.0, -1.301e-16, 0.1716))


def butter2(fc: Any, Ts: float) -> tuple[Any, Any]:
    """The 2nd-order digital Butterworth low-pass of scipy.signal.butter(2, fc, fs=1/Ts), symbolic in ``fc``.

    The closed form of the bilinear design with prewarping: K = tan(pi fc Ts), n = 1 + sqrt(2) K + K^2,
    b = [K^2, 2 K^2, K^2] / n, a = [2 (K^2 - 1), 1 - sqrt(2) K + K^2] / n, normalised by den[0] as the
    DirectForm layout has it (a without its leading 1).  At Ts = 4 ms, fc = 62.5 Hz (fs/4) it is eq. (44).

    Returns
    -------
    b, a : casadi column vectors of 3 and 2 entries
    """
    K = ca.tan(math.pi * fc * Ts)
    n = 1 + math.sqrt(2.0) * K + K * K
    b = ca.vertcat(K * K, 2 * K * K, K * K) / n
    a = ca.vertcat(2 * (K * K - 1), 1 - math.sqrt(2.0) * K + K * K) / n
    return b, a


def cutoff_designable(spec: FilterSpec | None, Ts: float, name: str, key: str, owner: str) -> Designable:
    """The cutoff of a Q filter as a design parameter (``toolbox.core.blocks.Designable``): a 2nd-order
    Butterworth's, below the Nyquist frequency 1 / (2 Ts), mapped to (b, a) by :func:`butter2`.

    A filter given by coefficients (the paper's (44) as printed, even though it is the 62.5 Hz design at 4 ms),
    or of another order, has no cutoff to design: the declaration then says so (``why``) and what to write.
    """
    if spec is not None and spec.kind == "butterworth" and spec.order == 2:
        return Designable(name, key, owner, float(spec.cutoff_hz), (0.0, 0.5 / float(Ts), "()"),
                          scenario_value=butterworth_table)
    what = ("built from a transfer function, not a filter spec" if spec is None else
            "a coefficient filter" if spec.kind == "coefficients" else f"a Butterworth filter of order {spec.order}")
    return Designable(name, key, owner, why=f"{key} is {what}, which has no cutoff to design; give {key} = "
                                            "{kind = 'butterworth', order = 2, cutoff_hz = ...}")


class CutoffDesign:
    """Mixin of a block with a Q filter among its parameters: it declares the filter's cutoff as a design parameter
    (:func:`cutoff_designable`) and maps it to the filter's (b, a) by :func:`butter2` (``Block.designables``,
    ``Block.design``).

    The class sets ``cutoff = (design name, scenario key, b parameter, a parameter)`` and ``design_names``; an
    instance holds ``filter_spec`` (the FilterSpec its filter was designed from, or None) and ``Ts``, and says by
    ``_filtered()`` whether it has the filter at all.
    """

    cutoff: ClassVar[tuple[str, str, str, str]]
    design_names: ClassVar[Mapping[str, str]]

    def _filtered(self) -> bool:
        return True

    def designables(self) -> tuple[Designable, ...]:
        if not self._filtered():
            return ()
        name, key, _, _ = self.cutoff
        return (cutoff_designable(self.filter_spec, self.Ts, name, key, self.design_names[name]),)

    def design(self, values: Mapping[str, Any]) -> dict[str, Any]:
        name, _, b_name, a_name = self.cutoff
        b, a = butter2(values[name], self.Ts)
        return {b_name: b, a_name: a}
