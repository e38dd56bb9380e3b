"""The time-domain alternative: an output-error (OE) fit of y = z^-D B(z) / A(z) u + e to a log's u and y.

The model is that of :mod:`toolbox.sysid.fit` (nb < na, D samples of delay, ni poles fixed at z = 1).  It
minimises the simulated output error V = sum_k (y_k - yhat_k)^2, yhat = ``scipy.signal.lfilter`` of u through the
model from rest (Ljung, *System Identification: Theory for the User*, 2nd ed., 1999, the output-error model
structure), by Levenberg-Marquardt (``scipy.optimize.least_squares(method="lm")``, a finite-difference
Jacobian), from the ARX (equation-error) least-squares fit on the same data refined by Steiglitz-McBride
iterations, its unstable poles reflected into the unit circle so that no simulation diverges.

The record is taken as starting at rest: y is measured from y[0], and the simulation starts from zero state.  OE
on closed-loop data is the direct method: u is correlated with the noise the controller feeds back, and the
estimate is biased unless the noise is small; a closed-loop log (:func:`toolbox.sysid.frf.is_closed_loop`) gives
a :class:`~toolbox.sysid.frf.ClosedLoopBiasWarning`.  Order (nb, na not given): every na in 1 .. ``max_order``
with nb = na - 1, the least MDL = N ln(V / N) + n ln N (Rissanen 1978) for n parameters and N samples.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from .frf import ClosedLoopBiasWarning, check_excitation, is_closed_loop
from .levy import check_orders, select
from .log import Log, read_log
from .model import FitResult, make_result

__all__ = ["SM_ITERATIONS", "fit_oe"]

#: Steiglitz-McBride iterations at most before the output-error refinement (they stop when A' settles).
SM_ITERATIONS = 20
#: The output error's V is floored at (V_FLOOR ``|y|``)^2 in the criterion: noise-free data would otherwise reward
#: every order past the true one for rounding-level gains.
V_FLOOR = 1e-9


def _filters(b: np.ndarray, a: np.ndarray, nb: int, na: int, delay: int, ni: int) -> tuple[np.ndarray, np.ndarray]:
    """lfilter's coefficients (powers of z^-1) of z^-D B / ((z - 1)^ni A'): the numerator delayed by
    D + na - nb samples."""
    den = np.concatenate([[1.0], a])
    for _ in range(ni):
        den = np.convolve(den, [1.0, -1.0])
    return np.concatenate([np.zeros(delay + na - nb), b]), den


def _eq_error(u: np.ndarray, yf: np.ndarray, nb: int, n: int, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """The equation-error (ARX) least squares of yf = z^-lag B / A' u: (b, a')."""
    start = max(n, lag + nb)
    rows = np.arange(start, len(yf))
    X = np.column_stack([-yf[rows - i] for i in range(1, n + 1)] + [u[rows - lag - j] for j in range(nb + 1)])
    theta = scipy.linalg.lstsq(X, yf[rows], lapack_driver="gelsy", check_finite=False)[0]
    return theta[n:], theta[:n]


def _stable(a: np.ndarray) -> np.ndarray:
    """a' with its roots outside the unit circle reflected inside (1 / conj p): same ``|A'|`` on the circle."""
    if not a.size:
        return a
    p = np.roots(np.concatenate([[1.0], a]))
    p = np.where(np.abs(p) > 1.0, 1.0 / np.conj(p), p)
    return np.real(np.poly(p))[1:]


def _start(u: np.ndarray, y: np.ndarray, nb: int, na: int, delay: int, ni: int) -> tuple[np.ndarray, np.ndarray]:
    """ARX on (1 - z^-1)^ni y, then Steiglitz-McBride iterations (1965: ARX on u and y filtered by 1 / A' of the
    previous iterate, the time-domain twin of Sanathanan-Koerner), each A' made stable (module docstring)."""
    yf = y
    for _ in range(ni):
        yf = np.diff(yf, prepend=0.0)
    n, lag = na - ni, delay + na - nb
    b, a = _eq_error(u, yf, nb, n, lag)
    a = _stable(a)
    for _ in range(SM_ITERATIONS if n else 0):
        den = np.concatenate([[1.0], a])
        b_new, a_new = _eq_error(scipy.signal.lfilter([1.0], den, u), scipy.signal.lfilter([1.0], den, yf), nb, n,
                                 lag)
        a_new = _stable(a_new)
        done = np.linalg.norm(a_new - a) <= 1e-10 * max(np.linalg.norm(a_new), 1.0)
        b, a = b_new, a_new
        if done:
            break
    return b, a


def _oe_one(lg: Log, u: np.ndarray, y: np.ndarray, nb: int, na: int, delay: int, ni: int) -> FitResult:
    b0, a0 = _start(u, y, nb, na, delay, ni)

    def res(th):
        bz, az = _filters(th[:nb + 1], th[nb + 1:], nb, na, delay, ni)
        with np.errstate(over="ignore", invalid="ignore"):
            e = y - scipy.signal.lfilter(bz, az, u)
        return np.where(np.isfinite(e), e, 1e100)   # a diverging trial step is rejected, not fatal

    th0 = np.concatenate([b0, a0])
    sol = scipy.optimize.least_squares(res, th0, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12,
                                       max_nfev=100 * (th0.size + 1))
    th = sol.x if sol.cost <= 0.5 * np.sum(res(th0) ** 2) else th0
    b, a = th[:nb + 1], th[nb + 1:]
    e = res(th)
    V = float(e @ e)
    N, k = len(y), nb + 1 + na - ni
    floor = (V_FLOOR * float(np.linalg.norm(y))) ** 2
    crit = {"name": "MDL (output error)", "cost": V, "parameters": k,
            "value": float(N * np.log(max(V, floor, 1e-300) / N) + k * np.log(N))}
    _, den = _filters(b, a, nb, na, 0, ni)
    return make_result(b, np.concatenate([den, np.zeros(delay)]), lg.Ts, 1.0 / (N * lg.Ts), nb=nb, na=na,
                       delay=delay, integrators=ni, method="oe: ARX start, LM on the simulated output error",
                       criterion=crit, residuals=e)


def fit_oe(log, nb: int | None = None, na: int | None = None, *, delay: int = 0, integrators: int = 0,
           max_order: int = 8) -> FitResult:
    """The output-error fit (module docstring) of a log.

    Parameters
    ----------
    log : Log, path, DataFrame or dict
    nb, na : int, optional
        Degrees of B and A in z, nb < na; neither: selected by MDL.
    delay : int
        D, samples of pure delay.
    integrators : int
        Poles fixed at z = 1, counted in na.
    max_order : int

    Warns
    -----
    ClosedLoopBiasWarning
        A closed-loop log.

    Raises
    ------
    TableFileError
        A bad log, or one without excitation (u constant).
    ScenarioTypeError
        Bad degrees, delay or integrator count.
    """
    nb, na, ni, D = check_orders(nb, na, integrators, delay)
    lg = read_log(log)
    check_excitation(lg, "u")
    if is_closed_loop(lg):
        warnings.warn("output-error fit of a closed-loop log: u is correlated with the noise the controller feeds "
                      "back, so the estimate is biased unless the noise is small (the FRF fit with the injection "
                      "w is not)", ClosedLoopBiasWarning, stacklevel=2)
    u, y = lg.u, lg.y - lg.y[0]
    if nb is not None:
        return _oe_one(lg, u, y, nb, na, D, ni)
    return select({(m - 1, m): _oe_one(lg, u, y, m - 1, m, D, ni) for m in range(max(1, ni), max_order + 1)})
