"""The variable parameter model Pv(z, theta) = theta P(z) (eqs. (13), (39)) and its identification system QS (Fig. 2).

QS runs the fixed model P beside the plant and gives the regressor phi(k), so that
the model output is ``y_a(k) = theta phi(k)`` and the identification error (10) is
``eps = y - y_a``.  Because P is strictly proper, phi(k) depends on past inputs only
and is known at k before u(k): theta(k) can be sought within the control period and
used by the feedforward at the same sample.

What drives P inside QS (the paper leaves it open; ``[method] qs_input``):

``u``
    The measured total plant input (feedback + feedforward + DOB output): phi = P[u].
``u_minus_ud``
    The plant input without the DOB output: phi = P[u - u_d].  With the DOB, u_d
    cancels the input disturbance, u - u_d is what the plant effectively receives
    (u + d), and phi stays consistent with y.  Without a DOB it equals ``u``.
``parallel_loop``
    The literal Fig. 2: a parallel closed loop with its own copies of P and C, the same
    reference and feedforward, and the estimate in its output,
    ``u_a = C[r - theta_hat phi_a] + u_ff``, ``phi_a = P[u_a]``.

Measured (``python -m toolbox study paper``; seek, ``vpm+dob`` loop, 40 s):

* ``u`` identifies theta to the seek's precision wherever the plant input is fully
  measured (Fig. 4(a)-(c): RMS 2.9e-4 against theta, or the bound), but an unmeasured
  input disturbance biases it: with an integrating plant and a constant d, phi = P[u]
  misses P[d], which grows without bound (0.2 after 40 s for d = 0.01), and theta_hat
  drifts (Fig. 4(d): RMS 0.16).
* ``u_minus_ud`` removes that drift only if u_d cancels nothing but d.  It also cancels
  the model error theta - theta_m, and then u - u_d ~ P^-1[y / theta_m] below the Q_d
  bandwidth: any theta_m explains y, theta is weakly identifiable and wanders (Fig. 4(b):
  RMS 0.048 with no disturbance at all; Fig. 4(d): 0.052).
* ``parallel_loop`` with the DOB removes the bias of a constant disturbance at constant
  theta (theta = 1 with (43): RMS 1.4e-5), since the DOB makes the real loop behave like
  the disturbance-free parallel one; with a varying theta the same effect makes theta
  weakly identifiable (Fig. 4(b): 0.14).  It gives the lowest tracking errors, but with
  the DOB doing the work.

On a double integrator (a motion axis, 1/(m s^2)) the gap of ``u`` grows as d t^2 / 2 instead (d = 0.01:
8 after 40 s, 128 after 160 s; theta_hat at a bound 87 % of the time), and a theta estimate in the loop gets
an IdentificationWarning (:func:`toolbox.assembly.validate.check_identification`, with the measurements).

No choice removes the bias while theta varies.  Over 10^6 samples with (43)
(``python -m toolbox study long_run``) the gap ``|y / theta - phi|`` of ``u`` grows without bound
(1.95 in the first 10^5 samples, 19.5 in the last), while ``u_minus_ud`` (0.030) and
``parallel_loop`` (0.18) stay bounded.  The default is ``u``: the only one that
identifies theta correctly when the model structure holds (the paper's Fig. 4(a)-(c)),
which is what the estimators are for; the others are one key away.

Theta starts at 1 (Remark 1: theta(0) = [1 ... 1]), clipped into the bounds when they exclude 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import casadi as ca
import control
import numpy as np

from ..core.blocks import Block, Designable
from ..core.metrics import theta_metrics, theta_metrics_batch
from ..core.registry import estimator_kind
from ..core.systems import DirectForm, relative_degree
from ..errors import AlgebraicLoopError, ModelError, ScenarioKeyError
from .controllers import PDController, pd_numerator
from .estimators import (
    CASADI,
    IDENTIFICATIONS,
    Bounds,
    EstimatorSettings,
    check_identification,
    state_layout,
    state_names,
)

__all__ = ["QS_INPUTS", "MEASURED_QS_INPUTS", "qs_drive", "DEFAULT_QS_INPUT", "VariableParameterModel",
           "IdentificationSystem", "EstimatorBlock", "IDENTIFICATIONS", "BIAS_TERMS", "check_qs_input"]

#: What drives the identification system QS (``[method] qs_input``).
QS_INPUTS = ("u", "u_minus_ud", "parallel_loop")


def check_qs_input(qs_input: str, controller_kind: str, two_dof: bool) -> None:
    """``parallel_loop`` copies the controller as one C(z) on e: refused (ScenarioKeyError) for a controller
    with a second path on y (cascade, two_dof).  Checked by validation before any run and by the loop's build."""
    if qs_input == "parallel_loop" and two_dof:
        raise ScenarioKeyError(f"method.qs_input = 'parallel_loop' copies a one-degree-of-freedom controller; "
                               f"the scenario's is {controller_kind!r}: use 'u' or 'u_minus_ud'")
#: The QS inputs made of measured signals (the multi-parameter VPM's QS takes these too).
MEASURED_QS_INPUTS = ("u", "u_minus_ud")


def qs_drive(s, qs_input: str):
    """What drives P in QS for a measured ``qs_input``: the applied u, or u - u_d (u without a DOB)."""
    return s["u"] - s["u_d"] if qs_input == "u_minus_ud" and "u_d" in s else s["u"]
#: Chosen by measurement (module docstring).
DEFAULT_QS_INPUT = "u"


@dataclass(frozen=True)
class VariableParameterModel:
    """Pv(z, theta) = theta P(z) with theta in the bounds of Assumption 1."""

    model: control.TransferFunction
    bounds: Bounds

    def tf(self, theta: float) -> control.TransferFunction:
        """Pv at a frozen theta (eq. (39))."""
        return theta * self.model


@dataclass(frozen=True)
class IdentificationSystem(Block):
    """QS of Fig. 2: provides ``phi`` (module docstring for ``qs_input``).

    With ``qs_input = "parallel_loop"`` and a PD controller (``pd`` gives its (kp, kd, Ts)), the parallel
    loop's copy of C declares the PD's design parameters too, so a design of kp or kd moves both copies.
    """

    model: control.TransferFunction = field(repr=False)
    qs_input: str = "u"
    controller: control.TransferFunction | None = field(default=None, repr=False)
    name: str = "qs"
    pd: tuple[float, float, float] | None = None   # (kp, kd, Ts) of the controller when it is the PD of (37)

    design_names = PDController.design_names

    def __post_init__(self) -> None:
        if relative_degree(self.model) < 1:
            raise AlgebraicLoopError(
                "model: QS needs a strictly proper model P (phi(k) must not depend on u(k)); "
                f"relative degree is {relative_degree(self.model)}"
            )
        if self.qs_input == "parallel_loop" and self.controller is None:
            raise ValueError("qs: the parallel loop needs the controller C")

    @property
    def _df(self) -> DirectForm:
        return DirectForm.from_tf(self.model)

    def state_layout(self):
        layout = [("model", self._df.nx)]
        if self.qs_input == "parallel_loop":
            layout.append(("controller", DirectForm.from_tf(self.controller).nx))
        return tuple(layout)

    def params(self):
        df = self._df
        out = {"b": df.b, "a": df.a}
        if self.qs_input == "parallel_loop":
            dc = DirectForm.from_tf(self.controller)
            out.update({"c_b": dc.b, "c_a": dc.a})
        return out

    def output(self, x, s, p):
        return {"phi": DirectForm.output(x["model"], 0.0, p["b"], p["a"], self._df.n)}

    def update(self, x, s, p):
        n = self._df.n
        if self.qs_input in MEASURED_QS_INPUTS:
            return {"model": DirectForm.update(x["model"], qs_drive(s, self.qs_input), s["phi"], n)}
        nc = DirectForm.from_tf(self.controller).n
        e_a = s["r"] - s["theta_hat"] * s["phi"]
        u_fb = DirectForm.output(x["controller"], e_a, p["c_b"], p["c_a"], nc)
        u_a = u_fb + s["u_ff"]
        return {"model": DirectForm.update(x["model"], u_a, s["phi"], n),
                "controller": DirectForm.update(x["controller"], e_a, u_fb, nc)}

    def designables(self):
        if self.qs_input != "parallel_loop" or self.pd is None:
            return ()
        kp, kd, Ts = self.pd
        return PDController("qs_controller", self.controller, "e_a", "u_fb_a", kp=kp, kd=kd, Ts=Ts).designables()

    def design(self, values):
        """The parallel loop's C: ``c_b`` of (37) (:func:`toolbox.parts.controllers.pd_numerator`)."""
        return {"c_b": pd_numerator(values["kp"], values["kd"], self.pd[2])}

    def structure(self):
        nc = DirectForm.from_tf(self.controller).n if self.controller is not None else None
        return ("IdentificationSystem", self.name, self._df.n, self.qs_input, nc)


#: The offset terms of ``identification = "bias"`` besides theta phi (EstimatorBlock.bias_regressor).
BIAS_TERMS = ("output", "force", "coulomb")


@dataclass(frozen=True)
class EstimatorBlock(Block):
    """theta_hat(k) from y_meas(k) and phi(k) by a registered estimator (:mod:`toolbox.core.registry`; the
    built-in ones are in :mod:`toolbox.parts.estimators`).

    Bounds, guard and the estimator's ``continuous`` settings (the seek's kappa, delta, xi_max; the
    QP's rho; RLS's forgetting and p_max) are parameters of the sample Function; the others (the
    seek's N_max, m and update rule, the QP's window) shape the graph.  The estimator's tested values
    (the seek's m start values) are exogenous signals; its diagnostics besides ``steps`` are outputs
    ``estimator_NAME``.

    ``identification`` (``[method] identification``) is one the kind declares
    (``EstimatorKind.identifications``, checked by :func:`toolbox.parts.estimators.check_identification`):
    ``level`` and ``differenced`` run the kind's scalar step on the pair of :meth:`regression`; ``bias``
    runs the kind's :class:`~toolbox.parts.estimators.BiasFit` on the regressor of :meth:`bias_regressor`.
    """

    kind: str
    settings: EstimatorSettings
    bounds: Bounds
    guard: float
    theta0: float = 1.0
    identification: str = "level"   # ``[method] identification`` (IDENTIFICATIONS)
    model: control.TransferFunction | None = field(default=None, repr=False)   # QS's P, for the bias terms
    bias_terms: tuple[str, ...] = BIAS_TERMS
    Ts: float = 1.0
    name: str = "estimator"

    def __post_init__(self) -> None:
        check_identification(self.kind, self.identification)
        if self.identification == "bias":
            if self.model is None:
                raise ModelError("method.identification = 'bias' needs QS's model P (for P[1] and P[sign(v)])")
            bad = [t for t in self.bias_terms if t not in BIAS_TERMS]
            if bad or not self.bias_terms:
                raise ModelError(f"method.bias_terms = {list(self.bias_terms)!r}: expected a non-empty subset of "
                                 f"{', '.join(BIAS_TERMS)}")

    @property
    def _n_bias(self) -> int:
        return 1 + len(self.bias_terms)

    @property
    def _model_df(self):
        return DirectForm.from_tf(self.model)

    @property
    def _kind(self):
        return estimator_kind(self.kind)

    @property
    def _sub(self):
        return self.settings.of(self.kind)

    def _bias_layout(self) -> tuple:
        """The bias fit's memory, (name, size, initial) (BiasFit.state_layout)."""
        return tuple(self._kind.bias_fit.state_layout(self._sub, self._n_bias))

    def state_layout(self):
        if self.identification == "bias":
            n, nm = self._n_bias, self._model_df.nx
            fit = tuple((k, size) for k, size, _ in self._bias_layout())
            return (("theta", 1), ("coef", n - 1), *fit, ("p_one", nm), ("p_sign", nm), ("y_prev", 1))
        diff = (("y_prev", 1), ("phi_prev", 1)) if self.identification == "differenced" else ()
        return (("theta", 1), *state_names(self.kind, self.settings), *diff)

    def x0(self):
        # Remark 1 starts theta at 1; inside the bounds, which may exclude 1
        x = {"theta": np.array([float(np.clip(self.theta0, self.bounds.lo, self.bounds.hi))])}
        if self.identification == "bias":   # the offsets start at 0, the fit's memory where it says
            x.update({k: np.zeros(n) for k, n in self.state_layout()[1:]})
            for k, size, v in self._bias_layout():
                x[k] = np.broadcast_to(np.asarray(v, float), (size,)).copy()
            return x
        for k, n, v in state_layout(self.kind, self.settings):
            x[k] = np.full(n, float(v))
        if self.identification == "differenced":   # y(-1) = phi(-1) = 0: the loop starts at rest
            x["y_prev"], x["phi_prev"] = np.zeros(1), np.zeros(1)
        return x

    def params(self):
        out = {"lo": np.array([self.bounds.lo]), "hi": np.array([self.bounds.hi]), "guard": np.array([self.guard])}
        if self.identification == "bias":
            df = self._model_df
            out.update({"m_b": df.b, "m_a": df.a, "inv_Ts": np.array([1.0 / self.Ts])})
        sub = self._sub
        for f in self._kind.continuous:
            out[f] = np.array([float(getattr(sub, f))])
        return out

    def _fractions(self, N: int):
        ek = self._kind
        return ek.candidates(self._sub, N) if ek.candidates is not None else None

    def exogenous(self):
        fr = self._fractions(1)
        return {"estimator_candidates": fr.shape[0]} if fr is not None and fr.shape[0] else {}

    def signals(self, N):
        return {"estimator_candidates": self._fractions(N)} if self.exogenous() else {}

    def _symbolic_settings(self, p):
        sub = self._sub
        if sub is None:
            return None
        vals = {f: getattr(sub, f) for f in sub.__dataclass_fields__}
        vals.update({f: p[f] for f in self._kind.continuous})
        return SimpleNamespace(**vals)

    def _step(self, x, s, p):
        lo, hi = p["lo"], p["hi"]
        cands = []
        if "estimator_candidates" in s:
            fr = s["estimator_candidates"]
            cands = [lo + fr[i] * (hi - lo) for i in range(fr.numel())]
        state = {k: x[k] for k, _ in state_names(self.kind, self.settings)}
        y, phi = self.regression(x, s)
        return self._kind.step(CASADI, self._symbolic_settings(p), y, phi, x["theta"], lo, hi,
                               p["guard"], state, cands)

    def regression(self, x, s):
        """The (y, phi) the estimator fits y = theta phi to (``[method] identification``):

        ``level``: y_meas(k) and phi(k), the paper's (10).  ``differenced``: delta y = theta delta phi, with
        delta y = y_meas(k) - y_meas(k-1) and delta phi = phi(k) - phi(k-1): a constant output offset b
        (y = theta phi + b) cancels, and so does any term that is constant over a sample; what remains is
        identified where delta phi is excited (the guard is then on ``|delta phi|``: ``EstimatorBlock.guard``,
        by default 1e-3 of max ``|delta r|``, toolbox.assembly.assemble).  An input-side offset or Coulomb friction
        enters through the plant (P[1] is a ramp on an integrating plant, whose difference is constant, not zero):
        differencing does not remove those."""
        if self.identification == "differenced":
            return s["y_meas"] - x["y_prev"], s["phi"] - x["phi_prev"]
        return s["y_meas"], s["phi"]

    def bias_regressor(self, x, p):
        """``identification = "bias"``: the terms z of y_meas = theta phi + c . z, by name.  ``output`` 1 (a constant
        output offset), ``force`` P[1] (a constant force at the plant input, whose response through an integrating
        P is a ramp), ``coulomb`` P[sign(v_hat)] with v_hat = (y(k) - y(k-1)) / Ts (Coulomb friction on the
        measured velocity).  The kind's BiasFit fits theta and c (toolbox.parts.estimators)."""
        df = self._model_df
        return {"output": ca.SX(1.0),
                "force": DirectForm.output(x["p_one"], 0.0, p["m_b"], p["m_a"], df.n),
                "coulomb": DirectForm.output(x["p_sign"], 0.0, p["m_b"], p["m_a"], df.n)}

    def _bias_step(self, x, s, p):
        terms = self.bias_regressor(x, p)
        z = ca.vertcat(s["phi"], *[terms[t] for t in self.bias_terms])
        state = {k: x[k] for k, _, _ in self._bias_layout()}
        theta, coef, fit = self._kind.bias_fit.step(self._symbolic_settings(p), s["y_meas"], z, x["theta"],
                                                    x["coef"], p["lo"], p["hi"], state)
        return theta, coef, fit, terms

    def output(self, x, s, p):
        if self.identification == "bias":
            theta, coef, fit, terms = self._bias_step(x, s, p)
            return {"theta_hat": theta, "estimator_steps": ca.SX(1.0), "_estimator_bias_coef": coef,
                    **{f"_estimator_bias_{k}": v for k, v in fit.items()},
                    "_estimator_p_one": terms["force"], "_estimator_p_sign": terms["coulomb"]}
        theta, new_state, diag = self._step(x, s, p)
        out = {"theta_hat": theta, "estimator_steps": diag["steps"]}
        out.update({f"estimator_{d}": diag[d] for d in self._kind.diagnostics})
        out.update({f"_estimator_state_{k}": v for k, v in new_state.items()})
        return out

    def update(self, x, s, p):
        if self.identification == "bias":
            df = self._model_df
            sign_v = ca.sign((s["y_meas"] - x["y_prev"]) * p["inv_Ts"])
            fit = {k: s[f"_estimator_bias_{k}"] for k, _, _ in self._bias_layout()}
            return {"theta": s["theta_hat"], "coef": s["_estimator_bias_coef"], **fit,
                    "p_one": DirectForm.update(x["p_one"], 1.0, s["_estimator_p_one"], df.n),
                    "p_sign": DirectForm.update(x["p_sign"], sign_v, s["_estimator_p_sign"], df.n),
                    "y_prev": s["y_meas"]}
        out = {"theta": s["theta_hat"]}
        for k, _ in state_names(self.kind, self.settings):
            out[k] = s[f"_estimator_state_{k}"]
        if self.identification == "differenced":
            out["y_prev"], out["phi_prev"] = s["y_meas"], s["phi"]
        return out

    def metrics(self, signals, scenario):
        return theta_metrics(signals["theta_hat"], signals["theta_true"], self.bounds, signals["estimator_steps"])

    def metrics_batch(self, signals, scenario):
        return theta_metrics_batch(signals["theta_hat"], signals["theta_true"], self.bounds,
                                   signals["estimator_steps"])

    def designables(self):
        """The kind's ``designable`` settings (the qp estimator's rho), each a parameter of the sample Function as
        it is (a ``continuous`` setting), with the key ``estimator.KIND.SETTING`` and the settings class's own
        validation."""
        ek, sub = self._kind, self._sub
        out = []
        for f in ek.designable:
            if f not in ek.continuous:
                raise ModelError(f"estimator {self.kind!r}: designable setting {f!r} is not continuous (a parameter of "
                                 "the loop); declare it in continuous too")
            out.append(Designable(f, f"estimator.{self.kind}.{f}", f"the {self.kind} estimator's {f}",
                                  float(getattr(sub, f)), validate=lambda v, f=f: replace(sub, **{f: v})))
        return tuple(out)

    def design(self, values):
        """A designable setting enters the sample Function as itself."""
        return {f: values[f] for f in self._kind.designable}

    def structure(self):
        bias = ()
        if self.identification == "bias":   # the fit's graph constants (the QP's lambda = 1 - 1 / window)
            bias = (self._model_df.n, self.bias_terms, *self._kind.bias_fit.structure(self._sub))
        return ("EstimatorBlock", self.name, self.kind, self._kind.structure(self._sub), self.identification, *bias)
