"""An independent, deliberately plain re-implementation of the Fig. 1 loop, sample by sample.

It shares no code with the toolbox: difference equations written out from the
raw coefficients with Python lists, so a test comparing the two checks the
toolbox's realisation, wiring, plant switch, theta placement, disturbance and
noise, not a copy of itself.
"""

from __future__ import annotations

import math

import numpy as np


class DiffEq:
    """y(k) = (sum_j num[j] u(k - d - j) - sum_{i>=1} den[i] y(k - i)) / den[0], d = len(den) - len(num)."""

    def __init__(self, num, den):
        self.set(num, den)
        self.u_hist: list[float] = []  # newest first: u(k-1), u(k-2), ...
        self.y_hist: list[float] = []

    def set(self, num, den):
        self.num, self.den = [float(v) for v in num], [float(v) for v in den]
        self.d = len(self.den) - len(self.num)

    def output(self, u_now: float) -> float:
        acc = 0.0
        for j, bj in enumerate(self.num):
            lag = self.d + j
            if lag == 0:
                acc += bj * u_now
            elif lag - 1 < len(self.u_hist):
                acc += bj * self.u_hist[lag - 1]
        for i in range(1, len(self.den)):
            if i - 1 < len(self.y_hist):
                acc -= self.den[i] * self.y_hist[i - 1]
        return acc / self.den[0]

    def push(self, u_now: float, y_now: float):
        self.u_hist.insert(0, u_now)
        self.y_hist.insert(0, y_now)


def simulate_reference(*, plant, controller, N, r, theta, acts_on="output", ff=None, preview=0,
                       d_ext=None, cos_dist=None, noise=None, switch=None):
    """Plain loop. ``plant``/``controller``/``ff`` are (num, den); ``r`` has N + preview samples;
    ``switch`` = (k_s, (num', den')); ``cos_dist`` = (amplitude, gain)."""
    P, C = DiffEq(*plant), DiffEq(*controller)
    F = DiffEq(*ff) if ff is not None else None
    d_ext = np.zeros(N) if d_ext is None else d_ext
    noise = np.zeros(N) if noise is None else noise
    out = {k: np.zeros(N) for k in ("y", "e", "u", "u_ff", "d")}
    y_prev = 0.0
    for k in range(N):
        if switch is not None and k == switch[0]:
            P.set(*switch[1])
        w = P.output(0.0)
        y = theta[k] * w if acts_on == "output" else w
        d = d_ext[k] + (cos_dist[0] * math.cos(cos_dist[1] * y_prev) if cos_dist else 0.0)
        e_meas = r[k] - (y + noise[k])
        u_fb = C.output(e_meas)
        C.push(e_meas, u_fb)
        u_ff = 0.0
        if F is not None:
            u_ff = F.output(r[k + preview])
            F.push(r[k + preview], u_ff)
        u = u_fb + u_ff
        v = u + d if acts_on == "output" else theta[k] * (u + d)
        P.push(v, w)
        y_prev = y
        for name, val in (("y", y), ("e", r[k] - y), ("u", u), ("u_ff", u_ff), ("d", d)):
            out[name][k] = val
    return out
