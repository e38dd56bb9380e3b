"""The frequency-domain least-squares machinery of :mod:`toolbox.sysid.fit` (whose docstring states the method):
the target a fit sees, Levy (1959) with Sanathanan-Koerner (1963) iterations, the Levenberg-Marquardt refinement
on the complex output error, the MDL criterion (Pintelon & Schoukens, *System Identification: A Frequency Domain
Approach*, 2nd ed., 2012), and the checks of the orders shared with the other fits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from ..core.schema import check_int
from ..errors import ScenarioTypeError
from .frf import FRFEstimate
from .model import FitResult, make_result

__all__ = ["SK_ITERATIONS", "Target", "check_orders", "discrete_fit", "levy_sk", "mdl", "refine", "select"]

#: Sanathanan-Koerner iterations at most (they stop when the coefficients change by less than 1e-12 relative).
SK_ITERATIONS = 30


@dataclass(frozen=True)
class Target:
    """What a fit of the free part sees: G'_k = G_k z_k^D (z_k - 1)^ni at z_k, and the weights of G'.

    ``calibrated``: the weights are inverse variances (the criterion's V is then chi-squared like).
    ``v_scale``: (M - 2) / (M - 1) for variances from M >= 3 periods, else 1: the sample variance of M periods
    has E{1 / var_hat} = (M - 1) / (M - 2) / var, so V is scaled back before the criterion (as for P & S's
    sample maximum likelihood estimator); the minimiser is the same.
    """

    z: np.ndarray
    G: np.ndarray
    w: np.ndarray
    calibrated: bool
    v_scale: float = 1.0

    @classmethod
    def of(cls, frf: FRFEstimate, delay: int, integrators: int) -> Target:
        z = np.exp(1j * frf.omega * frf.Ts)
        G = frf.response
        var = frf.noise_variance()
        calibrated = var is not None
        w = 1.0 / var if calibrated else 1.0 / np.maximum(np.abs(G) ** 2, 1e-300)
        q = z ** delay * (z - 1.0) ** integrators
        M = frf.averages
        v_scale = (M - 2) / (M - 1) if frf.variance is not None and M >= 3 else 1.0
        return cls(z=z, G=G * q, w=w / np.abs(q) ** 2, calibrated=calibrated, v_scale=v_scale)


def mdl(V: float, n: int, F: int, calibrated: bool) -> float:
    """The MDL criterion (:mod:`toolbox.sysid.fit`) of a weighted cost V with n parameters at F complex frequencies."""
    pen = 0.5 * n * np.log(2 * F)
    return float(V + pen) if calibrated else float(F * np.log(max(V, 1e-300) / F) + pen)


def _basis(z: np.ndarray, nb: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """z^(nb - j - n), j = 0..nb (the numerator's columns), and z^-i, i = 1..n (the denominator's), on the unit
    circle: B/z^n and (A - z^n)/z^n."""
    zb = z[:, None] ** (nb - np.arange(nb + 1) - n)[None, :]
    za = z[:, None] ** (-np.arange(1, n + 1))[None, :]
    return zb, za


def levy_sk(t: Target, nb: int, n: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Levy's linear fit, then SK iterations (:mod:`toolbox.sysid.fit`): (b, a without its leading 1, SK iterations)."""
    zb, za = _basis(t.z, nb, n)
    M = np.hstack([zb, -t.G[:, None] * za])
    theta, it = None, 0
    scale = np.ones(len(t.z))
    for it in range(SK_ITERATIONS + 1):
        r = np.sqrt(t.w) / scale
        Ar = M * r[:, None]
        A = np.vstack([Ar.real, Ar.imag])
        rhs = np.concatenate([(t.G * r).real, (t.G * r).imag])
        cn = np.linalg.norm(A, axis=0)
        cn[cn == 0] = 1.0
        new = scipy.linalg.lstsq(A / cn, rhs, lapack_driver="gelsy", check_finite=False)[0] / cn
        done = theta is not None and np.linalg.norm(new - theta) <= 1e-12 * np.linalg.norm(new)
        theta = new
        scale = np.abs(1.0 + za @ theta[nb + 1:])      # |A(z)| / |z^n|
        if done:
            break
    return theta[:nb + 1], theta[nb + 1:], it


def refine(t: Target, nb: int, n: int, b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on V from (b, a) (:mod:`toolbox.sysid.fit`); the Jacobian of B/A is exact."""
    zb, za = _basis(t.z, nb, n)
    sw = np.sqrt(t.w)

    def parts(th):
        Bz = zb @ th[:nb + 1]
        Az = 1.0 + za @ th[nb + 1:]
        return Bz, Az

    def res(th):
        Bz, Az = parts(th)
        e = sw * (Bz / Az - t.G)
        return np.concatenate([e.real, e.imag])

    def jac(th):
        Bz, Az = parts(th)
        J = np.hstack([zb / Az[:, None], -(Bz / Az ** 2)[:, None] * za]) * sw[:, None]
        return np.vstack([J.real, J.imag])

    th0 = np.concatenate([b, a])
    if th0.size > 2 * len(t.z):
        return b, a
    sol = scipy.optimize.least_squares(res, th0, jac=jac, method="lm", x_scale="jac", xtol=1e-14, ftol=1e-14,
                                       gtol=1e-14, max_nfev=200 * (th0.size + 1))
    th = sol.x if np.all(np.isfinite(sol.x)) and sol.cost <= 0.5 * np.sum(res(th0) ** 2) else th0
    return th[:nb + 1], th[nb + 1:]


def _assemble(b: np.ndarray, a: np.ndarray, delay: int, integrators: int) -> tuple[np.ndarray, np.ndarray]:
    """num, den in descending powers of z: B, and (z - 1)^ni A' z^D."""
    den = np.concatenate([[1.0], a])
    for _ in range(integrators):
        den = np.polymul(den, [1.0, -1.0])
    return np.asarray(b, dtype=float), np.concatenate([den, np.zeros(delay)])


def discrete_fit(frf: FRFEstimate, t: Target, nb: int, na: int, delay: int, integrators: int) -> FitResult:
    """One order's fit: Levy, SK, LM; the criterion and the residuals G_k - G(z_k)."""
    n = na - integrators
    b, a, it = levy_sk(t, nb, n)
    b, a = refine(t, nb, n, b, a)
    num, den = _assemble(b, a, delay, integrators)
    z = np.exp(1j * frf.omega * frf.Ts)
    e = frf.response - np.polyval(num, z) / np.polyval(den, z)
    q = np.abs(z ** delay * (z - 1.0) ** integrators) ** 2     # the weights of G' carry 1 / |q|^2
    V = float(np.sum(t.w * q * np.abs(e) ** 2))
    k = nb + 1 + n
    crit = {"name": "MDL" + ("" if t.calibrated else " (relative weights)"), "cost": V,
            "value": mdl(V * t.v_scale, k, len(t.z), t.calibrated), "parameters": k}
    return make_result(num, den, frf.Ts, float(frf.f_hz.min()), nb=nb, na=na, delay=delay,
                       integrators=integrators, method=f"frf: Levy, SK x {it}, LM; weights "
                       + ("1/variance" if t.calibrated else "1/|G|^2"), criterion=crit, residuals=e)


def check_orders(nb, na, integrators: int, delay, where: str = "order") -> tuple[int | None, int | None, int, int]:
    """Checked (nb, na, ni, D): nb < na, na >= ni, D >= 0; nb and na both given or neither."""
    ni = check_int(integrators, "integrators", minimum=0)
    D = check_int(delay, "delay", minimum=0)
    if (nb is None) != (na is None):
        raise ScenarioTypeError(f"{where}: give both nb and na (or neither, to select the order), got nb = {nb!r}, "
                                f"na = {na!r}")
    if nb is not None:
        nb = check_int(nb, f"{where} nb", minimum=0)
        na = check_int(na, f"{where} na", minimum=1)
        if not nb < na:
            raise ScenarioTypeError(f"{where} nb = {nb}, na = {na}: expected nb < na (a strictly proper model)")
        if na < ni:
            raise ScenarioTypeError(f"{where} na = {na}: expected na >= integrators = {ni}")
    return nb, na, ni, D


def select(fits: dict[tuple[int, int], FitResult]) -> FitResult:
    """The fit of least criterion, its criterion carrying the table of every order tried."""
    best = min(fits.values(), key=lambda f: f.criterion["value"])
    table = {f"{nb},{na}": f.criterion["value"] for (nb, na), f in fits.items()}
    best.criterion["table"] = table
    best.criterion["selected"] = True
    return best
