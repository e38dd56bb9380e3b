"""Feedforward controllers: the fixed-model inverse (Fig. 1, Solutions 1 and 2) and the
variable-parameter-model feedforward F(z, theta) = F(z) f^-1(theta) of Fig. 3 (eqs. (21)-(22)).

* Solution 1, eq. (4): ``F = P^-1`` when P is biproper (relative degree 0).
* Solution 2, eqs. (6)-(7): ``F = z^-d P^-1`` driven by the reference previewed
  ``d`` samples, ``u_ff(k) = (z^-d P^-1)[r](k + d)``, where d is the relative
  degree of P.  Solution 1 is the case d = 0, so one function serves both.

Both need the zeros of P strictly inside the unit circle: they become the poles
of F.  A zero on or outside the circle makes the exact inverse unstable; ZPETC
(Solution 3, eq. (8)) handles that case.  A zero close to the circle (the paper's
plant (36) has one at z = -0.99724) is cancelable but gives F a lightly damped,
sign-alternating mode that rings in u_ff at start-up.

F(z, theta) (:class:`VPMFeedforward`) divides by theta_m, the estimate filtered by Q
(:class:`ThetaModel`); see :data:`INVERSE_ORDERS` for where the division sits.  The
default ``"pre"`` was chosen by measurement (the paper study's ablation): with theta on
the plant output, F[r/theta] is exact given theta at the previewed sample, while F[r]/theta
leaves an error of the size of the theta variation itself (Fig. 5(b), vpm with the closed
form: RMS 8.1e-5 for "pre" against 1.9e-2 for "post").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import control
import numpy as np

from .blocks import Block, LTIBlock
from .errors import ModelError, UnstableModelError
from .systems import DirectForm, coefficients, relative_degree, split_zeros

__all__ = ["INVERSES", "INVERSE_ORDERS", "Q_PLACEMENTS", "DEFAULT_INVERSE_ORDER", "DEFAULT_ZERO_RADIUS",
           "exact_inverse", "approximate_inverse",
           "FixedFeedforward", "ZeroFeedforward", "ThetaModel", "VPMFeedforward"]

#: Inverse kinds a method may name (``fixed:zpetc``...).
INVERSES = ("exact", "zpetc", "zmetc", "npz_ignore")
#: Zeros with |z| < radius are cancelable (default 1.0: those strictly inside the unit circle).
DEFAULT_ZERO_RADIUS = 1.0
#: An uncancelable zero this close to the unit circle cannot be mirrored by ZMETC.
ZMETC_CIRCLE_TOL = 1e-9


def exact_inverse(model: control.TransferFunction, name: str = "model",
                  radius: float = DEFAULT_ZERO_RADIUS) -> tuple[control.TransferFunction, int]:
    """The preview inverse ``z^-d P^-1`` (eq. (7)) and its preview ``d``.

    Returns
    -------
    F : control.TransferFunction
        Biproper, with the zeros of ``model`` as poles.
    d : int
        Relative degree of ``model``: the number of samples of reference preview F needs.

    Raises
    ------
    UnstableModelError
        ``model`` has zeros that are not cancelable (|z| >= ``radius``; by default on or
        outside the unit circle).
    """
    num, den = coefficients(model)
    if not np.any(num):
        raise ModelError(f"{name}: numerator is identically zero; a model with zero gain has no inverse")
    _, unc = split_zeros(model, radius)
    if unc.size:
        zs = ", ".join(f"{z:.6g}" for z in unc)
        where = "on or outside the unit circle" if radius == 1.0 else f"at |z| >= zero_radius = {radius}"
        raise UnstableModelError(
            f"{name}: zeros {zs} lie {where}, so the exact inverse z^-d P^-1 would be unstable or ring; "
            "expected cancelable zeros only (use an approximate inverse: inverse = 'zpetc', 'zmetc' or 'npz_ignore')"
        )
    d = relative_degree(model)
    F = control.tf(den, np.concatenate([num, np.zeros(d)]), model.dt)
    return F, d


def _tf_from_zinv(n: np.ndarray, d: np.ndarray, dt: float) -> control.TransferFunction:
    """N(z^-1) / D(z^-1) as a transfer function in descending powers of z."""
    L = max(n.size, d.size)
    return control.tf(np.concatenate([n, np.zeros(L - n.size)]), np.concatenate([d, np.zeros(L - d.size)]), dt)


def approximate_inverse(model: control.TransferFunction, kind: str = "zpetc", radius: float = DEFAULT_ZERO_RADIUS,
                        name: str = "model") -> tuple[control.TransferFunction, int]:
    """A causal (approximate) inverse G_c of ``model`` and its preview p: u_ff(k) = G_c[r](k + p).

    With P(z^-1) = z^-d B^a(z^-1) B^u(z^-1) / A(z^-1) (Tomizuka 1987), B^u holding the zeros
    with |z| >= ``radius`` (s of them, B^u monic in z^-1) and B^u*(z^-1) = z^-s B^u(z) its
    coefficient-reversed polynomial:

    ``exact``      G_c = A / B,                                 p = d   (only if s = 0)
    ``zpetc``      G_c = A B^u* / (B^a [B^u(1)]^2),             p = d + s   (eq. (8))
    ``zmetc``      G_c = A / (B^a B^u*),                        p = d   (zeros strictly off the circle)
    ``npz_ignore`` G_c = A / (B^a B^u(1)),                      p = d

    Then z^p G_c P is ``1``, ``|B^u(e^jw)|^2 / B^u(1)^2`` (real, non-negative: zero phase
    error), ``B^u / B^u*`` (all-pass: zero magnitude error) and ``B^u / B^u(1)`` respectively,
    each of unit DC gain.  The poles of G_c are the cancelable zeros (and, for ZMETC, the
    mirrored ones 1/z_j), so G_c is stable whenever the cancelable zeros are inside the circle.
    """
    if kind not in INVERSES:
        raise ModelError(f"inverse = {kind!r}: expected one of {', '.join(INVERSES)}")
    if not radius > 0:
        raise ModelError(f"zero_radius = {radius!r}: expected a number > 0")
    if kind == "exact":
        return exact_inverse(model, name, radius)
    num, den = coefficients(model)
    d = relative_degree(model)
    zeros = np.roots(num) if num.size > 1 else np.zeros(0, complex)
    unc = zeros[np.abs(zeros) >= radius]
    canc = zeros[np.abs(zeros) < radius]
    if np.any(np.abs(canc) >= 1.0):
        raise UnstableModelError(f"{name}: zero_radius = {radius} > 1 would cancel zeros outside the unit circle")
    Bu = np.real(np.poly(unc)) if unc.size else np.array([1.0])
    Ba = num[0] * (np.real(np.poly(canc)) if canc.size else np.array([1.0]))
    s, Bu1 = unc.size, float(np.sum(Bu))
    if Bu1 == 0.0:
        raise UnstableModelError(f"{name}: a zero at z = 1 gives the model zero DC gain; it has no inverse of unit "
                                 "DC gain")
    Bu_star = Bu[::-1]
    if kind == "zpetc":
        return _tf_from_zinv(np.polymul(den, Bu_star) / Bu1 ** 2, Ba, model.dt), d + s
    if kind == "npz_ignore":
        return _tf_from_zinv(den / Bu1, Ba, model.dt), d
    near = unc[np.abs(np.abs(unc) - 1.0) <= ZMETC_CIRCLE_TOL]
    inside = unc[np.abs(unc) < 1.0]
    if near.size or inside.size:
        bad = np.concatenate([near, inside])
        raise UnstableModelError(
            f"{name}: ZMETC mirrors uncancelable zeros to 1/z; zeros {', '.join(f'{z:.6g}' for z in bad)} are on or "
            "inside the unit circle, so the mirror would be marginal or unstable; use zpetc or npz_ignore"
        )
    return _tf_from_zinv(den, np.polymul(Ba, Bu_star), model.dt), d


@dataclass(frozen=True)
class FixedFeedforward(LTIBlock):
    """u_ff = (z^-d M^-1)[r](k + d): the traditional method of Fig. 1, with model M."""

    name: str = "feedforward"
    tf: control.TransferFunction = field(default=None, repr=False)  # type: ignore[assignment]
    input: str = "r_window"
    output_name: str = "u_ff"
    index: int = 0

    @classmethod
    def from_model(cls, model: control.TransferFunction, name: str = "model", inverse: str = "exact",
                   radius: float = DEFAULT_ZERO_RADIUS) -> FixedFeedforward:
        F, d = approximate_inverse(model, inverse, radius, name)
        return cls(tf=F, index=d)

    @property
    def preview(self) -> int:
        return self.index


@dataclass(frozen=True)
class ZeroFeedforward(Block):
    """No feedforward: u_ff = 0 (the 'without compensation' curves of Fig. 5)."""

    name: str = "feedforward"
    preview: int = 0

    def output(self, x, s, p):
        return {"u_ff": ca.SX(0.0)}


# ---------------------------------------------------------------------------- Fig. 3: F(z, theta)
#: Where 1/theta enters the inverse: "pre" F[r / theta] (exact when theta acts on the plant
#: output, y = theta P[u]), "post" F[r] / theta (exact when theta acts on the input).
INVERSE_ORDERS = ("pre", "post")
#: Where the Q filter of (22) acts: on the estimate (theta_m = Q[theta_hat]) or on u_ff.
Q_PLACEMENTS = ("theta", "u_ff")
#: Chosen by measurement (README; the paper study's ablation).
DEFAULT_INVERSE_ORDER = "pre"


@dataclass(frozen=True)
class ThetaModel(Block):
    """The theta the feedforward and the DOB use, ``theta_m``.

    ``source``: ``"estimate"``, theta_m = Q[theta_hat] (Q started at rest at 1, so that
    theta_m(0) = 1), or theta_hat itself when Q acts on u_ff (``q`` is None);
    ``"oracle"``, the true theta, previewed ``oracle_preview`` samples (``values`` holds
    theta_true(k + preview)): the upper bound any estimator can reach; ``"one"``: 1
    (the fixed model).
    """

    source: str
    q: control.TransferFunction | None = field(default=None, repr=False)
    values: np.ndarray | None = field(default=None, repr=False)
    name: str = "theta_model"

    def _n(self) -> int:
        return DirectForm.from_tf(self.q).n if self.q is not None else 0

    def state_layout(self):
        return (("q", 2 * self._n()),) if self.source == "estimate" and self.q is not None else ()

    def x0(self):
        return {k: np.ones(n) for k, n in self.state_layout()}  # at rest at theta = 1

    def params(self):
        if self.source == "estimate" and self.q is not None:
            df = DirectForm.from_tf(self.q)
            return {"b": df.b, "a": df.a}
        return {}

    def exogenous(self):
        return {"theta_oracle": 1} if self.source == "oracle" else {}

    def signals(self, N):
        return {"theta_oracle": np.asarray(self.values[:N], float)[None, :]} if self.source == "oracle" else {}

    def output(self, x, s, p):
        if self.source == "one":
            return {"theta_m": ca.SX(1.0)}
        if self.source == "oracle":
            return {"theta_m": s["theta_oracle"]}
        if self.q is None:
            return {"theta_m": s["theta_hat"]}
        return {"theta_m": DirectForm.output(x["q"], s["theta_hat"], p["b"], p["a"], self._n())}

    def update(self, x, s, p):
        if self.source == "estimate" and self.q is not None:
            return {"q": DirectForm.update(x["q"], s["theta_hat"], s["theta_m"], self._n())}
        return {}

    def structure(self):
        return ("ThetaModel", self.name, self.source, self._n())


@dataclass(frozen=True)
class VPMFeedforward(Block):
    """F(z, theta) = F(z) f^-1(theta) (eq. (21)) with F = z^-d M^-1 on r(k + d).

    ``order = "pre"``: u_ff = F[r(k+d) / theta_m(k)]; ``"post"``: u_ff = F[r(k+d)] / theta_m(k).
    With theta on the plant output (y = theta P[u]) the exact inverse is P^-1[r / theta], but
    at the preview sample: u_ff(k) needs theta(k + d).  Using theta_m(k) leaves a residual
    proportional to the change of theta over d samples (the oracle with ``oracle_preview = d``
    removes it).  With theta on the input, "post" with theta(k) is exact.  ``q_uff``: the Q of
    (22) on u_ff instead of on theta.
    """

    F: control.TransferFunction = field(repr=False)
    preview: int
    order: str = DEFAULT_INVERSE_ORDER
    q_uff: control.TransferFunction | None = field(default=None, repr=False)
    name: str = "feedforward"

    def __post_init__(self) -> None:
        if self.order not in INVERSE_ORDERS:
            raise ModelError(f"inverse_order = {self.order!r}: expected one of {', '.join(INVERSE_ORDERS)}")

    @classmethod
    def from_model(cls, model, order=DEFAULT_INVERSE_ORDER, q_uff=None, name="model", inverse: str = "exact",
                   radius: float = DEFAULT_ZERO_RADIUS) -> VPMFeedforward:
        """F(z, theta) = G_c(z) / theta (Solution 3 when ``inverse`` is an approximate inverse)."""
        F, d = approximate_inverse(model, inverse, radius, name)
        return cls(F=F, preview=d, order=order, q_uff=q_uff)

    def _dfs(self):
        return DirectForm.from_tf(self.F), (DirectForm.from_tf(self.q_uff) if self.q_uff is not None else None)

    def state_layout(self):
        dF, dq = self._dfs()
        return (("F", dF.nx),) + ((("q", dq.nx),) if dq is not None else ())

    def params(self):
        dF, dq = self._dfs()
        out = {"b": dF.b, "a": dF.a}
        if dq is not None:
            out.update({"q_b": dq.b, "q_a": dq.a})
        return out

    def output(self, x, s, p):
        dF, dq = self._dfs()
        r = s["r_window"][self.preview]
        v = r / s["theta_m"] if self.order == "pre" else r
        f = DirectForm.output(x["F"], v, p["b"], p["a"], dF.n)
        g = f if self.order == "pre" else f / s["theta_m"]
        out = {"_ff_in": v, "_ff_raw": f, "_ff_pre_q": g}
        out["u_ff"] = DirectForm.output(x["q"], g, p["q_b"], p["q_a"], dq.n) if dq is not None else g
        return out

    def update(self, x, s, p):
        dF, dq = self._dfs()
        out = {"F": DirectForm.update(x["F"], s["_ff_in"], s["_ff_raw"], dF.n)}
        if dq is not None:
            out["q"] = DirectForm.update(x["q"], s["_ff_pre_q"], s["u_ff"], dq.n)
        return out

    def structure(self):
        dF, dq = self._dfs()
        return ("VPMFeedforward", self.name, dF.n, self.preview, self.order, dq.n if dq is not None else None)
