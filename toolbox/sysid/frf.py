"""The frequency response of the plant u -> y from an experiment's log, with its variance or its coherence.

Two estimators, chosen by the data (Pintelon & Schoukens, *System Identification: A Frequency Domain Approach*,
2nd ed., Wiley-IEEE 2012):

* **periodic** (the period P from the argument or ``log.meta["period"]``): the first ``transient_periods``
  periods are dropped (default 1: the loop's response to the switch-on is not periodic yet), a drift between
  periods (a constant-velocity ride, an integrator's offset) is taken out as the straight line through the
  periods' means, and the DFT of each remaining period is averaged at the excited lines; H = Y / U of the
  averages, and its variance per line from the spread of the periods (P & S: sample variances and
  covariance of Y and U over the M periods, divided by M, propagated to the ratio to first order).
  Averaging before the division is the errors-in-variables estimate: the noise of u and y averages out, so it
  is consistent in closed loop too whatever excites the loop periodically.
* **non-periodic**: H1 = S_uy / S_uu by Welch's averaged periodograms (``scipy.signal.csd``, ``welch``) with the
  coherence gamma^2 = ``|S_uy|^2`` / (S_uu S_yy).

In **closed loop** u is correlated with the noise fed back through the controller, and S_uy / S_uu is biased
towards -1 / C where the noise dominates.  When the log has the injection ``w``, the indirect estimate
P = S_wy / S_wu is used instead (P & S, measurements in closed loop): w is independent of the noise, so the bias
goes (periodic: the lines are those w drives, where Y / U = (Y W*) / (U W*); non-periodic: csd(w, y) /
csd(w, u), its coherence the smaller of gamma^2(w, y) and gamma^2(w, u)).  Without ``w`` the direct estimate is
returned with a :class:`ClosedLoopBiasWarning` whenever the log is a closed loop's (:func:`is_closed_loop`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import control
import numpy as np
import scipy.signal

from ..core.schema import check_int
from ..errors import ScenarioTypeError, TableFileError
from .log import Log, read_log

__all__ = ["ClosedLoopBiasWarning", "FRFEstimate", "LINE_THRESHOLD", "check_excitation", "estimate_frf",
           "is_closed_loop"]

#: A line (or Welch bin) is excited where the excitation's amplitude is at least this fraction of its largest
#: (-40 dB): the lines a multisine does not drive are 1e-13 below with exact arithmetic, and noise through the
#: loop stays well under this in any log worth identifying from.
LINE_THRESHOLD = 1e-2
#: The relative standard deviation below which a variance is not trusted (noise-free data give 1e-16): the
#: weights of a fit come from max(variance, (VARIANCE_FLOOR ``|H|``)^2).
VARIANCE_FLOOR = 1e-9


class ClosedLoopBiasWarning(UserWarning):
    """The direct estimate S_uy / S_uu of a closed-loop log: biased where u is correlated with the noise."""


@dataclass(frozen=True, eq=False)
class FRFEstimate:
    """A frequency response estimated from a log (module docstring).

    Attributes
    ----------
    frd : control.FrequencyResponseData
        The response at ``omega = 2 pi f_hz`` rad/s, ``dt = Ts``.  (python-control 0.10 cannot evaluate a
        discrete FRD through ``frequency_response``; read :attr:`response` or ``frd.eval(omega)``.)
    f_hz : ndarray
        The frequencies [Hz]: the excited lines k / (P Ts), or the excited Welch bins.
    variance : ndarray or None
        Periodic data: the variance of each complex value from the spread of M >= 2 periods (None for one).
    coherence : ndarray or None
        Non-periodic data: the coherence per bin (None for periodic data).
    lines : ndarray of int
        The DFT lines (periodic) or Welch bins (non-periodic) the values are at.
    method : str
        How it was estimated (``"periodic, indirect S_wy/S_wu, 7 periods"``, ...).
    averages : int
        Periods averaged, or Welch segments.
    """

    frd: control.FrequencyResponseData = field(repr=False)
    f_hz: np.ndarray = field(repr=False)
    coherence: np.ndarray | None = field(repr=False)
    variance: np.ndarray | None = field(repr=False)
    lines: np.ndarray = field(repr=False)
    method: str
    Ts: float
    period: int | None
    averages: int

    @property
    def response(self) -> np.ndarray:
        """The complex response at :attr:`f_hz`."""
        return np.asarray(self.frd.frdata[0, 0, :])

    @property
    def omega(self) -> np.ndarray:
        return np.asarray(self.frd.omega)

    def noise_variance(self) -> np.ndarray | None:
        """The variance of each value: the periods' spread, or from the coherence (Bendat & Piersol, *Random
        Data*, ch. 9, the random error of an FRF estimate: ``|H|^2`` (1 - gamma^2) / (2 n gamma^2) for n segments);
        floored at (VARIANCE_FLOOR ``|H|``)^2.  None when neither is known (one period)."""
        H2 = np.abs(self.response) ** 2
        if self.variance is not None:
            var = self.variance
        elif self.coherence is not None:
            g = np.clip(self.coherence, 1e-12, 1.0)
            var = H2 * (1.0 - g) / (2.0 * self.averages * g)
        else:
            return None
        return np.maximum(var, (VARIANCE_FLOOR ** 2) * H2)


def is_closed_loop(log: Log) -> bool:
    """Whether ``log`` is a closed loop's: ``meta["loop"]`` (``"closed"`` or ``"open"``) when given, else
    whether it has a reference ``r`` or a feedforward ``u_ff`` column (a servo loop logs them; an open-loop
    test applies u alone)."""
    loop = log.meta.get("loop")
    if loop in ("closed", "open"):
        return loop == "closed"
    return log.r is not None or log.u_ff is not None


def _period_of(log: Log, period: int | None) -> int | None:
    if period is None:
        period = log.meta.get("period")
        if period is None:
            return None
        if isinstance(period, float) and period.is_integer():
            period = int(period)
        return check_int(period, "log.json period", minimum=2)
    return check_int(period, "period", minimum=2)


def check_excitation(log: Log, column: str | None = None) -> np.ndarray:
    """The excitation the lines are read from: w when present (and ``column`` is not ``"u"``), else u; refused
    (TableFileError) when w is zero or u constant."""
    if log.w is not None and column != "u":
        if not np.any(log.w != 0.0):
            raise TableFileError("log: column 'w' is zero: no excitation (drop the column to estimate from u "
                                 "alone)")
        return log.w
    if np.ptp(log.u) == 0.0:
        raise TableFileError(f"log: column 'u' is constant ({log.u[0]!r}): no excitation")
    return log.u


def _warn_direct(log: Log) -> None:
    if log.w is None and is_closed_loop(log):
        warnings.warn("closed-loop log without the injection w: the direct estimate S_uy / S_uu is biased where u "
                      "is correlated with the noise fed back by the controller; log w for the indirect estimate "
                      "S_wy / S_wu", ClosedLoopBiasWarning, stacklevel=3)


def _detrend_periods(x: np.ndarray, P: int) -> np.ndarray:
    """``x`` (M x P) less the straight line through its periods' means (a drift; zero for periodic x)."""
    M = x.shape[0]
    if M < 2:
        return x
    m = np.arange(M) - (M - 1) / 2
    slope = float(m @ x.mean(axis=1)) / float(m @ m) / P      # per sample
    n = np.arange(M * P).reshape(M, P) - (M * P - 1) / 2
    return x - slope * n


def _pick_lines(X: np.ndarray, top: int, given, where: str) -> np.ndarray:
    if given is not None:
        k = np.asarray([check_int(v, f"{where}[{i}]", minimum=1) for i, v in enumerate(given)], dtype=int)
        if k.size == 0 or k.max() > top:
            raise ScenarioTypeError(f"{where} = {list(given)!r}: expected lines in 1 .. {top}")
        return np.unique(k)
    mag = np.abs(X[1:top + 1])
    return 1 + np.flatnonzero(mag >= LINE_THRESHOLD * mag.max())


def _periodic(log: Log, P: int, transient: int, lines) -> FRFEstimate:
    total = log.N // P
    if total < 1:
        raise TableFileError(f"log: {log.N} samples: too short for one period of {P} samples")
    M = total - transient
    if M < 1:
        raise TableFileError(f"log: {total} whole period(s) of {P} samples, and the first {transient} are dropped "
                             f"as the transient (transient_periods = {transient}): none is left; record more "
                             "periods or pass transient_periods = 0")
    span = slice(transient * P, (transient + M) * P)
    exc = check_excitation(log)
    seg = {c: getattr(log, c)[span].reshape(M, P) for c in ("u", "y")}
    seg = {c: np.fft.rfft(_detrend_periods(x, P), axis=1) for c, x in seg.items()}
    X = np.fft.rfft(exc[span].reshape(M, P), axis=1).mean(axis=0)
    top = (P - 1) // 2
    if not np.any(np.abs(X[1:top + 1]) > 0.0):
        raise TableFileError("log: the excitation has no line between DC and Nyquist: no excitation")
    k = _pick_lines(X, top, lines if lines is not None else log.meta.get("lines"),
                    "lines" if lines is not None else "log.json lines")
    U, Y = seg["u"][:, k], seg["y"][:, k]
    Um, Ym = U.mean(axis=0), Y.mean(axis=0)
    if np.any(Um == 0.0):
        raise TableFileError(f"log: column 'u' has no component at line {int(k[Um == 0.0][0])}: no excitation")
    H = Ym / Um
    var = None
    if M >= 2:   # P & S: the sample (co)variances of the means, to first order in the ratio
        vY = np.sum(np.abs(Y - Ym) ** 2, axis=0) / (M - 1) / M
        vU = np.sum(np.abs(U - Um) ** 2, axis=0) / (M - 1) / M
        cYU = np.sum((Y - Ym) * np.conj(U - Um), axis=0) / (M - 1) / M
        var = np.abs(H) ** 2 * np.maximum(vY / np.abs(Ym) ** 2 + vU / np.abs(Um) ** 2
                                          - 2.0 * np.real(cYU / (Ym * np.conj(Um))), 0.0)
    how = "indirect Y/U at the lines of w" if log.w is not None else "direct Y/U"
    f = k / (P * log.Ts)
    return FRFEstimate(frd=control.FrequencyResponseData(H, 2 * np.pi * f, dt=log.Ts), f_hz=f, coherence=None,
                       variance=var, lines=k, method=f"periodic, {how}, {M} period(s) averaged", Ts=log.Ts,
                       period=P, averages=M)


def _welch(log: Log, nperseg: int | None, window: str) -> FRFEstimate:
    exc = check_excitation(log)
    n = nperseg if nperseg is not None else min(log.N, max(64, 2 ** int(np.log2(max(log.N // 8, 1)))))
    n = check_int(n, "nperseg", minimum=8)
    if n > log.N:
        raise TableFileError(f"log: {log.N} samples: too short for one Welch segment of nperseg = {n}")
    kw = {"fs": 1.0 / log.Ts, "nperseg": n, "window": window}
    f, Sxx = scipy.signal.welch(exc, **kw)
    if log.w is not None:
        _, Swy = scipy.signal.csd(log.w, log.y, **kw)
        _, Swu = scipy.signal.csd(log.w, log.u, **kw)
        _, Syy = scipy.signal.welch(log.y, **kw)
        _, Suu = scipy.signal.welch(log.u, **kw)
        H = Swy / Swu
        coh = np.minimum(np.abs(Swy) ** 2 / (Sxx * Syy), np.abs(Swu) ** 2 / (Sxx * Suu))
        how = "indirect csd(w,y)/csd(w,u)"
    else:
        _, Suy = scipy.signal.csd(log.u, log.y, **kw)
        _, Syy = scipy.signal.welch(log.y, **kw)
        H = Suy / Sxx
        coh = np.abs(Suy) ** 2 / (Sxx * Syy)
        how = "H1 = S_uy/S_uu"
    top = (n - 1) // 2
    k = 1 + np.flatnonzero(Sxx[1:top + 1] >= LINE_THRESHOLD ** 2 * Sxx[1:top + 1].max())
    segments = 1 + (log.N - n) // (n - n // 2)
    return FRFEstimate(frd=control.FrequencyResponseData(H[k], 2 * np.pi * f[k], dt=log.Ts), f_hz=f[k],
                       coherence=np.clip(coh[k], 0.0, 1.0), variance=None, lines=k,
                       method=f"Welch, {how}, {segments} segments of {n}", Ts=log.Ts, period=None,
                       averages=segments)


def estimate_frf(log, *, period: int | None = None, transient_periods: int = 1, lines=None,
                 nperseg: int | None = None, window: str = "hann") -> FRFEstimate:
    """The frequency response u -> y of ``log`` (module docstring).

    Parameters
    ----------
    log : Log, path, DataFrame or dict
        Read by :func:`toolbox.sysid.read_log`.
    period : int, optional
        P in samples; default ``log.meta["period"]``; neither: the non-periodic (Welch) estimate.
    transient_periods : int
        Periods dropped at the start (periodic data; default 1).
    lines : sequence of int, optional
        The excited lines (periodic); default ``log.meta["lines"]``, else the lines where the excitation (w, or
        u) is within :data:`LINE_THRESHOLD` of its largest.
    nperseg : int, optional
        Welch segment length (default: a power of two giving about 8 segments, at least 64 samples).
    window : str
        Welch window (``scipy.signal.get_window``).

    Warns
    -----
    ClosedLoopBiasWarning
        A closed-loop log without ``w``: the direct estimate is biased.

    Raises
    ------
    TableFileError
        A bad log (:func:`read_log`), shorter than one period (or one segment), or without excitation (u
        constant, w zero).
    ScenarioTypeError
        A bad period, transient count, line or segment length.
    """
    lg = read_log(log)
    P = _period_of(lg, period)
    transient = check_int(transient_periods, "transient_periods", minimum=0)
    if P is None:
        est = _welch(lg, nperseg, window)
    else:
        if P > lg.N:
            raise TableFileError(f"log: {lg.N} samples: too short for one period of {P} samples")
        est = _periodic(lg, P, transient, lines)
    _warn_direct(lg)
    return est
