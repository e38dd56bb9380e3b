"""The validation step beneath the assembly: what a scenario's models imply, checked once before any run.

A :class:`~toolbox.scenario.Scenario` is data: building one checks its keys, values, files and grid, nothing
that needs its models.  :func:`validate` checks the rest, with the same error classes and messages the
constructor raised when it did this work:

* the scenario's own method is one this version can run (the method grammar, :mod:`toolbox.assembly.methods`),
  and its feedforward kind's own check (``FeedforwardKind.check_scenario``: mvpm builds its model);
* for each method that inverts the model exactly (feedforward or DOB), the model's zeros
  (:func:`check_exact_inverse`);
* the Q filters are proper, stable and of unit DC gain at Ts;
* P and P' are proper, of one order, their switch ``form`` possible
  (:func:`toolbox.parts.plant.check_plant_models`), stable unless ``allow_unstable``;
* the multi-parameter model of ``[mvpm]``, where the table is set;
* the nominal loop is stable (:func:`check_loop_stability`), with a warning where it is not somewhere in the
  bounds;
* for each method, an estimator in the loop whose QS runs a double integrator open loop gets a warning
  (:func:`check_identification`).

:func:`toolbox.load_scenario`, ``simulate``, the CLI, the sweeps' checks before their runs and the design specs
call it.  Each result is kept on the scenario (``scenario.memo``), and the costly checks are cached by the values
they read (the loop's roots by the coefficients and the thetas, the filters by their design and Ts), so a sweep
whose points share their models checks them once.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..core.registry import feedforward_kind
from ..core.systems import check_stable, coefficients, integrators, stability
from ..errors import IdentificationWarning, StabilityWarning, UnstableModelError
from ..parts.feedforward import exact_inverse
from ..parts.mvpm import MVPMSettings, model_of
from ..parts.plant import check_plant_models
from ..parts.vpm import check_qs_input
from ..scenario import Scenario, read_scenario
from .methods import ILC, Method, parse_method, scenario_method_name

__all__ = ["THETA_GRID_POINTS", "check_exact_inverse", "check_identification", "check_loop_stability", "load_scenario",
           "theta_grid", "validate"]

#: How far up the stack the loop-stability warning points (the caller of load_scenario, simulate, ...).
_STACKLEVEL = 5


def validate(scenario: Scenario, methods: Iterable[str | Method] = ()) -> Scenario:
    """Check what the scenario's models imply (module docstring) and, for each of ``methods``, its kind's own
    check; returns the scenario.  Each check runs once per scenario (and per method).

    Raises
    ------
    ModelError, UnstableModelError, ScenarioError, MethodError
        The first failing check, named as the constructor named it.
    """
    done = scenario.memo.setdefault("validated", set())
    if "" not in done:
        _check_models(scenario)
        done.add("")
    for m in methods:
        mm = m if isinstance(m, Method) else parse_method(m)
        if mm.name not in done:
            if mm.feedforward != ILC and mm.kind.check_scenario is not None:
                mm.kind.check_scenario(scenario)
            if mm.feedforward != ILC and (mm.kind.takes_inverse or mm.dob):
                check_exact_inverse(scenario, mm)
            # an estimator observes or drives the loop: the scenario's (or the method needs one: the build names it)
            if mm.feedforward != ILC and mm.kind.observes and (mm.kind.needs_estimator or scenario.method.estimator):
                check_qs_input(scenario.method.qs_input, scenario.controller.kind,
                               scenario.controller_parts[1] is not None)
            check_identification(scenario, mm)
            done.add(mm.name)
    return scenario


def _check_models(sc: Scenario) -> None:
    cfg = sc.method
    parse_method(scenario_method_name(cfg.feedforward, cfg.inverse))   # refuses what this version cannot run
    sc.q_tf, sc.q_d_tf   # proper, stable, unit DC gain (toolbox.core.filters)
    check_plant_models(sc.plant_tf, sc.switch_tf, sc.plant.switch.form if sc.plant.switch else None)
    if cfg.feedforward != ILC and feedforward_kind(cfg.feedforward).check_scenario is not None:
        feedforward_kind(cfg.feedforward).check_scenario(sc)
    if sc.mvpm != MVPMSettings():
        model_of(sc)   # parameter names, bounds and zeros checked against the model
    hint = " (set [plant] allow_unstable = true to simulate it anyway)"
    check_stable(sc.plant_tf, "plant", sc.plant.allow_unstable, hint=hint)
    if sc.plant.switch is not None:
        check_stable(sc.switch_tf, "plant.switch", sc.plant.allow_unstable, hint=hint)
    check_loop_stability(sc)


def check_exact_inverse(sc: Scenario, m: Method) -> None:
    """A method that inverts the model exactly (its feedforward or its DOB, ``inverse = "exact"``) needs the
    model's zeros inside ``zero_radius``: refused here, before any run, as the loop's build would refuse it
    (:func:`toolbox.parts.feedforward.exact_inverse`, cached there, so the build does not repeat the work)."""
    if (m.inverse or sc.method.inverse) == "exact":
        exact_inverse(sc.model_tf, "model" if sc.model else "plant (as the model)", sc.method.zero_radius)


def load_scenario(spec: str | Path | Scenario, base_dir: str | Path | None = None, where: str = "scenario"
                  ) -> Scenario:
    """A built-in scenario name, a ``.toml`` path (relative to ``base_dir`` if given: the folder of the sweep or
    design file that names it) or a Scenario, read (:func:`toolbox.scenario.read_scenario`) and validated
    (:func:`validate`): the one place a name or a file becomes a scenario to run."""
    return validate(read_scenario(spec, base_dir, where))


#: The frozen gains of every stability check (the nominal loop's, the DOB's, the design constraint's):
#: this many points from the lower to the upper bound, both included (theta_grid).
THETA_GRID_POINTS = 9


def theta_grid(bounds, points: int | None = None) -> np.ndarray:
    """The frozen thetas the stability checks use: :data:`THETA_GRID_POINTS` (or ``points``) from lo to hi;
    [1] without bounds."""
    if bounds is None:
        return np.array([1.0])
    return np.linspace(bounds.lo, bounds.hi, THETA_GRID_POINTS if points is None else points)


def check_loop_stability(scenario) -> None:
    """The frozen-theta loop theta P C / (1 + theta P C) without the DOB, with P and with P' if the plant
    switches: refused (UnstableModelError) when unstable at theta = 1 unless ``[controller]
    allow_unstable_loop``; a StabilityWarning naming theta and the pole when unstable at a point of
    :func:`theta_grid` (:func:`toolbox.analysis.check_dob_stability` adds the DOB).  Part of :func:`validate`;
    the roots are computed once per set of values they read (P, P', C and the bounds, ``_loop_roots``)."""
    cn, cd = coefficients(scenario.controller_tf)
    plants = [("P", scenario.plant_tf)] + ([("P'", scenario.switch_tf)] if scenario.switch_tf is not None else [])
    b = scenario.method.bounds
    thetas = tuple(float(t) for t in theta_grid(b)) if b is not None else ()
    for label, P in plants:
        pn, pd = coefficients(P)
        (kind, poles), unstable = _loop_roots(tuple(pn), tuple(pd), tuple(cn), tuple(cd), thetas)
        if kind == "unstable" and not scenario.controller.allow_unstable_loop:
            raise UnstableModelError(
                f"controller: the nominal closed loop with {label} (theta = 1) is unstable, poles "
                f"{', '.join(f'{p:.6g}' for p in poles)}; expected a stabilising controller (or set "
                "[controller] allow_unstable_loop = true)")
        if unstable is not None:
            theta, worst = unstable
            warnings.warn(f"{scenario.name}: the closed loop with {label} is unstable at theta = {theta:.4g} "
                          f"inside the bounds: pole {worst:.6g} (|p| = {abs(worst):.6g})",
                          StabilityWarning, stacklevel=_STACKLEVEL)


@functools.lru_cache(maxsize=1024)
def _loop_roots(pn: tuple, pd: tuple, cn: tuple, cd: tuple, thetas: tuple):
    """(stability at theta = 1, (poles)), and the first theta of ``thetas`` with an unstable loop and its
    largest pole (or None): the roots of A_P A_C + theta B_P B_C."""
    def char(theta):
        return np.polyadd(np.polymul(pd, cd), theta * np.polymul(pn, cn))

    # one pole at z = 1 at most: a plant may be a double integrator, a loop that keeps one has not stabilised it
    nominal = stability(char(1.0), max_integrators=1)
    for theta in thetas:
        kind, poles = stability(char(theta), max_integrators=1)
        if kind == "unstable":
            return nominal, (theta, poles[np.argmax(np.abs(poles))])
    return nominal, None


def check_identification(scenario: Scenario, method: Method) -> bool:
    """Warn (IdentificationWarning, naming the method and what to use instead) when ``method`` feeds on a theta
    estimate whose QS runs a double integrator open loop; returns whether it warned.  Part of :func:`validate`.

    QS drives its model P with the measured input (``qs_input = "u"``, or ``"u_minus_ud"`` without a DOB, where
    it is u), so phi = P[u] misses P[d] of any unmeasured input force d.  On the paper's single integrator that
    gap grows like d t; on a double integrator (the model of a motion axis, 1/(m s^2)) like d t^2 / 2.
    Measured on fig5b with P = ZOH of 1/s^2 and its PD, d = 0.01 constant, vpm:zpetc+dob, every estimator:
    max ``|y / theta - phi|`` = 0.5 after 10 s, 8 after 40 s, 128 after 160 s, theta_hat at a bound 87 % of the
    time, RMS theta error 0.21 (the paper's plant: 0.047, 0.197; 20 %; 0.16).  A warning, not a refusal: with
    no such force and theta on the output, phi = y / theta exactly (gap 2e-16, RMS theta error 1e-5 by the
    closed form over 40 s).  Bounded instead: ``parallel_loop`` (gap 0.094 over 160 s; RMS theta error 0.13
    without the DOB, 0.39 with it: the DOB leaves theta weakly identifiable), ``u_minus_ud`` with the DOB
    (0.29; 0.26), and ``identification = "bias"`` with its ``force`` term, which fits P[d] (RMS theta error
    0.083, never at a bound), so these do not warn.
    """
    cfg = scenario.method
    qs = cfg.qs_input
    open_loop = qs == "u" or (qs == "u_minus_ud" and not method.dob)
    fits_force = cfg.identification == "bias" and "force" in cfg.bias_terms
    if not (method.kind.needs_estimator and open_loop and not fits_force):
        return False
    if integrators(scenario.model_tf)[0] < 2:
        return False
    as_u = " (without the DOB it is u)" if qs == "u_minus_ud" else ""
    warnings.warn(
        f"{scenario.name}: {method.name} identifies theta with qs_input = {qs!r}{as_u} on a double integrator "
        "(a double pole at z = 1): QS runs it open loop, so phi = P[u] misses P[d] of any unmeasured input force, "
        "which grows as d t^2 / 2 and drives theta_hat to a bound (d = 0.01 on 1/s^2: |y/theta - phi| = 8 after "
        "40 s); exact only while no such force acts. Use qs_input = 'parallel_loop', or 'u_minus_ud' with the "
        "DOB, or identification = 'bias' with the 'force' term", IdentificationWarning, stacklevel=_STACKLEVEL)
    return True
