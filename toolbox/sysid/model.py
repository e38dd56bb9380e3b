"""An identified model: the :class:`~toolbox.sysid.model.FitResult` of a fit, its stability verdict, and ``model.toml``.

``model.toml`` holds the sampling time at the top level and the model as a scenario's ``[model]`` table (``num``
and ``den`` in descending powers of z, the pure delay folded into ``den``), so it can be pasted into a scenario.
Floats are written as their ``repr`` (tomli_w): they read back bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np
import tomli_w

from ..core.systems import as_tf, check_dt
from ..errors import ScenarioKeyError, ScenarioTypeError
from ..scenario import read_toml

__all__ = ["FitResult", "INTEGRATOR_FRACTION", "classify_poles", "read_model", "write_model"]

#: A pole within this fraction of the lowest fitted frequency's ``|z - 1|`` of z = 1 is an integrator, not an unstable
#: pole: the data cannot tell 1 + 1e-5 from 1 below their lowest line (a motion plant's poles at z = 1).
INTEGRATOR_FRACTION = 0.1


@dataclass(frozen=True, eq=False)
class FitResult:
    """A fitted model.

    Attributes
    ----------
    tf : control.TransferFunction
        The discrete model z^-D B(z) / A(z) with the delay folded into the denominator.
    num, den : ndarray
        Its coefficients, descending powers of z (``den`` monic).
    nb, na, delay, integrators : int
        Degrees of B and A (A including the integrators; the delay not), the delay D in samples, and the poles
        fixed at z = 1 (s = 0 for a continuous model).
    method : str
        What was fitted and how (``"frf: Levy, SK x 12, LM"``, ``"oe"``, ...).
    criterion : dict
        ``name`` (the order criterion), ``value`` at the chosen order, ``cost`` (the weighted residual V) and,
        when the order was selected, ``table``: the value at each order tried, ``"nb,na"`` -> value.
    residuals : ndarray
        Data less model: complex at the FRF's frequencies (method frf), real per sample (method oe).
    stable : bool
        No pole outside the unit circle other than integrators (:func:`classify_poles`).
    unstable_poles : ndarray
        Those poles (complex), empty when stable.
    continuous : control.TransferFunction or None
        The continuous model in s whose ZOH sample is :attr:`tf` (``continuous=True``).
    """

    tf: control.TransferFunction = field(repr=False)
    num: np.ndarray = field(repr=False)
    den: np.ndarray = field(repr=False)
    nb: int
    na: int
    delay: int
    integrators: int
    method: str
    criterion: dict[str, Any] = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    stable: bool
    unstable_poles: np.ndarray = field(repr=False)
    continuous: control.TransferFunction | None = field(default=None, repr=False)

    @property
    def Ts(self) -> float:
        return float(self.tf.dt)

    def response(self, f_hz: np.ndarray) -> np.ndarray:
        """The model's frequency response at ``f_hz`` [Hz]."""
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) * self.Ts)
        return np.polyval(self.num, z) / np.polyval(self.den, z)


def classify_poles(den: np.ndarray, Ts: float, f_low: float) -> tuple[np.ndarray, int]:
    """The unstable poles of ``den`` (``|p|`` > 1) and the count of integrators (within :data:`INTEGRATOR_FRACTION` of
    ``|exp(j 2 pi f_low Ts) - 1|`` of z = 1: not counted unstable, whichever side of the circle they fell)."""
    poles = np.roots(den) if len(den) > 1 else np.zeros(0, dtype=complex)
    near = np.abs(poles - 1.0) <= INTEGRATOR_FRACTION * abs(np.exp(2j * np.pi * f_low * Ts) - 1.0)
    unstable = poles[(np.abs(poles) > 1.0) & ~near]
    return unstable, int(np.count_nonzero(near))


def make_result(num: np.ndarray, den: np.ndarray, Ts: float, f_low: float, **kw: Any) -> FitResult:
    """A :class:`FitResult` of num/den (delay already folded), its stability classified at ``f_low``."""
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    unstable, _ = classify_poles(den, Ts, f_low)
    return FitResult(tf=control.tf(num, den, Ts), num=num, den=den, stable=unstable.size == 0,
                     unstable_poles=unstable, **kw)


def write_model(path: str | Path, fit: FitResult) -> Path:
    """``path`` (``model.toml``): top-level ``Ts`` and ``[model]`` ``num``, ``den`` (module docstring)."""
    path = Path(path)
    doc = {"Ts": float(fit.Ts), "model": {"num": [float(v) for v in fit.num], "den": [float(v) for v in fit.den]}}
    head = (f"# identified: {fit.method}; nb = {fit.nb}, na = {fit.na}, delay = {fit.delay} samples "
            "(folded into den)\n")
    path.write_text(head + tomli_w.dumps(doc))
    return path


def read_model(path: str | Path) -> control.TransferFunction:
    """The discrete model of a ``model.toml`` (as :func:`write_model` writes it): ``control.tf(num, den, Ts)``
    with the coefficients bit for bit.

    Raises
    ------
    ScenarioFileNotFoundError, ScenarioError
        No such file; not TOML.
    ScenarioKeyError, ScenarioTypeError
        A missing ``Ts`` or ``[model]`` ``num``/``den``, an unknown key, a value of the wrong type.
    ModelError, SamplingTimeError
        Non-finite coefficients, an improper model, a bad Ts.
    """
    doc = read_toml(path, "model")
    where = Path(path).name
    for k in doc:
        if k not in ("Ts", "model"):
            raise ScenarioKeyError(f"{where}: unknown key {k!r}; expected Ts and [model]")
    if "Ts" not in doc or "model" not in doc:
        raise ScenarioKeyError(f"{where}: missing required key {'Ts' if 'Ts' not in doc else 'model'!r}")
    m = doc["model"]
    if not isinstance(m, dict):
        raise ScenarioTypeError(f"{where}: model: expected a table with num and den, got {m!r}")
    for k in m:
        if k not in ("num", "den"):
            raise ScenarioKeyError(f"{where}: model: unknown key {k!r}; expected num, den")
    for k in ("num", "den"):
        if k not in m:
            raise ScenarioKeyError(f"{where}: model: missing required key {k!r}")
    Ts = check_dt(doc["Ts"], f"{where}: Ts")
    as_tf((m["num"], m["den"], Ts), f"{where}: model")   # the checks; the object is built from the raw lists
    return control.tf([float(v) for v in m["num"]], [float(v) for v in m["den"]], Ts)
