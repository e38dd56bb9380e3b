"""Run a scenario: assemble the blocks of the loop, roll it in CasADi, return a :class:`Result`.

``simulate(scenario)`` runs the scenario's own method (``[method]``);
``simulate(scenario, "none")`` or :func:`simulate_methods` run others on the same
scenario.  Everything the loop needs is computed before the run as arrays (the
reference with its preview, theta_true, the disturbance, seeded noise); the horizon
loop itself is one call of a ``mapaccum`` Function.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .blocks import ILCInput, LTIBlock, Reference, Sum
from .dob import DisturbanceObserver
from .errors import ScenarioKeyError, SimulationError
from .estimators import ESTIMATORS
from .feedforward import FixedFeedforward, ThetaModel, VPMFeedforward, ZeroFeedforward, approximate_inverse
from .loop import Loop
from .methods import ORACLES, Method, parse_method
from .metrics import theta_metrics, tracking_metrics
from .plant import Actuator, VariableGainPlant
from .scenario import Scenario, load_scenario
from .signals import reference_signal, theta_signal
from .vpm import EstimatorBlock, IdentificationSystem

__all__ = ["RECORDED", "Result", "build_loop", "simulate", "simulate_methods"]

#: Signals every run records (each of shape (N,)).
RECORDED = ("r", "theta_true", "y", "y_meas", "e", "e_meas", "u", "u_fb", "u_ff", "d")
#: Recorded besides when theta is estimated.
ESTIMATOR_RECORDED = ("phi", "theta_hat", "estimator_steps")
#: Recorded besides with the seek: 1 where |eps_j| < delta, or the increment bound xi_max, ended it.
SEEK_RECORDED = ("estimator_delta_stop", "estimator_xi_stop")


def _method(scenario: Scenario, method: str | Method | None) -> Method:
    if method is None:
        method = scenario.method.method_name
    m = method if isinstance(method, Method) else parse_method(method)
    return m


def _estimator(scenario: Scenario, estimator: str | None) -> str | None:
    est = estimator if estimator is not None else scenario.method.estimator
    if est is not None:
        if est not in ESTIMATORS:
            raise ScenarioKeyError(f"estimator {est!r}: expected one of {', '.join(ESTIMATORS)}")
        if scenario.method.bounds is None:
            raise ScenarioKeyError(f"estimator {est!r}: the scenario has no [method] bounds = [lo, hi]")
    return est


def _plant_block(scenario: Scenario) -> VariableGainPlant:
    """The plant of Fig. 1 with theta, the disturbance, the seeded noise and the switch P -> P'."""
    N, dist = scenario.N, scenario.disturbance
    fb_dist = None
    if dist.kind == "output_cosine":
        s = dist.as_dict()
        fb_dist = (s["amplitude"], s["gain"])
    noise = scenario.noise.sample(N) if scenario.noise is not None and scenario.noise.sigma > 0 else None
    return VariableGainPlant(
        model=scenario.plant_tf,
        theta=scenario.theta(),
        theta_acts_on=scenario.plant.theta_acts_on,
        disturbance=scenario.disturbance_exogenous() if dist.kind != "none" else None,
        feedback_disturbance=fb_dist,
        noise=noise,
        switch_model=scenario.switch_tf,
        switch_k=scenario.switch_k,
        switch_form=scenario.plant.switch.form if scenario.plant.switch is not None else "difference_equation",
    )


def _tail_blocks(scenario: Scenario, ff, dob: tuple, u_ilc: np.ndarray | None) -> tuple:
    """e, e_meas, the controller, the feedforward, the DOB, a learned input and u (-> actuator)."""
    terms = ((1.0, "u_fb"), (1.0, "u_ff")) + (((1.0, "u_d"),) if dob else ()) + \
        (((1.0, "u_ilc"),) if u_ilc is not None else ())
    learned = (ILCInput(np.asarray(u_ilc, float)),) if u_ilc is not None else ()
    act = scenario.actuator
    if act is not None:
        tail = (Sum("input", "u_cmd", terms), Actuator(scenario.Ts, act.limit, act.rate_limit))
    else:
        tail = (Sum("input", "u", terms),)
    return (
        Sum("error", "e", ((1.0, "r"), (-1.0, "y"))),
        Sum("error_meas", "e_meas", ((1.0, "r"), (-1.0, "y_meas"))),
        LTIBlock("controller", scenario.controller_tf, "e_meas", "u_fb"),
        ff,
        *dob,
        *learned,
        *tail,
    )


def _oracle_theta_model(scenario: Scenario, m: Method) -> ThetaModel:
    """theta_m of the oracle references (:mod:`toolbox.methods`): ``oracle`` feeds the true theta,
    clipped to ``[method] bounds``, through the same Q as the VPM's estimate (so theta_m is what a
    perfect estimator would give); ``oracle_raw`` feeds it unclipped and unfiltered.  Both read it
    ``oracle_preview`` samples ahead for F, and at k for the DOB."""
    cfg, N = scenario.method, scenario.N
    if scenario.plant.theta.kind == "table" and cfg.oracle_preview > 0:
        raise ScenarioKeyError("oracle_preview > 0 needs a theta rule that extends past the run (not a table)")
    theta_all = theta_signal(scenario.plant.theta, N + cfg.oracle_preview, scenario.Ts)
    q = None
    if m.feedforward == "oracle":
        if cfg.bounds is None:
            raise ScenarioKeyError(
                f"method {m.name!r}: the oracle clips the true theta to [method] bounds = [lo, hi] and the scenario "
                "has none; add bounds, or use 'oracle_raw' (the unbounded, unfiltered true theta)")
        theta_all = cfg.bounds.clip(theta_all)
        q = scenario.q_tf if cfg.q_on == "theta" else None
    return ThetaModel("oracle", q=q, values=theta_all[cfg.oracle_preview:],
                      now=theta_all[:N] if cfg.oracle_preview > 0 else None)


def build_loop(scenario: Scenario, method: str | Method | None = None, estimator: str | None = None,
               u_ilc: np.ndarray | None = None) -> Loop:
    """The blocks of Fig. 1 / Fig. 3 (with QS of Fig. 2) for ``scenario`` and ``method``, in this order:

    reference -> plant output (y, y_meas, d) -> QS (phi) -> estimator (theta_hat) ->
    theta_m (Q[theta_hat], the oracle references' theta, or 1) -> e = r - y, e_meas = r - y_meas ->
    controller C[e_meas] = u_fb -> feedforward u_ff -> DOB u_d -> u = u_fb + u_ff + u_d
    (-> actuator limits) -> updates.

    ``fixed`` uses the fixed model (theta_m = 1 in the DOB); ``vpm`` needs an estimator
    (``estimator`` or the scenario's ``[method] estimator``); with ``none`` or ``fixed`` an
    estimator only observes.  ``u_ilc`` (N samples) is a learned input added to u (ILC).
    """
    m = _method(scenario, method)
    if m.ilc is not None:
        raise SimulationError(f"method {m.name!r} learns over trials: use simulate() or toolbox.ilc.run_trials")
    est = _estimator(scenario, estimator)
    cfg = scenario.method
    if m.feedforward == "mvpm":
        return _build_mvpm_loop(scenario, m, u_ilc)
    if m.feedforward == "vpm" and est is None:
        raise ScenarioKeyError(f"method {m.name!r}: vpm needs an estimator ([method] estimator or --estimator)")
    inverse = m.inverse or cfg.inverse
    model_name = "model" if scenario.model else "plant (as the model)"
    N = scenario.N
    theta_blocks: tuple = ()
    inverse_args = (scenario.model_tf, inverse, cfg.zero_radius, model_name, cfg.fir)
    if inverse == "fir" and cfg.fir.u_max is not None:  # the |u_ff| bound holds on this run's reference
        inverse_args += (reference_signal(scenario.reference, N, cfg.fir.preview, scenario.Ts),)
    G, p = None, 0
    if m.feedforward in ("fixed", "vpm", *ORACLES) or (m.dob and inverse != "exact"):
        G, p = approximate_inverse(*inverse_args)  # once: the feedforward and the DOB share it (a FIR is a QP)
    if m.feedforward == "fixed":
        ff = FixedFeedforward(tf=G, index=p)
    elif m.feedforward in ("vpm", *ORACLES):
        q_uff = scenario.q_tf if cfg.q_on == "u_ff" and m.feedforward != "oracle_raw" else None
        ff = VPMFeedforward(F=G, preview=p, order=cfg.inverse_order, q_uff=q_uff)
    else:
        ff = ZeroFeedforward()
    if m.feedforward == "vpm":
        theta_blocks = (ThetaModel("estimate", q=scenario.q_tf if cfg.q_on == "theta" else None),)
    elif m.feedforward in ORACLES:
        theta_blocks = (_oracle_theta_model(scenario, m),)
    elif m.dob:
        theta_blocks = (ThetaModel("one"),)
    ref = Reference("reference", reference_signal(scenario.reference, N, ff.preview, scenario.Ts), ff.preview)
    plant = _plant_block(scenario)
    ident: tuple = ()
    if est is not None:
        ident = (
            IdentificationSystem(model=scenario.model_tf, qs_input=cfg.qs_input, controller=scenario.controller_tf),
            EstimatorBlock(kind=est, settings=scenario.estimator, bounds=cfg.bounds,
                           guard=scenario.estimator.guard_for(ref.values[:N])),
        )
    dob: tuple = ()
    if m.dob:  # the DOB's z^-p Pv^-1 is the same (approximate) inverse as the feedforward's
        dob_theta = "theta_now" if m.feedforward in ORACLES and cfg.oracle_preview > 0 else "theta_m"
        if inverse == "exact":
            dob = (DisturbanceObserver(model=scenario.model_tf, q_d=scenario.q_d_tf, order=cfg.inverse_order,
                                       theta_signal=dob_theta),)
        else:
            dob = (DisturbanceObserver(model=scenario.model_tf, q_d=scenario.q_d_tf, order=cfg.inverse_order,
                                       inverse=G, inverse_delay=p, theta_signal=dob_theta),)
    blocks = (ref, plant, *ident, *theta_blocks, *_tail_blocks(scenario, ff, dob, u_ilc))
    record = RECORDED + (ESTIMATOR_RECORDED if est is not None else ())
    record += SEEK_RECORDED if est == "seek" else ()
    record += (("theta_m",) if theta_blocks else ()) + (("u_d",) if m.dob else ()) + \
        (("u_cmd",) if scenario.actuator else ())
    record += ("u_ilc",) if u_ilc is not None else ()
    return Loop(blocks, record)


def _build_mvpm_loop(scenario: Scenario, m: Method, u_ilc: np.ndarray | None) -> Loop:
    """The loop of Fig. 3 with the multi-parameter VPM (:mod:`toolbox.mvpm`) in place of theta P."""
    from .mvpm import MVPMDisturbanceObserver, MVPMEstimator, MVPMFeedforward, MVPMIdentification, MVPMThetaModel

    cfg, st = scenario.method, scenario.mvpm
    if cfg.q_on != "theta":
        raise ScenarioKeyError("mvpm filters its parameters by Q (q_on = 'theta'); q_on = 'u_ff' is not supported")
    mpm = scenario.mvpm_model()
    N = scenario.N
    ff = MVPMFeedforward(mpm)
    ref = Reference("reference", reference_signal(scenario.reference, N, ff.preview, scenario.Ts), ff.preview)
    blocks = (ref, _plant_block(scenario),
              MVPMIdentification(mpm, cfg.qs_input),
              MVPMEstimator(mpm, int(st.window), float(st.rho), scenario.estimator.guard_for(ref.values[:N]),
                            float(st.shape_rho)),
              MVPMThetaModel(mpm, q=scenario.q_tf),
              *_tail_blocks(scenario, ff, (MVPMDisturbanceObserver(mpm, scenario.q_d_tf),) if m.dob else (), u_ilc))
    record = RECORDED + tuple(f"{k}_{nm}" for k in ("theta_hat", "theta_m", "phi") for nm in mpm.names) + (
        "mvpm_phi0", "mvpm_at_bound", "mvpm_zero_active", "mvpm_held", "mvpm_n_active", "mvpm_projected")
    record += (("u_d",) if m.dob else ()) + (("u_cmd",) if scenario.actuator else ())
    record += ("u_ilc",) if u_ilc is not None else ()
    return Loop(blocks, record)


@dataclass(frozen=True)
class Result:
    """One run: the time grid, every recorded signal by name, the state trajectory and the metrics."""

    scenario: Scenario
    method: Method
    estimator: str | None
    t: np.ndarray = field(repr=False)
    signals: Mapping[str, np.ndarray] = field(repr=False)
    loop: Loop = field(repr=False)
    states: np.ndarray = field(repr=False)
    trials: list | None = field(default=None, repr=False)   # ILC: per-trial metrics

    def __getattr__(self, name: str) -> np.ndarray:
        signals = self.__dict__.get("signals", {})
        if name in signals:
            return signals[name]
        raise AttributeError(f"Result has no attribute or signal {name!r}; signals: {', '.join(signals)}")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def state(self, name: str) -> np.ndarray:
        """Trajectory of a named state (``"plant.lti"``, ``"feedforward.x"``...), shape (N + 1, size)."""
        idx = self.loop.state_index
        if name not in idx:
            raise KeyError(f"unknown state {name!r}; known: {', '.join(idx)}")
        return self.states[:, idx[name]]

    @property
    def name(self) -> str:
        """The method name as written (the key in metrics.json)."""
        return self.method.name

    @property
    def metrics(self) -> dict[str, float]:
        """Tracking metrics; with an estimator also the identification metrics."""
        out = tracking_metrics(self.signals, self.scenario.Ts)
        if "theta_hat" in self.signals:
            out.update(theta_metrics(self.signals["theta_hat"], self.signals["theta_true"],
                                     self.scenario.method.bounds, self.signals["estimator_steps"]))
        if "mvpm_at_bound" in self.signals:
            from .mvpm import mvpm_metrics

            out.update(mvpm_metrics(self))
        return out


def _check_finite(signals: Mapping[str, np.ndarray], Ts: float) -> None:
    first = None
    for name, v in signals.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name, v[bad[0]])
    if first is not None:
        k, name, val = first
        raise SimulationError(
            f"signal {name!r} became {val} at sample k = {k} (t = {k * Ts:.6g} s); the run is unstable or "
            "ill-posed and no result is returned"
        )


def simulate(scenario: Scenario | str, method: str | Method | None = None, *, estimator: str | None = None,
             x0: Mapping[str, Any] | None = None, u_ilc: np.ndarray | None = None,
             compiled: bool | None = None) -> Result:
    """Simulate ``scenario`` (a Scenario, built-in name or .toml path) with ``method``.

    Parameters
    ----------
    scenario : Scenario or str
    method : str or Method, optional
        ``FF[:INVERSE][+dob]`` (:mod:`toolbox.methods`); default: the scenario's ``[method]``.
    estimator : str, optional
        seek | closed_form | qp | rls; default: the scenario's ``[method] estimator`` (maybe none).
    x0 : mapping, optional
        Initial values of named states, e.g. ``{"plant.lti": [...]}``; the rest start at rest.
    u_ilc : ndarray, optional
        A learned feedforward input added to u.  For an ILC method (``ilc:LAW``, ``FF+ilc``) the
        trials of :func:`toolbox.ilc.run_trials` run and the last trial is returned, with the
        per-trial metrics in ``Result.trials``.
    compiled : bool, optional
        Run the rolled loop as generated C (cached on disk; the VM with a warning when no C
        compiler is found).  Default: ``toolbox.loop.DEFAULT_COMPILED`` (``VPMFF_COMPILED=1``).

    Raises
    ------
    SimulationError
        A signal became NaN or infinite (the message names the first sample and signal).
    """
    sc = load_scenario(scenario)
    m = _method(sc, method)
    if m.ilc is not None:
        from dataclasses import replace

        from .ilc import run_trials

        ilc = run_trials(sc, m)
        last = ilc.last
        return replace(last, method=m, trials=ilc.metrics)
    est = _estimator(sc, estimator)
    if m.dob:
        from .analysis import check_dob_stability

        check_dob_stability(sc, m)
    if u_ilc is not None and np.shape(u_ilc) != (sc.N,):
        raise SimulationError(f"u_ilc has shape {np.shape(u_ilc)}; expected ({sc.N},)")
    loop = build_loop(sc, m, est, u_ilc)
    raw = loop.run(sc.N, x0, compiled)
    _check_finite(raw.signals, sc.Ts)
    return Result(scenario=sc, method=m, estimator=est, t=sc.t, signals=raw.signals, loop=loop, states=raw.states)


def simulate_methods(scenario: Scenario | str, methods: Iterable[str | Method],
                     estimator: str | None = None) -> dict[str, Result]:
    """Run several methods on one scenario; keys are the method names as written."""
    sc = load_scenario(scenario)
    out: dict[str, Result] = {}
    for m in methods:
        mm = m if isinstance(m, Method) else parse_method(m)
        out[mm.name] = simulate(sc, mm, estimator=estimator)
    return out
