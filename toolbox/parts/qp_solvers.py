"""Reference solvers of the ``qp`` estimator's problem, outside the loop (the study of the estimators, the tests'
KKT certificates): cvxpy with DPP parameters, OSQP set up once, and the KKT residual.  The loop's own solve is
the closed form inside the sample Function (:mod:`toolbox.parts.estimators`)."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Sequence

import numpy as np

from .estimator_settings import Bounds

__all__ = ["CvxpyQP", "OsqpQP", "quiet_c_stdout", "qp_kkt_residual"]


class CvxpyQP:
    """The ``qp`` problem as a cvxpy DPP problem built once (Parameters), solved with OSQP.

    ``solve(y, phi, theta_prev)`` with arrays of the window's samples (newest first).
    """

    def __init__(self, bounds: Bounds, rho: float = 0.0, window: int = 1, eps: float = 1e-10):
        import cvxpy as cp

        self.theta = cp.Variable()
        self.y, self.phi = cp.Parameter(window), cp.Parameter(window)
        self.prev, self.lo, self.hi = cp.Parameter(), cp.Parameter(), cp.Parameter()
        self.lo.value, self.hi.value = bounds.lo, bounds.hi
        self.rho = rho
        obj = 0.5 * cp.sum_squares(self.y - self.theta * self.phi) + 0.5 * rho * cp.square(self.theta - self.prev)
        self.problem = cp.Problem(cp.Minimize(obj), [self.theta >= self.lo, self.theta <= self.hi])
        if not self.problem.is_dpp():
            raise AssertionError("the qp estimator problem must be DPP")
        # cvxpy's canonical form carries an auxiliary variable per residual, so the solution sits on active
        # equality constraints and OSQP's polish (a regularised KKT solve) needs more refinement steps
        # than its default 3 to reach 1e-7 when phi is small (measured: 6e-6 off at phi = 6e-3 with 3)
        self.opts = dict(solver=cp.OSQP, eps_abs=eps, eps_rel=eps, polishing=True, polish_refine_iter=20,
                         max_iter=100_000, warm_start=True)

    def set_bounds(self, bounds: Bounds) -> None:
        self.lo.value, self.hi.value = bounds.lo, bounds.hi

    def solve(self, y: Sequence[float], phi: Sequence[float], theta_prev: float) -> float:
        self.y.value, self.phi.value = np.atleast_1d(y), np.atleast_1d(phi)
        self.prev.value = theta_prev
        self.problem.solve(**self.opts)
        return float(self.theta.value)


class OsqpQP:
    """The ``qp`` problem with OSQP directly: set up once, changed with ``update()``, warm-started.

    The objective is divided by its curvature c = sum phi^2 + rho before it reaches OSQP
    (P = [1], q = -(sum phi y + rho theta_prev) / c: the same minimiser).  Without that,
    OSQP's stopping test on the dual residual, eps, bounds the error in theta only by
    eps / c, which at phi = 1e-3 is 1e-4.  ``dual`` is reported for the unscaled
    problem (OSQP's sign convention: > 0 on the upper bound, < 0 on the lower).

    OSQP 1.x prints "Polishing not needed ..." to the C stdout on every solve with an
    inactive bound, whatever ``verbose`` says (osqp/osqp#785); wrap long loops in
    :func:`quiet_c_stdout`.
    """

    def __init__(self, bounds: Bounds, rho: float = 0.0, eps: float = 1e-10):
        import osqp
        import scipy.sparse as sp

        self.rho = rho
        self.solver = osqp.OSQP()
        P = sp.csc_matrix(np.array([[1.0]]))
        A = sp.csc_matrix(np.array([[1.0]]))
        self.solver.setup(P, np.array([0.0]), A, np.array([bounds.lo]), np.array([bounds.hi]), eps_abs=eps,
                          eps_rel=eps, polishing=True, verbose=False, warm_starting=True, max_iter=100_000)
        self.last = None
        self.dual = float("nan")

    def set_bounds(self, bounds: Bounds) -> None:
        self.solver.update(l=np.array([bounds.lo]), u=np.array([bounds.hi]))

    def solve(self, y: Sequence[float], phi: Sequence[float], theta_prev: float) -> float:
        y, phi = np.atleast_1d(y), np.atleast_1d(phi)
        c = float(phi @ phi) + self.rho
        if not c > 0:
            raise ValueError("qp: sum phi^2 + rho = 0, the problem has no curvature (the in-loop guard holds theta)")
        self.solver.update(q=np.array([-(float(phi @ y) + self.rho * theta_prev) / c]))
        self.last = self.solver.solve(raise_error=True)
        self.dual = float(self.last.y[0]) * c
        return float(self.last.x[0])


@contextlib.contextmanager
def quiet_c_stdout():
    """Silence what C libraries print to file descriptor 1 (see :class:`OsqpQP`)."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def qp_kkt_residual(theta: float, dual: float, y: Sequence[float], phi: Sequence[float], theta_prev: float,
                    bounds: Bounds, rho: float) -> dict[str, float]:
    """KKT conditions of the ``qp`` problem at (theta, dual of lo <= theta <= hi in OSQP's sign convention:
    dual > 0 on the upper bound, < 0 on the lower).  Returns the residuals of stationarity,
    primal feasibility and complementarity."""
    y, phi = np.atleast_1d(y), np.atleast_1d(phi)
    grad = (float(phi @ phi) + rho) * theta - (float(phi @ y) + rho * theta_prev)
    up, low = max(dual, 0.0), max(-dual, 0.0)
    return {
        "stationarity": abs(grad + up - low),
        "primal": max(bounds.lo - theta, theta - bounds.hi, 0.0),
        "complementarity": max(up * abs(bounds.hi - theta), low * abs(theta - bounds.lo)),
    }
