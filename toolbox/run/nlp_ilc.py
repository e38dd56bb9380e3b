"""The ILC law ``nlp``: norm-optimal ILC on the nominal (nonlinear) model as a CasADi NLP, with the actuator's
limit (Volckaert, Diehl & Swevers, "Generalized norm optimal iterative learning control", Mech. Syst. Signal
Process. 39, 2013: a model correction from the measured trial, then the next input under constraints).

**The model** is the scenario's plant kind with its nominal parameters (theta = 1, no theta rule, no switch),
integrated by the simulator's own sample Function (the same RK4 sub-steps for an ODE), in the scenario's
closed loop u = C[e] + u_ff without the DOB and without the actuator's clip (the limit is a constraint instead).
For an ODE plant the sign friction is replaced by its ``tanh`` form (``velocity_scale``) and the encoder's
quantisation and the plant's own saturation are left out: the NLP needs derivatives.  For an LTI plant the
scenario's ``[model]`` is the model where one is given.  The law never sees the true plant.

**1. Model correction.**  ``correction = "output"`` (the default): alpha is an *additive output* signal, y_model
= y_nom(u) + alpha, fed back as the sensor's reading (the plant block's noise channel).  From the trial (its
applied u and measured y), with y_nom[u] the nominal model run open loop on the applied u,

    alpha = argmin ``||y_meas - y_nom[u] - alpha||^2`` + lambda ``||D alpha||^2``

(D the first difference): a linear regularised least squares, solved exactly; with lambda = 0, alpha is the
residual itself and the corrected model reproduces the trial.  Output by default, because it needs no inverse
of the model (an input correction is a deconvolution through it) and it absorbs what no input explains
(sensor offsets, noise); for a linear model the step is then exactly the lifted norm-optimal one.

``correction = "input"`` (gILC's tutorials): alpha is an *additive input* signal, added where the input
disturbance d enters the plant (after the drive; in the units of u), y_model = y_nom(u + alpha).  Then

    alpha = argmin ``||y_meas - y_nom[u + alpha]||^2`` + lambda ``||D alpha||^2``

is itself an NLP through the nominal model, run open loop on the applied u (multiple shooting over the plant's
sample Function, IPOPT, warm-started from the last trial's alpha).  It explains a wrong mass or friction
where it acts, so the control step sees the correction move with the input.  But it is a deconvolution: the
last samples of alpha, those that reach y only after the trial (the plant's relative degree), are not
determined by the data (lambda > 0 fixes them; lambda = 0 leaves them to IPOPT's regularisation, as gILC
does), and where the model has a zero near -1 (the ZOH of a double integrator: fig5b, the EMPS) alpha's content
near the Nyquist frequency barely reaches y: noise-free, fig5b's alpha came back 3e-3 off (relative) at tol
1e-12, against 1e-12 for the output correction and for gILC's pendulum, which has no zero.

``model_params`` (``[ilc.nlp.model_params]``) replaces entries of the model's ``[plant.params]``: a model whose
parameters are not the plant's (an identified model, or gILC's tutorial with its 1 % wrong mass).

**2. Control.**  With e_model(U) = r - y_model(U; alpha) through the model's closed loop,

    min_U  w_e ``||e_model(U)||^2`` + w_dt ``||U - U_prev||^2`` + w_s ``||D U||^2``
    s.t.   ``|u_model(k)|`` <= [actuator] limit,  ``|u_model(k) - u_model(k-1)|`` <= rate_limit Ts,

U the whole feedforward of the next trial, solved by IPOPT through CasADi with exact sparse derivatives and
``bound_relax_factor = 0`` (the limit holds on the model to IPOPT's tolerance), by multiple shooting: the states
X (nx x N) are variables and the sample Function is mapped over the N samples (``Function.map``), never
unrolled.  The NLP is built once per scenario and trial length with (U_prev, alpha, r) as parameters, and each
trial is warm-started from the previous solution.  **The objective's scale** c (a constant: the minimiser is
the same) is a choice, ``scaling``: ``"error_norm"`` (the default) divides by ``||e_j||^2``, a cost of order one;
``"gradient"`` multiplies by 50 / (w_e max|e_j|), so that its gradient peaks at IPOPT's scaling ceiling of 100
and ``tol`` means the same on any plant, error size and N.  IPOPT stops on the gradient, so with "error_norm"
the stop loosens as N grows: on gILC's pendulum (N = 2000, tol 1e-10) the plan ended 1.1 off the exact model
inverse, against 4e-3 with "gradient" (gILC's own; its inputs then equal gILC's to 1.5e-12); but on the EMPS's
saturating move "gradient" made the warm solves several times slower (measured, trial 3: 183 s against
15-20 s), so the default stays.
``+dob`` with ``nlp`` is refused (the DOB is not modelled inside the NLP).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg

from ..assembly.assemble import build_loop, plant_block
from ..core.blocks import ExogenousInput
from ..core.loop import Loop
from ..errors import ModelError, SimulationError
from ..parts.ilc import ILCSettings, process_sensitivity
from ..scenario import Scenario

__all__ = ["NLPUpdate", "model_scenario"]

#: IPOPT's return statuses taken as a solution.
_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _merged(params: dict, changes: dict) -> dict:
    out = dict(params)
    for k, v in changes.items():
        out[k] = _merged(out.get(k, {}), v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def model_scenario(scenario: Scenario, N: int, model_params: dict | None = None) -> Scenario:
    """The nominal model's scenario of the module docstring, N samples long, its feedforward a table;
    ``model_params`` replaces entries of an ODE plant's ``[plant.params]``."""
    d = scenario.to_dict()
    plant = dict(d["plant"])
    if model_params:
        if plant.get("kind") != "ode":
            raise ModelError(f"ilc.nlp.model_params = {model_params!r}: only an ODE plant has [plant.params]; the "
                             "model of an LTI plant is the scenario's [model]")
        plant["params"] = _merged(dict(plant.get("params", {})), model_params)
    plant["theta"] = {"kind": "constant", "value": 1.0}
    plant.pop("switch", None)
    if plant.get("kind") == "ode":
        params = dict(plant.get("params", {}))
        if params.get("friction", "sign") == "sign" and "ode" not in params:
            params["friction"] = "tanh"
        params.pop("quantization", None)
        params.pop("saturation", None)
        plant["params"] = params
    elif scenario.model is not None:   # an LTI plant: the scenario's [model] is the model
        plant = {k: v for k, v in plant.items() if k not in ("num", "den", "continuous", "discretize", "tf")}
        plant.update(scenario.model.to_table())
    d.update({"plant": plant, "duration": N * scenario.Ts, "feedforward": {"values": [0.0] * N},
              "reference": {"kind": "sine", "amplitude": 0.0, "omega": 1.0}})
    for key in ("actuator", "noise", "model", "disturbance"):
        d.pop(key, None)
    d["method"] = {k: v for k, v in d.get("method", {}).items() if k not in ("estimator", "dob", "feedforward")}
    d["method"]["feedforward"] = "table"
    return Scenario.from_dict(d, base_dir=scenario.base_dir)


class NLPUpdate:
    """The law ``nlp`` for one scenario and trial length (module docstring); ``update(...)`` after each trial.

    Attributes
    ----------
    last : dict
        Of the last update: ``alpha``, IPOPT's ``status`` and ``iterations``, the primal ``x`` and the multipliers
        ``lam_g`` / ``lam_x`` (the warm start of the next), and the model's ``u`` and ``e`` at the solution.
    """

    def __init__(self, scenario: Scenario, settings: ILCSettings, N: int):
        self.settings, self.N = settings.nlp, int(N)
        self.model = model_scenario(scenario, N, settings.nlp.model_table)
        self.loop = build_loop(self.model, "table", observe=False)
        loop, s = self.loop, settings.nlp
        rec = loop.record
        self._iy, self._iu, self._ie = rec.index("y"), rec.index("u"), rec.index("e_meas")
        exo = loop.exo_index
        for k in ("r_window", "noise", "u_ff_table"):
            if k not in exo:
                raise ModelError(f"ilc law 'nlp': the model loop has no exogenous {k!r} (plant kind "
                                 f"{self.model.plant.kind!r}); expected the built-in plant blocks")
        self._W0 = loop.pack_signals(N)
        self._alpha_at = "d_ext" if s.correction == "input" else "noise"
        if self._alpha_at not in exo:
            raise ModelError(f"ilc law 'nlp': correction = {s.correction!r} needs the plant's exogenous "
                             f"{self._alpha_at!r} (plant kind {self.model.plant.kind!r})")
        self._p0, self._x0 = loop.pack_params(), loop.pack_x0()
        act = scenario.actuator
        self.limit = act.limit if act is not None else None
        self.rate = act.rate_limit * scenario.Ts if act is not None and act.rate_limit is not None else None
        T = process_sensitivity(scenario)
        w = np.linspace(1e-4, np.pi, 4000)
        peak = float(np.max(np.abs(np.asarray(T(np.exp(1j * w))).ravel()))) ** 2
        scale = peak if s.relative else 1.0
        self.w_e, self.w_dt, self.w_s = s.weight_e, s.weight_dt * scale, s.weight_s * scale
        self._build()
        self.last: dict[str, Any] = {}

    # -- the NLP, built once ---------------------------------------------------------------------------------
    def _build(self) -> None:
        loop, N = self.loop, self.N
        F, nx = loop.step(), loop.nx
        exo = loop.exo_index
        U, X = ca.MX.sym("U", 1, N), ca.MX.sym("X", nx, N)
        P = ca.MX.sym("P", 3, N)           # U_prev, alpha, r
        c = ca.MX.sym("c")                 # the objective's scale (_scale)
        rows = []
        W0 = ca.DM(self._W0)
        for name, sl in sorted(exo.items(), key=lambda kv: kv[1].start):
            if name == "u_ff_table":
                rows.append(U)
            elif name == self._alpha_at:
                rows.append(P[1, :])
            elif name == "r_window":   # r(k) and its preview r(k + i), held at the end
                n = sl.stop - sl.start
                rows += [ca.horzcat(P[2, i:], ca.repmat(P[2, N - 1], 1, i)) for i in range(n)]
            else:
                rows.append(W0[sl, :])
        W = ca.vertcat(*rows)
        Xn, OUT = F.map(N, "thread", 2)(ca.horzcat(ca.DM(self._x0), X[:, :-1]), W, ca.repmat(ca.DM(self._p0), 1, N))
        e, u = OUT[self._ie, :], OUT[self._iu, :]
        f = c * (self.w_e * ca.sumsqr(e) + self.w_dt * ca.sumsqr(U - P[0, :]) + self.w_s * ca.sumsqr(U[1:] - U[:-1]))
        g, self._lbg, self._ubg = [ca.vec(Xn - X)], [np.zeros(nx * N)], [np.zeros(nx * N)]
        if self.limit is not None:
            g.append(ca.vec(u))
            self._lbg.append(np.full(N, -self.limit))
            self._ubg.append(np.full(N, self.limit))
        if self.rate is not None:
            g.append(ca.vec(u - ca.horzcat(0.0, u[:-1])))
            self._lbg.append(np.full(N, -self.rate))
            self._ubg.append(np.full(N, self.rate))
        self._lbg, self._ubg = np.concatenate(self._lbg), np.concatenate(self._ubg)
        x = ca.vertcat(ca.vec(U), ca.vec(X))
        p = ca.vertcat(ca.vec(P), c)
        self.nlp = {"x": x, "p": p, "f": f, "g": ca.vertcat(*g)}
        s = self.settings
        # the adaptive barrier update: 15 iterations (8.6 s) for the EMPS's first trial at N = 10^4 against 62
        # (34 s) with IPOPT's default monotone one (measured side by side)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.bound_relax_factor": 0.0,
                "ipopt.tol": s.tol, "ipopt.max_iter": s.max_iter, "ipopt.mu_strategy": "adaptive"}
        if s.jit:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}})
        self.solver = ca.nlpsol("ilc_nlp", "ipopt", self.nlp, opts)
        # the trials after the first start from the last solution and its multipliers, close to the barrier's end
        warm = {**opts, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9}
        self.warm_solver = ca.nlpsol("ilc_nlp_warm", "ipopt", self.nlp, warm)
        self._model_out = ca.Function("model_out", [x, p], [e, u])

    # -- step 1: the correction ------------------------------------------------------------------------------
    def correction(self, y_meas: np.ndarray, u_applied: np.ndarray) -> np.ndarray:
        """alpha of the module docstring from the trial's measured y and applied u."""
        if self.settings.correction == "none":
            return np.zeros(self.N)
        if self.settings.correction == "input":
            return self._input_correction(np.asarray(y_meas, float), np.asarray(u_applied, float))
        resid = np.asarray(y_meas, float) - self._open_loop(u_applied)
        lam = self.settings.regularization
        if lam == 0:
            return resid
        # (I + lambda D^T D) alpha = resid, D^T D tridiagonal: a banded solve
        diag = 1.0 + lam * np.r_[1.0, np.full(self.N - 2, 2.0), 1.0]
        off = np.r_[0.0, np.full(self.N - 1, -lam)]
        return scipy.linalg.solveh_banded(np.vstack([off, diag]), resid)

    def _plant_loop(self, u_applied: np.ndarray) -> Loop:
        applied = ExogenousInput(np.asarray(u_applied, float), "u_applied", "u", "applied_input")
        return Loop((applied, plant_block(self.model)), ("y",))

    def _open_loop(self, u_applied: np.ndarray, alpha: np.ndarray | None = None) -> np.ndarray:
        """y_nom[u_applied (+ alpha)]: the nominal model run open loop (alpha at its input disturbance)."""
        plant = self._plant_loop(u_applied)
        W = plant.pack_signals(self.N)
        if alpha is not None:
            W[plant.exo_index["d_ext"], :] = alpha
        _, Y = plant.rolled(self.N)(plant.pack_x0(), W, plant.pack_params())
        return np.asarray(Y, float)[plant.record.index("y"), :]

    def _input_correction(self, y_meas: np.ndarray, u_applied: np.ndarray) -> np.ndarray:
        """The input correction's NLP (module docstring), built at its first use and warm-started after."""
        N = self.N
        if getattr(self, "_est", None) is None:
            plant = self._plant_loop(np.zeros(N))
            F, exo, nx = plant.step(), plant.exo_index, plant.nx
            A, X, Pm, c = ca.MX.sym("A", 1, N), ca.MX.sym("X", nx, N), ca.MX.sym("Pm", 2, N), ca.MX.sym("c")
            W0 = ca.DM(plant.pack_signals(N))
            rows = [Pm[0, :] if name == "u_applied" else A if name == "d_ext" else W0[sl, :]
                    for name, sl in sorted(exo.items(), key=lambda kv: kv[1].start)]
            x0, p0 = ca.DM(plant.pack_x0()), ca.DM(plant.pack_params())
            Xn, OUT = F.map(N, "thread", 2)(ca.horzcat(x0, X[:, :-1]), ca.vertcat(*rows), ca.repmat(p0, 1, N))
            y = OUT[plant.record.index("y"), :]
            lam = self.settings.regularization
            f = c * (ca.sumsqr(Pm[1, :] - y) + lam * ca.sumsqr(A[1:] - A[:-1]))
            nlp = {"x": ca.vertcat(ca.vec(A), ca.vec(X)), "p": ca.vertcat(ca.vec(Pm), c), "f": f,
                   "g": ca.vec(Xn - X)}
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": self.settings.tol,
                    "ipopt.max_iter": self.settings.max_iter, "ipopt.mu_strategy": "adaptive"}
            self._est = (ca.nlpsol("ilc_nlp_correction", "ipopt", nlp, opts), plant)
        solver, plant = self._est
        alpha0 = self.last.get("alpha")
        alpha0 = np.zeros(N) if alpha0 is None or np.shape(alpha0) != (N,) else np.asarray(alpha0, float)
        # the initial states: the model's own open-loop run with the last alpha (the gaps closed)
        W = plant.pack_signals(N)
        W[plant.exo_index["u_applied"], :] = u_applied
        W[plant.exo_index["d_ext"], :] = alpha0
        Xg, Yg = plant.rolled(N)(plant.pack_x0(), W, plant.pack_params())
        resid = y_meas - np.asarray(Yg, float)[plant.record.index("y"), :]
        if self.settings.scaling == "error_norm":
            c = 1.0 / max(float(resid @ resid), 1e-20 * (float(y_meas @ y_meas) + 1.0))
        else:
            peak = float(np.max(np.abs(resid)))
            c = 50.0 / peak if peak > 1e-12 * (float(np.max(np.abs(y_meas))) + 1e-300) else 1.0
        pv = np.concatenate([np.vstack([u_applied, y_meas]).ravel(order="F"), [c]])
        x0 = np.concatenate([alpha0, np.asarray(Xg, float).ravel(order="F")])
        sol = solver(x0=x0, p=pv, lbg=0.0, ubg=0.0)
        stats = solver.stats()
        if stats["return_status"] not in _SOLVED:
            raise SimulationError(f"ilc law 'nlp': the input correction's IPOPT returned {stats['return_status']!r} "
                                  f"after {stats['iter_count']} iterations (ilc.nlp.tol, max_iter, regularization)")
        self.last_correction = {"status": stats["return_status"], "iterations": int(stats["iter_count"])}
        return np.asarray(sol["x"], float).ravel()[:N].copy()

    # -- step 2: the control ---------------------------------------------------------------------------------
    def update(self, r: np.ndarray, y_meas: np.ndarray, u_applied: np.ndarray, u_ff: np.ndarray,
               r_next: np.ndarray | None = None) -> np.ndarray:
        """The next trial's whole feedforward U from the trial's r, measured y, applied u and feedforward u_ff;
        ``r_next`` the next trial's reference where it differs (a non-repetitive task), else r."""
        r, y_meas, u_ff = (np.asarray(v, float) for v in (r, y_meas, u_ff))
        alpha = self.correction(y_meas, u_applied)
        e_j = r - y_meas
        r = r if r_next is None else np.asarray(r_next, float)
        return self._control(u_ff, alpha, r, self._scale(e_j))

    def plan(self, r: np.ndarray) -> np.ndarray:
        """The first trial's U of ``first = "plan"``: the control step on the uncorrected model (alpha = 0, U_prev
        = 0), its objective divided by ``||r||^2`` (the error of u_ff = 0 on the model, to first order)."""
        r = np.asarray(r, float)
        return self._control(np.zeros(self.N), np.zeros(self.N), r, self._scale(r))

    def _scale(self, e: np.ndarray) -> float:
        """c of the objective (module docstring): 1 / ||e||^2, or with ``scaling = "gradient"`` 50 / (w_e max|e|)."""
        if self.settings.scaling == "error_norm":
            return 1.0 / max(float(e @ e), 1e-300)
        peak = float(np.max(np.abs(e))) if e.size else 0.0
        return 50.0 / (self.w_e * peak) if peak > 0 else 1.0

    def _control(self, u_ff: np.ndarray, alpha: np.ndarray, r: np.ndarray, c: float) -> np.ndarray:
        pv = np.concatenate([np.vstack([u_ff, alpha, r]).ravel(order="F"), [c]])
        if "x" in self.last:
            solver, x0 = self.warm_solver, self.last["x"]
            extra = {"lam_g0": self.last["lam_g"], "lam_x0": self.last["lam_x"]}
        else:
            solver, x0, extra = self.solver, self._guess(u_ff, alpha, r), {}
        sol = solver(x0=x0, p=pv, lbg=self._lbg, ubg=self._ubg, **extra)
        stats = solver.stats()
        if stats["return_status"] not in _SOLVED:
            raise SimulationError(f"ilc law 'nlp': IPOPT returned {stats['return_status']!r} after "
                                  f"{stats['iter_count']} iterations (ilc.nlp.tol, max_iter)")
        x = np.asarray(sol["x"], float).ravel()
        e_m, u_m = (np.asarray(v, float).ravel() for v in self._model_out(x, pv))
        self.last = {"x": x, "lam_g": np.asarray(sol["lam_g"], float).ravel(),
                     "lam_x": np.asarray(sol["lam_x"], float).ravel(), "p": pv, "alpha": alpha,
                     "status": stats["return_status"], "iterations": int(stats["iter_count"]), "e": e_m, "u": u_m}
        return x[:self.N].copy()

    def _guess(self, u_ff: np.ndarray, alpha: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The first trial's initial point: U = u_ff and X the model loop's own run with it (the gaps closed)."""
        W = self._W0.copy()
        exo = self.loop.exo_index
        W[exo["u_ff_table"], :] = u_ff
        W[exo[self._alpha_at], :] = alpha
        sl = exo["r_window"]
        for i in range(sl.stop - sl.start):
            W[sl.start + i, :] = np.r_[r[i:], np.full(i, r[-1])]
        X, _ = self.loop.rolled(self.N)(self._x0, W, self._p0)
        return np.concatenate([u_ff, np.asarray(X, float).ravel(order="F")])

    def warm_start(self, values: dict[str, np.ndarray]) -> None:
        """Resume from a stored warm start (``x``, ``lam_g``, ``lam_x``: ``last`` of an earlier update)."""
        self.last = {k: np.asarray(v, float) for k, v in values.items()}
