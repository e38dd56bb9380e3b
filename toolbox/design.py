"""Design by optimisation: gradients through the rolled loop, and tuning by NLP (CasADi + IPOPT).

The rolled loop is one CasADi expression of its design parameters, so a tracking cost over a whole
run has an exact gradient by algorithmic differentiation (reverse mode through ``mapaccum``).  The
*smooth* design parameters are mapped into the loop's parameter vector symbolically:

``kp``, ``kd``
    the PD controller (37): its numerator is [kp + kd/Ts, -kd/Ts] (a ``pd`` controller);
``q_cutoff_hz``, ``q_d_cutoff_hz``
    the cutoff of Q (22) and of Q_d, each a 2nd-order Butterworth (the paper's (44) is the one at
    62.5 Hz), through the closed form of scipy.signal.butter's bilinear design with prewarping:
    K = tan(pi fc Ts), b = [K^2, 2 K^2, K^2] / n, a = [2 (K^2 - 1), 1 - sqrt(2) K + K^2] / n,
    n = 1 + sqrt(2) K + K^2;
``rho``
    the weight of the ``qp`` estimator.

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
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .analysis.frequency import closed_loop_poles, theta_grid
from .assembly.assemble import build_loop
from .assembly.methods import parse_method
from .assembly.validate import load_scenario
from .core.axes import scenario_values
from .core.filters import PAPER_Q, butterworth_table
from .core.registry import estimator_names
from .core.schema import check_int, check_number, check_string, check_table
from .core.trust import fragment, require_scenario
from .errors import ScenarioError, ScenarioKeyError, ScenarioTypeError
from .parts.feedforward import fir_inverse  # the optimal FIR inverse by QP lives with the other inverses
from .run.simulate import simulate

__all__ = ["SMOOTH_PARAMETERS", "butter2", "cost_function", "gradient", "apply_design", "tune", "grid_search",
           "TuneResult", "fir_inverse", "DesignSpec", "read_spec", "run_spec"]

SMOOTH_PARAMETERS = ("kp", "kd", "q_cutoff_hz", "q_d_cutoff_hz", "rho")


def butter2(fc, Ts):
    """2nd-order digital Butterworth low-pass (scipy.signal.butter(2, fc, fs=1/Ts)), symbolic in fc:
    the numerator b (3) and the denominator's a (2), normalised by den[0] (the DirectForm layout)."""
    K = ca.tan(math.pi * fc * Ts)
    n = 1 + math.sqrt(2.0) * K + K * K
    b = ca.vertcat(K * K, 2 * K * K, K * K) / n
    a = ca.vertcat(2 * (K * K - 1), 1 - math.sqrt(2.0) * K + K * K) / n
    return b, a


def _current(scenario, name: str) -> float:
    cfg = scenario.method
    if name in ("kp", "kd"):
        if scenario.controller.kind != "pd":
            raise ScenarioKeyError(
                f"design: {name!r} needs a pd controller, the scenario has {scenario.controller.kind!r}")
        return float(getattr(scenario.controller, name))
    if name in ("q_cutoff_hz", "q_d_cutoff_hz"):
        spec = cfg.q_filter if name == "q_cutoff_hz" else cfg.q_d_filter
        if spec.kind == "butterworth" and spec.order == 2:
            return float(spec.cutoff_hz)
        # the paper's (44) is the 62.5 Hz design at Ts = 4 ms; other coefficient filters have no cutoff
        if spec == PAPER_Q and abs(scenario.Ts - 0.004) < 1e-12:
            return 62.5
        key = "method.q_filter" if name == "q_cutoff_hz" else "method.q_d_filter"
        raise ScenarioKeyError(f"design: {name!r} needs {key} = {{kind = 'butterworth', order = 2, cutoff_hz}}")
    if name == "rho":
        return float(scenario.estimator.qp.rho)
    raise ScenarioKeyError(f"design: {name!r} is not a smooth parameter ({', '.join(SMOOTH_PARAMETERS)}); tune "
                           "non-smooth settings by grid_search (the spec's [outer] table)")


def _parameter_vector(loop, scenario, names: Sequence[str], d: ca.MX) -> ca.MX:
    p0 = loop.pack_params()
    idx = loop.param_index
    pe = [ca.MX(v) for v in p0]

    def need(key, why):
        if key not in idx:
            raise ScenarioKeyError(f"design: {why} is not part of this loop (no {key!r}); check the method")
        return idx[key]

    for i, name in enumerate(names):
        if name == "kp" or name == "kd":
            sl = need("controller.b", "the PD controller")
            kp = d[names.index("kp")] if "kp" in names else _current(scenario, "kp")
            kd = d[names.index("kd")] if "kd" in names else _current(scenario, "kd")
            pe[sl.start] = kp + kd / scenario.Ts
            pe[sl.start + 1] = -kd / scenario.Ts
        elif name in ("q_cutoff_hz", "q_d_cutoff_hz"):
            bkey, akey = ("theta_model.b", "theta_model.a") if name == "q_cutoff_hz" else ("dob.qd_b", "dob.qd_a")
            bs, as_ = need(bkey, "Q on theta" if name == "q_cutoff_hz" else "the DOB's Q_d"), need(akey, name)
            b, a = butter2(d[i], scenario.Ts)
            for j in range(3):
                pe[bs.start + j] = b[j]
            for j in range(2):
                pe[as_.start + j] = a[j]
        elif name == "rho":
            sl = need("estimator.rho", "the qp estimator's rho")
            pe[sl.start] = d[i]
        else:
            raise ScenarioKeyError(f"design: unknown parameter {name!r}; smooth parameters: "
                                   f"{', '.join(SMOOTH_PARAMETERS)}")
    return ca.vertcat(*pe)


def cost_function(scenario, method: str, names: Sequence[str], u_weight: float = 0.0,
                  estimator: str | None = None) -> ca.Function:
    """``J(d) -> (cost, gradient)`` for the design vector d (values of ``names``) on ``scenario``."""
    names = list(names)
    for n in names:
        if n not in SMOOTH_PARAMETERS:
            raise ScenarioKeyError(f"design: {n!r} is not a smooth parameter ({', '.join(SMOOTH_PARAMETERS)}); "
                                   "tune it by grid_search")
    loop = build_loop(scenario, method, estimator)
    N = scenario.N
    d = ca.MX.sym("d", len(names))
    X, OUT = loop.rolled(N)(ca.DM(loop.pack_x0()), ca.DM(loop.pack_signals(N)), _parameter_vector(loop, scenario,
                                                                                                    names, d))
    e = OUT[loop.record.index("e"), :]
    J = ca.sqrt(ca.sumsqr(e) / N)
    if u_weight:
        J = J + u_weight * ca.sqrt(ca.sumsqr(OUT[loop.record.index("u"), :]) / N)
    return ca.Function("design_cost", [d], [J, ca.gradient(J, d)], ["d"], ["J", "grad"])


def gradient(scenario, method: str, names: Sequence[str], values: Sequence[float] | None = None,
             u_weight: float = 0.0, estimator: str | None = None) -> dict[str, Any]:
    """The cost and its AD gradient at ``values`` (default: the scenario's own)."""
    vals = np.asarray(values if values is not None else [_current(scenario, n) for n in names], float)
    J, g = cost_function(scenario, method, names, u_weight, estimator)(vals)
    return {"names": list(names), "values": vals, "cost": float(J), "gradient": np.asarray(g).ravel()}


def apply_design(scenario, names: Sequence[str], values: Sequence[float]):
    """The scenario with the design values written into its keys (filters as Butterworth designs)."""
    upd: dict[str, Any] = {}
    for n, v in zip(names, values):
        v = float(v)
        if n in ("kp", "kd"):
            upd[f"controller.{n}"] = v
        elif n == "q_cutoff_hz":
            upd["method.q_filter"] = butterworth_table(v)
        elif n == "q_d_cutoff_hz":
            upd["method.q_d_filter"] = butterworth_table(v)
        elif n == "rho":
            upd["estimator"] = {**scenario.estimator.to_table(), "qp": {**scenario.estimator.to_table()["qp"],
                                                                         "rho": v}}
        else:
            raise ScenarioKeyError(f"design: unknown parameter {n!r}")
    return scenario.with_values(upd)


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
    """max closed-loop pole radius of a design (python-control), for IPOPT; derivatives by finite differences."""

    def __init__(self, scenarios, method, names):
        ca.Callback.__init__(self)
        self.scenarios, self.method, self.names = list(scenarios), method, list(names)
        self.construct("pole_radius", {"enable_fd": True, "fd_method": "central"})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(len(self.names), 1)

    def eval(self, arg):
        d = np.asarray(arg[0]).ravel()
        return [_max_pole_radius([apply_design(s, self.names, d) for s in self.scenarios], self.method)]


@dataclass
class TuneResult:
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


def tune(train: Sequence, test: Sequence, method: str, names: Sequence[str],
         box: Mapping[str, tuple[float, float]], radius: float = 0.9995, u_weight: float = 0.0,
         estimator: str | None = None, max_iter: int = 30) -> TuneResult:
    """Minimise the mean cost over ``train`` by IPOPT in the box, subject to the pole radius <= ``radius``;
    report the cost on ``train`` and on the held-out ``test`` before and after."""
    if not train:
        raise ScenarioError("design: at least one training scenario is needed")
    names = list(names)
    x0 = np.array([_current(train[0], n) for n in names])
    lbx = [box[n][0] for n in names]
    ubx = [box[n][1] for n in names]
    for n, lo, hi in zip(names, lbx, ubx):
        if not lo < hi:
            raise ScenarioError(f"design: box for {n!r} is [{lo}, {hi}]; expected lo < hi")
    x0 = np.clip(x0, lbx, ubx)
    d = ca.MX.sym("d", len(names))
    costs = [cost_function(s, method, names, u_weight, estimator) for s in train]
    test_costs = [cost_function(s, method, names, u_weight, estimator) for s in test]
    scale = np.array([float(c(x0)[0]) for c in costs])
    scale[scale <= 0] = 1.0
    obj = sum(c(d)[0] / s for c, s in zip(costs, scale)) / len(costs)   # each scenario's cost relative to its start
    # every training scenario (and P' where its plant switches) must stay inside the radius
    rad = _RadiusCallback(train, method, names)
    solver = ca.nlpsol("tune", "ipopt", {"x": d, "f": obj, "g": rad(d)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter,
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.sb": "yes",
                        "ipopt.bound_relax_factor": 0.0})  # the box is the box: no relaxation past it
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=-np.inf, ubg=radius)
    xopt = np.asarray(sol["x"]).ravel()
    stats = solver.stats()

    def values(fns, x):
        return [float(f(x)[0]) for f in fns]

    return TuneResult(
        names=names, initial=x0, optimum=xopt,
        train_before=values(costs, x0), train_after=values(costs, xopt),
        test_before=values(test_costs, x0), test_after=values(test_costs, xopt),
        radius_after=_max_pole_radius([apply_design(s, names, xopt) for s in train], method),  # afterwards
        test_radius_after=_max_pole_radius([apply_design(s, names, xopt) for s in test], method) if test else
        float("nan"),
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
    for n in names:
        if n not in SMOOTH_PARAMETERS:
            raise ScenarioKeyError(f"design.parameters: {fragment(n)} is not a smooth parameter "
                                   f"({', '.join(SMOOTH_PARAMETERS)}); tune non-smooth settings by grid_search (the "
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
        for n in names:
            _current(sc, n)   # each parameter applies to each scenario (a pd controller, a Butterworth filter)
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
