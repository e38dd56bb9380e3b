"""Tracking metrics of a run (the keys of ``metrics.json``).

``e = r - y`` with the true output y.  ``*_after_1s`` use the samples with
``k > round(1 / Ts)``, past the start-up transient.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["METRIC_KEYS", "tracking_metrics"]

METRIC_KEYS = ("rms_e", "max_abs_e", "rms_e_after_1s", "max_abs_e_after_1s", "max_abs_u", "rms_u", "max_abs_u_ff")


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
    }
