"""ILC over trials (:mod:`toolbox.ilc` holds the laws): run an ILC method, ``ilc:LAW`` or ``FF[...]+ilc[:LAW]``,
trial after trial, each a :func:`toolbox.simulate.simulate` of the loop with the learned input u_ilc.

This module sits above :mod:`toolbox.simulate` (it runs it); ``simulate(scenario, "fixed+ilc")`` reaches it
through :func:`toolbox.registry.trial_runner`, which this module registers itself with.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from .errors import ModelError
from .ilc import (
    ILCConvergenceError,
    ILCConvergenceWarning,
    ILCResult,
    ILCSettings,
    _NormOptimal,
    apply_q,
    convergence_bound,
    learning_operator,
)
from .methods import Method, parse_method
from .registry import register_trial_runner
from .scenario import load_scenario
from .simulate import simulate

__all__ = ["run_trials"]


def run_trials(scenario, method, trials: int | None = None, trial_values: Sequence[Mapping[str, Any]] | None = None,
               settings: ILCSettings | None = None) -> ILCResult:
    """Run ILC ``method`` (``ilc:LAW`` or ``FF[...]+ilc[:LAW]``) over trials.

    ``trial_values[j]`` are scenario values (dotted keys) for trial j (non-repetitive tasks);
    ``settings`` overrides the scenario's ``[ilc]`` table (``law`` is taken from the method
    name when it names one).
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
    bound = convergence_bound(sc, s)
    if not bound["holds"]:
        msg = (f"ILC {m.name}: sup |Q (1 - L T)| = {bound['sup']:.4g} >= 1 (at {bound['w_at_sup']:.4g} rad/s): "
               "monotonic convergence is not guaranteed")
        if s.on_violation == "error":
            raise ILCConvergenceError(msg)
        if s.on_violation == "warn":
            warnings.warn(msg, ILCConvergenceWarning, stacklevel=2)
    base = m.without_ilc()
    u = np.zeros(sc.N)
    results, metrics = [], []
    solver = None
    diverged = False
    for j in range(n_trials):
        sc_j = sc.with_values(values[j]) if j < len(values) and values[j] else sc
        res = simulate(sc_j, base, u_ilc=u)
        results.append(res)
        mt = dict(res.metrics)
        mt["trial"] = j + 1
        mt["norm_e"] = float(np.linalg.norm(res.e))
        metrics.append(mt)
        if mt["norm_e"] > s.divergence_factor * metrics[0]["norm_e"] or not np.isfinite(mt["norm_e"]):
            diverged = True
            warnings.warn(f"ILC {m.name}: ||e|| grew from {metrics[0]['norm_e']:.4g} to {mt['norm_e']:.4g} by trial "
                          f"{j + 1}: diverging, stopped", ILCConvergenceWarning, stacklevel=2)
            break
        e = res.e_meas
        if s.law == "norm_optimal":
            solver = solver or _NormOptimal(sc, s, sc.N)
            u = solver(e, u)
        else:
            u = apply_q(s, sc.Ts, u + learning_operator(sc_j, s)[0](e))
    return ILCResult(method=m.name, trials=results, metrics=metrics, bound=bound, diverged=diverged, u_ilc=u)


register_trial_runner(run_trials)
