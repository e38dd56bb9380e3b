"""Warnings that name the problem: what a finished run's metrics say is wrong with it.

Three checks, each a warning class of :mod:`toolbox.errors` a user can filter, and a short code that
``metrics.json`` (``"warnings"`` per method) and a sweep's ``warnings`` column record:

``theta_at_bound`` (:class:`~toolbox.errors.BoundWarning`)
    theta_hat sat at a bound of ``[method] bounds`` for more than :data:`BOUND_SHARE` of the run's samples
    (``at_bound_fraction``, the estimator's metric).  The estimate is then the bound, not the plant: the true gain
    lies outside the bounds, or y is not explained by theta P (a gain on the input of an integrating plant, an
    unmeasured force, too little excitation while the estimator holds).
``u_ff_ringing`` (:class:`~toolbox.errors.RingingWarning`)
    After the inverse's own start-up, the peak of ``|u_ff|`` exceeds :data:`RINGING_RATIO` times the level the same
    inverse asks at any theta in the bounds.  The start-up is :data:`STARTUP_TIME_CONSTANTS` time constants of the
    slowest pole of the feedforward's filter (F(z), and Q when it acts on u_ff): the kick F packs the first samples
    into (u_ff(0) of about 700 against a steady 3.14 on the paper's plant) has decayed by e^-5 by then.  The level
    is max ``|F[r](k)|`` over the same samples, the feedforward at theta = 1 (what the fixed method commands), divided
    by min(1, lo) (the VPM's 1 / theta within the bounds).  Checked where the feedforward has an LTI inverse
    (``fixed``, ``vpm``, ``oracle``: :meth:`toolbox.core.blocks.Block.nominal_feedforward`) and its start-up ends
    before the run does; a fixed feedforward is its own level, so it never fires there.
``tracking_lost`` (:class:`~toolbox.errors.TrackingLossWarning`)
    RMS e above :data:`TRACKING_LOSS_SHARE` of the RMS of the reference about its start value, r - r(0): the
    error is as large as a good part of the move itself.  (The paper study's verdict counts "lost tracking" by
    its own absolute threshold, :data:`toolbox.studies.paper_verdict.LOST_TRACKING_RMS_E`.)

The thresholds are module constants, stated in every message.  What the checks read is one :class:`RunContext`
per scenario, method and loop (the bounds, the start-up length, the level, the reference's scale: computed once,
the batch shares it among the runs of one model) and, per run, its metrics and the peak of ``|u_ff|`` after the
start-up.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.signal

from ..core.metrics import AT_BOUND_TOL
from ..core.signals import reference_signal
from ..errors import BoundWarning, RingingWarning, RunWarning, TrackingLossWarning

__all__ = ["BOUND_SHARE", "RINGING_RATIO", "STARTUP_TIME_CONSTANTS", "TRACKING_LOSS_SHARE", "WARNING_CODES",
           "Finding", "RunContext", "run_context", "startup_peaks", "measures", "diagnose", "emit", "codes_text"]

#: theta_hat at a bound for more than this share of the samples: ``theta_at_bound``.
BOUND_SHARE = 0.10
#: The peak of ``|u_ff|`` after the start-up above this many times the inverse's own level: ``u_ff_ringing``.
#: Measured on the paper's cases (vpm+dob, seek, the "pre" order): 8.4x (Fig. 5(a)), 11.8x (5(b)), 13x (5(c)),
#: 2000x (5(d)) and 300x (5(e)); at 10 the checks would flag 5(b) and 5(c) as well (docs/warnings.md).
RINGING_RATIO = 20.0
#: The inverse's start-up: this many time constants of its slowest pole.
STARTUP_TIME_CONSTANTS = 5
#: RMS e above this share of RMS(r - r(0)): ``tracking_lost``.
TRACKING_LOSS_SHARE = 0.5
#: Every code, with its warning class.
WARNING_CODES: dict[str, type[RunWarning]] = {"theta_at_bound": BoundWarning, "u_ff_ringing": RingingWarning,
                                              "tracking_lost": TrackingLossWarning}


@dataclass(frozen=True)
class Finding:
    """One warning of one run: its code (:data:`WARNING_CODES`) and a message that names the numbers."""

    code: str
    message: str

    @property
    def category(self) -> type[RunWarning]:
        return WARNING_CODES[self.code]

    def as_dict(self) -> dict[str, str]:
        return {"code": self.code, "message": self.message}


@dataclass(frozen=True)
class RunContext:
    """What the checks of one scenario, method and loop need besides a run's own numbers.

    ``startup`` is the first sample past the inverse's start-up (None: no LTI inverse, or a start-up that does not
    end within the run), ``level`` max ``|F[r]|`` from there on, ``gain_floor`` min(1, lo), ``r_scale`` RMS(r - r(0)).
    """

    label: str
    Ts: float
    bounds: tuple[float, float] | None
    startup: int | None
    level: float
    gain_floor: float
    r_scale: float


def _filter(tf, x: np.ndarray) -> np.ndarray:
    """tf[x] from rest (a proper discrete tf, coefficients in descending powers of z)."""
    num = np.atleast_1d(np.asarray(tf.num[0][0], float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], float))
    b = np.concatenate([np.zeros(den.size - num.size), num])   # powers of z^-1, as lfilter reads them
    return scipy.signal.lfilter(b, den, x)


def _startup_samples(tf) -> int:
    """:data:`STARTUP_TIME_CONSTANTS` time constants of the slowest pole of ``tf``, in samples (0: an FIR)."""
    den = np.atleast_1d(np.asarray(tf.den[0][0], float))
    radius = float(np.max(np.abs(np.roots(den)))) if den.size > 1 else 0.0
    if radius <= 0.0:
        return 0
    if radius >= 1.0:   # an inverse is stable by construction (toolbox.parts.feedforward); never within the run
        return 2 ** 62
    return math.ceil(STARTUP_TIME_CONSTANTS / -math.log(radius))


def run_context(scenario, method, loop) -> RunContext:
    """The :class:`RunContext` of ``scenario`` run by ``loop`` with ``method`` (a parsed
    :class:`~toolbox.assembly.methods.Method`).  The bound check applies to a method whose feedforward uses the
    estimate (``needs_estimator``): beside ``none`` or ``fixed`` the estimator only observes."""
    N, Ts = scenario.N, scenario.Ts
    bounds = scenario.method.bounds
    uses = method.kind.needs_estimator and "theta_hat" in loop.record
    bounds_t = (bounds.lo, bounds.hi) if bounds is not None and uses else None
    startup, level, r = None, 0.0, None
    for block in loop.blocks:
        got = block.nominal_feedforward()
        if got is None:
            continue
        tf, preview = got
        k0 = _startup_samples(tf)
        if k0 < N:
            r = reference_signal(scenario.reference, N, preview, Ts)
            u_nom = np.abs(_filter(tf, r[preview:preview + N]))
            startup = k0
            # a reference at rest after the start-up has level 0: the floor keeps a rounding-level u_ff from firing
            level = max(float(np.max(u_nom[k0:])), 1e-3 * float(np.max(u_nom)))
        break
    if r is None:
        r = reference_signal(scenario.reference, N, 0, Ts)
    r = r[:N]
    r_scale = float(np.sqrt(np.mean(np.square(r - r[0])))) if N else 0.0
    # the VPM's u_ff is F / theta_m with theta_m in the bounds; a fixed one is F itself
    floor = min(1.0, bounds.lo) if bounds is not None and method.kind.needs_estimator else 1.0
    return RunContext(label=f"{scenario.name}: {method.name}", Ts=Ts, bounds=bounds_t, startup=startup, level=level,
                      gain_floor=floor, r_scale=r_scale)


def startup_peaks(u_ff: np.ndarray, ctx: RunContext) -> np.ndarray | float:
    """max ``|u_ff(k)|`` for k past the start-up (NaN without a start-up): one run (N,) or R runs (R, N)."""
    u = np.asarray(u_ff)
    if ctx.startup is None:
        return np.full(u.shape[0], np.nan) if u.ndim == 2 else float("nan")
    tail = np.abs(u[..., ctx.startup:])
    return np.max(tail, axis=-1) if u.ndim == 2 else float(np.max(tail))


def _pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def _bound_detail(signals: Mapping[str, np.ndarray], lo: float, hi: float) -> str:
    th = np.asarray(signals["theta_hat"])
    if th.ndim != 1:   # the multi-parameter VPM: any parameter at a bound counts (its own diagnostics name which)
        return ""
    tol = AT_BOUND_TOL * (hi - lo)
    at_lo, at_hi = th - lo <= tol, hi - th <= tol
    parts = [f"{_pct(float(np.mean(at_lo)))} at the lower bound {lo:g}, {_pct(float(np.mean(at_hi)))} at the upper "
             f"{hi:g}"]
    tt = signals.get("theta_true")
    if tt is not None and np.any(at_lo | at_hi):
        tt = np.asarray(tt)
        inside = (tt > lo) & (tt < hi)
        share = float(np.mean(inside[at_lo | at_hi]))
        parts.append(f"the simulated true theta ({float(np.min(tt)):.4g} .. {float(np.max(tt)):.4g}) lay inside the "
                     f"bounds at {_pct(share)} of those samples")
    return " (" + "; ".join(parts) + ")"


def measures(metrics: Mapping[str, float], ctx: RunContext, peak: float = float("nan")) -> dict[str, float]:
    """What each check compares with its threshold (NaN where it does not apply): ``bound_share``
    (at_bound_fraction, against :data:`BOUND_SHARE`), ``ringing_ratio`` (the peak of ``|u_ff|`` past the start-up over
    level / min(1, lo), against :data:`RINGING_RATIO`), ``tracking_share`` (RMS e over RMS(r - r(0)), against
    :data:`TRACKING_LOSS_SHARE`).  A check fires where its measure exceeds its threshold."""
    share = metrics.get("at_bound_fraction")
    bound = float(share) if ctx.bounds is not None and share is not None else float("nan")
    ring = peak * ctx.gain_floor / ctx.level if ctx.startup is not None and ctx.level > 0 else float("nan")
    rms_e = metrics.get("rms_e")
    track = float(rms_e) / ctx.r_scale if rms_e is not None and ctx.r_scale > 0 else float("nan")
    return {"bound_share": bound, "ringing_ratio": float(ring), "tracking_share": track}


def diagnose(metrics: Mapping[str, float], ctx: RunContext, peak: float = float("nan"),
             signals: Mapping[str, np.ndarray] | None = None) -> tuple[Finding, ...]:
    """The findings of one run from its ``metrics``, its ``peak`` (:func:`startup_peaks`) and ``ctx``.

    ``signals``, where given (a single run), add detail to the messages: which bound, the true theta's range.
    """
    out = []
    got = measures(metrics, ctx, peak)
    share = got["bound_share"]
    if share > BOUND_SHARE:
        lo, hi = ctx.bounds
        detail = _bound_detail(signals, lo, hi) if signals is not None and "theta_hat" in signals else ""
        out.append(Finding("theta_at_bound", f"{ctx.label}: theta_hat sat at a bound of [{lo:g}, {hi:g}] for "
                           f"{_pct(share)} of the run, more than {_pct(BOUND_SHARE)}{detail}. The estimate is the "
                           "bound there, not the plant: check that the true gain lies within the bounds, that theta "
                           "acts where [plant] theta_acts_on and [method] inverse_order say (a gain on the input of "
                           "an integrating plant is not y = theta P[u]: try [method] identification = "
                           "'differenced'), and that the plant is excited enough while theta is sought"))
    if got["ringing_ratio"] > RINGING_RATIO:
        out.append(Finding("u_ff_ringing", f"{ctx.label}: |u_ff| reached {peak:.4g} after the inverse's start-up "
                           f"(t >= {ctx.startup * ctx.Ts:.4g} s, {STARTUP_TIME_CONSTANTS} time constants of its "
                           f"slowest pole) against {ctx.level:.4g}, what the inverse asks at theta = 1 "
                           f"({got['ringing_ratio']:.3g}x that over 1/min(1, lo), more than "
                           f"{RINGING_RATIO:g}x): the inverse rings. A theta_m that moves from sample to sample "
                           "reaches the inverse's high-frequency gain through r / theta_m ('pre'): try "
                           "[method] inverse_order = 'post' (exact with theta on the input), or a slower Q "
                           "on theta ([method] q_filter)"))
    if got["tracking_share"] > TRACKING_LOSS_SHARE:
        rms_e = metrics["rms_e"]
        out.append(Finding("tracking_lost", f"{ctx.label}: RMS e {rms_e:.4g} is {got['tracking_share']:.3g} of the "
                           f"reference's RMS about r(0), {ctx.r_scale:.4g} (more than {TRACKING_LOSS_SHARE:g}): the "
                           "loop lost the reference. Check the loop's stability margins, the actuator's limit, and "
                           "the other warnings of this run"))
    return tuple(out)


def codes_text(findings) -> str:
    """The codes of ``findings`` as one cell: space-separated, '' for none."""
    return " ".join(f.code for f in findings)


def emit(findings, stacklevel: int = 3) -> None:
    """Each finding as a Python warning of its class (filterable: ``warnings.simplefilter("ignore", BoundWarning)``)."""
    for f in findings:
        warnings.warn(f.message, f.category, stacklevel=stacklevel)
