"""One offline ILC step from a machine's log: :func:`~toolbox.learning.learn.learn` (``python -m toolbox learn``).

On a real machine ILC runs between trials: the drive executes a move and logs it (the log format of
:mod:`toolbox.sysid.log`), the next feedforward is computed from the log, loaded, and the next move runs.
:func:`learn` is that step, with the laws of :mod:`toolbox.parts.ilc` (the same update functions
:func:`toolbox.run.trials.run_trials` calls, so a trial learned through files is the trial learned in the
simulation):

* the **scenario** gives Ts, the model (``[model]``, else the ``[plant]``), the controller, ``[method]
  inverse``, ``dob`` (whether the machine's loop has the DOB: it shapes the loop the laws learn through) and
  ``[ilc]``.  Its reference and duration are replaced by the log's; it needs no ``[reference]`` of its own.
  Past the log's end r is held at its last value for the laws that preview it (``bf``'s stencils): on a move
  that ends at rest this is the reference itself;
* the **error** learned from is r - y as logged (the learner sees only the log);
* ``u_ff`` in the log is the whole feedforward applied at the plant input in that trial (everything added to
  C[e]); the returned ``u_ff`` is the whole feedforward for the next trial;
* signal laws (``inverse``, ``ptype``, ``norm_optimal``): u_ff_next = Q[u_ff + L[e]] (the lifted QP for
  ``norm_optimal``, at N up to ``[ilc] max_samples``);
* ``bf``: u_ff = Psi(r) theta_ff (+ C_y[r] with a two-degree-of-freedom controller, as the ``bf`` kind adds it).
  theta_ff comes from the state (0 for a fresh learner); when the log's u_ff is not the feedforward that theta
  gives (a fresh machine's u_ff = 0, say), the error is first carried to it on the model,
  e' = e - J[u_theta - u_ff], so the step is the norm-optimal one from what was applied.  With the log's u_ff
  equal to u_theta, e' = e bit for bit.
* the convergence condition is checked on the model before the first step (no state), as ``run_trials`` does,
  and reported; ``[ilc] on_violation`` says whether a failure is an error.

``predicted_rms_e`` is the RMS of e - J[u_ff_next - u_ff] on the model (J the loop from u_ff to y, with the DOB
where the scenario has it): what the next trial would leave if the machine were the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import control
import numpy as np

from ..assembly.validate import validate
from ..core.log import Log, read_log
from ..core.signals import REFERENCE_KINDS
from ..errors import ModelError, ScenarioError, TableFileError
from ..parts.basis import BF_TERMS, basis_matrix
from ..parts.ilc import (
    ILC_LAWS,
    PARAMETER_LAWS,
    ILCSettings,
    NormOptimalUpdate,
    convergence_bound,
    lfilter_tf,
    signal_update,
)
from ..run.basis_ilc import basis_convergence, basis_learning, feedforward_loop
from ..run.nlp_ilc import NLPUpdate
from ..run.output import scenario_hash
from ..run.trials import convergence_violation
from ..scenario import Scenario, read_scenario, read_toml
from .state import LearnState, read_state

__all__ = ["Learned", "learn", "learner_scenario"]

#: The learner's scenario's reference: never read (every signal comes from the log); a scenario must have one.
_UNREAD_REFERENCE = {"kind": "sine", "amplitude": 0.0, "omega": 1.0}
assert _UNREAD_REFERENCE["kind"] in REFERENCE_KINDS
#: The log's Ts against the scenario's (a CSV's 17 digits keep t to 1e-15).
TS_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class Learned:
    """What :func:`learn` returns: the next trial's whole feedforward and what it knows of it."""

    u_ff: np.ndarray = field(repr=False)
    predicted_rms_e: float
    state: LearnState = field(repr=False)
    report: str = field(repr=False)
    rms_e: float = 0.0                  # the logged trial's RMS of r - y
    max_abs_e: float = 0.0
    law: str = ""
    bound: dict[str, Any] | None = field(default=None, repr=False)   # the convergence check (first step only)

    @property
    def theta_ff(self) -> dict[str, float] | None:
        """Law ``bf``: the next trial's gains by term name."""
        if self.state.theta_ff is None:
            return None
        return dict(zip(self.state.terms, (float(v) for v in self.state.theta_ff)))


def learner_scenario(scenario: Any, lg: Log) -> Scenario:
    """The scenario the learner uses for ``lg``: ``scenario`` (a Scenario, a built-in name or a ``.toml`` path, which
    may lack ``[reference]`` and ``duration``) with the log's duration, a reference that is never read, no
    feedforward of its own and no estimator; validated.  The log's Ts must be the scenario's."""
    if isinstance(scenario, Scenario):
        d, base = scenario.to_dict(), scenario.base_dir
    elif isinstance(scenario, (str, Path)) and str(scenario).endswith(".toml"):
        d, base = read_toml(scenario, "scenario"), Path(scenario).resolve().parent
    else:
        sc = read_scenario(scenario)
        d, base = sc.to_dict(), sc.base_dir
    Ts = d.get("Ts")
    if Ts is not None and isinstance(Ts, (int, float)) and not math.isclose(float(Ts), lg.Ts, rel_tol=TS_RTOL):
        raise TableFileError(f"log: its t steps by Ts = {lg.Ts!r} s; the scenario's Ts = {Ts!r} s (expected the "
                             "log of a run of this scenario's loop)")
    d = {**d, "duration": lg.N * lg.Ts, "reference": dict(_UNREAD_REFERENCE)}
    d.pop("feedforward", None)
    method = dict(d.get("method", {}))
    if method.get("feedforward") == "table":
        method["feedforward"] = "none"
    method.pop("estimator", None)
    d["method"] = method
    sc = Scenario.from_dict(d, base_dir=base)
    if sc.N != lg.N:
        raise TableFileError(f"log: {lg.N} rows at Ts = {lg.Ts!r} s do not make a whole duration of the scenario's "
                             f"grid ({sc.N} samples)")
    return validate(sc)


def _check_log(lg: Log, sc: Scenario) -> None:
    for col in ("r", "u_ff"):
        if lg.column(col) is None:
            why = "the reference the trial followed" if col == "r" else \
                "the feedforward the trial applied (zeros for none)"
            raise TableFileError(f"log: missing column {col!r}; learn needs {why}")
    if "dob" in lg.meta and bool(lg.meta["dob"]) != bool(sc.method.dob):
        raise ScenarioError(f"log: the machine ran with dob = {bool(lg.meta['dob'])} (log.json); the learner's "
                            f"scenario says [method] dob = {bool(sc.method.dob)}: expected the same loop")


def _response(J: control.StateSpace, x: np.ndarray) -> np.ndarray:
    """J[x] from rest over the trial (python-control)."""
    if not np.any(x):
        return np.zeros_like(x)
    T = np.arange(x.size) * J.dt
    return np.asarray(control.forced_response(J, T, x).outputs, float).ravel()


def _with_preview(r: np.ndarray, p: int) -> np.ndarray:
    return np.concatenate([r, np.full(p, r[-1])]) if p else r.copy()


def _basis_feedforward(psi: np.ndarray, theta: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Psi theta + c, summed term by term in the order the ``bf`` block sums them (so that equal theta gives the
    loop's own u_ff bit for bit with one degree of freedom)."""
    u = np.zeros(psi.shape[0])
    for i in range(psi.shape[1]):
        u = u + theta[i] * psi[:, i]
    return u + c if np.any(c) else u


def _settings(sc: Scenario, law: str | None) -> ILCSettings:
    s = sc.ilc
    if law is not None:
        if law not in ILC_LAWS:
            raise ModelError(f"learn: law = {law!r}; expected one of {', '.join(ILC_LAWS)}")
        s = replace(s, law=law)
    if s.law == "inverse" and sc.method.inverse == "fir" and sc.method.fir.u_max is not None:
        raise ModelError("learn: [method] inverse = 'fir' with fir.u_max designs the inverse on the scenario's "
                         "reference, which a learner from logs does not have; drop u_max or choose another inverse")
    return s


def learn(scenario: Any, log: Any, law: str | None = None, state: LearnState | str | Path | None = None
          ) -> Learned:
    """The next trial's feedforward from one trial's log (module docstring).

    Parameters
    ----------
    scenario : Scenario, built-in name or .toml path
        The learner's scenario: Ts, model, controller, ``[method] inverse`` and ``dob``, ``[ilc]``.
    log : path, DataFrame, dict or Log
        One trial in the log format of :mod:`toolbox.sysid.log`: ``t``, ``r``, ``y``, ``u_ff`` (``u``, ``w`` may
        be there).
    law : str, optional
        ``inverse``, ``ptype``, ``norm_optimal`` or ``bf``; default the scenario's ``[ilc] law`` (else inverse).
    state : LearnState or path, optional
        The previous call's ``state`` (or the folder :func:`toolbox.learning.write_state` wrote); None: the first
        trial (the convergence condition is checked).

    Returns
    -------
    Learned

    Raises
    ------
    TableFileError
        A bad log: missing columns, NaN, non-uniform t, another Ts, a length the scenario's grid cannot hold.
    StateError
        A state of another scenario, law, setting, length, Ts or DOB flag.
    ILCConvergenceError
        The condition fails and ``[ilc] on_violation = "error"``.
    """
    lg = log if isinstance(log, Log) else read_log(log)
    sc = learner_scenario(scenario, lg)
    _check_log(lg, sc)
    s = _settings(sc, law)
    dob = bool(sc.method.dob)
    key = {"scenario_hash": scenario_hash(sc), "law": s.law, "settings": s.to_table(), "N": lg.N, "Ts": sc.Ts,
           "dob": dob}
    st = read_state(state) if isinstance(state, (str, Path)) else state
    if st is not None:
        st.check(*key.values())
    e = lg.r - lg.y
    u_log = lg.u_ff
    J = feedforward_loop(sc, dob)
    bound = None
    theta_next, terms = None, ()
    if s.law in PARAMETER_LAWS:
        terms = tuple(sc.bf.terms)
        psi = basis_matrix(_with_preview(lg.r, max(BF_TERMS[t] for t in terms)), lg.N, sc.Ts, terms)
        op = basis_learning(sc, s, psi, dob)
        if st is None:
            bound = basis_convergence(sc, s, psi, op, dob)
            if not bound["holds"]:
                convergence_violation(s, f"learn bf: the update's rate {bound['sup']:.4g} >= 1 at theta = "
                                         f"{bound['theta_at_sup']:.4g}: theta_ff diverges there")
        cy = sc.controller_parts[1]
        c = lfilter_tf(cy, lg.r) if cy is not None else np.zeros(lg.N)
        theta = np.asarray(st.theta_ff, float) if st is not None and st.theta_ff is not None else np.zeros(len(terms))
        u_theta = _basis_feedforward(psi, theta, c)
        e_step = e if np.array_equal(u_theta, u_log) else e - _response(J, u_theta - u_log)
        theta_next = theta + op.step(e_step)
        u_next = _basis_feedforward(psi, theta_next, c)
    elif s.law == "nlp":
        u_next, warm, pred_e = _nlp(sc, s, lg, st)
    else:
        if st is None:
            bound = convergence_bound(sc, s)
            if not bound["holds"]:
                convergence_violation(s, f"learn {s.law}: sup |Q (1 - L T)| = {bound['sup']:.4g} >= 1 (at "
                                         f"{bound['w_at_sup']:.4g} rad/s): monotonic convergence is not guaranteed")
        solver = NormOptimalUpdate(sc, s, lg.N) if s.law == "norm_optimal" else None
        u_next = signal_update(sc, s, e, u_log, solver)
    predicted = pred_e if s.law == "nlp" else e - _response(J, u_next - u_log)
    new = LearnState(**key, trial=(st.trial if st is not None else 0) + 1, u_ff=u_next, e=e, theta_ff=theta_next,
                     terms=terms, **(warm if s.law == "nlp" else {}))
    rms, peak = float(np.sqrt(np.mean(e ** 2))), float(np.max(np.abs(e)))
    pred = float(np.sqrt(np.mean(predicted ** 2)))
    out = Learned(u_ff=u_next, predicted_rms_e=pred, state=new, report="", rms_e=rms, max_abs_e=peak, law=s.law,
                  bound=bound)
    return replace(out, report=report_markdown(out, sc, lg))


def _nlp(sc: Scenario, s: ILCSettings, lg: Log, st: LearnState | None):
    """The law nlp from the log (its U is the whole feedforward): the next u_ff, the warm start for the state, and
    the model's error at the solution (the prediction)."""
    if sc.method.dob:
        raise ModelError("learn: the law 'nlp' does not model the DOB inside its NLP; the learner's scenario has "
                         "[method] dob = true")
    solver = NLPUpdate(sc, s, lg.N)
    if st is not None and st.nlp_x is not None:
        solver.warm_start({"x": st.nlp_x, "lam_g": st.nlp_lam_g, "lam_x": st.nlp_lam_x})
    u_next = solver.update(lg.r, lg.y, lg.u, lg.u_ff)
    last = solver.last
    return u_next, {"nlp_x": last["x"], "nlp_lam_g": last["lam_g"], "nlp_lam_x": last["lam_x"]}, last["e"]


def report_markdown(learned: Learned, sc: Scenario, lg: Log) -> str:
    """``report.md``: the trial's RMS and max e, the predicted next RMS e, the condition, theta_ff for bf."""
    st = learned.state
    lines = [f"# learn: trial {st.trial} of {sc.name} ({learned.law})", "",
             f"- log: {lg.N} samples, Ts = {lg.Ts!r} s",
             f"- this trial: RMS e = {learned.rms_e:.6g}, max |e| = {learned.max_abs_e:.6g} (e = r - y as logged)",
             f"- predicted next trial on the model: RMS e = {learned.predicted_rms_e:.6g}",
             f"- law {learned.law}, [ilc] {st.settings}; DOB in the loop: {st.dob}",
             f"- scenario hash {st.scenario_hash}"]
    if learned.bound is not None:
        b = learned.bound
        lines.append(f"- convergence condition on the model (first step): sup = {b['sup']:.6g}, "
                     f"{'holds' if b['holds'] else 'FAILS'}")
    th = learned.theta_ff
    if th is not None:
        lines += ["", "## theta_ff (the next trial's gains)", "", "| term | gain |", "|---|---|"]
        lines += [f"| {k} | {v:.17g} |" for k, v in th.items()]
    return "\n".join(lines) + "\n"
