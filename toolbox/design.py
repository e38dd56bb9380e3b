"""Design by optimisation: gradients through the rolled loop, and tuning by NLP (CasADi + IPOPT).

The rolled loop is one CasADi expression of its design parameters, so a tracking cost over a whole
run has an exact gradient by algorithmic differentiation (reverse mode through ``mapaccum``).  The
*smooth* design parameters are declared by the blocks that own them (``Block.designables``,
:class:`toolbox.core.blocks.Designable`: the name, the scenario key, the current value, the valid values),
and each block maps their values into its own parameters symbolically (``Block.design``):

``kp``, ``kd``
    the PD controller (37) (:class:`toolbox.parts.controllers.PDController`): its numerator is
    [kp + kd/Ts, -kd/Ts] (and the parallel loop's copy of C in QS, with ``qs_input = "parallel_loop"``);
``q_cutoff_hz``, ``q_d_cutoff_hz``
    the cutoff of Q (22) (the theta model) and of Q_d (the DOB), each a 2nd-order Butterworth, through the
    closed form of scipy.signal.butter's bilinear design with prewarping (:func:`toolbox.core.filters.butter2`).
    A filter given by coefficients has no cutoff: the paper's (44) is the 62.5 Hz design at Ts = 4 ms, and a
    design that starts from it says so (``{kind = "butterworth", order = 2, cutoff_hz = 62.5}``);
``rho``
    the weight of the ``qp`` estimator (its kind's ``designable`` settings, as themselves).

:func:`smooth_parameters` is that documented set (``SMOOTH_PARAMETERS``, its names); which of them a loop
offers is for its blocks to say (:func:`design_parameters`), and a name it does not offer is refused with the
ones it does.

The cost is ``RMS(e) + u_weight * RMS(u)`` over the run (e = r - y with the true output).
Integer or non-smooth settings (the filter order, N_max, kappa, the guard, the bounds) act through
clip, sign and argmin: their derivative is zero or undefined almost everywhere.  Tune them by an
outer derivative-free search (:func:`grid_search`), as :func:`tune` does around its NLP.

:func:`tune` minimises the mean cost over training scenarios with IPOPT (``nlpsol``, shipped with
casadi) subject to box bounds and a stability constraint: the largest closed-loop pole radius, with
the DOB if the method has one, over theta on a grid of the bounds, must not exceed ``radius``.  That
constraint is evaluated with python-control (:mod:`toolbox.analysis`) inside a CasADi Callback
(finite-difference derivatives), and checked again afterwards.  The result is validated on
held-out scenarios that the optimiser did not see.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .analysis.frequency import closed_loop_poles, theta_grid
from .assembly.assemble import build_loop, resolve_estimator, resolve_method
from .assembly.methods import parse_method
from .assembly.validate import load_scenario
from .core.axes import scenario_values
from .core.blocks import Designable
from .core.filters import butter2
from .core.loop import Loop
from .core.registry import controller_kind, controller_names, estimator_kind, estimator_names
from .core.schema import check_int, check_number, check_string, check_table
from .core.trust import fragment, require_scenario
from .errors import ModelError, ScenarioError, ScenarioKeyError, ScenarioTypeError
from .parts.dob import DisturbanceObserver
from .parts.feedforward import ThetaModel, fir_inverse  # fir_inverse: the optimal FIR inverse lives with the others
from .run.simulate import simulate

__all__ = [  # noqa: F822 (SMOOTH_PARAMETERS is computed by the module's __getattr__)
    "SMOOTH_PARAMETERS", "smooth_parameters", "design_parameters", "butter2", "cost_function", "gradient",
    "apply_design", "tune", "grid_search", "TuneResult", "fir_inverse", "DesignSpec", "read_spec", "run_spec"]

#: The block classes of the built-in loops that declare design parameters (their ``design_names``), in the
#: order the docs list them, after the controller kinds' (``ControllerKind.design_names``); the estimator kinds'
#: ``designable`` settings follow.
_DECLARING = (ThetaModel, DisturbanceObserver)


def smooth_parameters() -> dict[str, str]:
    """The documented set of smooth design parameters, name -> what it is: the names the built-in blocks
    declare (``design_names``: kp, kd, q_cutoff_hz, q_d_cutoff_hz) and every registered estimator kind's
    ``designable`` settings (the qp estimator's rho; a plugin's too)."""
    out: dict[str, str] = {}
    for name in controller_names():
        for k, v in controller_kind(name).design_names.items():
            out.setdefault(k, v)
    for cls in _DECLARING:
        out.update(cls.design_names)
    for name in estimator_names():
        for f in estimator_kind(name).designable:
            out.setdefault(f, f"the {name} estimator's {f}")
    return out


def __getattr__(name: str):
    if name == "SMOOTH_PARAMETERS":   # the names of smooth_parameters(), plugins included
        return tuple(smooth_parameters())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _declarations(loop: Loop) -> dict[str, list[tuple[Any, Designable]]]:
    """name -> (block, declaration) of every design parameter the loop's blocks declare (a name may have
    several owners: the PD and the parallel loop's copy of it)."""
    out: dict[str, list[tuple[Any, Designable]]] = {}
    for b in loop.blocks:
        for p in b.designables():
            out.setdefault(p.name, []).append((b, p))
    return out


def _describe(scenario, method, estimator) -> str:
    m = resolve_method(scenario, method).name
    est = resolve_estimator(scenario, estimator)
    return f"{m}, estimator {est!r}" if est is not None else m


def _offered(loop: Loop, names: Sequence[str], what: str) -> dict[str, Designable]:
    """The declarations of ``names`` in ``loop``, in that order; a name it does not offer is refused by name, with
    the ones it does (``what`` describes the loop: method and estimator)."""
    decl = _declarations(loop)
    available = [n for n, ds in decl.items() if all(p.why is None for _, p in ds)]
    offers = f"it offers {', '.join(available)}" if available else "it offers none"
    if len(set(names)) != len(names):
        raise ScenarioKeyError(f"design: parameters {list(names)!r}: a parameter is named twice")
    out = {}
    for n in names:
        if n in decl:
            why = next((p.why for _, p in decl[n] if p.why is not None), None)
            if why is not None:
                raise ScenarioKeyError(f"design: {n!r} does not apply to this loop ({what}): {why}")
            out[n] = decl[n][0][1]
            continue
        known = smooth_parameters()
        if n in known:
            raise ScenarioKeyError(f"design: {n!r}: {known[n]} is not part of this loop ({what}; {offers})")
        raise ScenarioKeyError(f"design: {n!r} is not a smooth parameter of this loop ({what}; {offers}); tune "
                               "non-smooth settings by grid_search (the spec's [outer] table)")
    return out


def design_parameters(scenario, method: str | None = None, names: Sequence[str] | None = None,
                      estimator: str | None = None) -> dict[str, Designable]:
    """The design parameters the loop of ``scenario`` and ``method`` (default: the scenario's own) offers, as
    its blocks declare them: name -> :class:`toolbox.core.blocks.Designable` (the scenario's current value, the
    scenario key, the valid values).  With ``names``: exactly those, in that order.

    Raises
    ------
    ScenarioKeyError
        A name the loop does not offer (or, as built, cannot: a coefficient filter has no cutoff), named with
        the ones it does.
    """
    loop = build_loop(scenario, method, estimator)
    if names is None:
        return {n: ds[0][1] for n, ds in _declarations(loop).items() if all(p.why is None for _, p in ds)}
    return _offered(loop, list(names), _describe(scenario, method, estimator))


def _parameter_vector(loop: Loop, names: Sequence[str], d: ca.MX) -> ca.MX:
    """The loop's packed parameters with the design vector ``d`` (the values of ``names``) written in: each block
    that declares one of them maps its design values to its own parameters (``Block.design``: (37) for the PD,
    :func:`butter2` for a cutoff, a setting as itself), its other design parameters at their current values;
    every other entry is the loop's number."""
    pe = [ca.MX(v) for v in loop.pack_params()]
    idx = loop.param_index
    for b in loop.blocks:
        own = b.designables()
        if not any(p.name in names for p in own):
            continue
        values: dict[str, Any] = {}
        for p in own:
            if p.name in names:
                values[p.name] = d[names.index(p.name)]
            elif p.value is None:
                raise ScenarioKeyError(f"design: {b.name}: {p.why}")
            else:
                values[p.name] = p.value
        for key, expr in b.design(values).items():
            sl = idx[f"{b.name}.{key}"]
            expr = expr if isinstance(expr, ca.MX) else ca.MX(expr)
            if expr.numel() != sl.stop - sl.start:
                raise ModelError(f"design: block {b.name!r} maps its design parameters to {expr.numel()} entries of "
                                 f"{key!r}, which has {sl.stop - sl.start}")
            for j in range(sl.stop - sl.start):
                pe[sl.start + j] = expr[j]
    return ca.vertcat(*pe)


def _prepare(scenario, method: str | None, names: Sequence[str], estimator: str | None
             ) -> tuple[Loop, dict[str, Designable]]:
    """The loop and the declarations of ``names`` in it (refused by name where it does not offer one)."""
    loop = build_loop(scenario, method, estimator)
    return loop, _offered(loop, list(names), _describe(scenario, method, estimator))


def _cost(loop: Loop, N: int, names: Sequence[str], u_weight: float) -> ca.Function:
    d = ca.MX.sym("d", len(names))
    X, OUT = loop.rolled(N)(ca.DM(loop.pack_x0()), ca.DM(loop.pack_signals(N)), _parameter_vector(loop, names, d))
    e = OUT[loop.record.index("e"), :]
    J = ca.sqrt(ca.sumsqr(e) / N)
    if u_weight:
        J = J + u_weight * ca.sqrt(ca.sumsqr(OUT[loop.record.index("u"), :]) / N)
    return ca.Function("design_cost", [d], [J, ca.gradient(J, d)], ["d"], ["J", "grad"])


def cost_function(scenario, method: str, names: Sequence[str], u_weight: float = 0.0,
                  estimator: str | None = None) -> ca.Function:
    """``J(d) -> (cost, gradient)`` for the design vector d (values of ``names``, design parameters the loop's
    blocks declare: :func:`design_parameters`) on ``scenario``."""
    names = list(names)
    loop, _ = _prepare(scenario, method, names, estimator)
    return _cost(loop, scenario.N, names, u_weight)


def gradient(scenario, method: str, names: Sequence[str], values: Sequence[float] | None = None,
             u_weight: float = 0.0, estimator: str | None = None) -> dict[str, Any]:
    """The cost and its AD gradient at ``values`` (default: the scenario's own, as the blocks declare them)."""
    names = list(names)
    loop, decl = _prepare(scenario, method, names, estimator)
    vals = np.asarray(values if values is not None else [decl[n].value for n in names], float)
    J, g = _cost(loop, scenario.N, names, u_weight)(vals)
    return {"names": names, "values": vals, "cost": float(J), "gradient": np.asarray(g).ravel()}


def _apply(scenario, decl: Mapping[str, Designable], values: Sequence[float]):
    if len(values) != len(decl):
        raise ScenarioError(f"design: {len(values)} values for {len(decl)} parameters ({', '.join(decl)})")
    upd = {p.key: p.scenario_value(p.check(v, f"design: {n}")) for (n, p), v in zip(decl.items(), values)}
    return scenario.with_values(upd)


def apply_design(scenario, names: Sequence[str], values: Sequence[float], method: str | None = None,
                 estimator: str | None = None):
    """The scenario with the design values written into the keys their blocks declare (a cutoff as its
    Butterworth table); ``method``: the loop whose blocks declare them (default: the scenario's own)."""
    return _apply(scenario, design_parameters(scenario, method, names, estimator), values)


def _max_pole_radius(scenarios, method: str) -> float:
    """The largest closed-loop pole radius over every scenario, theta on the stability checks' grid of its
    bounds (:func:`toolbox.analysis.theta_grid`), the method's model gain at each, and (where the plant
    switches) both P and P'."""
    worst = 0.0
    m = parse_method(method)
    for scenario in scenarios:
        for switched in ([False, True] if scenario.plant.switch is not None else [False]):
            for th in theta_grid(scenario.method.bounds):
                poles = closed_loop_poles(scenario, m.without_ilc().name, theta=float(th),
                                          theta_m=m.kind.theta_m(float(th)), switched=switched)
                worst = max(worst, float(np.max(np.abs(poles))) if len(poles) else 0.0)
    return worst


class _RadiusCallback(ca.Callback):
    """max closed-loop pole radius of a design (python-control), for IPOPT; derivatives by finite differences.
    ``designs``: (scenario, declarations of the names) pairs (:func:`_prepare`)."""

    def __init__(self, designs, method, names):
        ca.Callback.__init__(self)
        self.designs, self.method, self.names = list(designs), method, list(names)
        self.construct("pole_radius", {"enable_fd": True, "fd_method": "central"})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(len(self.names), 1)

    def eval(self, arg):
        d = np.asarray(arg[0]).ravel()
        return [_max_pole_radius([_apply(s, decl, d) for s, decl in self.designs], self.method)]


@dataclass
class TuneResult:
    """What :func:`tune` returns: the tuned names' initial and optimal values, the cost before and after on the
    training and held-out scenarios, the largest closed-loop pole radius after, and IPOPT's status and iterations."""

    names: list
    initial: np.ndarray
    optimum: np.ndarray
    train_before: list
    train_after: list
    test_before: list
    test_after: list
    radius_after: float
    ipopt_status: str
    iterations: int
    outer: dict = field(default_factory=dict)
    #: the same radius on the held-out scenarios (not constrained: a design can fail there)
    test_radius_after: float = float("nan")


def _check_box(decl: Mapping[str, Designable], box: Mapping[str, tuple[float, float]], where: str = "design.box"
               ) -> tuple[list[float], list[float]]:
    """(lower, upper) bounds of ``box`` for the declared names: lo < hi, both values the parameter may take."""
    lbx, ubx = [], []
    for n, p in decl.items():
        lo, hi = box[n]
        if not lo < hi:
            raise ScenarioError(f"design: box for {n!r} is [{lo}, {hi}]; expected lo < hi")
        lbx.append(p.check(lo, f"{where}.{n}[0]"))
        ubx.append(p.check(hi, f"{where}.{n}[1]"))
    return lbx, ubx


def tune(train: Sequence, test: Sequence, method: str, names: Sequence[str],
         box: Mapping[str, tuple[float, float]], radius: float = 0.9995, u_weight: float = 0.0,
         estimator: str | None = None, max_iter: int = 30) -> TuneResult:
    """Minimise the mean cost over ``train`` by IPOPT in the box, subject to the pole radius <= ``radius``;
    report the cost on ``train`` and on the held-out ``test`` before and after.  The start is the first training
    scenario's design (its blocks' declared values), clipped into the box."""
    if not train:
        raise ScenarioError("design: at least one training scenario is needed")
    names = list(names)
    prepared = [_prepare(s, method, names, estimator) for s in (*train, *test)]
    decls = [decl for _, decl in prepared]
    for decl in decls[1:]:
        _check_box(decl, box)   # the box lies where every scenario's parameters may go (each Ts has its Nyquist)
    lbx, ubx = _check_box(decls[0], box)
    x0 = np.clip(np.array([decls[0][n].value for n in names]), lbx, ubx)
    d = ca.MX.sym("d", len(names))
    fns = [_cost(loop, s.N, names, u_weight) for (loop, _), s in zip(prepared, (*train, *test))]
    costs, test_costs = fns[:len(train)], fns[len(train):]
    scale = np.array([float(c(x0)[0]) for c in costs])
    scale[scale <= 0] = 1.0
    obj = sum(c(d)[0] / s for c, s in zip(costs, scale)) / len(costs)   # each scenario's cost relative to its start
    # every training scenario (and P' where its plant switches) must stay inside the radius
    train_designs = list(zip(train, decls[:len(train)]))
    test_designs = list(zip(test, decls[len(train):]))
    rad = _RadiusCallback(train_designs, method, names)
    solver = ca.nlpsol("tune", "ipopt", {"x": d, "f": obj, "g": rad(d)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter,
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.sb": "yes",
                        "ipopt.bound_relax_factor": 0.0})  # the box is the box: no relaxation past it
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=-np.inf, ubg=radius)
    xopt = np.asarray(sol["x"]).ravel()
    stats = solver.stats()

    def values(fns, x):
        return [float(f(x)[0]) for f in fns]

    def radius_at(designs, x):
        return _max_pole_radius([_apply(s, decl, x) for s, decl in designs], method)

    return TuneResult(
        names=names, initial=x0, optimum=xopt,
        train_before=values(costs, x0), train_after=values(costs, xopt),
        test_before=values(test_costs, x0), test_after=values(test_costs, xopt),
        radius_after=radius_at(train_designs, xopt),  # afterwards
        test_radius_after=radius_at(test_designs, xopt) if test else float("nan"),
        ipopt_status=str(stats.get("return_status")),
        iterations=int(stats.get("iter_count", -1)))


def grid_search(scenarios: Sequence, method: str, grid: Mapping[str, Sequence[Any]],
                estimator: str | None = None) -> dict[str, Any]:
    """Derivative-free search of non-smooth settings (dotted scenario keys or sweep-derived axes such as
    ``bounds_width``): the mean RMS error over ``scenarios`` at every grid point; returns the best."""
    keys = list(grid)
    rows = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        point = dict(zip(keys, combo))
        vals = scenario_values(point)
        cost = float(np.mean([simulate(s.with_values(vals), method, estimator=estimator).metrics["rms_e"]
                              for s in scenarios]))
        rows.append({**point, "mean_rms_e": cost})
    best = min(rows, key=lambda r: r["mean_rms_e"])
    return {"rows": rows, "best": best}


_SPEC_KEYS = ("method", "parameters", "box", "train", "test", "radius", "u_weight", "max_iter", "values", "outer",
              "estimator")


#: Grid points of a spec's [outer] table at most (each point runs every training scenario): a bound on a typo.
MAX_OUTER_POINTS = 10_000
#: IPOPT iterations a spec may ask for at most.
MAX_ITER = 10_000


@dataclass(frozen=True)
class DesignSpec:
    """A design spec read and validated (:func:`read_spec`): every value checked, every scenario loaded, before
    anything runs."""

    method: str
    names: tuple[str, ...]
    box: dict
    train: tuple
    test: tuple
    radius: float
    u_weight: float
    max_iter: int
    outer: dict
    estimator: str | None


def _string_list(value: Any, where: str, allow_empty: bool = False) -> list[str]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or (not value and not allow_empty):
        raise ScenarioTypeError(f"{where} = {fragment(value)}: expected a {'' if allow_empty else 'non-empty '}list "
                                "of names")
    return [check_string(v, f"{where}[{i}]") for i, v in enumerate(value)]


def read_spec(spec: Mapping[str, Any], base_dir=None) -> DesignSpec:
    """Validate a design spec (:func:`run_spec`'s docstring) and load its scenarios; nothing runs.

    Raises
    ------
    ToolboxError
        The first bad key or value, named (ScenarioKeyError, ScenarioTypeError, MethodError, UntrustedPathError,
        UntrustedImportError, ...).
    """
    check_table(spec, "design", _SPEC_KEYS, required=("method", "parameters", "box", "train"))
    method = check_string(spec["method"], "design.method")
    if parse_method(method).ilc is not None:
        raise ScenarioError(f"design.method = {method!r}: learns over trials; a design tunes single-run methods")
    names = _string_list(spec["parameters"], "design.parameters")
    known = smooth_parameters()
    for n in names:
        if n not in known:
            raise ScenarioKeyError(f"design.parameters: {fragment(n)} is not a smooth parameter "
                                   f"({', '.join(known)}); tune non-smooth settings by grid_search (the "
                                   "spec's [outer] table)")
    if len(set(names)) != len(names):
        raise ScenarioKeyError(f"design.parameters = {names!r}: a parameter is named twice")
    box_t = check_table(spec["box"], "design.box", tuple(names), required=tuple(names))
    box = {}
    for n in names:
        b = box_t[n]
        if isinstance(b, (str, bytes, Mapping)) or not isinstance(b, (list, tuple)) or len(b) != 2:
            raise ScenarioTypeError(f"design.box.{n} = {fragment(b)}: expected [lo, hi]")
        lo, hi = check_number(b[0], f"design.box.{n}[0]"), check_number(b[1], f"design.box.{n}[1]")
        if not lo < hi:
            raise ScenarioError(f"design.box.{n} = [{lo}, {hi}]: expected lo < hi")
        box[n] = (lo, hi)
    radius = check_number(spec.get("radius", 0.9995), "design.radius", positive=True)
    if radius > 1.0:
        raise ScenarioTypeError(f"design.radius = {radius!r}: expected a pole radius in (0, 1]")
    u_weight = check_number(spec.get("u_weight", 0.0), "design.u_weight", nonnegative=True)
    max_iter = check_int(spec.get("max_iter", 30), "design.max_iter", minimum=1)
    if max_iter > MAX_ITER:
        raise ScenarioTypeError(f"design.max_iter = {max_iter}: expected at most {MAX_ITER} (MAX_ITER)")
    est = spec.get("estimator")
    if est is not None:
        est = check_string(est, "design.estimator", estimator_names())
    values = dict(check_table(spec.get("values", {}), "design.values"))
    outer = dict(check_table(spec.get("outer", {}), "design.outer"))
    points = 1
    for k, v in outer.items():
        if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (list, tuple)) or not v:
            raise ScenarioTypeError(f"design.outer.{k} = {fragment(v)}: expected a non-empty list of values")
        points *= len(v)
    if points > MAX_OUTER_POINTS:
        raise ScenarioError(f"design.outer: {points} grid points; expected at most {MAX_OUTER_POINTS} "
                            "(MAX_OUTER_POINTS)")

    def load(name, where):
        sc = load_scenario(name, base_dir, where)   # a file the spec names lies in its folder (toolbox.core.trust)
        require_scenario(sc)   # code it names is trusted, before any of the design runs
        sc = sc.with_values(values) if values else sc
        # each parameter is declared by a block of each scenario's loop (a pd controller, a Butterworth filter),
        # and the box lies where each may go
        _check_box(design_parameters(sc, method, names, est), box)
        for k, v in outer.items():
            for x in v:
                sc.with_values(scenario_values({k: x}))   # each outer value, one at a time
        return sc

    train = tuple(load(n, f"design.train[{i}]") for i, n in enumerate(_string_list(spec["train"], "design.train")))
    test = tuple(load(n, f"design.test[{i}]") for i, n in enumerate(_string_list(spec.get("test", []), "design.test",
                                                                                  allow_empty=True)))
    return DesignSpec(method, tuple(names), box, train, test, radius, u_weight, max_iter, outer, est)


def run_spec(spec: Mapping[str, Any], base_dir=None) -> dict[str, Any]:
    """A design spec (TOML; ``python -m toolbox design SPEC.toml --out DIR``)::

        method = "fixed+dob"
        parameters = ["kd", "q_d_cutoff_hz"]
        train = ["fig5b", "fig5d"]          # built-in names or scenario files (inside the spec's folder)
        test = ["fig5a", "fig5e"]           # held out: the optimiser never sees them
        radius = 0.9995                     # max closed-loop pole radius over theta in the bounds
        [box]
        kd = [5.0, 20.0]
        q_d_cutoff_hz = [2.0, 100.0]
        [values]                            # set on every scenario first (e.g. a Butterworth Q_d to tune)
        "method.q_d_filter" = {kind = "butterworth", order = 2, cutoff_hz = 62.5}
        [outer]                             # optional derivative-free grid over non-smooth settings, first
        bounds_width = [0.4, 0.6]

    The spec is validated whole first (:func:`read_spec`).
    """
    d = read_spec(spec, base_dir)
    train, test = list(d.train), list(d.test)
    out: dict[str, Any] = {}
    if d.outer:
        gs = grid_search(train, d.method, d.outer, d.estimator)
        best = {k: v for k, v in gs["best"].items() if k != "mean_rms_e"}
        train = [s.with_values(scenario_values(best)) for s in train]
        test = [s.with_values(scenario_values(best)) for s in test]
        out["outer"] = gs
    res = tune(train, test, d.method, list(d.names), d.box, d.radius, d.u_weight, d.estimator, d.max_iter)
    out["result"] = res
    return out
