"""Scenario + method -> blocks -> :class:`~toolbox.core.loop.Loop`: the one place that turns a method name into
the blocks of Figs. 1-3, and the declarations of the built-in feedforward and plant kinds.

:func:`build_loop` looks the method's feedforward up in :mod:`toolbox.core.registry` and lets the kind's
``build`` return its :class:`Parts`; the assembly around them is the same for every kind, in this order:

    reference -> plant output (y, y_meas, d) -> [QS (phi) -> estimator (theta_hat)] -> the kind's
    front blocks (theta_m) -> e = r - y, e_meas = r - y_meas -> controller C[e_meas] = u_fb ->
    the kind's feedforward u_ff -> the kind's DOB u_d -> [a learned input u_ilc] ->
    u = u_fb + u_ff + u_d (+ u_ilc) (-> actuator limits) -> updates.

QS and the estimator run whenever an estimator is given and the kind ``observes`` (with ``none`` or
``fixed`` they only observe).  The order of the blocks and of the terms of each sum is part of the
numbers: a new kind adds blocks, it does not reorder these.

Built-in feedforward kinds (:mod:`toolbox.assembly.methods` for the grammar): ``none``, ``fixed`` (Fig. 1),
``vpm`` (Fig. 3), ``mvpm`` (:mod:`toolbox.parts.mvpm`), and the references ``oracle``, ``oracle_raw``.
Built-in plant kind: ``variable_gain`` (:class:`toolbox.parts.plant.VariableGainPlant`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.blocks import Block, ILCInput, LTIBlock, Reference, Sum
from ..core.loop import Loop
from ..core.metrics import METRIC_KEYS
from ..core.registry import (
    FeedforwardKind,
    PlantKind,
    controller_kind,
    estimator_kind,
    feedforward_kind,
    plant_kind,
    register_feedforward,
    register_plant,
)
from ..core.signals import reference_signal, theta_signal
from ..core.systems import coefficients
from ..core.trust import import_function
from ..errors import ModelError, ScenarioKeyError, SimulationError
from ..parts.basis import AdaptiveBasisFeedforward, BasisFeedforward, basis_matrix, fit_theta
from ..parts.dob import DisturbanceObserver
from ..parts.feedforward import FixedFeedforward, ThetaModel, VPMFeedforward, ZeroFeedforward, approximate_inverse
from ..parts.mvpm import (
    MVPM_METRIC_KEYS,
    MVPMDisturbanceObserver,
    MVPMEstimator,
    MVPMFeedforward,
    MVPMIdentification,
    MVPMThetaModel,
    model_of,
)
from ..parts.nonlinear import (
    FUNCTION_KEYS,
    InverseDynamicsFeedforward,
    ODEPlant,
    check_ode_params,
    ode_linear_part,
    ode_params_doc,
    prepare_ode_params,
)
from ..parts.plant import Actuator, VariableGainPlant
from ..parts.table_feedforward import TableFeedforward, feedforward_values
from ..parts.vpm import EstimatorBlock, IdentificationSystem, check_qs_input
from .methods import Method, parse_method

__all__ = ["RECORDED", "ESTIMATOR_RECORDED", "Parts", "Context", "bf_theta", "reference_basis", "resolve_method",
           "resolve_estimator", "estimator_record", "plant_block", "build_loop", "declared_metrics"]

#: Signals every run records (each of shape (N,)).
RECORDED = ("r", "theta_true", "y", "y_meas", "e", "e_meas", "u", "u_fb", "u_ff", "d")
#: Recorded besides when theta is estimated (then also ``estimator_NAME`` per diagnostic of the estimator).
ESTIMATOR_RECORDED = ("phi", "theta_hat", "estimator_steps")


@dataclass(frozen=True)
class Parts:
    """What a feedforward kind contributes to the loop (:func:`build_loop` places them).

    ``feedforward`` provides ``u_ff`` (its ``preview`` sizes the reference window); ``front`` are
    the blocks between the plant (and QS/estimator) and the error sums, which give ``theta_m``;
    ``dob`` provides ``u_d`` (empty without ``+dob``); ``record`` names extra signals to record;
    ``preview`` the reference window the blocks read (``r_window`` has ``preview + 1`` entries).
    """

    feedforward: Block
    front: tuple[Block, ...] = ()
    dob: tuple[Block, ...] = ()
    record: tuple[str, ...] = ()
    preview: int | None = None   # samples of reference preview; None: the feedforward block's ``preview``

    @property
    def reference_preview(self) -> int:
        return self.preview if self.preview is not None else self.feedforward.preview


@dataclass
class Context:
    """What a kind's ``build`` reads: the scenario, the parsed method, the estimator (or None), and the
    shared (approximate) inverse, designed once for the feedforward and the DOB."""

    scenario: Any
    method: Method
    estimator: str | None
    _inverse: tuple | None = field(default=None, repr=False)

    @property
    def inverse_kind(self) -> str:
        return self.method.inverse or self.scenario.method.inverse

    def inverse(self) -> tuple:
        """(G, p): the approximate inverse z^p G ~ Pv^-1 of the method's INVERSE (eqs. (7), (8), ...)."""
        if self._inverse is None:
            sc, cfg = self.scenario, self.scenario.method
            model_name = "model" if sc.model else "plant (as the model)"
            args = (sc.model_tf, self.inverse_kind, cfg.zero_radius, model_name, cfg.fir)
            if self.inverse_kind == "fir" and cfg.fir.u_max is not None:  # the |u_ff| bound holds on this run's r
                args += (reference_signal(sc.reference, sc.N, cfg.fir.preview, sc.Ts),)
            self._inverse = approximate_inverse(*args)  # a FIR is a QP: designed once
        return self._inverse

    def guard(self, preview: int) -> float:
        """The estimators' guard on the reference the loop will see (the window of ``preview``)."""
        sc = self.scenario
        return sc.estimator.guard_for(reference_signal(sc.reference, sc.N, preview, sc.Ts)[:sc.N])

    def dob(self, theta_signal: str = "theta_m", compensated: str | None = None) -> tuple[Block, ...]:
        """The DOB of Fig. 3 on the scenario's model, with the method's inverse (empty without ``+dob``);
        ``compensated``: the part of u the feedforward spends beyond the linear model (the DOB reads u minus it)."""
        if not self.method.dob:
            return ()
        sc, cfg = self.scenario, self.scenario.method
        q_d = {"q_d": sc.q_d_tf, "filter_spec": cfg.q_d_filter, "Ts": float(sc.Ts)}   # Q_d and its design
        if self.inverse_kind == "exact":
            return (DisturbanceObserver(model=sc.model_tf, order=cfg.inverse_order, theta_signal=theta_signal,
                                        compensated=compensated, **q_d),)
        G, p = self.inverse()
        return (DisturbanceObserver(model=sc.model_tf, order=cfg.inverse_order, inverse=G, inverse_delay=p,
                                    theta_signal=theta_signal, compensated=compensated, **q_d),)

    def unit_gain(self) -> tuple[Block, ...]:
        """theta_m = 1 for the DOB of a fixed model (nothing without ``+dob``)."""
        return (ThetaModel("one"),) if self.method.dob else ()


# ---------------------------------------------------------------------------- the built-in feedforward kinds
def _build_none(ctx: Context) -> Parts:
    front = ctx.unit_gain()
    return Parts(ZeroFeedforward(), front, ctx.dob(), ("theta_m",) if front else ())


def _build_table(ctx: Context) -> Parts:
    """u_ff from ``[feedforward] file`` (a learned feedforward replayed, :func:`toolbox.learn`)."""
    front = ctx.unit_gain()
    return Parts(TableFeedforward(feedforward_values(ctx.scenario)), front, ctx.dob(),
                 ("theta_m",) if front else ())


def _build_fixed(ctx: Context) -> Parts:
    G, p = ctx.inverse()
    front = ctx.unit_gain()
    return Parts(FixedFeedforward(tf=G, index=p), front, ctx.dob(), ("theta_m",) if front else ())


def _vpm_feedforward(ctx: Context, q_on_u_ff: bool) -> VPMFeedforward:
    sc, cfg = ctx.scenario, ctx.scenario.method
    G, p = ctx.inverse()
    return VPMFeedforward(F=G, preview=p, order=cfg.inverse_order, q_uff=sc.q_tf if q_on_u_ff else None)


def _axis_parameters(scenario, what: str) -> tuple:
    p = scenario.plant.parameters
    if scenario.plant.kind != "ode" or "ode" in p:
        raise ScenarioKeyError(f"{what} inverts the axis library's model: it needs [plant] kind = 'ode' without "
                               f"'ode' (the scenario's plant is {scenario.plant.kind!r}"
                               + (", a user ODE)" if "ode" in p else ")"))
    return scenario.plant.params


def _build_invdyn(ctx: Context) -> Parts:
    sc = ctx.scenario
    ff = InverseDynamicsFeedforward(_axis_parameters(sc, "method invdyn"), float(sc.Ts))
    front = ctx.unit_gain()
    return Parts(ff, front, ctx.dob(compensated="u_ff_nl"), ("u_ff_nl",) + (("theta_m",) if front else ()))


def reference_basis(scenario) -> np.ndarray:
    """Psi of the scenario's reference and ``[bf] terms`` over the run, (N, n) (toolbox.parts.basis.basis_matrix)."""
    cfg = scenario.bf
    r = reference_signal(scenario.reference, scenario.N, cfg.preview, scenario.Ts)
    return basis_matrix(r, scenario.N, scenario.Ts, cfg.terms)


def bf_theta(scenario, ctx: Context | None = None) -> np.ndarray:
    """theta_ff of the ``bf`` feedforward: ``[bf] theta``, or the least-squares fit of Psi theta_ff to the model's
    inverse (the scenario's ``fixed`` feedforward signal, ``[method] inverse``) over the scenario's reference."""
    import scipy.signal

    cfg = scenario.bf
    if cfg.theta is not None:
        return np.asarray(cfg.theta, float)
    ctx = ctx or Context(scenario, parse_method("fixed"), None)
    G, p = ctx.inverse()
    r = reference_signal(scenario.reference, scenario.N, max(p, cfg.preview), scenario.Ts)
    num, den = coefficients(G)
    target = scipy.signal.lfilter(num, den, r)[p:p + scenario.N]   # u_ff(k) = G[r](k + p), the fixed feedforward
    return fit_theta(basis_matrix(r, scenario.N, scenario.Ts, cfg.terms), target)


def feedforward_model_loop(scenario):
    """J = P / (1 + P (C_e + C_y)) on the model: from u_ff to y, with the controller's feedback of y (C_y = 0 for
    one degree of freedom).  A DOB on the same exact model leaves u_ff alone (toolbox.run.basis_ilc.feedforward_loop
    interconnects the blocks and tests/test_basis.py compares the two)."""
    import control

    ce, cy = scenario.controller_parts
    return control.feedback(scenario.model_tf, ce if cy is None else ce + cy)


def _adaptive_bf(ctx: Context, theta0: np.ndarray):
    """The RLS feedforward of ``[bf] adapt = "rls"`` (toolbox.parts.basis): P(0) = p0 diag(1 / sum phi_i^2) over this
    run's reference, phi = J Psi on the model."""
    import scipy.signal

    sc, cfg = ctx.scenario, ctx.scenario.bf
    J = feedforward_model_loop(sc)
    psi = reference_basis(sc)
    num, den = coefficients(J)
    energy = np.sum(scipy.signal.lfilter(num, den, psi, axis=0) ** 2, axis=0)
    if not np.all(energy > 0):
        dead = [t for t, v in zip(cfg.terms, energy) if not v > 0]
        raise ModelError(f"bf adapt: the term(s) {', '.join(dead)} are zero over this reference; expected terms the "
                         "reference excites")
    return AdaptiveBasisFeedforward(cfg.terms, theta0, np.diag(cfg.p0 / energy), J, float(cfg.forgetting),
                                    float(sc.Ts))


def _build_bf(ctx: Context) -> Parts:
    """u_ff = Psi(r) theta_ff (toolbox.parts.basis), theta_ff from :func:`bf_theta`, or adapted from it online."""
    sc = ctx.scenario
    theta = bf_theta(sc, ctx)
    front = ctx.unit_gain()
    record = ("theta_m",) if front else ()
    if sc.bf.adapt == "rls":
        ff = _adaptive_bf(ctx, theta)
        return Parts(ff, front, ctx.dob(), record + ff.records)
    return Parts(BasisFeedforward(sc.bf.terms, theta, float(sc.Ts)), front, ctx.dob(), record)


def _build_vpm(ctx: Context) -> Parts:
    sc, cfg = ctx.scenario, ctx.scenario.method
    ff = _vpm_feedforward(ctx, cfg.q_on == "u_ff")
    theta = ThetaModel("estimate", q=sc.q_tf if cfg.q_on == "theta" else None, filter_spec=cfg.q_filter,
                       Ts=float(sc.Ts))
    return Parts(ff, (theta,), ctx.dob(), ("theta_m",))


def _oracle_builder(clipped: bool):
    """theta_m of the oracle references (:mod:`toolbox.assembly.methods`): ``oracle`` feeds the true theta,
    clipped to ``[method] bounds``, through the same Q as the VPM's estimate (so theta_m is what a
    perfect estimator would give); ``oracle_raw`` feeds it unclipped and unfiltered.  Both read it
    ``oracle_preview`` samples ahead for F, and at k for the DOB."""

    def build(ctx: Context) -> Parts:
        sc, cfg, m, N = ctx.scenario, ctx.scenario.method, ctx.method, ctx.scenario.N
        ff = _vpm_feedforward(ctx, cfg.q_on == "u_ff" and clipped)
        if sc.plant.theta.kind == "table" and cfg.oracle_preview > 0:
            raise ScenarioKeyError("oracle_preview > 0 needs a theta rule that extends past the run (not a table)")
        theta_all = theta_signal(sc.plant.theta, N + cfg.oracle_preview, sc.Ts)
        q = None
        if clipped:
            if cfg.bounds is None:
                raise ScenarioKeyError(
                    f"method {m.name!r}: the oracle clips the true theta to [method] bounds = [lo, hi] and the "
                    "scenario has none; add bounds, or use 'oracle_raw' (the unbounded, unfiltered true theta)")
            theta_all = cfg.bounds.clip(theta_all)
            q = sc.q_tf if cfg.q_on == "theta" else None
        theta = ThetaModel("oracle", q=q, values=theta_all[cfg.oracle_preview:],
                           now=theta_all[:N] if cfg.oracle_preview > 0 else None, filter_spec=cfg.q_filter,
                           Ts=float(sc.Ts))
        return Parts(ff, (theta,), ctx.dob("theta_now" if cfg.oracle_preview > 0 else "theta_m"), ("theta_m",))

    return build


def _build_mvpm(ctx: Context) -> Parts:
    """The multi-parameter VPM (:mod:`toolbox.parts.mvpm`) in place of theta P: its own identification,
    estimator, filtered parameters, time-varying inverse and DOB."""
    sc, cfg, st = ctx.scenario, ctx.scenario.method, ctx.scenario.mvpm
    if cfg.q_on != "theta":
        raise ScenarioKeyError("mvpm filters its parameters by Q (q_on = 'theta'); q_on = 'u_ff' is not supported")
    mpm = model_of(sc)
    ff = MVPMFeedforward(mpm)
    front = (MVPMIdentification(mpm, cfg.qs_input),
             MVPMEstimator(mpm, int(st.window), float(st.rho), ctx.guard(ff.preview), float(st.shape_rho)),
             MVPMThetaModel(mpm, q=sc.q_tf))
    record = tuple(f"{k}_{nm}" for k in ("theta_hat", "theta_m", "phi") for nm in mpm.names) + (
        "mvpm_phi0", "mvpm_at_bound", "mvpm_zero_active", "mvpm_held", "mvpm_n_active", "mvpm_projected")
    dob = (MVPMDisturbanceObserver(mpm, sc.q_d_tf, filter_spec=cfg.q_d_filter, Ts=float(sc.Ts)),) \
        if ctx.method.dob else ()
    return Parts(ff, front, dob, record)


for _kind in (
    FeedforwardKind("none", _build_none, "no feedforward (the 'without compensation' curves of Fig. 5)",
                    takes_inverse=False),
    FeedforwardKind("fixed", _build_fixed, "the traditional fixed-model inverse z^-d M^-1 (Fig. 1)"),
    FeedforwardKind("invdyn", _build_invdyn, "model-based nonlinear feedforward: the axis library's inverse "
                    "dynamics with friction and offset, (M r'' + F_v r' + F_c s(r') + offset) / g",
                    takes_inverse=False, check_scenario=lambda sc: _axis_parameters(sc, "method invdyn")),
    FeedforwardKind("bf", _build_bf, "basis-function feedforward Psi(r) theta_ff (acc, vel, jerk, snap, coulomb, "
                    "const by finite differences), theta_ff given or fitted to the model's inverse",
                    takes_inverse=False),
    FeedforwardKind("vpm", _build_vpm, "F(z, theta) with the estimated theta, Q on theta (Fig. 3, (21)-(22))",
                    needs_estimator=True, model_gain="theta", estimated_gain=True),
    FeedforwardKind("mvpm", _build_mvpm, "the multi-parameter VPM: a gain per numerator coefficient",
                    inverses=("exact",), observes=False, model_gain="theta", estimated_gain=True,
                    check_scenario=model_of, metrics=MVPM_METRIC_KEYS,
                    inverse_hint="mvpm inverts Pv(z, theta) exactly, its zeros kept inside [mvpm] zero_radius; "
                                 "it takes no approximate inverse"),
    FeedforwardKind("oracle", _oracle_builder(clipped=True),
                    "reference: F(z, theta) with Q[clip(theta)], the true theta as a perfect estimator gives it",
                    model_gain="theta", reads_true_theta=True),
    FeedforwardKind("oracle_raw", _oracle_builder(clipped=False),
                    "reference: F(z, theta) with the raw true theta (no bounds, no Q)",
                    model_gain="theta", reads_true_theta=True),
    FeedforwardKind("table", _build_table, "u_ff from [feedforward] file, one value a sample: a learned "
                    "feedforward replayed (toolbox.learn; with a 2-DOF controller no C_y[r] is added)",
                    takes_inverse=False, check_scenario=feedforward_values),
):
    register_feedforward(_kind)


# ---------------------------------------------------------------------------- the built-in plant kind
def _plant_signals(scenario) -> dict[str, Any]:
    """What every plant kind reads of the scenario besides its model: the exogenous disturbance, the output
    feedback of (43) (amplitude, gain) and the seeded measurement noise (None where absent)."""
    dist = scenario.disturbance
    fb_dist = None
    if dist.kind == "output_cosine":
        s = dist.as_dict()
        fb_dist = (s["amplitude"], s["gain"])
    noise = scenario.noise.sample(scenario.N) if scenario.noise is not None and scenario.noise.sigma > 0 else None
    return {"disturbance": scenario.disturbance_exogenous() if dist.kind != "none" else None,
            "feedback_disturbance": fb_dist, "noise": noise}


def _variable_gain_plant(scenario) -> VariableGainPlant:
    """The plant of Fig. 1 with theta, the disturbance, the seeded noise and the switch P -> P'."""
    return VariableGainPlant(
        model=scenario.plant_tf,
        theta=scenario.theta(),
        theta_acts_on=scenario.plant.theta_acts_on,
        **_plant_signals(scenario),
        switch_model=scenario.switch_tf,
        switch_k=scenario.switch_k,
        switch_form=scenario.plant.switch.form if scenario.plant.switch is not None else "difference_equation",
    )


def _no_params(params, where: str) -> None:
    if params:
        raise ScenarioKeyError(f"{where}: the variable_gain plant takes no parameters; got {', '.join(params)}")


def _ode_plant(scenario) -> ODEPlant:
    """``[plant] kind = "ode"``: the ODE of ``[plant.params]`` (toolbox.parts.nonlinear), with the scenario's theta
    rule on its named parameter, the disturbance (43) and the seeded noise; the ``[plant]`` LTI model is its
    linear part."""
    if scenario.plant.switch is not None:
        raise ModelError("plant.switch: an ode plant has no model switch; vary a parameter with [plant.theta] "
                         "(theta_parameter) instead")
    if scenario.plant.theta_acts_on != "output":
        raise ModelError(f"plant.theta_acts_on = {scenario.plant.theta_acts_on!r}: an ode plant scales the "
                         "parameter named by [plant.params] theta_parameter instead")
    # imported here, before the loop's build (whose KeyError handler would misname a missing function), and
    # checked at every build: a structure cached in this process is not run again for code no longer trusted
    for where, path in scenario.imports():
        import_function(path, where)
    return ODEPlant(model=scenario.plant_tf, params_table=scenario.plant.params, theta=scenario.theta(),
                    Ts=float(scenario.Ts), **_plant_signals(scenario))


register_plant(PlantKind("ode", _ode_plant, check_ode_params,
                         "x' = f(x, u, p, d) by RK4 between samples: the axis library (mass, friction, offset, "
                         "saturation, encoder) or your own ODE (toolbox.parts.nonlinear)",
                         prepare=prepare_ode_params, linear_part=ode_linear_part, params_doc=ode_params_doc,
                         code_keys=FUNCTION_KEYS))
register_plant(PlantKind("variable_gain", _variable_gain_plant, _no_params,
                         "y = theta(k) P[u + d] (or P[theta (u + d)]), with the switch P -> P', (43) and noise"))


# ---------------------------------------------------------------------------- assembly
def resolve_method(scenario, method: str | Method | None) -> Method:
    """The parsed method: ``method``, or the scenario's own ``[method]``."""
    if method is None:
        method = scenario.method.method_name
    return method if isinstance(method, Method) else parse_method(method)


def resolve_estimator(scenario, estimator: str | None) -> str | None:
    """The estimator: ``estimator``, or the scenario's ``[method] estimator`` (maybe None); it must be
    registered and the scenario must have bounds."""
    est = estimator if estimator is not None else scenario.method.estimator
    if est is not None:
        estimator_kind(est)
        if scenario.method.bounds is None:
            raise ScenarioKeyError(f"estimator {est!r}: the scenario has no [method] bounds = [lo, hi]")
    return est


def estimator_record(estimator: str) -> tuple[str, ...]:
    """The signals a run records for ``estimator``: phi, theta_hat, the evaluations and its diagnostics."""
    return ESTIMATOR_RECORDED + tuple(f"estimator_{d}" for d in estimator_kind(estimator).diagnostics)


def declared_metrics(method: str | Method, estimator: str | None = None, plant: str = "variable_gain"
                     ) -> tuple[str, ...]:
    """The names of the metrics a run reports (``Result.metrics``), as its kinds declare them: the tracking
    metrics every run has (:data:`toolbox.core.metrics.METRIC_KEYS`), the estimator's when one runs beside the loop
    (``estimator`` given and a feedforward kind that ``observes``, as :func:`build_loop` places it), the
    feedforward kind's own and the plant kind's (``metrics`` of :mod:`toolbox.core.registry`'s kinds).

    Parameters
    ----------
    method : str or Method
        The method name (``FF[:INVERSE][+dob]``).
    estimator : str or None
        The estimator the run uses (None: none; resolve the scenario's own first, :func:`resolve_estimator`).
    plant : str
        The plant kind (``[plant] kind``).
    """
    kind = (method if isinstance(method, Method) else parse_method(method)).kind
    names = list(METRIC_KEYS)
    if estimator is not None and kind.observes:
        names += estimator_kind(estimator).metrics
    names += kind.metrics
    names += plant_kind(plant).metrics
    return tuple(dict.fromkeys(names))


def plant_block(scenario) -> Block:
    """The plant block of the scenario's ``[plant] kind``."""
    return plant_kind(scenario.plant.kind).build(scenario)


def _controller_blocks(scenario, feedforward: Block) -> tuple[tuple, tuple]:
    """The controller's blocks and the extra terms of u.

    One degree of freedom: u_fb = C[e_meas].  Two (``cascade``, ``two_dof``): u_fb = C_e[e_meas] - C_y[y_meas],
    and a feedforward then adds C_y[r]: with y = r the loop needs u = P^-1[r] (divided by theta for the VPM,
    (21)), and the controller gives -C_y[r] of it, so u_ff = P^-1[r] / theta + C_y[r]; the 1/theta of (21)
    scales only the inverse, the C_y[r] part undoes the controller's own feedback of the reference.  The DOB
    reads u and y, so it inverts the plant whatever the controller is."""
    kind = controller_kind(scenario.controller.kind)
    if kind.build is not None:   # the kind's own blocks (the PD's declare its gains: toolbox.parts.controllers)
        return tuple(kind.build(scenario)), ()
    ce, cy = scenario.controller_parts
    if cy is None:
        return (LTIBlock("controller", ce, "e_meas", "u_fb"),), ()
    blocks = (LTIBlock("controller", ce, "e_meas", "u_fb_e"), LTIBlock("controller_y", cy, "y_meas", "u_fb_y"),
              Sum("controller_sum", "u_fb", ((1.0, "u_fb_e"), (-1.0, "u_fb_y"))))
    if isinstance(feedforward, (ZeroFeedforward, TableFeedforward)):   # a table is the whole feedforward already
        return blocks, ()
    return blocks + (LTIBlock("feedforward_cy", cy, "r", "u_ff_cy"),), ((1.0, "u_ff_cy"),)


def _tail_blocks(scenario, ff: Block, dob: tuple, u_ilc: np.ndarray | None) -> tuple:
    """e, e_meas, the controller, the feedforward, the DOB, a learned input and u (-> actuator)."""
    controller, extra = _controller_blocks(scenario, ff)
    terms = ((1.0, "u_fb"), (1.0, "u_ff")) + extra + (((1.0, "u_d"),) if dob else ()) + \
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
        *controller,
        ff,
        *dob,
        *learned,
        *tail,
    )


def build_loop(scenario, method: str | Method | None = None, estimator: str | None = None,
               u_ilc: np.ndarray | None = None, observe: bool = True) -> Loop:
    """The blocks of Fig. 1 / Fig. 3 (with QS of Fig. 2) for ``scenario`` and ``method`` (module docstring).

    ``fixed`` uses the fixed model (theta_m = 1 in the DOB); ``vpm`` needs an estimator
    (``estimator`` or the scenario's ``[method] estimator``); with ``none`` or ``fixed`` an
    estimator only observes.  ``u_ilc`` (N samples) is a learned input added to u (ILC).  ``observe =
    False`` leaves out QS and an estimator that would only observe (the frequency-domain analysis).
    """
    m = resolve_method(scenario, method)
    if m.ilc is not None:
        raise SimulationError(f"method {m.name!r} learns over trials: use simulate() or toolbox.run.trials.run_trials")
    kind = feedforward_kind(m.feedforward)
    est = resolve_estimator(scenario, estimator) if observe or kind.needs_estimator else None
    if kind.needs_estimator and est is None:
        raise ScenarioKeyError(f"method {m.name!r}: {kind.name} needs an estimator ([method] estimator or "
                               "--estimator)")
    parts = kind.build(Context(scenario, m, est))
    N, p = scenario.N, parts.reference_preview
    ref = Reference("reference", reference_signal(scenario.reference, N, p, scenario.Ts), p)
    ident: tuple = ()
    if est is not None and kind.observes:
        cfg = scenario.method
        check_qs_input(cfg.qs_input, scenario.controller.kind, scenario.controller_parts[1] is not None)
        c = scenario.controller
        ident = (
            IdentificationSystem(model=scenario.model_tf, qs_input=cfg.qs_input, controller=scenario.controller_tf,
                                 pd=(c.kp, c.kd, float(scenario.Ts)) if c.kind == "pd" else None),
            EstimatorBlock(kind=est, settings=scenario.estimator, bounds=cfg.bounds,
                           guard=scenario.estimator.guard_for(ref.values[:N] if cfg.identification == "level"
                                                              else np.diff(ref.values[:N], prepend=0.0)),
                           identification=cfg.identification, model=scenario.model_tf,
                           bias_terms=cfg.bias_terms, Ts=float(scenario.Ts)),
        )
    blocks = (ref, plant_block(scenario), *ident, *parts.front, *_tail_blocks(scenario, parts.feedforward,
                                                                                 parts.dob, u_ilc))
    record = RECORDED + (estimator_record(est) if ident else ()) + parts.record
    record += (("u_d",) if m.dob else ()) + (("u_cmd",) if scenario.actuator else ())
    record += ("u_ilc",) if u_ilc is not None else ()
    return Loop(blocks, record)
