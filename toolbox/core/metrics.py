"""Tracking metrics of a run (the keys of ``metrics.json``).

``e = r - y`` with the true output y.  ``*_after_1s`` use the samples with
``k > round(1 / Ts)``, past the start-up transient.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

import numpy as np

__all__ = ["METRIC_KEYS", "THETA_METRIC_KEYS", "AT_BOUND_TOL", "at_bound", "tracking_metrics", "tracking_metrics_batch",
           "theta_metrics", "theta_metrics_batch"]

#: The tracking metrics of every run, in the order of a table's columns (:func:`tracking_metrics`).
METRIC_KEYS = ("rms_e", "max_abs_e", "rms_e_after_1s", "max_abs_e_after_1s", "max_abs_u", "rms_u", "max_abs_u_ff",
               "rms_u_after_1s", "max_abs_u_ff_after_1s")
#: The identification metrics of a run that estimates theta (:func:`theta_metrics`).
THETA_METRIC_KEYS = ("rms_theta_error", "rms_theta_error_vs_clipped", "at_bound_fraction", "mean_estimator_steps")
#: An estimate counts as at a bound within this fraction of the bound width (hi - lo), for the single gain and
#: for every parameter of the multi-parameter VPM alike (the estimators clip exactly: any tiny value works).
AT_BOUND_TOL = 1e-9


def at_bound(theta, lo, hi):
    """True where ``theta`` is within :data:`AT_BOUND_TOL` of the width from ``lo`` or ``hi``."""
    width = hi - lo
    return (theta - lo <= AT_BOUND_TOL * width) | (hi - theta <= AT_BOUND_TOL * width)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def tracking_metrics(signals: Mapping[str, np.ndarray], Ts: float) -> dict[str, float]:
    """The metrics of :data:`METRIC_KEYS` from the signals ``e``, ``u`` and ``u_ff``."""
    e, u, u_ff = (np.asarray(signals[k]) for k in ("e", "u", "u_ff"))
    late = np.arange(e.size) > round(1.0 / Ts)
    return {
        "rms_e": _rms(e),
        "max_abs_e": _max_abs(e),
        "rms_e_after_1s": _rms(e[late]),
        "max_abs_e_after_1s": _max_abs(e[late]),
        "max_abs_u": _max_abs(u),
        "rms_u": _rms(u),
        "max_abs_u_ff": _max_abs(u_ff),
        # past the start-up transient of the inverse: the control effort a method keeps asking for
        "rms_u_after_1s": _rms(u[late]),
        "max_abs_u_ff_after_1s": _max_abs(u_ff[late]),
    }


_WORK = threading.local()


def _work(slot: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
    """A scratch array of ``shape`` kept per thread and slot.  The batch reductions below write their temporaries
    (squares, absolute values) into these instead of fresh arrays: a fresh MB-sized array per task is memory the
    C library maps and unmaps, whose page faults slowed a sweep's metrics 4x after the heap had grown once
    (measured: 2,400 runs in 2.9 s or 4.3 s depending on what the process had done before)."""
    need = int(np.prod(shape))
    key = f"{slot}_{np.dtype(dtype).char}"
    buf = getattr(_WORK, key, None)
    if buf is None or buf.size < need:
        buf = np.empty(max(need, 1), dtype=dtype)
        setattr(_WORK, key, buf)
    return buf[:need].reshape(shape)


def _rms_rows(sq: np.ndarray) -> np.ndarray:
    """sqrt(mean(x^2)) of each row, from the squares."""
    return np.sqrt(np.mean(sq, axis=1)) if sq.shape[1] else np.full(sq.shape[0], np.nan)


def _max_rows(a: np.ndarray) -> np.ndarray:
    return np.max(a, axis=1) if a.shape[1] else np.full(a.shape[0], np.nan)


def _rows(cols: Mapping[str, np.ndarray]) -> list[dict[str, float]]:
    return [dict(zip(cols, vals)) for vals in zip(*(v.tolist() for v in cols.values()))]


def tracking_metrics_batch(e: np.ndarray, u: np.ndarray, u_ff: np.ndarray, Ts: float) -> list[dict[str, float]]:
    """:func:`tracking_metrics` of R runs at once: ``e``, ``u`` and ``u_ff`` of shape (R, N) (views are fine).

    Each row is reduced as :func:`tracking_metrics` reduces one run: numpy's pairwise sum over the row's
    squares, contiguous here as there (the window after 1 s a slice of the same squares: the same numbers in the
    same order), so every entry equals the per-run metric bit for bit (tests/test_batch.py)."""
    e, u, u_ff = (np.asarray(x) for x in (e, u, u_ff))
    k0 = min(e.shape[1], round(1.0 / Ts) + 1)   # the samples k > round(1 / Ts), as tracking_metrics' mask
    e2, ae = np.square(e, out=_work("a", e.shape)), np.abs(e, out=_work("b", e.shape))
    u2, au = np.square(u, out=_work("c", u.shape)), np.abs(u, out=_work("d", u.shape))
    aff = np.abs(u_ff, out=_work("e", u_ff.shape))
    return _rows({
        "rms_e": _rms_rows(e2),
        "max_abs_e": _max_rows(ae),
        "rms_e_after_1s": _rms_rows(e2[:, k0:]),
        "max_abs_e_after_1s": _max_rows(ae[:, k0:]),
        "max_abs_u": _max_rows(au),
        "rms_u": _rms_rows(u2),
        "max_abs_u_ff": _max_rows(aff),
        "rms_u_after_1s": _rms_rows(u2[:, k0:]),
        "max_abs_u_ff_after_1s": _max_rows(aff[:, k0:]),
    })


def theta_metrics(theta_hat: np.ndarray, theta_true: np.ndarray, bounds, steps: np.ndarray | None = None
                  ) -> dict[str, float]:
    """Identification metrics: RMS of theta_hat - theta_true, and against clip(theta_true, lo, hi)
    (the true theta as an estimator confined to the bounds could at most see it; not a bound on
    tracking: where the model is wrong another gain may track better); the share of samples at a bound (a
    model-validity diagnostic: theta outside the range, or y not explained by theta P); the
    mean number of J evaluations per sample."""
    th, tt = np.asarray(theta_hat), np.asarray(theta_true)
    at = at_bound(th, bounds.lo, bounds.hi)
    out = {
        "rms_theta_error": _rms(th - tt),
        "rms_theta_error_vs_clipped": _rms(th - np.clip(tt, bounds.lo, bounds.hi)),
        "at_bound_fraction": float(np.mean(at)),
    }
    if steps is not None:
        out["mean_estimator_steps"] = float(np.mean(steps))
    return out


def theta_metrics_batch(theta_hat: np.ndarray, theta_true: np.ndarray, bounds, steps: np.ndarray | None = None
                        ) -> list[dict[str, float]]:
    """:func:`theta_metrics` of R runs at once (arrays (R, N)), equal to the per-run metrics bit for bit (the same
    operations as :func:`theta_metrics` and :func:`at_bound`, into scratch arrays)."""
    th, tt = np.asarray(theta_hat), np.asarray(theta_true)
    shape = th.shape
    d, c = _work("a", shape), _work("b", shape)
    np.square(np.subtract(th, tt, out=d), out=d)
    np.square(np.subtract(th, np.clip(tt, bounds.lo, bounds.hi, out=c), out=c), out=c)
    width = bounds.hi - bounds.lo
    at, other = _work("f", shape, bool), _work("g", shape, bool)
    np.less_equal(np.subtract(th, bounds.lo, out=_work("c", shape)), AT_BOUND_TOL * width, out=at)
    np.less_equal(np.subtract(bounds.hi, th, out=_work("c", shape)), AT_BOUND_TOL * width, out=other)
    np.logical_or(at, other, out=at)
    cols = {
        "rms_theta_error": _rms_rows(d),
        "rms_theta_error_vs_clipped": _rms_rows(c),
        "at_bound_fraction": np.mean(at, axis=1) if shape[1] else np.full(shape[0], np.nan),
    }
    if steps is not None:
        cols["mean_estimator_steps"] = np.mean(steps, axis=1) if shape[1] else np.full(shape[0], np.nan)
    return _rows(cols)
