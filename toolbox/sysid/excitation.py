"""Excitation signals of an identification experiment: a periodic random-phase multisine and a log chirp.

The multisine is the signal of the frequency-domain methods (Pintelon & Schoukens, *System Identification: A
Frequency Domain Approach*, 2nd ed., Wiley-IEEE 2012): a sum of sines at chosen lines
k / (P Ts) of one period of P samples, flat amplitude, seeded random phases.  Applied for whole periods it leaks
nothing: the DFT of each steady-state period is exact at the lines, and the spread of the periods is the noise
(:mod:`toolbox.sysid.frf`).  Its crest factor (peak / RMS) is lowered by the time-frequency swapping of Van der
Ouderaa, Schoukens & Renneboog (1988): clip the time signal, keep the phases of the clipped signal's spectrum at
the lines, restore the flat amplitudes, repeat; the phases with the lowest crest factor seen are kept.  A random
start of 400 lines reaches a crest factor of about 1.6 in :data:`CREST_ITERATIONS` (from about 3.4; Schroeder's
phases, ``phases="schroeder"``, start at 1.7 and reach about 1.5).

The log chirp sweeps f1 -> f2 over a duration with the instantaneous frequency rising exponentially
(``scipy.signal.chirp(method="logarithmic")``): equal time per octave, the choice for a plant spanning decades.
It is not periodic: estimate its FRF by Welch (H1) with the coherence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.signal

from ..core.schema import check_int, check_number, check_string
from ..errors import ScenarioTypeError

__all__ = ["CREST_ITERATIONS", "CLIP_FRACTION", "Multisine", "Chirp", "multisine", "log_chirp", "crest_factor"]

#: Swapping iterations of the crest-factor reduction (100 FFTs of one period: milliseconds at P = 2^14).
CREST_ITERATIONS = 100
#: Each iteration clips at this fraction of the current peak (0.8 reached 1.56 from random phases in 200
#: iterations on 398 lines, 0.9 reached 1.66 and 0.95 1.92: a deeper clip moves the phases faster).
CLIP_FRACTION = 0.8
#: How an amplitude is meant: the RMS of the signal, or its peak.
SCALES = ("rms", "peak")
#: A multisine's start phases: seeded random, or Schroeder's (module docstring: the crest factor of each).
PHASES = ("random", "schroeder")


def crest_factor(x: np.ndarray) -> float:
    """Peak over RMS of ``x`` (sqrt(2) for one sine)."""
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x)) / np.sqrt(np.mean(x ** 2)))


@dataclass(frozen=True, eq=False)
class Multisine:
    """A periodic multisine: ``signal`` (M periods of P samples), the excited ``lines`` k (frequency
    k / (P Ts) Hz), and what :func:`toolbox.sysid.write_log` records beside a log (:attr:`~Multisine.meta`)."""

    signal: np.ndarray = field(repr=False)
    lines: np.ndarray
    period: int
    Ts: float
    crest_factor: float
    seed: int | None
    amplitude: float
    scale: str
    band: tuple[float, float] | None = None

    @property
    def f_hz(self) -> np.ndarray:
        """The frequencies of the excited lines [Hz]."""
        return self.lines / (self.period * self.Ts)

    @property
    def periods(self) -> int:
        return len(self.signal) // self.period

    @property
    def meta(self) -> dict[str, Any]:
        """The signal's description for ``log.json`` (the period and the lines are what the FRF reads)."""
        return {"signal": "multisine", "Ts": self.Ts, "period": self.period, "lines": [int(k) for k in self.lines],
                "band": list(self.band) if self.band is not None else None, "seed": self.seed,
                "amplitude": self.amplitude, "scale": self.scale, "crest_factor": self.crest_factor}


@dataclass(frozen=True, eq=False)
class Chirp:
    """A log chirp (module docstring): ``signal`` and its description (:attr:`~Chirp.meta`)."""

    signal: np.ndarray = field(repr=False)
    Ts: float
    f1: float
    f2: float
    amplitude: float

    @property
    def meta(self) -> dict[str, Any]:
        return {"signal": "log_chirp", "Ts": self.Ts, "band": [self.f1, self.f2],
                "duration": len(self.signal) * self.Ts, "amplitude": self.amplitude}


def _lines(period: int, Ts: float, band: Sequence[float] | None, lines: Sequence[int] | None) -> np.ndarray:
    """The excited lines: those of ``band`` [Hz] or the given ones, between DC and Nyquist (both excluded: DC is
    not a sine, and a sine at Nyquist has an amplitude set by its phase)."""
    top = (period - 1) // 2
    if (band is None) == (lines is None):
        raise ScenarioTypeError("multisine: give one of band = (f1, f2) Hz or lines = [k, ...]")
    if band is not None:
        if len(band) != 2:
            raise ScenarioTypeError(f"multisine band = {band!r}: expected (f1, f2) in Hz")
        f1 = check_number(band[0], "multisine band[0]", positive=True)
        f2 = check_number(band[1], "multisine band[1]", positive=True)
        if f2 < f1:
            raise ScenarioTypeError(f"multisine band = {band!r}: expected f1 <= f2")
        df = 1.0 / (period * Ts)
        k = np.arange(max(1, int(np.ceil(f1 / df - 1e-9))), min(top, int(np.floor(f2 / df + 1e-9))) + 1)
        if k.size == 0:
            raise ScenarioTypeError(f"multisine band = {band!r} Hz holds no line of a period of {period} samples "
                                    f"(lines at multiples of {df:g} Hz up to {top * df:g} Hz)")
        return k
    k = np.array([check_int(v, f"multisine lines[{i}]", minimum=1) for i, v in enumerate(lines)], dtype=int)
    if k.size == 0 or k.max() > top:
        raise ScenarioTypeError(f"multisine lines = {list(lines)!r}: expected lines in 1 .. {top} (below Nyquist "
                                f"for a period of {period} samples)")
    if np.unique(k).size != k.size:
        raise ScenarioTypeError(f"multisine lines = {list(lines)!r}: a line is given twice")
    return np.sort(k)


def _swap(phases: np.ndarray, lines: np.ndarray, period: int, iterations: int) -> tuple[np.ndarray, float]:
    """Van der Ouderaa's time-frequency swapping (module docstring): the best phases seen, their crest factor."""
    X = np.zeros(period // 2 + 1, dtype=complex)
    best_cf, best = np.inf, phases
    for _ in range(iterations + 1):
        X[lines] = np.exp(1j * phases)
        x = np.fft.irfft(X, period)
        cf = crest_factor(x)
        if cf < best_cf:
            best_cf, best = cf, phases
        c = CLIP_FRACTION * np.max(np.abs(x))
        phases = np.angle(np.fft.rfft(np.clip(x, -c, c))[lines])
    return best, best_cf


def multisine(period: int, *, Ts: float = 1.0, band: Sequence[float] | None = None,
              lines: Sequence[int] | None = None, amplitude: float = 1.0, scale: str = "rms", periods: int = 1,
              seed: int | None = 0, phases: str = "random", iterations: int = CREST_ITERATIONS) -> Multisine:
    """A periodic random-phase multisine with a reduced crest factor (module docstring).

    Parameters
    ----------
    period : int
        P, samples a period (at least 4).
    Ts : float
        Sampling time [s]; the lines lie at k / (P Ts) Hz.
    band : (f1, f2), optional
        Excite every line with f1 <= k / (P Ts) <= f2 [Hz] (exclusive with ``lines``).
    lines : sequence of int, optional
        The lines k to excite, 1 <= k < P / 2.
    amplitude : float
        The signal's RMS (``scale="rms"``, default) or its peak (``scale="peak"``).
    periods : int
        M, periods returned (the signal has M P samples).
    seed : int or None
        Seed of the random phases (``numpy.random.default_rng``).
    phases : {"random", "schroeder"}
        The start of the crest-factor reduction: seeded uniform phases, or Schroeder's (1970)
        phi_k = -k (k - 1) pi / F of F flat lines.
    iterations : int
        Swapping iterations (0: the starting phases as they are).

    Returns
    -------
    Multisine

    Raises
    ------
    ScenarioTypeError
        A bad period, band, line, amplitude, scale, count or phase rule (naming the value).
    """
    P = check_int(period, "multisine period", minimum=4)
    Ts = check_number(Ts, "multisine Ts", positive=True)
    A = check_number(amplitude, "multisine amplitude", positive=True)
    check_string(scale, "multisine scale", SCALES)
    check_string(phases, "multisine phases", PHASES)
    M = check_int(periods, "multisine periods", minimum=1)
    n_it = check_int(iterations, "multisine iterations", minimum=0)
    k = _lines(P, Ts, band, lines)
    F = k.size
    if phases == "random":
        start = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, F)
    else:
        j = np.arange(1, F + 1)
        start = -j * (j - 1) * np.pi / F
    ph, _ = _swap(start, k, P, n_it)
    X = np.zeros(P // 2 + 1, dtype=complex)
    X[k] = np.exp(1j * ph)
    x = np.fft.irfft(X, P)
    x *= A / (np.sqrt(np.mean(x ** 2)) if scale == "rms" else np.max(np.abs(x)))
    return Multisine(signal=np.tile(x, M), lines=k, period=P, Ts=Ts, crest_factor=crest_factor(x), seed=seed,
                     amplitude=A, scale=scale, band=(float(band[0]), float(band[1])) if band is not None else None)


def log_chirp(f1: float, f2: float, duration: float, Ts: float, amplitude: float = 1.0) -> Chirp:
    """A log (exponential) chirp from ``f1`` to ``f2`` Hz over ``duration`` seconds, sampled at ``Ts``, of peak
    ``amplitude``; it starts at 0 (a sine: no step at t = 0).

    Raises
    ------
    ScenarioTypeError
        Non-positive frequencies, f2 above Nyquist, f1 >= f2, a duration shorter than two samples.
    """
    f1 = check_number(f1, "chirp f1", positive=True)
    f2 = check_number(f2, "chirp f2", positive=True)
    T = check_number(duration, "chirp duration", positive=True)
    Ts = check_number(Ts, "chirp Ts", positive=True)
    A = check_number(amplitude, "chirp amplitude", positive=True)
    if not f1 < f2 <= 0.5 / Ts:
        raise ScenarioTypeError(f"chirp f1 = {f1!r}, f2 = {f2!r}: expected 0 < f1 < f2 <= Nyquist = {0.5 / Ts:g} Hz")
    n = int(round(T / Ts))
    if n < 2:
        raise ScenarioTypeError(f"chirp duration = {T!r}: expected at least two samples of Ts = {Ts!r}")
    t = np.arange(n) * Ts
    x = scipy.signal.chirp(t, f0=f1, t1=t[-1], f1=f2, method="logarithmic", phi=-90.0)
    return Chirp(signal=A * x, Ts=Ts, f1=f1, f2=f2, amplitude=A)
