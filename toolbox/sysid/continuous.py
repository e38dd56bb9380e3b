"""A continuous model sampled by ZOH, fitted to a measured FRF: the discrete form with the ZOH structure.

The model is G(s) = b(s) / a(s), deg b = nb < deg a = na, ni poles fixed at s = 0, sampled by a zero-order hold
with a known pure delay of D samples:  G_d(z) = z^-D ZOH{G}(z).  Fitting G_d (not G(jw)) keeps the hold and the
aliasing of the sampled data in the model, and the discrete zeros the sampling adds (na - 1 - nb of them) follow
from the continuous parameters instead of being free.  It works in the scaled time s' = s Ts (the poles of a
plant below Nyquist have ``|s'|`` < pi: coefficients of order one), and:

1. starts from the discrete fit of order na (:func:`toolbox.sysid.levy.discrete_fit`): its poles p give
   s' = log p (a real negative p, which no real continuous pole samples to, gives log ``|p|``);
2. with the poles fixed the sampled model is linear in b (ZOH{.} is linear in G): b by weighted least squares;
3. refines (a, b) by Levenberg-Marquardt on the weighted complex output error V (:mod:`toolbox.sysid.fit`), the
   model sampled by ``scipy.signal.cont2discrete(method="zoh")`` at every step (a finite-difference Jacobian).

Written out as the discrete num/den (the delay folded in), with the continuous model in s beside it
(:attr:`FitResult.continuous`).
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from ..core.progress import Progress
from .frf import FRFEstimate
from .levy import Target, discrete_fit, mdl, select
from .model import FitResult, make_result

__all__ = ["fit_continuous", "zoh"]


def zoh(b: np.ndarray, a: np.ndarray, delay: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """num, den (descending powers of z, ``delay`` samples folded into den) of b(s') / a(s') sampled by ZOH at
    Ts' = 1."""
    num, den, _ = scipy.signal.cont2discrete((np.asarray(b, float), np.asarray(a, float)), 1.0, method="zoh")
    num = np.atleast_1d(np.squeeze(num))
    nz = np.flatnonzero(np.abs(num) > 1e-14 * np.max(np.abs(num)))   # cont2discrete pads with (near) zeros
    num = num[nz[0]:] if nz.size else num[-1:]
    return num, np.concatenate([den, np.zeros(delay)])


def _den(alpha: np.ndarray, integrators: int) -> np.ndarray:
    return np.concatenate([np.concatenate([[1.0], alpha]), np.zeros(integrators)])   # s'^ni (s'^n + ...)


def _response(b, alpha, integrators: int, delay: int, z: np.ndarray) -> np.ndarray:
    num, den = zoh(b, _den(alpha, integrators), delay)
    return np.polyval(num, z) / np.polyval(den, z)


def _start(frf: FRFEstimate, t: Target, nb: int, na: int, delay: int, ni: int) -> tuple[np.ndarray, np.ndarray]:
    """(b, alpha) from the discrete fit's poles (module docstring, 1 and 2)."""
    d = discrete_fit(frf, t, na - 1, na, delay, ni)
    p = np.roots(d.den[:len(d.den) - delay])
    p = p[np.argsort(np.abs(p - 1.0))][ni:]          # the fixed integrators sampled to z = 1
    s = np.log(p.astype(complex))
    s = np.where((np.abs(p.imag) < 1e-12) & (p.real < 0), np.log(np.abs(p)), s)
    alpha = np.real(np.poly(s))[1:] if s.size else np.zeros(0)
    z = np.exp(1j * frf.omega * frf.Ts)
    cols = np.column_stack([_response(np.eye(nb + 1)[j], alpha, ni, delay, z) for j in range(nb + 1)])
    sw = 1.0 / np.sqrt(_variance_of_G(frf))
    A = cols * sw[:, None]
    rhs = frf.response * sw
    b = scipy.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([rhs.real, rhs.imag]),
                           lapack_driver="gelsy", check_finite=False)[0]
    return b, alpha


def _variance_of_G(frf: FRFEstimate) -> np.ndarray:
    """The variance of G_k itself (Target holds the weights of the modified G')."""
    var = frf.noise_variance()
    return var if var is not None else np.maximum(np.abs(frf.response) ** 2, 1e-300)


def _fit_one(frf: FRFEstimate, t: Target, nb: int, na: int, delay: int, ni: int) -> FitResult:
    b0, a0 = _start(frf, t, nb, na, delay, ni)
    z = np.exp(1j * frf.omega * frf.Ts)
    sw = 1.0 / np.sqrt(_variance_of_G(frf))
    n = na - ni

    def res(th):
        try:   # a step of LM to coefficients too large to sample (inf in the state matrix) is a bad step, not a fault
            e = sw * (_response(th[:nb + 1], th[nb + 1:], ni, delay, z) - frf.response)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            return np.full(2 * len(z), 1e100)
        out = np.concatenate([e.real, e.imag])
        return np.where(np.isfinite(out), out, 1e100)

    th0 = np.concatenate([b0, a0])
    sol = scipy.optimize.least_squares(res, th0, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12,
                                       max_nfev=200 * (th0.size + 1))
    th = sol.x if sol.cost <= 0.5 * np.sum(res(th0) ** 2) else th0
    b, alpha = th[:nb + 1], th[nb + 1:]
    num, den = zoh(b, _den(alpha, ni), delay)
    e = frf.response - np.polyval(num, z) / np.polyval(den, z)
    V = float(np.sum(np.abs(e * sw) ** 2))
    k = nb + 1 + n
    crit = {"name": "MDL" + ("" if t.calibrated else " (relative weights)"), "cost": V,
            "value": mdl(V * t.v_scale, k, len(z), t.calibrated), "parameters": k}
    Ts = frf.Ts
    # back from s' = s Ts: b(s Ts) / a(s Ts), made monic in s
    cnum = b * Ts ** (nb - np.arange(nb + 1)) / Ts ** na
    cden = _den(alpha, ni) * Ts ** (na - np.arange(na + 1)) / Ts ** na
    return make_result(num, den, Ts, float(frf.f_hz.min()), nb=nb, na=na, delay=delay, integrators=ni,
                       method="frf, continuous with ZOH: discrete start, LS numerator, LM", criterion=crit,
                       residuals=e, continuous=control.tf(cnum, cden))


def fit_continuous(frf: FRFEstimate, nb: int | None, na: int | None, *, delay: int = 0, integrators: int = 0,
                   max_order: int = 8) -> FitResult:
    """The continuous model (module docstring) of degrees nb < na in s; neither given: every na in 1 ..
    ``max_order`` and nb in 0 .. na - 1, the one of least MDL kept (:mod:`toolbox.sysid.fit`).  Arguments as
    :func:`toolbox.sysid.fit_frf` (checked there)."""
    t = Target.of(frf, delay, integrators)
    if nb is not None:
        return _fit_one(frf, t, nb, na, delay, integrators)
    F = len(t.z)
    orders = [(m, n) for n in range(max(1, integrators), max_order + 1) for m in range(n)
              if m + 1 + n - integrators <= 2 * F]
    fits = {}
    with Progress(len(orders), "identify (continuous, MDL over orders)", unit="fit") as bar:
        for m, n in orders:
            fits[(m, n)] = _fit_one(frf, t, m, n, delay, integrators)
            bar.update(1, order=f"{m},{n}")
    return select(fits)
