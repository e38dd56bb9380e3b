"""The blocks of the multi-parameter VPM: identification, estimator, filtered parameters, the time-varying
inverse and the DOB (the protocol of :mod:`toolbox.core.blocks`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import control
import numpy as np

from ...core.blocks import Block
from ...core.filters import CutoffDesign, FilterSpec
from ...core.metrics import AT_BOUND_TOL  # one at-bound tolerance for the single gain and every mvpm parameter
from ...core.systems import DirectForm, shift_window
from ...errors import ScenarioKeyError
from ..dob import Q_D_CUTOFF, Q_D_DESIGN_NAMES, dob_lti
from ..feedforward import exact_inverse
from ..vpm import MEASURED_QS_INPUTS, qs_drive
from .diagnostics import run_metrics
from .model import MultiParameterModel
from .qp import active_set_solve, constraint_rows


@dataclass(frozen=True)
class MVPMIdentification(Block):
    """QS for the vector theta: ``mvpm_phi`` (n) and ``mvpm_phi0`` (the fixed coefficients' part)."""

    mpm: MultiParameterModel
    qs_input: str = "u"
    name: str = "mvpm_qs"

    def __post_init__(self) -> None:
        if self.qs_input not in MEASURED_QS_INPUTS:
            raise ScenarioKeyError(f"method.qs_input = {self.qs_input!r}: mvpm supports "
                                   f"{' and '.join(repr(q) for q in MEASURED_QS_INPUTS)}")

    def state_layout(self):
        return (("v", self.mpm.df.n),)

    def params(self):
        df = self.mpm.df
        return {"b": df.b, "a": df.a}

    def output(self, x, s, p):
        phi, phi0 = self.mpm.regressors(x["v"], p["b"])
        out = {"mvpm_phi": ca.vertcat(*phi), "mvpm_phi0": ca.SX(phi0)}
        out.update({f"phi_{nm}": phi[j] for j, nm in enumerate(self.mpm.names)})
        return out

    def update(self, x, s, p):
        vk = qs_drive(s, self.qs_input) - ca.dot(p["a"], x["v"])   # the single-gain QS's drive
        return {"v": shift_window(x["v"], vk)}

    def structure(self):
        return ("MVPMIdentification", self.name, self.mpm.structure(), self.qs_input)


@dataclass(frozen=True)
class MVPMEstimator(Block):
    """theta_hat(k) (vector) by the windowed box- and zero-constrained QP (module docstring)."""

    mpm: MultiParameterModel
    window: int
    rho: float
    guard: float
    shape_rho: float = 0.0
    name: str = "mvpm_estimator"

    def state_layout(self):
        n, W = self.mpm.n, self.window
        return (("theta", n), ("win_phi", n * W), ("win_t", W))

    def x0(self):
        th = np.clip(np.ones(self.mpm.n), self.mpm.lo, self.mpm.hi)  # Remark 1: theta(0) = [1 ... 1]
        return {"theta": th, "win_phi": np.zeros(self.mpm.n * self.window), "win_t": np.zeros(self.window)}

    def params(self):
        return {"b": self.mpm.df.b, "lo": np.array(self.mpm.lo), "hi": np.array(self.mpm.hi),
                "rho": np.array([self.rho]), "shape_rho": np.array([self.shape_rho]),
                "R": np.array([self.mpm.zero_radius]), "guard": np.array([self.guard])}

    def output(self, x, s, p):
        n, W = self.mpm.n, self.window
        phi, target = s["mvpm_phi"], s["y_meas"] - s["mvpm_phi0"]
        win_phi = ca.vertcat(phi, x["win_phi"][: n * (W - 1)])
        win_t = ca.vertcat(target, x["win_t"][: W - 1])
        Phi = ca.reshape(win_phi, n, W).T        # rows: samples k, k-1, ...
        H0 = ca.mtimes(Phi.T, Phi)
        tr = ca.trace(H0)
        tp = x["theta"]
        sw = ca.mtimes([tp.T, H0, tp]) / (ca.dot(tp, tp) + 1e-300)
        reg = p["rho"] * sw + 1e-300
        H = H0 + reg * ca.SX.eye(n) + p["shape_rho"] * sw * (ca.SX.eye(n) - ca.SX.ones(n, n) / n)
        g = ca.mtimes(Phi.T, win_t) + reg * x["theta"]
        G, h = constraint_rows(self.mpm, p["b"], [p["lo"][j] for j in range(n)], [p["hi"][j] for j in range(n)],
                            p["R"])
        theta, n_active = active_set_solve(H, g, G, h, x["theta"])
        held = ca.sqrt(tr) < p["guard"]
        theta = ca.if_else(held, x["theta"], theta)
        theta = ca.fmin(ca.fmax(theta, p["lo"]), p["hi"])   # rounding only: the solve is feasible
        width = p["hi"] - p["lo"]
        at = ca.SX(0)
        for j in range(n):
            at = ca.logic_or(at, ca.logic_or(theta[j] - p["lo"][j] <= AT_BOUND_TOL * width[j],
                                             p["hi"][j] - theta[j] <= AT_BOUND_TOL * width[j]))
        zero_rows = [ca.mtimes(ca.vertcat(*[ca.SX(v) for v in G[i]]).T, theta) - h[i] for i in range(2 * n, len(G))]
        zero_active = ca.SX(0)
        for r in zero_rows:
            zero_active = ca.logic_or(zero_active, r >= -1e-9)
        out = {"mvpm_theta_hat": theta, "mvpm_at_bound": ca.if_else(at, 1.0, 0.0),
               "mvpm_zero_active": ca.if_else(zero_active, 1.0, 0.0), "mvpm_held": ca.if_else(held, 1.0, 0.0),
               "mvpm_n_active": ca.if_else(held, -1.0, n_active),
               "_mvpm_win_phi": win_phi, "_mvpm_win_t": win_t}
        out.update({f"theta_hat_{nm}": theta[j] for j, nm in enumerate(self.mpm.names)})
        return out

    def update(self, x, s, p):
        return {"theta": s["mvpm_theta_hat"], "win_phi": s["_mvpm_win_phi"], "win_t": s["_mvpm_win_t"]}

    def metrics(self, signals, scenario):
        return run_metrics(signals, scenario)

    def structure(self):
        return ("MVPMEstimator", self.name, self.mpm.structure(), self.window)


@dataclass(frozen=True)
class MVPMThetaModel(Block):
    """theta_m = Proj(Q[theta_hat]): Q of (22) per component (at rest at 1), then the Euclidean projection
    onto the estimator's feasible set (box and zero radius), since Q's overshoot can carry a feasible
    theta_hat out of it (measured on Fig. 5(e) without the projection: model zeros of theta_m up to
    ``|z|`` = 1.095, an unstable inverse at those samples).  ``q`` None: theta_m = theta_hat."""

    mpm: MultiParameterModel
    q: control.TransferFunction | None = field(default=None, repr=False)
    name: str = "mvpm_theta_model"

    @property
    def n(self) -> int:
        return self.mpm.n

    def _nq(self) -> int:
        return DirectForm.from_tf(self.q).n if self.q is not None else 0

    def state_layout(self):
        return tuple((f"q{j}", 2 * self._nq()) for j in range(self.n)) if self.q is not None else ()

    def x0(self):
        return {k: np.ones(n) for k, n in self.state_layout()}

    def params(self):
        if self.q is None:
            return {}
        df = DirectForm.from_tf(self.q)
        return {"b": df.b, "a": df.a, "model_b": self.mpm.df.b, "lo": np.array(self.mpm.lo),
                "hi": np.array(self.mpm.hi), "R": np.array([self.mpm.zero_radius])}

    def output(self, x, s, p):
        th = s["mvpm_theta_hat"]
        names = self.mpm.names
        if self.q is None:
            return {"mvpm_theta_m": th, "mvpm_projected": ca.SX(0.0), **{f"theta_m_{nm}": th[j]
                                                                          for j, nm in enumerate(names)}}
        n = self.n
        tq = ca.vertcat(*[DirectForm.output(x[f"q{j}"], th[j], p["b"], p["a"], self._nq()) for j in range(n)])
        G, h = constraint_rows(self.mpm, p["model_b"], [p["lo"][j] for j in range(n)], [p["hi"][j] for j in range(n)],
                            p["R"])
        tm, _ = active_set_solve(ca.SX.eye(n), tq, G, h, th)   # min |t - tq|^2 over the feasible set
        moved = ca.norm_2(tm - tq) > 1e-12
        return {"mvpm_theta_m": tm, "_mvpm_theta_q": tq, "mvpm_projected": ca.if_else(moved, 1.0, 0.0),
                **{f"theta_m_{nm}": tm[j] for j, nm in enumerate(names)}}

    def update(self, x, s, p):
        if self.q is None:
            return {}
        # Q's own state runs on the unprojected output, so it stays the linear filter of (22)
        return {f"q{j}": DirectForm.update(x[f"q{j}"], s["mvpm_theta_hat"][j], s["_mvpm_theta_q"][j], self._nq())
                for j in range(self.n)}

    def structure(self):
        return ("MVPMThetaModel", self.name, self.mpm.structure(), self._nq())


def _tv_inverse(mpm: MultiParameterModel, v_past, s_in, theta, b, a):
    """The output-side inverse of y(k) = sum_i c_i(k) v(k - d - i), v = (1/A)[u] (module docstring):
    ``v = (s_in - sum_{i>=1} c_i v(k - i)) / c_0`` then ``out = A(q^-1)[v]``; ``v_past`` = v(k-1..k-n).
    With every c_i = theta b_i this is P^-1[s_in / theta], the single-gain "pre" order."""
    c = mpm.coefficients_at(theta, b)
    n = mpm.df.n
    v = (s_in - sum((c[i] * v_past[i - 1] for i in range(1, mpm.m + 1)), ca.SX(0.0))) / c[0]
    return v + sum((a[i - 1] * v_past[i - 1] for i in range(1, n + 1)), ca.SX(0.0)), v


@dataclass(frozen=True)
class MVPMFeedforward(Block):
    """u_ff(k) = (z^-d Pv(theta_m(k))^-1)[r](k + d): the time-varying inverse (module docstring)."""

    mpm: MultiParameterModel
    name: str = "feedforward"

    @property
    def preview(self) -> int:
        return self.mpm.d

    def state_layout(self):
        return (("v_past", self.mpm.df.n),)

    def params(self):
        return {"b": self.mpm.df.b, "a": self.mpm.df.a}

    def output(self, x, s, p):
        u_ff, v = _tv_inverse(self.mpm, x["v_past"], s["r_window"][self.mpm.d], s["mvpm_theta_m"], p["b"], p["a"])
        return {"u_ff": u_ff, "_mvpm_ff_v": v}

    def update(self, x, s, p):
        return {"v_past": shift_window(x["v_past"], s["_mvpm_ff_v"])}

    def structure(self):
        return ("MVPMFeedforward", self.name, self.mpm.structure())


@dataclass(frozen=True)
class MVPMDisturbanceObserver(CutoffDesign, Block):
    """u_d = Q_d[u(k - d) - (z^-d Pv(theta_m(k))^-1)[y_meas](k)], as :class:`toolbox.parts.dob.DisturbanceObserver`
    with the time-varying inverse (and the same design parameter, Q_d's cutoff)."""

    mpm: MultiParameterModel
    q_d: control.TransferFunction = field(repr=False)
    name: str = "dob"
    filter_spec: FilterSpec | None = field(default=None, repr=False)   # what Q_d was designed from (its cutoff)
    Ts: float | None = None

    cutoff = Q_D_CUTOFF
    design_names = Q_D_DESIGN_NAMES

    def _nq(self) -> int:
        return DirectForm.from_tf(self.q_d).n

    def state_layout(self):
        return (("v_past", self.mpm.df.n), ("u_delay", self.mpm.d), ("q_d", 2 * self._nq()))

    def params(self):
        dq = DirectForm.from_tf(self.q_d)
        return {"b": self.mpm.df.b, "a": self.mpm.df.a, "qd_b": dq.b, "qd_a": dq.a}

    def output(self, x, s, p):
        est, v = _tv_inverse(self.mpm, x["v_past"], s["y_meas"], s["mvpm_theta_m"], p["b"], p["a"])
        w = x["u_delay"][self.mpm.d - 1] - est
        u_d = DirectForm.output(x["q_d"], w, p["qd_b"], p["qd_a"], self._nq())
        return {"u_d": u_d, "_mvpm_dob_v": v, "_mvpm_dob_w": w}

    def update(self, x, s, p):
        return {"v_past": shift_window(x["v_past"], s["_mvpm_dob_v"]), "u_delay": shift_window(x["u_delay"], s["u"]),
                "q_d": DirectForm.update(x["q_d"], s["_mvpm_dob_w"], s["u_d"], self._nq())}

    def lti(self, op):
        """At frozen theta_m = op["theta_m"] * [1 ... 1] (the single-gain operating point; the stability
        check of :func:`toolbox.analysis.check_dob_stability` uses it): the single-gain DOB's form."""
        inv, d = exact_inverse(self.mpm.model, "model")
        return dob_lti(inv, d, self.q_d, float(op.get("theta_m", 1.0)), self.name)

    def structure(self):
        return ("MVPMDisturbanceObserver", self.name, self.mpm.structure(), self._nq())
