"""The theta estimators of the variable parameter model (Section III): one algorithm, two back ends.

Every estimator maps ``(y(k), phi(k), theta(k-1), bounds, settings) -> (theta(k), diagnostics)``
with the identification error of eq. (10), ``eps = y - theta * phi``, and the cost of
eqs. (12)/(18), ``J = eps^2 / 2``.  Each algorithm is written once against a small
operations shim (:data:`NUMPY` or :data:`CASADI`) and so exists both as numpy code
(:func:`run_numpy`, one Python call per sample) and as a CasADi SX graph (inside the
rolled loop, fixed iteration counts unrolled with ``if_else``).  The two agree to
rounding (a test checks 1e-12 over whole runs).

Estimators
----------
``seek``
    Algorithm 1 with (18)-(20).  **Initial value** (the paragraph before (20)): theta(k-1)
    and ``m`` values within the bounds are tested and the one of least J is the start
    theta(k-1) + theta_opt(k); every ``h`` samples the ``m`` tested values are replaced by
    seeded random values in the bounds, and (18) keeps them only if they are better.
    **Steps**: up to ``n_max`` evaluations of J within one control period; the increment
    of step j is ``xi_j = kappa * s_j`` with a sign s_j (the paper's sign-function form of
    (19)), the cumulative increment xi = sum xi_j obeys ``|xi| <= xi_max`` (the paper's
    phi, renamed so it is not confused with the regressor): a step that would exceed it is
    saturated at +-xi_max, evaluated, and ends the seek),
    iterates are projected onto [lo, hi], the seek stops when ``|eps_j| < delta`` or
    after ``n_max`` evaluations, and theta(k) is the argmin_j J of all evaluated
    iterates (18).

    *Our reading of (19)*, ``dxi_j = kappa * eps_j * deps_j``: taken as the derivative
    with respect to theta, ``deps/dtheta = -phi`` and ``eps * deps = dJ/dtheta``, so with
    kappa > 0 the law as printed *climbs* J.  ``update = "gradient_sign"`` (default) uses
    the descent direction ``s_j = -sign(eps_j * deps_j/dtheta) = sign(eps_j * phi)``.
    ``update = "difference_sign"`` reads the dot as the change between steps,
    ``deps_j = eps_j - eps_{j-1}``: the direction is kept while ``|eps|`` falls and reversed
    when ``eps_j * deps_j > 0`` (``|eps|`` grew), an extremum-seeking probe that needs no
    sign of phi; the first probe goes up.  Both descend J (tests).
``closed_form``
    ``theta = clip(y / phi, lo, hi)``.
``qp``
    The exact constrained problem ``min 1/2 sum_i (y_i - theta phi_i)^2 + rho/2 (theta - theta(k-1))^2``
    s.t. ``lo <= theta <= hi`` over the last ``window`` samples (window = 1: this sample).
    A 1-D convex QP over an interval: its solution is the clipped unconstrained
    minimiser ``clip((sum phi y + rho theta(k-1)) / (sum phi^2 + rho), lo, hi)``, which is
    what runs in the loop; :class:`CvxpyQP` and :class:`OsqpQP` solve the same problem
    numerically (the certificates and the per-call cost comparison).
``rls``
    Recursive least squares with forgetting factor ``forgetting`` on ``y = theta phi``,
    projected on the bounds after each update; the covariance starts at ``p0`` and is
    capped at ``p_max`` (with lambda < 1 and phi = 0 it would grow as lambda^-k).  The
    traditional one-step adaptive identification the paper says the multi-step seek beats.

The guard
---------
y / phi is ill-conditioned where the output crosses zero: a noise sample or a small
unmodelled input becomes an arbitrary ratio.  Every estimator therefore **holds
theta(k-1)** while the regressor is small, ``|phi| < guard`` (for ``qp`` with a window:
``sqrt(sum phi_i^2) < guard``).  The guard is an absolute output level; by default
``1e-3 * max|r|`` (the scenario's reference scale): at the paper's r = 1.4 sin(t) that
holds theta on 0.06 % of the samples, and keeps the ratio's error below 7 % for noise
sigma = 1e-4.  ``guard = 0`` disables it.

Identification modes
--------------------
``[method] identification`` chooses what theta is fitted to (:data:`IDENTIFICATIONS`;
:class:`toolbox.parts.vpm.EstimatorBlock` builds the regressors).  Each kind declares the modes it
runs (``EstimatorKind.identifications``; a kind that does not declare runs ``level`` only): the
scalar step above serves ``level`` (eq. (10)) and ``differenced`` (the same step on the first
differences), and ``bias`` (y = theta phi + c . z) needs a vector least squares, the kind's
:class:`BiasFit`: :data:`RLS_BIAS` for ``rls``, :data:`QP_BIAS` for ``qp``.  Another mode is refused
by name, with the kinds that can run it (:func:`check_identification`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..core.registry import EstimatorKind, estimator_kind, estimator_names, register_estimator
from ..core.systems import shift_window
from ..errors import ModelError
from .estimator_settings import (  # noqa: F401  (the settings are data: their own module, named here too)
    SEEK_UPDATES,
    Bounds,
    EstimatorSettings,
    QPSettings,
    RLSSettings,
    SeekSettings,
)
from .qp_solvers import CvxpyQP, OsqpQP, qp_kkt_residual, quiet_c_stdout  # noqa: F401

__all__ = [  # noqa: F822 (ESTIMATORS is computed by the module's __getattr__)
    "ESTIMATORS",
    "SEEK_UPDATES",
    "Bounds",
    "SeekSettings",
    "QPSettings",
    "RLSSettings",
    "EstimatorSettings",
    "Ops",
    "NUMPY",
    "CASADI",
    "state_layout",
    "state_names",
    "estimator_step",
    "IDENTIFICATIONS",
    "BiasFit",
    "RLS_BIAS",
    "QP_BIAS",
    "identifications",
    "check_identification",
    "seek_candidates",
    "run_numpy",
    "CvxpyQP",
    "OsqpQP",
    "quiet_c_stdout",
    "qp_kkt_residual",
]

# ---------------------------------------------------------------------------- the operations shim
class Ops:
    """The scalar operations an estimator's step is written on: numpy floats (:data:`NUMPY`) or CasADi SX
    (:data:`CASADI`).  A step that uses only these runs both one Python call per sample
    (:func:`run_numpy`) and inside the rolled loop, where ``where`` is ``casadi.if_else`` (both branches
    are evaluated: never divide by a value a branch guards against; use ``where`` on the divisor).

    ``where(c, a, b)``, ``fmin``, ``fmax``, ``fabs``, ``sign`` (sign(0) = 0), ``land``, ``lor``, ``lnot``,
    ``sqrt``, ``clip(x, lo, hi)`` and ``sum(vector)``.
    """

    def __init__(self, where, fmin, fmax, fabs, sign, land, lor, lnot, sqrt, vsum=None):
        self.where, self.fmin, self.fmax, self.fabs, self.sign = where, fmin, fmax, fabs, sign
        self.land, self.lor, self.lnot, self.sqrt = land, lor, lnot, sqrt
        self._sum = vsum

    def clip(self, x, lo, hi):
        return self.fmin(self.fmax(x, lo), hi)

    def sum(self, v):
        return self._sum(v)


#: The earlier private name of :class:`Ops`.
_Ops = Ops

#: The operations on Python floats: an estimator step run in Python (the checks and the benchmark).
NUMPY = Ops(where=lambda c, a, b: a if c else b, fmin=min, fmax=max, fabs=abs,
            sign=lambda x: float(np.sign(x)), land=lambda a, b: bool(a and b), lor=lambda a, b: bool(a or b),
            lnot=lambda a: not a, sqrt=math.sqrt, vsum=lambda v: float(np.sum(v)))
#: The operations on CasADi symbols: the same step inside the rolled loop.
CASADI = Ops(where=ca.if_else, fmin=ca.fmin, fmax=ca.fmax, fabs=ca.fabs, sign=ca.sign,
             land=ca.logic_and, lor=ca.logic_or, lnot=ca.logic_not, sqrt=ca.sqrt, vsum=ca.sum1)


def state_layout(kind: str, settings: EstimatorSettings) -> tuple[tuple[str, int, float], ...]:
    """The estimator's memory besides theta(k-1): (name, size, initial value) per entry."""
    return tuple(estimator_kind(kind).state_layout(settings.of(kind)))


def state_names(kind: str, settings: EstimatorSettings) -> tuple[tuple[str, int], ...]:
    """The estimator's memory besides theta(k-1) as (name, size) pairs: the states of its loop block
    (:class:`toolbox.parts.vpm.EstimatorBlock`)."""
    return tuple((name, n) for name, n, _ in state_layout(kind, settings))


def estimator_step(ops: Ops, kind: str, settings: EstimatorSettings, y, phi, theta_prev, lo, hi, guard,
                   state: Mapping[str, Any], candidates: Sequence[Any]) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """One sample of estimator ``kind``: returns (theta(k), next state, diagnostics).

    ``state`` holds the estimator's own memory (RLS covariance, LS window) besides
    theta(k-1); ``candidates`` are the values tested at k (the seek's m start values).
    """
    return estimator_kind(kind).step(ops, settings.of(kind), y, phi, theta_prev, lo, hi, guard, state, candidates)


def _closed_form_step(ops, s, y, phi, theta_prev, lo, hi, guard, state, candidates):
    small = ops.fabs(phi) < guard
    safe = ops.where(small, 1.0, phi)
    theta = ops.where(small, theta_prev, ops.clip(y / safe, lo, hi))
    return theta, {}, {"steps": ops.where(small, 0.0, 1.0)}


def _qp_state(q):
    return (("py", q.window - 1, 0.0), ("pp", q.window - 1, 0.0)) if q.window > 1 else ()


def _qp_step(ops, q, y, phi, theta_prev, lo, hi, guard, state, candidates):
    small = ops.fabs(phi) < guard
    py, pp = phi * y, phi * phi
    new_state = {}
    if q.window > 1:
        hist_py, hist_pp = state["py"], state["pp"]
        spy = py + ops.sum(hist_py)
        spp = pp + ops.sum(hist_pp)
        small = ops.sqrt(spp) < guard
        new_state = {"py": shift_window(hist_py, py), "pp": shift_window(hist_pp, pp)}
    else:
        spy, spp = py, pp
    den = spp + q.rho
    safe = ops.where(small, 1.0, den)
    theta = ops.where(small, theta_prev, ops.clip((spy + q.rho * theta_prev) / safe, lo, hi))
    return theta, new_state, {"steps": ops.where(small, 0.0, 1.0)}


def _rls_step(ops, r, y, phi, theta_prev, lo, hi, guard, state, candidates):
    small = ops.fabs(phi) < guard
    P = state["P"]
    den = r.forgetting + phi * phi * P
    K = P * phi / den
    upd = ops.clip(theta_prev + K * (y - theta_prev * phi), lo, hi)
    P_new = ops.fmin((P - K * phi * P) / r.forgetting, r.p_max)
    return ops.where(small, theta_prev, upd), {"P": P_new}, {"steps": ops.where(small, 0.0, 1.0)}


def _seek_step(ops, s, y, phi, theta_prev, lo, hi, guard, state, candidates):
    small = ops.fabs(phi) < guard
    theta, steps, by_delta, by_xi = _seek(ops, s, y, phi, theta_prev, lo, hi, candidates)
    return ops.where(small, theta_prev, theta), {}, {"steps": ops.where(small, 0.0, steps),
                                                     "delta_stop": ops.where(small, 0.0, by_delta),
                                                     "xi_stop": ops.where(small, 0.0, by_xi)}


def _seek(ops: Ops, s: SeekSettings, y, phi, theta_prev, lo, hi, candidates):
    def cost(th):
        e = y - th * phi
        return 0.5 * e * e, e

    # initial value theta(k-1) + theta_opt(k): argmin of J over theta(k-1) and the m tested values
    start = theta_prev
    J_start, _ = cost(theta_prev)
    for c in candidates:
        Jc, _ = cost(c)
        # fmin is the select of J by ``better`` for J >= 0 (a tie keeps an equal value): 1 operation against 4
        start, J_start = ops.where(Jc < J_start, c, start), ops.fmin(Jc, J_start)
    th = start
    J, eps = cost(th)
    best_th, best_J = th, J
    done = ops.fabs(eps) < s.delta
    xi = 0.0
    steps = 1.0
    direction = 1.0        # difference_sign: the first probe goes up
    eps_prev = eps
    by_delta = ops.where(done, 1.0, 0.0)   # why the seek ended early, for the tuning study's diagnostics
    by_xi = 0.0
    for _ in range(s.n_max - 1):
        if s.update == "gradient_sign":
            step = s.kappa * ops.sign(eps * phi)          # -kappa * sign(dJ/dtheta)
        else:
            grew = eps * (eps - eps_prev) > 0              # eps * deps > 0: |eps| grew, turn back
            direction = ops.where(grew, -direction, direction)
            step = s.kappa * direction
        raw = xi + step
        over = ops.fabs(raw) > s.xi_max                   # the increment bound |xi| <= xi_max is reached:
        xi_new = ops.clip(raw, -s.xi_max, s.xi_max)       # evaluate the saturated iterate, then end
        active = ops.lnot(done)
        th_new = ops.clip(start + xi_new, lo, hi)
        J_new, eps_new = cost(th_new)
        better = ops.land(active, J_new < best_J)
        # Once done, the iterates run on unread: every output is gated by ``active`` and ``done`` stays set, so
        # holding xi, theta and eps (a select each, 4 SX operations) changes no bit of the result for finite
        # inputs and takes a fifth off the seek's graph (compile time; tests/test_reference_vpm_loop.py holds it
        # to the reference bit for bit).  best_J keeps its select: as fmin(J_new, best_J), the same values,
        # it put an fmin on the loop-carried chain and the generated controller step went from 231 to 271 ns.
        best_th, best_J = ops.where(better, th_new, best_th), ops.where(better, J_new, best_J)
        eps_prev = eps
        xi, th, eps = xi_new, th_new, eps_new
        steps = steps + active                         # active is exactly 0 or 1
        hit_delta = ops.land(active, ops.fabs(eps_new) < s.delta)
        by_delta = ops.lor(by_delta, hit_delta)        # flags, exactly 0 or 1
        by_xi = ops.lor(by_xi, ops.land(active, over))
        done = ops.lor(done, ops.lor(over, hit_delta))
    return best_th, steps, by_delta, by_xi


def seek_candidates(s: SeekSettings, N: int) -> np.ndarray:
    """Fractions in [0, 1] of the m tested values at each k, shape (m, N): an even grid, and at
    every h-th sample (k = h, 2h, ...) seeded uniform random values.  The value is lo + frac (hi - lo)."""
    if s.m == 0:
        return np.zeros((0, N))
    grid = np.linspace(0.0, 1.0, s.m) if s.m > 1 else np.array([0.5])
    out = np.repeat(grid[:, None], N, axis=1)
    if s.h > 0:
        ks = np.arange(s.h, N, s.h)
        out[:, ks] = np.random.default_rng(s.seed).uniform(0.0, 1.0, size=(s.m, ks.size))
    return out


def _seek_fractions(s: SeekSettings, N: int) -> np.ndarray | None:
    return seek_candidates(s, N) if s.m else None


# ---------------------------------------------------------------------------- identification modes
#: ``[method] identification``: what theta is fitted to (:class:`toolbox.parts.vpm.EstimatorBlock`).  ``level``:
#: y = theta phi, the paper's (10); ``differenced``: delta y = theta delta phi, the same scalar step on differences;
#: ``bias``: y = theta phi + c . z with offset terms z, a vector least squares the kind supplies as a :class:`BiasFit`.
IDENTIFICATIONS = ("level", "differenced", "bias")
#: One line on each identification mode (``python -m toolbox list``).
IDENTIFICATION_DOCS = {
    "level": "y = theta phi, the paper's (10)",
    "differenced": "delta y = theta delta phi: an offset on y or u drops out",
    "bias": "y = theta phi + c . z, offset terms fitted beside theta",
}


@dataclass(frozen=True)
class BiasFit:
    """How an estimator kind runs ``identification = "bias"``: y = theta phi + c . z, theta in the bounds.

    The regressor ``z = [phi, z_1, ...]`` (n entries) is built by the estimator block; the fit owns the estimate's
    memory and its update (:attr:`toolbox.core.registry.EstimatorKind.bias_fit` names it).

    Parameters
    ----------
    state_layout : callable
        ``state_layout(settings, n) -> ((name, size, initial), ...)``: the fit's memory besides theta(k-1) and
        c(k-1), for n unknowns; ``initial`` a number or an array of ``size`` entries.
    step : callable
        ``step(settings, y, z, theta_prev, coef_prev, lo, hi, state) -> (theta, coef, state')`` on CasADi SX (the
        kind's ``continuous`` settings are symbols); ``coef`` holds the n - 1 offset coefficients.
    structure : callable
        ``structure(settings) -> tuple``: the settings that are constants of the graph (part of the loop's key).
    """

    state_layout: Callable[[Any, int], tuple] = field(repr=False)
    step: Callable[..., tuple] = field(repr=False)
    structure: Callable[[Any], tuple] = field(default=lambda settings: (), repr=False)


def identifications(kind: str) -> tuple[str, ...]:
    """The identification modes estimator ``kind`` declares (:data:`IDENTIFICATIONS`; a kind that does not declare
    runs ``level`` only)."""
    return tuple(estimator_kind(kind).identifications)


def check_identification(kind: str, identification: str, where: str = "method.identification") -> None:
    """Refuse an identification mode that is unknown or that estimator ``kind`` does not declare.

    Raises
    ------
    ModelError
        Naming the mode, the estimator and the registered estimators that can run it.
    """
    if identification not in IDENTIFICATIONS:
        raise ModelError(f"{where} = {identification!r}: expected one of {', '.join(IDENTIFICATIONS)}")
    ek = estimator_kind(kind)
    if identification not in ek.identifications:
        able = [n for n in estimator_names() if identification in estimator_kind(n).identifications]
        raise ModelError(f"estimator {kind!r} cannot run identification = {identification!r}; the ones that can: "
                         f"{', '.join(able) or 'none registered'}")
    if identification == "bias" and ek.bias_fit is None:
        raise ModelError(f"estimator {kind!r} declares identification = 'bias' without a bias_fit (a BiasFit: how "
                         "it fits theta and the offset terms together)")


def _rls_bias_state(r: RLSSettings, n: int) -> tuple:
    return (("cov", n * n, (float(r.p0) * np.eye(n)).ravel()),)


def _rls_bias_step(r, y, z, theta_prev, coef_prev, lo, hi, state):
    """``identification = "bias"`` by recursive least squares with the forgetting of ``[estimator.rls]`` on
    y = theta phi + c . z, theta projected into the bounds after each update (the covariance capped at p_max, as
    the scalar RLS).  Identifiable where phi and the terms are not collinear over the memory 1 / (1 - lambda): a
    reference that moves (and reverses, for the Coulomb term)."""
    n = z.numel()
    P = ca.reshape(state["cov"], n, n)
    w = ca.vertcat(theta_prev, coef_prev)
    lam = r.forgetting   # a parameter, not a constant: a sweep over it shares the structure
    Pz = ca.mtimes(P, z)
    den = lam + ca.dot(z, Pz)
    K = Pz / den
    w_new = w + K * (y - ca.dot(w, z))
    theta = ca.fmin(ca.fmax(w_new[0], lo), hi)
    P_new = (P - ca.mtimes(K, Pz.T)) / lam
    P_new = 0.5 * (P_new + P_new.T)   # symmetric to rounding
    P_new = ca.fmin(P_new, r.p_max)
    return theta, w_new[1:], {"cov": ca.reshape(P_new, n * n, 1)}


def _qp_bias_state(q: QPSettings, n: int) -> tuple:
    return (("normal", n * n, 0.0), ("rhs", n, 0.0))


def _qp_bias_step(q, y, z, theta_prev, coef_prev, lo, hi, state):
    """``identification = "bias"`` by the QP: the exponentially weighted least squares of y = theta phi + c . z with
    a memory of ``window`` samples (lambda = 1 - 1 / window), plus rho (theta - theta(k-1))^2, with theta in the
    bounds, solved exactly every sample from the weighted normal equations (the states): minimising over c for
    each theta leaves a convex quadratic in theta, so the bounded optimum is the unconstrained theta clipped, and
    c solves the reduced system.  A ridge of 1e-9 of the normal matrix's mean diagonal keeps it invertible while
    the memory fills.  (A sliding window of explicit samples needs a state per sample: with 4 parameters it is
    ill-conditioned below some hundred samples, 18 % at a bound at 25.)"""
    n = z.numel()
    lam = 1.0 - 1.0 / q.window
    S = lam * ca.reshape(state["normal"], n, n) + ca.mtimes(z, z.T)
    b = lam * state["rhs"] + z * y
    e0 = ca.DM.zeros(n, 1)
    e0[0] = 1.0
    A = S + q.rho * ca.mtimes(e0, e0.T) + (1e-9 * ca.trace(S) / n + 1e-300) * ca.DM.eye(n)
    rhs = b + q.rho * theta_prev * e0
    theta = ca.fmin(ca.fmax(ca.solve(A, rhs)[0], lo), hi)
    rest = ca.solve(A[1:, 1:], rhs[1:] - A[1:, 0] * theta)
    return theta, rest, {"normal": ca.reshape(S, n * n, 1), "rhs": b}


#: The bias-mode fits of the built-in least-squares estimators.
RLS_BIAS = BiasFit(_rls_bias_state, _rls_bias_step)
#: The bias-mode fit of the ``qp`` estimator (:data:`RLS_BIAS` is the ``rls`` one).
QP_BIAS = BiasFit(_qp_bias_state, _qp_bias_step, structure=lambda q: (q.window,))  # lambda: a graph constant

#: The scalar step runs on any (y, phi) pair, so every built-in kind runs the differenced regression too.
_SCALAR = ("level", "differenced")

for _kind in (
    EstimatorKind("seek", _seek_step, SeekSettings, continuous=("kappa", "delta", "xi_max"),
                  candidates=_seek_fractions, diagnostics=("delta_stop", "xi_stop"),
                  structural=("n_max", "m", "update"),
                  summary="Algorithm 1: the multi-step seek with (18)-(20)", identifications=_SCALAR),
    EstimatorKind("closed_form", _closed_form_step, summary="clip(y / phi, lo, hi), held while |phi| < guard",
                  identifications=_SCALAR),
    # rho enters the closed-form solution smoothly (no active set while the bounds do not bind): designable
    EstimatorKind("qp", _qp_step, QPSettings, state_layout=_qp_state, continuous=("rho",),
                  summary="the windowed, weighted least-squares QP in the bounds, solved exactly",
                  identifications=(*_SCALAR, "bias"), bias_fit=QP_BIAS, designable=("rho",)),
    EstimatorKind("rls", _rls_step, RLSSettings, state_layout=lambda r: (("P", 1, r.p0),),
                  continuous=("forgetting", "p_max"), summary="recursive least squares with forgetting, projected",
                  identifications=(*_SCALAR, "bias"), bias_fit=RLS_BIAS),
):
    register_estimator(_kind)




def __getattr__(name: str):
    if name == "ESTIMATORS":  # every registered estimator, plugins included
        return estimator_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def run_numpy(kind: str, settings: EstimatorSettings, y: np.ndarray, phi: np.ndarray, bounds: Bounds,
              guard: float, theta0: float = 1.0) -> dict[str, np.ndarray]:
    """The estimator over a recorded (y, phi) trajectory, one numpy call per sample (open loop).

    Returns ``theta_hat`` and the per-sample diagnostics: ``steps`` (evaluations of J; 0 where the
    guard holds theta) and, for the seek, ``delta_stop`` (1 where ``|eps_j|`` < delta ended the seek)
    and ``xi_stop`` (1 where the increment bound ``|xi|`` <= xi_max ended it).  Replaying a closed-loop
    run's (y_meas, phi) gives that run's theta_hat exactly (the operations are the loop's)."""
    N = len(y)
    ek = estimator_kind(kind)
    sub = settings.of(kind)
    state: dict[str, Any] = {name: (np.full(n, float(v)) if n > 1 else float(v))
                             for name, n, v in state_layout(kind, settings)}
    fr = ek.candidates(sub, N) if ek.candidates is not None else None
    cand = fr if fr is not None else np.zeros((0, N))
    lo, hi = float(bounds.lo), float(bounds.hi)
    theta = np.empty(N)
    diags: dict[str, np.ndarray] = {}
    prev = float(np.clip(theta0, lo, hi))
    for k in range(N):
        cs = [lo + f * (hi - lo) for f in cand[:, k]]
        th, state, diag = estimator_step(NUMPY, kind, settings, float(y[k]), float(phi[k]), prev, lo, hi, guard,
                                         state, cs)
        theta[k] = th
        for name, v in diag.items():
            diags.setdefault(name, np.empty(N))[k] = v
        prev = th
    return {"theta_hat": theta, **diags}
