"""Analysis helpers: discrete poles as physical modes, and measured mode decay.

The exact inverse of the paper's plant (36) has its pole at the plant zero
z = -0.99724: a mode that alternates sign every sample and decays slowly.  These
helpers state what such a pole means (damping ratio, time constant) and measure
what a simulation shows of it, so the two can be compared.
"""

from __future__ import annotations

import cmath
import math

import numpy as np

__all__ = ["pole_info", "fit_alternating_decay"]


def pole_info(z: complex, Ts: float) -> dict[str, float]:
    """The continuous-time equivalent of a discrete pole ``z`` (s = ln(z) / Ts).

    Returns ``|z|``, natural frequency ``wn`` [rad/s], damping ratio ``zeta``,
    time constant ``tau = -1 / Re(s)`` [s] (inf on the unit circle) and the
    number of samples ``n_e`` for the mode to decay by e.
    """
    z = complex(z)
    if z == 0:
        return {"abs": 0.0, "wn": math.inf, "zeta": 1.0, "tau": 0.0, "n_e": 0.0}
    s = cmath.log(z) / Ts
    wn = abs(s)
    tau = math.inf if s.real >= 0 else -1.0 / s.real
    return {"abs": abs(z), "wn": wn, "zeta": -s.real / wn if wn > 0 else 1.0, "tau": tau,
            "n_e": tau / Ts if math.isfinite(tau) else math.inf}


def fit_alternating_decay(u: np.ndarray, Ts: float, t_start: float = 0.0, t_end: float = 5.0) -> dict[str, float]:
    """Fit ``|u(k) - u(k+1)| / 2 ~ c exp(-t / tau)`` on [t_start, t_end]: the envelope of a
    sign-alternating mode riding on a slowly varying signal.

    The half first difference removes the slow part to first order (its residue is
    |du/dt| Ts / 2) and keeps the alternating amplitude.  Returns ``c``, ``tau`` and
    the RMS relative residual of the log-linear fit.
    """
    u = np.asarray(u, dtype=float)
    k0, k1 = int(round(t_start / Ts)), int(round(t_end / Ts))
    env = np.abs(u[k0 + 1:k1 + 1] - u[k0:k1]) / 2.0
    t = np.arange(k0, k1) * Ts
    keep = env > 0
    slope, intercept = np.polyfit(t[keep], np.log(env[keep]), 1)
    resid = np.log(env[keep]) - (slope * t[keep] + intercept)
    return {"c": float(math.exp(intercept)), "tau": float(-1.0 / slope) if slope < 0 else math.inf,
            "fit_rms_log_residual": float(np.sqrt(np.mean(resid ** 2)))}
