"""Frequency-domain analysis of the loop of Fig. 3 (python-control), and discrete poles as modes.

The linear part of the loop is assembled with ``control.interconnect`` from the *same
block objects the simulator rolls* (``toolbox.run.simulate.build_loop``): each block's
``lti(op)`` gives its python-control systems with theta frozen at the operating point
``op`` (``theta`` of the plant, ``theta_m`` of the model, ``switched`` for P'), named by
the loop's signal names, so nothing is retyped by hand.

* :func:`disturbance_to_error`: H_DE (no DOB) and H'_DE (with the DOB), from the input
  disturbance ``d_ext`` to ``e`` (eqs. (28), (32)).
* :func:`eq28_gap`: ``|H'_DE - H_DE (1 - z^-p Q_d)|`` / ``|H_DE|`` over frequency; zero to
  rounding when model = plant (the DOB turns d into (1 - z^-p Q_d) d), and the measured
  gap under model mismatch.
* :func:`closed_loop_poles`, :func:`dob_inner_loop_poles`: robust stability over a grid.
* :func:`pole_info`, :func:`fit_alternating_decay`: the exact inverse of the paper's plant
  (36) has its pole at the plant zero z = -0.99724, a sign-alternating mode that decays
  slowly; these state what such a pole means and measure what a simulation shows of it.
"""

from __future__ import annotations

import cmath
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import control
import numpy as np

from ..assembly.assemble import build_loop
from ..assembly.methods import Method, parse_method
from ..assembly.validate import THETA_GRID_POINTS, check_loop_stability, theta_grid
from ..core.blocks import Sum
from ..core.registry import estimator_names
from ..errors import ModelError, StabilityWarning
from ..parts.estimators import identifications

__all__ = ["pole_info", "fit_alternating_decay", "frequency_grid", "freq_response", "loop_systems", "analysis_loop",
           "analysis_estimator", "interconnect", "disturbance_to_error", "eq28_gap", "interconnected_a",
           "closed_loop_poles", "dob_inner_loop_poles", "stability_margin", "THETA_GRID_POINTS", "theta_grid",
           "check_loop_stability", "DOB_CHECK_CACHE_SIZE", "MISMATCHED_POINTS", "frozen_points",
           "unstable_frozen_points", "check_dob_stability"]


def pole_info(z: complex, Ts: float) -> dict[str, float]:
    """The continuous-time equivalent of a discrete pole ``z`` (s = ln(z) / Ts).

    Returns ``|z|``, natural frequency ``wn`` [rad/s], damping ratio ``zeta``,
    time constant ``tau = -1 / Re(s)`` [s] (inf on the unit circle) and the
    number of samples ``n_e`` for the mode to decay by e.
    """
    z = complex(z)
    if z == 0:
        return {"abs": 0.0, "wn": math.inf, "zeta": 1.0, "tau": 0.0, "n_e": 0.0}
    s = cmath.log(z) / Ts
    wn = abs(s)
    tau = math.inf if s.real >= 0 else -1.0 / s.real
    return {"abs": abs(z), "wn": wn, "zeta": -s.real / wn if wn > 0 else 1.0, "tau": tau,
            "n_e": tau / Ts if math.isfinite(tau) else math.inf}


def fit_alternating_decay(u: np.ndarray, Ts: float, t_start: float = 0.0, t_end: float = 5.0) -> dict[str, float]:
    """Fit ``|u(k) - u(k+1)| / 2 ~ c exp(-t / tau)`` on [t_start, t_end]: the envelope of a
    sign-alternating mode riding on a slowly varying signal.

    The half first difference removes the slow part to first order (its residue is
    ``|du/dt|`` Ts / 2) and keeps the alternating amplitude.  Returns ``c``, ``tau`` and
    the RMS relative residual of the log-linear fit.
    """
    u = np.asarray(u, dtype=float)
    k0, k1 = int(round(t_start / Ts)), int(round(t_end / Ts))
    env = np.abs(u[k0 + 1:k1 + 1] - u[k0:k1]) / 2.0
    t = np.arange(k0, k1) * Ts
    keep = env > 0
    slope, intercept = np.polyfit(t[keep], np.log(env[keep]), 1)
    resid = np.log(env[keep]) - (slope * t[keep] + intercept)
    return {"c": float(math.exp(intercept)), "tau": float(-1.0 / slope) if slope < 0 else math.inf,
            "fit_rms_log_residual": float(np.sqrt(np.mean(resid ** 2)))}


# ---------------------------------------------------------------------------- loop in python-control
def frequency_grid(Ts: float, n: int = 400, w_min: float = 1e-3) -> np.ndarray:
    """A log grid from ``w_min`` rad/s to the Nyquist frequency pi/Ts."""
    return np.logspace(np.log10(w_min), np.log10(np.pi / Ts), n)


def freq_response(sys: control.LTI, w: np.ndarray, Ts: float) -> np.ndarray:
    """Complex response of a discrete SISO system at e^{j w Ts}."""
    return np.asarray(sys(np.exp(1j * np.asarray(w) * Ts))).reshape(-1)


def loop_systems(loop, op: Mapping[str, Any]) -> list:
    """Every block's python-control systems at the operating point ``op`` (blocks' ``lti``)."""
    out = []
    for b in loop.blocks:
        out.extend(b.lti(op))
    return out


def analysis_estimator(scenario) -> str:
    """An estimator to build a loop with for the frozen-theta analysis: the scenario's own if it runs the
    scenario's ``[method] identification``, else the first registered kind that declares that mode
    (``EstimatorKind.identifications``).  Which one does not change the analysis: no estimator has an LTI
    form (``Block.lti`` is empty), theta is frozen at the operating point instead.

    Raises
    ------
    ModelError
        No registered estimator runs the scenario's identification mode.
    """
    cfg = scenario.method
    own = cfg.estimator
    if own is not None and cfg.identification in identifications(own):
        return own
    able = [name for name in estimator_names() if cfg.identification in identifications(name)]
    if not able:
        raise ModelError(f"method.identification = {cfg.identification!r}: no registered estimator runs it")
    return able[0]


def analysis_loop(scenario, method: str):
    """The simulator's loop for ``method``, as the frozen-theta analyses (here and :mod:`toolbox.run.basis_ilc`)
    linearise it.

    The estimator is irrelevant at a frozen theta (it has no LTI form), so it is dropped, except that vpm needs
    one to build (:func:`analysis_estimator`).

    Parameters
    ----------
    scenario : Scenario
    method : str
        A method name (:mod:`toolbox.assembly.methods`).

    Returns
    -------
    Loop
        The loop :func:`toolbox.assembly.assemble.build_loop` builds, whose blocks' ``lti`` give
        :func:`loop_systems`.
    """
    if parse_method(method).kind.needs_estimator:
        return build_loop(scenario, method, analysis_estimator(scenario))
    return build_loop(scenario, method, observe=False)


def interconnect(systems: list, inputs: Sequence[str], outputs: Sequence[str]) -> control.StateSpace:
    """The blocks' systems joined by signal name, from ``inputs`` to ``outputs``.

    Parameters
    ----------
    systems : list of control.StateSpace
        Named systems (:func:`loop_systems`).
    inputs, outputs : sequence of str
        Signal names of the interconnection's inputs and outputs.

    Returns
    -------
    control.StateSpace
        A plain state-space system (python-control's ``InterconnectedSystem`` dropped: later arithmetic on it
        is the ordinary one).
    """
    sys = control.interconnect(systems, inplist=list(inputs), outlist=list(outputs), check_unused=False)
    return control.ss(sys.A, sys.B, sys.C, sys.D, sys.dt)


def disturbance_to_error(scenario, method: str = "fixed", theta: float = 1.0, theta_m: float = 1.0,
                         switched: bool = False) -> control.StateSpace:
    """The transfer function from the input disturbance to the tracking error e = r - y.

    ``method`` without ``+dob`` gives H_DE, with it H'_DE.  ``theta`` is the plant's frozen
    gain, ``theta_m`` the model's (in the DOB's Pv = theta_m P); ``switched`` uses P'.
    """
    loop = analysis_loop(scenario, method)
    op = {"theta": theta, "theta_m": theta_m, "switched": switched}
    return interconnect(loop_systems(loop, op), ["d_ext"], ["e"])


def eq28_gap(scenario, w: np.ndarray, theta: float = 1.0, theta_m: float = 1.0, switched: bool = False,
             method: str = "fixed") -> dict[str, np.ndarray]:
    """The two sides of eq. (28) and their gaps over ``w``.

    Returns H_DE, H'_DE and the prediction H_DE (1 - z^-p Q_d) (p: the DOB's delay, 1 for
    the paper's plant), the complex relative gap ``|H'_DE - pred|`` / ``|H_DE|`` and the magnitude
    gap | ``|H'_DE|`` - ``|pred|`` | / ``|H_DE|``.  All three use the same, true plant.
    """
    H = freq_response(disturbance_to_error(scenario, method, theta, theta_m, switched), w, scenario.Ts)
    Hd = freq_response(disturbance_to_error(scenario, method + "+dob", theta, theta_m, switched), w, scenario.Ts)
    dob = next(b for b in analysis_loop(scenario, method + "+dob").blocks if b.name == "dob")
    z = np.exp(1j * w * scenario.Ts)
    pred = H * (1.0 - z ** (-dob.inverse_delay) * freq_response(scenario.q_d_tf, w, scenario.Ts))
    return {"w": w, "H_DE": H, "H_DE_dob": Hd, "prediction": pred,
            "complex_gap": np.abs(Hd - pred) / np.abs(H),
            "magnitude_gap": np.abs(np.abs(Hd) - np.abs(pred)) / np.abs(H)}


def interconnected_a(systems: Sequence) -> np.ndarray:
    """The state matrix of the systems connected by signal name, as ``control.interconnect`` connects them.

    Each input is driven by the output of the same name (inputs no system outputs are exogenous and leave
    the state matrix alone).  With every system x+ = A x + B u, y = C x + D u stacked, and the connection
    u = M y + (exogenous): y = (I - D M)^-1 C x, so A_cl = A + B M (I - D M)^-1 C.  The same matrix as
    ``control.interconnect(...).A`` (tests/test_dob.py compares their poles); ``interconnect`` builds a
    nonlinear interconnected system and linearises it numerically, which costs ~10 ms a loop against
    ~0.1 ms here, and the stability checks assemble hundreds of loops.
    """
    mats, ins, outs = [], [], []
    for s in systems:
        ss = s if isinstance(s, control.StateSpace) else control.ss(s)
        mats.append((np.atleast_2d(ss.A), np.atleast_2d(ss.B), np.atleast_2d(ss.C), np.atleast_2d(ss.D)))
        ins.extend(ss.input_labels)
        outs.extend(ss.output_labels)
    nx = sum(A.shape[0] for A, _, _, _ in mats)
    A = np.zeros((nx, nx))
    B = np.zeros((nx, len(ins)))
    C = np.zeros((len(outs), nx))
    D = np.zeros((len(outs), len(ins)))
    i = j = k = 0
    for Ai, Bi, Ci, Di in mats:
        n, m, q = Ai.shape[0], Di.shape[1], Di.shape[0]
        A[i:i + n, i:i + n], B[i:i + n, j:j + m], C[k:k + q, i:i + n], D[k:k + q, j:j + m] = Ai, Bi, Ci, Di
        i, j, k = i + n, j + m, k + q
    where = {}
    for idx, name in enumerate(outs):
        if name in where:
            raise ValueError(f"interconnected_a: signal {name!r} is the output of two systems")
        where[name] = idx
    M = np.zeros((len(ins), len(outs)))
    for idx, name in enumerate(ins):
        if name in where:
            M[idx, where[name]] = 1.0
    Y = np.linalg.solve(np.eye(len(outs)) - D @ M, C)
    return A + B @ M @ Y


def closed_loop_poles(scenario, method: str = "fixed", theta: float = 1.0, theta_m: float = 1.0,
                      switched: bool = False, loop=None) -> np.ndarray:
    """Poles of the whole linear loop (plant, controller, DOB if ``+dob``) at the operating point
    (``loop``: the analysis loop of ``method``, if already built): the eigenvalues of
    :func:`interconnected_a` of the blocks' python-control systems."""
    loop = loop if loop is not None else analysis_loop(scenario, method)
    op = {"theta": theta, "theta_m": theta_m, "switched": switched}
    A = interconnected_a(loop_systems(loop, op))
    return np.linalg.eigvals(A) if A.size else np.zeros(0, complex)


def dob_inner_loop_poles(scenario, theta: float = 1.0, theta_m: float = 1.0, switched: bool = False,
                         method: str = "fixed+dob") -> np.ndarray:
    """Poles of the DOB's inner loop: plant and DOB closed through u = u_c + u_d, without C."""

    loop = analysis_loop(scenario, method)
    op = {"theta": theta, "theta_m": theta_m, "switched": switched}
    keep = [b for b in loop.blocks if b.name in ("plant", "dob")]
    systems = [s for b in keep for s in b.lti(op)] + Sum("inner", "u", ((1.0, "u_c"), (1.0, "u_d"))).lti(op)
    return np.asarray(interconnect(systems, ["u_c"], ["y"]).poles())


def stability_margin(poles: np.ndarray, exclude: Sequence[complex] = (), tol: float = 1e-6) -> float:
    """1 - max ``|p|`` over ``poles`` (positive when all are strictly inside the unit circle),
    leaving out poles within ``tol`` of ``exclude``.

    The DOB's inner loop makes the plant behave like its model, so it keeps the model's own
    poles on the circle (the paper's integrator); pass them as ``exclude`` to measure what
    the DOB adds.
    """
    p = np.asarray(poles, complex)
    for x in exclude:
        p = p[np.abs(p - x) > tol]
    return float(1.0 - np.max(np.abs(p))) if p.size else 1.0


_DOB_CHECKED: dict = {}
#: Loop designs whose frozen-theta check is remembered (a sweep over designs keeps the latest).
DOB_CHECK_CACHE_SIZE = 256
#: For estimating methods, every mismatched (theta, theta_m) pair of a coarser grid of this many points (an
#: estimate held at a bound while theta is elsewhere), besides the matched pairs on :func:`theta_grid`.
MISMATCHED_POINTS = 3


def frozen_points(scenario, method) -> list[tuple[float, float]]:
    """The frozen (theta, theta_m) pairs :func:`unstable_frozen_points` checks for ``method``.

    theta_m = 1 for the fixed models; theta_m = theta (the matched model) for the oracle references; for
    the estimating methods (vpm, mvpm with every gain equal) the matched pairs and also every mismatched
    pair of a 3 x 3 grid: an estimator that compensates a wrong model does not sit at theta (on Fig. 5(e)
    with Q_d at 110 Hz the loop with P' is stable at every matched theta and unstable at theta = 1.1,
    theta_m = 0.8, ``|p|`` = 1.066, where theta_hat spends half of the run)."""
    m = method if isinstance(method, Method) else parse_method(method)
    kind = m.kind
    b = scenario.method.bounds
    thetas = theta_grid(b)
    matched = [(float(t), kind.theta_m(float(t))) for t in thetas]
    if not kind.estimated_gain or b is None:
        return matched
    grid = np.linspace(b.lo, b.hi, MISMATCHED_POINTS)
    return matched + [(float(t), float(tm)) for t in grid for tm in grid if t != tm]


def unstable_frozen_points(scenario, method, loop=None) -> list[tuple[float, float, bool, complex]]:
    """(theta, theta_m, switched, pole) of every frozen point of :func:`frozen_points` where the loop with the
    DOB has a pole outside the unit circle (with P, and with P' if the plant switches).

    Cached by the values the check reads: what each block's LTI form reads (``Block.lti_key``: the plant's
    P and P', the controller, the DOB's inverse and Q_d...) and the frozen points, so a sweep over signals,
    estimators, QS inputs or noise pays it once, and a change of any of those coefficients, whichever key
    it came from, is checked again.  ``loop``: the simulation's loop of ``method`` for this scenario, if built:
    its blocks with an LTI form are those of the analysis loop (the estimator, QS and the feedforward have none;
    tests/test_dob.py checks it), or refine them (a learned input u_ilc adds a term to u), so their keys give
    the cache key without building the analysis loop, which is built on a miss only."""
    m = method if isinstance(method, Method) else parse_method(method)
    name = m.without_ilc().name
    memo = getattr(scenario, "memo", None)
    if memo is not None and ("unstable_frozen_points", name) in memo:  # the same (immutable) scenario again
        return memo[("unstable_frozen_points", name)]
    key_loop = loop if loop is not None else analysis_loop(scenario, name)
    points = tuple(frozen_points(scenario, m))
    switches = (False, True) if scenario.plant.switch is not None else (False,)
    lti_keys = tuple(k for k in (b.lti_key() for b in key_loop.blocks) if k is not None)
    key = (name, lti_keys, points, switches)
    if key in _DOB_CHECKED:
        if memo is not None:
            memo[("unstable_frozen_points", name)] = _DOB_CHECKED[key]
        return _DOB_CHECKED[key]
    loop = analysis_loop(scenario, name)
    bad = []
    for theta, theta_m in points:
        for switched in switches:
            poles = closed_loop_poles(scenario, name, theta=theta, theta_m=theta_m, switched=switched, loop=loop)
            worst = poles[np.argmax(np.abs(poles))] if len(poles) else 0.0
            if abs(worst) > 1.0 + 1e-9:
                bad.append((theta, theta_m, switched, complex(worst)))
    _DOB_CHECKED[key] = bad
    if memo is not None:
        memo[("unstable_frozen_points", name)] = bad
    while len(_DOB_CHECKED) > DOB_CHECK_CACHE_SIZE:  # oldest first out
        _DOB_CHECKED.pop(next(iter(_DOB_CHECKED)))
    return bad


def check_dob_stability(scenario, method, loop=None) -> list[tuple[float, float, bool, complex]]:
    """Warn (StabilityWarning, naming theta, theta_m and the pole) when the loop with the DOB is unstable at
    some frozen point of :func:`frozen_points`.  Returns :func:`unstable_frozen_points` (``loop``: as there)."""
    m = method if isinstance(method, Method) else parse_method(method)
    if not m.dob:
        return []
    bad = unstable_frozen_points(scenario, m, loop)
    if bad:
        theta, theta_m, switched, pole = bad[0]
        model = " with P'" if switched else ""
        warnings.warn(f"{scenario.name}: the closed loop with the DOB ({m.without_ilc().name}){model} is unstable at "
                      f"theta = {theta:.4g}, theta_m = {theta_m:.4g}: pole {pole:.6g} (|p| = {abs(pole):.6g}); "
                      f"{len(bad)} unstable frozen point(s) in the bounds", StabilityWarning, stacklevel=3)
    return bad
