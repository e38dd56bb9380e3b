"""ILC over trials (:mod:`toolbox.parts.ilc` holds the laws): run an ILC method, ``ilc:LAW`` or ``FF[...]+ilc[:LAW]``,
trial after trial, each one run of the loop with the learned input u_ilc (:func:`toolbox.run.single.simulate_single`).

``simulate(scenario, "fixed+ilc")`` (:mod:`toolbox.run.simulate`, above this module) hands an ILC method here;
a trial is a single-run method, run by :mod:`toolbox.run.single` below both.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..assembly.assemble import bf_theta, reference_basis
from ..assembly.methods import ILC, Method, parse_method
from ..assembly.validate import load_scenario
from ..core import progress as progress_module
from ..core.signals import reference_signal
from ..errors import ModelError
from ..parts.ilc import (
    PARAMETER_LAWS,
    ILCConvergenceError,
    ILCConvergenceWarning,
    ILCResult,
    ILCSettings,
    NormOptimalUpdate,
    convergence_bound,
    signal_update,
)
from .basis_ilc import basis_convergence, basis_learning
from .nlp_ilc import NLPUpdate
from .single import simulate_single

__all__ = ["PROGRESS_AFTER_S", "convergence_violation", "run_trials"]

#: Trials that have run this long show their progress on stderr (``run_trials(progress=None)``): the toolbox's one
#: threshold, :data:`toolbox.core.progress.SHOW_AFTER_S`.
PROGRESS_AFTER_S = progress_module.SHOW_AFTER_S


def run_trials(scenario, method, trials: int | None = None, trial_values: Sequence[Mapping[str, Any]] | None = None,
               settings: ILCSettings | None = None, progress: bool | None = None) -> ILCResult:
    """Run ILC ``method`` (``ilc:LAW`` or ``FF[...]+ilc[:LAW]``) over trials.

    ``trial_values[j]`` are scenario values (dotted keys) for trial j (non-repetitive tasks);
    ``settings`` overrides the scenario's ``[ilc]`` table (``law`` is taken from the method
    name when it names one).  ``progress``: a line on stderr after each trial (None: once the trials have taken
    :data:`PROGRESS_AFTER_S` seconds; False: never).
    """
    sc = load_scenario(scenario)
    m = method if isinstance(method, Method) else parse_method(method)
    if m.ilc is None:
        raise ModelError(f"method {m.name!r} is not an ILC method (use ilc:LAW or FF+ilc)")
    if m.inverse and m.inverse != sc.method.inverse:
        # FF:INVERSE+ilc: the learning filter's P^-1 is the same inverse as the feedforward's
        sc = sc.with_values({"method.inverse": m.inverse})
    s = settings or sc.ilc
    if m.ilc:
        s = replace(s, law=m.ilc)
    n_trials = trials or s.trials
    values = list(trial_values or [])
    if s.law in PARAMETER_LAWS:
        if m.feedforward != PARAMETER_LAWS[s.law]:
            raise ModelError(f"method {m.name!r}: [ilc] law = {s.law!r} learns the parameters of the "
                             f"{PARAMETER_LAWS[s.law]!r} feedforward; name a signal law (inverse, ptype, norm_optimal)")
        return _run_basis_trials(sc, m, s, n_trials, values, _Progress(m.name, n_trials, progress))
    bound = convergence_bound(sc, s)
    if not bound["holds"]:
        convergence_violation(s, f"ILC {m.name}: sup |Q (1 - L T)| = {bound['sup']:.4g} >= 1 (at "
                              f"{bound['w_at_sup']:.4g} rad/s): monotonic convergence is not guaranteed")
    if s.law == "nlp" and m.dob:
        raise ModelError(f"method {m.name!r}: the law 'nlp' does not model the DOB inside its NLP; use it without "
                         "+dob")
    base = m.without_ilc()
    u = np.zeros(sc.N)
    results, metrics = [], []
    solver = None
    diverged = False
    show = _Progress(m.name, n_trials, progress)
    if s.law == "nlp" and s.nlp.first == "plan":
        if m.feedforward != ILC:
            raise ModelError(f"method {m.name!r}: [ilc.nlp] first = 'plan' plans the whole feedforward; with a base "
                             "feedforward use first = 'zero' (or the method ilc:nlp)")
        solver = NLPUpdate(sc, s, sc.N)
        sc_0 = _trial_scenario(sc, values, 0)
        u = solver.plan(reference_signal(sc_0.reference, sc_0.N, 0, sc_0.Ts))
    for j in range(n_trials):
        sc_j = _trial_scenario(sc, values, j)
        res = simulate_single(sc_j, base, u_ilc=u)
        results.append(res)
        metrics.append(_trial_metrics(res, j))
        show(j, metrics[-1])
        if _diverging(m, s, metrics):
            diverged = True
            break
        if s.law == "nlp":
            solver = solver or NLPUpdate(sc, s, sc.N)
            # ilc:nlp's U is all the feedforward: it plans for the next trial's reference; with a base feedforward
            # (FF+ilc:nlp) the next trial's base part is not known before it runs, so it learns on this one's
            plan = _trial_scenario(sc, values, j + 1) if j + 1 < n_trials and m.feedforward == ILC else sc_j
            u = _nlp_step(solver, res, u, plan)
            continue
        if s.law == "norm_optimal":
            solver = solver or NormOptimalUpdate(sc, s, sc.N)
        u = signal_update(sc_j, s, res.e_meas, u, solver)
    return ILCResult(method=m.name, trials=results, metrics=metrics, bound=bound, diverged=diverged, u_ilc=u)


def convergence_violation(s: ILCSettings, msg: str) -> None:
    """A failed convergence condition, as ``[ilc] on_violation`` says: an error, a warning, or nothing."""
    if s.on_violation == "error":
        raise ILCConvergenceError(msg)
    if s.on_violation == "warn":
        warnings.warn(msg, ILCConvergenceWarning, stacklevel=3)


def _trial_scenario(sc, values: list, j: int):
    return sc.with_values(values[j]) if j < len(values) and values[j] else sc


def _trial_metrics(res, j: int) -> dict:
    mt = dict(res.metrics)
    mt["trial"] = j + 1
    mt["norm_e"] = float(np.linalg.norm(res.e))
    return mt


def _diverging(m: Method, s: ILCSettings, metrics: list) -> bool:
    mt = metrics[-1]
    if mt["norm_e"] > s.divergence_factor * metrics[0]["norm_e"] or not np.isfinite(mt["norm_e"]):
        warnings.warn(f"ILC {m.name}: ||e|| grew from {metrics[0]['norm_e']:.4g} to {mt['norm_e']:.4g} by trial "
                      f"{mt['trial']}: diverging, stopped", ILCConvergenceWarning, stacklevel=3)
        return True
    return False


def _nlp_step(solver: NLPUpdate, res, u_ilc: np.ndarray, next_sc) -> np.ndarray:
    """The law nlp after one trial: its U is the whole feedforward (the base method's and the learned input, all
    that u adds to u_fb before the actuator), so the learned input is U less the base method's part.  The model
    is corrected from this trial and the control step plans for ``next_sc``'s reference (run_trials: the next
    trial's for ilc:nlp on a non-repetitive task, else this trial's)."""
    sig = res.signals
    whole = np.asarray(sig["u_cmd"] if "u_cmd" in sig else sig["u"], float) - np.asarray(sig["u_fb"], float)
    r_next = reference_signal(next_sc.reference, next_sc.N, 0, next_sc.Ts)
    return u_ilc + solver.update(res.r, res.y_meas, res.u, whole, r_next=r_next) - whole


class _Progress:
    """A line on stderr per trial once the trials have run :data:`PROGRESS_AFTER_S` (``mode`` None: unless progress
    is off, :func:`toolbox.core.progress.enabled`, or a study's count shows it already), always (True), or never."""

    def __init__(self, name: str, n: int, mode: bool | None):
        self.name, self.n, self.mode, self.t0 = name, n, mode, time.perf_counter()
        if mode is None and not (progress_module.enabled() and not progress_module.inside_activity()):
            self.mode = False

    def __call__(self, j: int, metrics: Mapping[str, Any]) -> None:
        elapsed = time.perf_counter() - self.t0
        if self.mode or (self.mode is None and elapsed >= PROGRESS_AFTER_S):
            print(f"ILC {self.name}: trial {j + 1}/{self.n}, RMS e {metrics['rms_e']:.4g}, {elapsed:.1f} s",
                  file=sys.stderr, flush=True)


def _run_basis_trials(sc, m: Method, s: ILCSettings, n_trials: int, values: list, show: _Progress) -> ILCResult:
    """Law ``bf`` (:mod:`toolbox.parts.ilc`): theta_ff learned from trial to trial, each trial the ``bf`` loop with
    that theta_ff.  Trial 1 starts from :func:`toolbox.assembly.assemble.bf_theta` of its scenario (``[bf] theta`` or
    the fit to the model's inverse).  The operator is built for each trial whose reference (hence Psi) differs from the
    trial before, and each is checked over the bounds before the first trial runs: ``bound`` is the worst check, with
    ``trial_at_sup`` and the rate per checked trial (``trials``)."""
    base = m.without_ilc()
    if sc.bf.adapt != "none":
        raise ModelError(f"method {m.name!r}: the law 'bf' learns one theta_ff per trial, and [bf] adapt = "
                         f"{sc.bf.adapt!r} changes it within the trial; choose one (adapt = 'none', or the method "
                         f"{base.name!r})")
    # every trial's operator, and its rate over the bounds, before the first trial runs (trials with the same
    # reference as the one before share one)
    scenarios = [_trial_scenario(sc, values, j) for j in range(n_trials)]
    operators, checks, psi = [], {}, None
    for j, sc_j in enumerate(scenarios):
        psi_j = reference_basis(sc_j)
        if psi is not None and psi_j.shape == psi.shape and np.array_equal(psi_j, psi):
            operators.append(operators[-1])
            continue
        psi = psi_j
        operators.append(basis_learning(sc_j, s, psi, m.dob))
        checks[j + 1] = basis_convergence(sc_j, s, psi, operators[-1], m.dob)
    worst = max(checks, key=lambda t: checks[t]["sup"])
    bound = {**checks[worst], "trial_at_sup": worst, "trials": {t: c["sup"] for t, c in checks.items()}}
    if not bound["holds"]:
        convergence_violation(s, f"ILC {m.name}: the basis-function update's rate rho(I - gamma (A + W_d)^-1 "
                              f"B_theta) = {bound['sup']:.4g} >= 1 at theta = {bound['theta_at_sup']:.4g}"
                              + (f" on trial {worst}'s reference" if len(checks) > 1 else "")
                              + ": theta_ff diverges there")
    theta = bf_theta(scenarios[0])
    thetas = [theta]
    results, metrics = [], []
    diverged = False
    for j, sc_j in enumerate(scenarios):
        res = simulate_single(sc_j.with_values({"bf.theta": [float(v) for v in theta]}), base)
        results.append(res)
        metrics.append(_trial_metrics(res, j))
        show(j, metrics[-1])
        if _diverging(m, s, metrics):
            diverged = True
            break
        theta = theta + operators[j].step(res.e_meas)
        thetas.append(theta)
    return ILCResult(method=m.name, trials=results, metrics=metrics, bound=bound, diverged=diverged,
                     u_ilc=np.zeros(sc.N), theta_ff=np.array(thetas))

