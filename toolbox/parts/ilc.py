"""Iterative learning control (ILC): the baseline the paper names but does not show (Sections I and V).

ILC learns a feedforward input u_ilc over trials of the same closed loop.  The input is added at
the plant input (u = u_fb + u_ff + u_ilc), so the loop seen from it is the process sensitivity

    T(z) = P / (1 + P C)       (model P, the scenario's controller C),

and with e_j the measured error of trial j the update is

    u_{j+1} = Q[ u_j + L[e_j] ]                                            (Bristow et al. 2006)

with a zero-phase Q (forward-backward filtering of a chosen filter, so Q(w) = ``|Q_f(e^jw)|^2``) and a
learning operator L, applied offline to the whole recorded trial (non-causal is allowed):

``inverse``
    L = gamma T^-1 = gamma (P^-1 + C), with P^-1 realised with its preview (the exact inverse, or
    the scenario's approximate inverse ``[method] inverse`` where P has unstable zeros).  With the
    exact model, Q = 1 and gamma = 1 it converges in one trial.
``ptype``
    L = gamma z^m: the error m samples ahead.  A one-step shift cannot meet the condition on the
    paper's loop (T lags about 109 degrees at 5 rad/s); a lead of m = 50 samples can (gamma = 4,
    Q a 2nd-order Butterworth at 10 Hz: sup = 0.988).

At the end of a trial the last p (preview) samples of L[e] would need errors past the trial: they
are set to zero, so the learned input never grows there (without it the model-inverse ILC with a
Q filter diverged at the last sample, by 10x per trial, measured).

``bf``
    ILC with basis functions (only with the ``bf`` feedforward: ``bf+ilc:bf``, ``bf+dob+ilc:bf``): the
    parameters theta_ff of u_ff = Psi(r) theta_ff (:mod:`toolbox.parts.basis`) are learned instead of a signal,

        theta_{j+1} = theta_j + gamma L_j e_j,   L_j = (A_j + W_d)^-1 Psi_j^T J^T W_e,
        A_j = Psi_j^T J^T W_e J Psi_j,

    the norm-optimal update of van de Wijdeven and Bosgra (2010), with gamma = 1 by default.  It
    minimises ``||e_{j+1}||^2_We`` + ``||theta_{j+1} - theta_j||^2_Wd`` on the model and puts no penalty on the
    size of theta (that would add a term W_th theta to the numerator and bias the fixed point).  J is the
    loop from the feedforward u_ff to y on the model (theta = 1): P S for a one-degree-of-freedom
    controller, the two-degree-of-freedom controller's loop for cascade and two_dof, and with ``+dob``
    the loop that includes the DOB.  J Psi is computed by running each basis column through that loop
    (python-control ``forced_response`` of the interconnected blocks): the N x N lifted J is never
    formed (:mod:`toolbox.run.basis_ilc` holds the operators).  W_e = ``weight_e`` I; W_d =
    ``weight_dtheta`` diag(A_j), so the weight is relative to each parameter's own information and
    means the same on any plant scale.  Psi_j is the basis of trial j's reference: on a non-repetitive
    task the parameters carry over and only L_j is rebuilt.  Before the first trial each L_j's rate
    rho(I - gamma (A + W_d)^-1 B_theta), B_theta = Psi^T J^T W_e J_theta Psi with J_theta the loop on
    the plant theta P, is checked for every frozen theta of ``[method] bounds`` (the model alone
    without bounds); at theta = 1 and gamma = 1 it is rho((A + W_d)^-1 W_d).  A basis whose
    equilibrated A, D A D with D = diag(A)^-1/2 (the condition number that units and scaling of the
    terms do not change), has a condition number above ``max_condition`` is refused with
    :class:`BasisConditionError`.  ``q_filter``, ``u_max`` and the signal weights do not apply.
``norm_optimal``
    u_{j+1} = argmin w_e ``||e_{j+1}||^2`` + s^2 (w_du ``||u_{j+1} - u_j||^2`` + w_u ``||u_{j+1}||^2``),
    s = ``||T_lift||_2``,
    s.t. ``|u|`` <= u_max, with e_{j+1} = e_j - T_lift (u_{j+1} - u_j) on the lifted (Toeplitz) system:
    a QP (:class:`NormOptimalUpdate`): its Hessian factored once per trial length, each trial two triangular
    solves, or with ``u_max`` an exact active-set solve warm-started from the last trial (OSQP where that does
    not settle); the cvxpy problem as written is kept as ``backend="cvxpy"`` to check it against.

Before running, the sufficient condition for monotonic convergence in the 2-norm,
``sup_w |Q (1 - L T)| < 1``, is evaluated with python-control on a frequency grid; when it fails
a :class:`ILCConvergenceWarning` is issued (or :class:`ILCConvergenceError` raised, with
``on_violation = "error"``).  During the trials a growth of ``||e_j||`` beyond ``divergence_factor``
times its first value stops the run and reports ``diverged``.

Every trial runs through the rolled CasADi loop (:func:`toolbox.run.simulate.simulate`); trials may
change theta, the reference or the plant through per-trial scenario values.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np
import scipy.linalg
import scipy.signal

from ..core import memory
from ..core.filters import FilterSpec
from ..core.schema import check_int, check_number, check_string, check_table
from ..core.sections import Section, key_rows, register_section
from ..errors import ModelError, ScenarioTypeError, SimulationError, ToolboxError
from .nlp_settings import NLP_CORRECTIONS, NLP_FIRST, NLPSettings  # noqa: F401  (the [ilc] table holds [ilc.nlp])

__all__ = ["ILC_LAWS", "ILCSettings", "ILCConvergenceWarning", "ILCConvergenceError", "BasisConditionError",
           "ILCResult", "NormOptimalUpdate", "process_sensitivity", "learning_operator", "convergence_bound",
           "signal_update", "NORM_OPTIMAL_BACKENDS"]

#: The ILC laws (``[ilc] law``, ``ilc:LAW``; module docstring).
ILC_LAWS = ("inverse", "ptype", "norm_optimal", "bf", "nlp")
#: Laws that learn the parameters of a feedforward kind rather than an input signal: law -> the kind.
PARAMETER_LAWS = {"bf": "bf"}
#: What ``[ilc] on_violation`` does when the convergence condition fails.
ON_VIOLATION = ("warn", "error", "ignore")


class ILCConvergenceWarning(UserWarning):
    """The sufficient monotonic-convergence condition sup ``|Q (1 - L T)|`` < 1 fails."""


class ILCConvergenceError(ToolboxError, ValueError):
    """As :class:`ILCConvergenceWarning`, with ``on_violation = "error"``."""


class BasisConditionError(ModelError):
    """ILC with basis functions: Psi^T J^T W_e J Psi is too ill-conditioned to learn all the terms."""


@dataclass(frozen=True)
class ILCSettings:
    """The ``[ilc]`` table (defaults: the paper's loop meets the condition with them)."""

    law: str = "inverse"
    trials: int = 10
    gamma: float | None = None      # learning gain; None: 4 for ptype, 1 for inverse
    lead: int = 50                  # P-type lead m in samples (0.2 s at Ts = 4 ms)
    q_filter: FilterSpec | None = FilterSpec("butterworth", order=2, cutoff_hz=10.0)   # None: Q = 1
    on_violation: str = "warn"
    divergence_factor: float = 10.0
    weight_e: float = 1.0           # norm-optimal weights (input weights relative to ||T_lift||^2)
    weight_du: float = 1e-3
    weight_u: float = 0.0
    u_max: float | None = None
    max_samples: int = 1500         # the lifted QP is N x N
    weight_dtheta: float = 0.0      # bf: W_d relative to diag(Psi^T J^T W_e J Psi)
    max_condition: float = 1e8      # bf: refuse a basis whose equilibrated A is worse conditioned
    nlp: NLPSettings = NLPSettings()   # [ilc.nlp]: the law nlp

    def __post_init__(self) -> None:
        check_string(self.law, "ilc.law", ILC_LAWS)
        check_string(self.on_violation, "ilc.on_violation", ON_VIOLATION)
        for name, minimum in (("trials", 1), ("lead", 0), ("max_samples", 1)):
            check_int(getattr(self, name), f"ilc.{name}", minimum=minimum)
        for name in ("gamma", "divergence_factor", "weight_e", "weight_du", "weight_u", "weight_dtheta"):
            if not (name == "gamma" and self.gamma is None):
                check_number(getattr(self, name), f"ilc.{name}", nonnegative=True)
        if self.u_max is not None:
            check_number(self.u_max, "ilc.u_max", positive=True)
        check_number(self.max_condition, "ilc.max_condition", positive=True)
        if self.law == "bf" and self.weight_e == 0:
            raise ScenarioTypeError("ilc.weight_e = 0 with law 'bf': the update would learn from no error; expected "
                                    "a number > 0")

    @property
    def gain(self) -> float:
        """gamma, or the law's default (P-type: 4, which meets the condition on the paper's loop with a
        lead of 50 samples and the default Q, sup = 0.988; inverse and bf: 1, the one-trial inverse and the
        full norm-optimal step)."""
        if self.gamma is not None:
            return float(self.gamma)
        return 4.0 if self.law == "ptype" else 1.0

    @classmethod
    def from_table(cls, table: Any) -> ILCSettings:
        vals = dict(check_table(table, "ilc", tuple(cls.__dataclass_fields__)))
        if "q_filter" in vals:
            q = vals["q_filter"]
            vals["q_filter"] = None if q == "none" else FilterSpec.from_table(q, "ilc.q_filter")
        if "nlp" in vals:
            vals["nlp"] = NLPSettings.from_table(vals["nlp"])
        return cls(**vals)

    def to_table(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            if k == "q_filter":
                out[k] = "none" if v is None else v.to_table()
            elif k == "nlp":
                if v != NLPSettings():   # written where set (older files keep their hashes)
                    out[k] = v.to_table()
            elif v is not None:
                out[k] = v
        return out


# ---------------------------------------------------------------------------- operators
def process_sensitivity(scenario, theta: float = 1.0) -> control.TransferFunction:
    """T = theta P / (1 + theta P C): from the ILC input (at the plant input) to y, on the model."""
    P = theta * scenario.model_tf
    return control.feedback(P, scenario.controller_tf)


def lfilter_tf(tf: control.TransferFunction, x: np.ndarray) -> np.ndarray:
    """Filter ``x`` through a proper discrete ``tf`` from rest (scipy.signal.lfilter)."""
    num, den = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
    num = np.concatenate([np.zeros(den.size - num.size), num])
    return scipy.signal.lfilter(num, den, x)


def _advance(x: np.ndarray, m: int) -> np.ndarray:
    """x(k + m), zero past the end of the trial."""
    if m == 0:
        return x.copy()
    out = np.zeros_like(x)
    out[:-m] = x[m:]
    return out


def _q_filter(settings: ILCSettings, Ts: float):
    if settings.q_filter is None:
        return None
    tf = settings.q_filter.tf(Ts, "ilc.q_filter")
    num, den = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
    return np.concatenate([np.zeros(den.size - num.size), num]), den


def apply_q(settings: ILCSettings, Ts: float, x: np.ndarray) -> np.ndarray:
    """The zero-phase Q: forward then backward filtering, both from rest, the trial padded with zeros.

    On the trial this is H^T H (H the lower-triangular Toeplitz matrix of the filter's impulse
    response on the padded trial), a symmetric operator of norm <= sup ``|Q_f|^2`` = 1, whose
    frequency response is ``|Q_f(e^jw)|^2``.  scipy.signal.filtfilt is not used: its odd-reflection
    padding and steady-state initial conditions turn the learned start-up spike of an inverse
    (u_ff(0) ~ 700 here) into a low-frequency bump, and the trials diverged with it (measured).
    """
    q = _q_filter(settings, Ts)
    if q is None:
        return x.copy()
    b, a = q
    # pad until the filter's impulse response has decayed to 1e-12 of its peak
    poles = np.roots(a) if a.size > 1 else np.zeros(0)
    rmax = float(np.max(np.abs(poles))) if poles.size else 0.0
    pad = int(np.ceil(np.log(1e-12) / np.log(rmax))) + b.size if rmax > 0 else b.size
    xp = np.concatenate([x, np.zeros(pad)])
    y = scipy.signal.lfilter(b, a, xp)
    return scipy.signal.lfilter(b, a, y[::-1])[::-1][: x.size]


def learning_operator(scenario, settings: ILCSettings):
    """L as a function e -> L[e] over a whole trial, and its frequency response L(w) (for the condition)."""
    from ..core.signals import reference_signal
    from .feedforward import approximate_inverse

    Ts = scenario.Ts
    if settings.law == "ptype":
        g, m = settings.gain, settings.lead
        return (lambda e: g * _advance(e, m)), (lambda w: g * np.exp(1j * w * Ts * m))
    if settings.law == "inverse":
        cfg = scenario.method
        ref = (reference_signal(scenario.reference, scenario.N, cfg.fir.preview, Ts)
               if cfg.inverse == "fir" and cfg.fir.u_max is not None else None)
        G, p = approximate_inverse(scenario.model_tf, cfg.inverse, cfg.zero_radius, "model", cfg.fir, ref)
        C = scenario.controller_tf
        g = settings.gain

        def L(e):
            out = g * (lfilter_tf(G, _advance(e, p)) + lfilter_tf(C, e))
            # the last p samples would need errors beyond the trial (their input reaches y only after it):
            # nothing to learn there, and the zeros assumed past the end would make P^-1 ring
            if p:
                out[-p:] = 0.0
            return out

        def Lw(w):
            z = np.exp(1j * w * Ts)
            return g * (np.asarray(G(z)).ravel() * z ** p + np.asarray(C(z)).ravel())
        return L, Lw
    raise ModelError(f"ilc.law {settings.law!r} has no learning filter (norm_optimal solves a QP)")


def convergence_bound(scenario, settings: ILCSettings, n: int = 3000) -> dict[str, Any]:
    """sup_w ``|Q(w) (1 - L(w) T(w))|`` on a log grid to Nyquist (python-control frequency responses).

    For ``norm_optimal`` (and ``nlp``) the update is monotone on the model by construction (its cost includes
    ``||e_{j+1}||^2`` and the previous input is feasible), so the bound is reported as 0.
    T is P/(1 + P C), the loop without the DOB: for ``FF+dob+ilc`` the DOB reshapes T below Q_d's
    bandwidth and this bound is that of the loop without it (not re-derived for the DOB).
    """
    if settings.law in ("norm_optimal", "nlp"):
        return {"sup": 0.0, "w_at_sup": float("nan"), "holds": True}
    Ts = scenario.Ts
    w = np.logspace(-3, np.log10(np.pi / Ts), n)
    z = np.exp(1j * w * Ts)
    T = np.asarray(process_sensitivity(scenario)(z)).ravel()
    q = _q_filter(settings, Ts)
    Q = np.ones_like(w) if q is None else np.abs(scipy.signal.freqz(q[0], q[1], worN=w * Ts)[1]) ** 2
    val = Q * np.abs(1.0 - learning_operator(scenario, settings)[1](w) * T)
    i = int(np.argmax(val))
    return {"sup": float(val[i]), "w_at_sup": float(w[i]), "holds": bool(val[i] < 1.0)}


def signal_update(scenario, settings: ILCSettings, e: np.ndarray, u: np.ndarray,
                  solver: NormOptimalUpdate | None = None) -> np.ndarray:
    """The next trial's learned input of a signal law from the last trial's error ``e`` and input ``u`` (the
    module docstring's update): ``norm_optimal`` by ``solver`` (a :class:`NormOptimalUpdate` of the trial's
    length), the others Q[u + L[e]].  One function for :func:`toolbox.run.trials.run_trials` and
    :func:`toolbox.learn`, so that a trial learned from a log is the trial learned in the simulation."""
    if settings.law == "norm_optimal":
        if solver is None:
            raise ModelError("ilc: the norm_optimal update needs its NormOptimalUpdate (the lifted QP)")
        return solver(e, u)
    return apply_q(settings, scenario.Ts, u + learning_operator(scenario, settings)[0](e))


#: The lifted norm-optimal QP's solvers (:class:`NormOptimalUpdate`): ``direct`` (the default: the cost's
#: Hessian factored once; OSQP called directly where ``u_max`` bounds u) and ``cvxpy`` (the problem as written,
#: solved by cvxpy with OSQP: the reference the direct solver is checked against).
NORM_OPTIMAL_BACKENDS = ("direct", "cvxpy")
#: OSQP's tolerances for the bounded lifted QP where the active-set solve does not settle (its fallback).
NORM_OPTIMAL_EPS = 1e-10
#: Pivoting steps of the bounded lifted QP's exact active-set solve before OSQP takes over.
BOX_QP_ITERATIONS = 50


class NormOptimalUpdate:
    """The lifted norm-optimal update (law ``norm_optimal``), built once per trial length;
    :func:`toolbox.run.trials.run_trials` and :func:`toolbox.learn` call it after each trial.

    With T the lifted (lower-triangular Toeplitz) process sensitivity and s = ``||T||_2^2``, the cost of the module
    docstring is u^T H u - 2 g^T u + const with

        H = w_e T^T T + s (w_du + w_u) I,     g = w_e T^T (e_j + T u_j) + s w_du u_j,

    so without ``u_max`` the update is u_{j+1} = H^-1 g: H (symmetric positive definite when w_du + w_u > 0, or
    when T is invertible) is Cholesky-factored once and each trial is two triangular solves.  With ``u_max`` it
    is the box-constrained QP min u^T H u - 2 g^T u, ``|u|`` <= u_max, solved exactly by block principal pivoting
    from the last trial's active set (a Cholesky of the free block a step), with OSQP (set up once, P = 2 H,
    A = I, only q updated) where that does not settle.

    Parameters
    ----------
    scenario : Scenario
        Its process sensitivity T (:func:`process_sensitivity`) is lifted into an N x N Toeplitz matrix.
    settings : ILCSettings
        The weights and ``u_max``; ``max_samples`` bounds N.
    N : int
        Samples of a trial.
    backend : {"direct", "cvxpy"}
        :data:`NORM_OPTIMAL_BACKENDS`.

    Raises
    ------
    ModelError
        N exceeds ``settings.max_samples``; a singular H (w_du = w_u = 0 with a strictly proper T).

    Notes
    -----
    Called with the last trial's error and input, ``(e, u)``, it returns the next trial's input.
    """

    def __init__(self, scenario, settings: ILCSettings, N: int, backend: str = "direct"):
        check_string(backend, "norm_optimal backend", NORM_OPTIMAL_BACKENDS)
        if N > settings.max_samples:
            raise ModelError(f"ilc: norm_optimal lifts the trial into an N x N problem; N = {N} exceeds "
                             f"ilc.max_samples = {settings.max_samples} (shorten the trial or raise it)")
        need, detail = memory.lifted_bytes(N, backend, settings.u_max is not None)
        memory.check(need, f"ilc: the lifted norm-optimal problem of N = {N} samples", detail)
        # the unit-pulse response (python-control's discrete impulse_response scales the pulse by 1/dt)
        pulse = np.zeros(N)
        pulse[0] = 1.0
        h = lfilter_tf(process_sensitivity(scenario), pulse)
        self.T = scipy.linalg.toeplitz(h, np.zeros(N))
        # input weights are relative to ||T||^2, so that they mean the same on any plant scale
        scale = float(np.linalg.norm(self.T, 2)) ** 2
        s = settings
        self.backend, self.u_max = backend, s.u_max
        self.w_e, self.w_du, self.w_u = float(s.weight_e), float(s.weight_du) * scale, float(s.weight_u) * scale
        if backend == "cvxpy":
            self._build_cvxpy(N)
            return
        H = self.w_e * (self.T.T @ self.T)
        H[np.diag_indices(N)] += self.w_du + self.w_u
        if self.u_max is None:
            try:
                self._chol = scipy.linalg.cho_factor(H, check_finite=False)
            except np.linalg.LinAlgError:
                raise ModelError("ilc: norm_optimal's Hessian w_e T^T T + s (w_du + w_u) I is singular (T is "
                                 "strictly proper); expected weight_du or weight_u > 0") from None
            return
        self._H = H
        self._active = np.zeros(N)          # the last trial's active set: the warm start of the next
        self._osqp = None                   # the fallback, set up on first need

    def _build_cvxpy(self, N: int) -> None:
        import cvxpy as cp

        self.u = cp.Variable(N)
        self.e_prev, self.u_prev = cp.Parameter(N), cp.Parameter(N)
        e_next = self.e_prev - self.T @ (self.u - self.u_prev)
        cost = self.w_e * cp.sum_squares(e_next) + self.w_du * cp.sum_squares(self.u - self.u_prev)
        if self.w_u:
            cost += self.w_u * cp.sum_squares(self.u)
        cons = [cp.abs(self.u) <= self.u_max] if self.u_max is not None else []
        self.problem = cp.Problem(cp.Minimize(cost), cons)

    def __call__(self, e: np.ndarray, u: np.ndarray) -> np.ndarray:
        e, u = np.asarray(e, float), np.asarray(u, float)
        if self.backend == "cvxpy":
            import cvxpy as cp

            self.e_prev.value, self.u_prev.value = e, u
            self.problem.solve(solver=cp.OSQP, eps_abs=1e-9, eps_rel=1e-9, max_iter=200_000, warm_start=True)
            if self.u.value is None:
                raise SimulationError(f"ilc: the norm-optimal QP failed ({self.problem.status})")
            return np.asarray(self.u.value)
        g = self.w_e * (self.T.T @ (e + self.T @ u)) + self.w_du * u
        if self.u_max is None:
            return scipy.linalg.cho_solve(self._chol, g, check_finite=False)
        x = self._box_qp(g)
        return x if x is not None else self._osqp_solve(g)

    def _box_qp(self, g: np.ndarray) -> np.ndarray | None:
        """min x^T H x - 2 g^T x, ``|x|`` <= u_max, by block principal pivoting (Judice & Pires 1994) from the last
        trial's active set: on a guess of the samples at a bound, the free ones solve H_ff x_f = g_f - H_fa x_a
        exactly (Cholesky); free ones past a bound join it, bound ones whose multiplier has the wrong sign leave
        it, until the KKT conditions hold.  None when it does not settle in :data:`BOX_QP_ITERATIONS` (then OSQP
        solves it)."""
        H, b = self._H, float(self.u_max)
        at = self._active.copy()
        for _ in range(BOX_QP_ITERATIONS):
            free = at == 0.0
            x = at * b
            if free.any():
                try:
                    c = scipy.linalg.cho_factor(H[np.ix_(free, free)], check_finite=False)
                except np.linalg.LinAlgError:
                    return None
                x[free] = scipy.linalg.cho_solve(c, g[free] - H[np.ix_(free, ~free)] @ x[~free], check_finite=False)
            out = free & (np.abs(x) > b)
            lam = -2.0 * (H @ x - g) * at              # the multipliers of the active bounds (>= 0 at the optimum)
            back = ~free & (lam < 0.0)
            if not out.any() and not back.any():
                self._active = at
                return x
            at[out] = np.sign(x[out])
            at[back] = 0.0
        return None

    def _osqp_solve(self, g: np.ndarray) -> np.ndarray:
        """The bounded QP by OSQP (set up once: P = 2 H, A = I; only q changes), to :data:`NORM_OPTIMAL_EPS`."""
        import osqp
        import scipy.sparse as sps

        N, b = g.size, float(self.u_max)
        if self._osqp is None:
            self._osqp = osqp.OSQP()
            self._osqp.setup(P=sps.csc_matrix(np.triu(2.0 * self._H)), q=-2.0 * g, A=sps.identity(N, format="csc"),
                             l=np.full(N, -b), u=np.full(N, b), eps_abs=NORM_OPTIMAL_EPS, eps_rel=NORM_OPTIMAL_EPS,
                             max_iter=200_000, polish=False, warm_starting=True, verbose=False)
        else:
            self._osqp.update(q=-2.0 * g)
        res = self._osqp.solve()
        if res.info.status_val not in (1, 2):   # solved, solved inaccurate
            raise SimulationError(f"ilc: the norm-optimal QP failed (OSQP: {res.info.status})")
        x = np.clip(np.asarray(res.x, float), -b, b)
        self._active = np.where(x >= b * (1 - 1e-9), 1.0, np.where(x <= -b * (1 - 1e-9), -1.0, 0.0))
        return x

@dataclass(frozen=True)
class ILCResult:
    """The trials of one ILC run: per-trial metrics and results, the condition, divergence."""

    method: str
    trials: list = field(repr=False)          # Result per trial
    metrics: list                             # per-trial metrics dicts
    bound: dict
    diverged: bool
    u_ilc: np.ndarray = field(repr=False)     # the last learned input (zeros for law bf: it learns theta_ff)
    theta_ff: np.ndarray | None = field(default=None, repr=False)   # law bf: theta_ff of each trial, and the next

    @property
    def rms_e(self) -> np.ndarray:
        return np.array([m["rms_e"] for m in self.metrics])

    @property
    def last(self):
        return self.trials[-1]


# ---------------------------------------------------------------------------- the [ilc] table
#: One line per key of ``[ilc]`` (the schema reference).
ILC_KEY_DOCS: dict[str, str] = {
    "law": f"the learning law: {', '.join(ILC_LAWS)} (or the law of FF+ilc:LAW)", "trials": "trials, >= 1",
    "gamma": "learning gain; none: 4 for ptype, 1 for inverse and bf",
    "lead": "P-type lead m in samples", "q_filter": "Q of the learning update: a filter table, or 'none'",
    "on_violation": f"when the convergence condition fails: {', '.join(ON_VIOLATION)}",
    "divergence_factor": "stop when RMS e grows by this factor over the first trial's",
    "weight_e": "norm-optimal and bf: weight on the error", "weight_du": "norm-optimal: weight on the change of u",
    "weight_u": "norm-optimal: weight on u", "u_max": "norm-optimal: |u| <= u_max, > 0",
    "max_samples": "norm-optimal: the lifted QP is N x N; N above this is refused",
    "weight_dtheta": "bf: W_d relative to diag(Psi^T J^T W_e J Psi)",
    "max_condition": "bf: refuse a basis whose equilibrated A is worse conditioned",
    "nlp": "nlp: the sub-table [ilc.nlp] (its keys below)",
}
#: The ILC laws (``[ilc] law``, or ``FF+ilc:LAW``): one line each and the keys of ``[ilc]`` each reads besides
#: ``law``, ``trials``, ``on_violation`` and ``divergence_factor``, which every law reads.
LAWS: dict[str, tuple[str, tuple[str, ...]]] = {
    "inverse": ("u_{j+1} = Q[u_j + gamma z^-d P^-1 e_j]: the model-inverse law", ("gamma", "q_filter")),
    "ptype": ("u_{j+1} = Q[u_j + gamma e_j(k + lead)]: P-type with lead", ("gamma", "lead", "q_filter")),
    "norm_optimal": ("the lifted N x N norm-optimal QP (Cholesky once; an exact active set with u_max), "
                     "optionally |u| <= u_max",
                     ("weight_e", "weight_du", "weight_u", "u_max", "max_samples")),
    "bf": ("the basis-function feedforward's theta_ff learned by a norm-optimal step (toolbox.run.basis_ilc)",
           ("gamma", "weight_e", "weight_dtheta", "max_condition")),
    "nlp": ("norm-optimal ILC on the nominal (nonlinear) model as a CasADi NLP, a model correction and the "
            "actuator's limit (toolbox.run.nlp_ilc); its settings in [ilc.nlp]", ("nlp",)),
}
assert tuple(LAWS) == ILC_LAWS   # one list of laws


def _law_rows() -> dict:
    rows = {r.name: r for r in key_rows(ILCSettings, docs=ILC_KEY_DOCS)}
    rows["nlp"] = [dataclasses.replace(r, name=f"nlp.{r.name}") for r in key_rows(NLPSettings)]
    common = ("law", "trials", "on_violation", "divergence_factor")
    return {f'[ilc] law = "{law}"': (summary, [r for k in (*common, *keys) for r in
                                               (rows[k] if isinstance(rows[k], list) else [rows[k]])])
            for law, (summary, keys) in LAWS.items()}


register_section(Section(
    "ilc", lambda t, ctx: ILCSettings.from_table({} if t is None else t),
    lambda s, wctx: None if s == ILCSettings() else s.to_table(), "iterative learning control over trials; "
    "the law chooses which keys apply", order=80, keys=lambda: key_rows(ILCSettings, docs=ILC_KEY_DOCS),
    kinds=_law_rows))
