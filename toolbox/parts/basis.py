"""Feedforward with basis functions (issue 20): u_ff(k) = Psi(r)(k) theta_ff.

The motion-control answer to a reference that changes (van der Meulen, Tousain, Bosgra 2008; Bolder, Oomen
2014-2015): the feedforward is a few physical terms of the reference, so parameters fitted on one reference
carry over to another.  The basis is built from the previewed reference by exact finite differences at Ts, each
one stencil over r(k..k+4), forward from k (the held u(k) acts over [k, k+1], and a plant of relative degree d
needs r(k+d)):

=========  ========================================================  =======
term       psi(k)                                                    preview
=========  ========================================================  =======
const      1                                                         0
vel        (r(k+1) - r(k)) / Ts                                      1
coulomb    sign(vel(k))                                              1
acc        (r(k+2) - 2 r(k+1) + r(k)) / Ts^2                         2
jerk       (r(k+3) - 3 r(k+2) + 3 r(k+1) - r(k)) / Ts^3              3
snap       (r(k+4) - 4 r(k+3) + 6 r(k+2) - 4 r(k+1) + r(k)) / Ts^4   4
=========  ========================================================  =======

The block previews the largest of the chosen terms.  These stencils are the exact inverse of some discrete plants:
for P(z) = Ts^2 / (z^2 + (b Ts - 2) z + 1 - b Ts) (a double integrator with a damping b), z^-2 P^-1 gives
u(k) = acc(k) + b vel(k), so ``terms = ["acc", "vel"]`` with theta_ff = [1, b] is its exact feedforward
(tests/test_basis.py).

theta_ff comes from ``[bf] theta`` (one number per term), or, left out, from the model: the least-squares fit of
Psi theta_ff to the scenario's inverse of the model (``[method] inverse``, the ``fixed`` feedforward signal)
applied to r over the run.  Learned over trials it is ILC with basis functions (the law ``bf`` of
:mod:`toolbox.parts.ilc`: ``bf+ilc:bf``, ``bf+dob+ilc:bf``).

**Online adaptation** (``[bf] adapt = "rls"``, :class:`AdaptiveBasisFeedforward`) learns theta_ff within the run
by recursive least squares with forgetting ``lambda`` (``[bf] forgetting``).  On a linear loop the error is

    e(k) = e_0(k) - J[u_ff](k),

e_0 the error without feedforward and J the loop from u_ff to y.  The regression, with J the *model's* loop
J = P / (1 + P (C_e + C_y)) (C_y = 0 for a PD controller; the DOB, built on the same exact model, leaves u_ff alone
and is not in J), is

    z(k) = e_meas(k) + J[u_ff](k)  ~  e_0(k)  =  phi(k)^T theta*,   phi(k) = (J Psi)(k),

the filtered-basis ("filtered-x") least squares: both J[u_ff] and each column of J Psi are run through J inside
the loop, from rest, and the RLS step is

    K = P phi / (lambda + phi^T P phi),  theta(k+1) = theta(k) + K (z(k) - phi^T theta(k)),
    P(k+1) = (P - K phi^T P) / lambda.

So theta(k) minimises sum_{i<k} lambda^(k-1-i) (e_0(i) - phi(i)^T theta)^2 plus the prior, which is ``||e||^2`` over
samples 0..k-1 with a constant theta: with lambda = 1 it reaches what one trial of ILC with basis functions
(W_d = 0) reaches, without the trial (tests/test_basis.py: to 1e-7, short of the last sample).  The regression
is exact on the model; on a plant theta P, J differs (less so with the DOB, which holds the loop near the
model) and theta estimates the best constant for the model's J, not the plant's.

The prior is theta(0) (``[bf] theta`` or the model's fit) with P(0) = p0 diag(1 / sum_k phi_i(k)^2), the sums
over the run's reference on the model, so ``[bf] p0`` (default 1e3) is the prior's weakness relative to one
run's information and means the same on any plant scale.  The commanded u_ff is
filtered (with actuator limits the applied input differs: not modelled); u_ff(k) uses theta(k), the update at k
reads e_meas(k), which u_ff(k) has not reached yet (the plant is strictly proper).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..core.blocks import Block
from ..core.schema import check_number, check_string, check_table
from ..core.sections import Section, key_rows, register_section
from ..core.systems import DirectForm
from ..errors import ModelError, ScenarioKeyError, ScenarioTypeError

__all__ = ["BF_TERMS", "BF_ADAPT", "BFSettings", "BasisFeedforward", "AdaptiveBasisFeedforward", "basis_matrix",
           "fit_theta"]

#: The terms and the preview each needs (module docstring).
BF_TERMS: dict[str, int] = {"const": 0, "vel": 1, "coulomb": 1, "acc": 2, "jerk": 3, "snap": 4}
#: Binomial stencils of the n-th forward difference over r(k..k+n).
_STENCILS = {1: (-1.0, 1.0), 2: (1.0, -2.0, 1.0), 3: (-1.0, 3.0, -3.0, 1.0), 4: (1.0, -4.0, 6.0, -4.0, 1.0)}
_ORDER = {"vel": 1, "acc": 2, "jerk": 3, "snap": 4}
#: ``[bf] adapt``: none (theta_ff fixed over the run) or rls (module docstring).
BF_ADAPT = ("none", "rls")


@dataclass(frozen=True)
class BFSettings:
    """``[bf]``: the basis terms and, optionally, theta_ff (else fitted to the model's inverse)."""

    terms: tuple[str, ...] = ("acc", "vel")
    theta: tuple[float, ...] | None = None
    adapt: str = "none"
    forgetting: float = 1.0
    p0: float = 1e3

    def __post_init__(self) -> None:
        check_string(self.adapt, "bf.adapt", BF_ADAPT)
        check_number(self.forgetting, "bf.forgetting", interval=(0.0, 1.0, "(]"))
        check_number(self.p0, "bf.p0", positive=True)
        if not self.terms:
            raise ScenarioKeyError("bf.terms = []: expected at least one of " + ", ".join(BF_TERMS))
        bad = [t for t in self.terms if t not in BF_TERMS]
        if bad:
            raise ScenarioKeyError(f"bf.terms: unknown term {bad[0]!r}; expected some of {', '.join(BF_TERMS)}")
        if len(set(self.terms)) != len(self.terms):
            raise ScenarioKeyError(f"bf.terms = {list(self.terms)!r}: a term is repeated")
        if self.theta is not None and len(self.theta) != len(self.terms):
            raise ScenarioTypeError(f"bf.theta has {len(self.theta)} values for {len(self.terms)} terms "
                                    f"({', '.join(self.terms)}); expected one per term")

    @property
    def preview(self) -> int:
        return max(BF_TERMS[t] for t in self.terms)

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> BFSettings:
        t = check_table(table, "bf", ("terms", "theta", "adapt", "forgetting", "p0"))
        terms = t.get("terms", list(cls.terms))
        if isinstance(terms, (str, bytes)) or not isinstance(terms, (list, tuple)):
            raise ScenarioTypeError(f"bf.terms = {terms!r}: expected a list of term names")
        theta = t.get("theta")
        if theta is not None:
            if isinstance(theta, (str, bytes)) or not isinstance(theta, (list, tuple)):
                raise ScenarioTypeError(f"bf.theta = {theta!r}: expected a list of numbers")
            theta = tuple(check_number(v, f"bf.theta[{i}]") for i, v in enumerate(theta))
        rest = {k: t[k] for k in ("adapt", "forgetting", "p0") if k in t}
        return cls(tuple(str(x) for x in terms), theta, **rest)

    def to_table(self) -> dict[str, Any]:
        out: dict[str, Any] = {"terms": list(self.terms)}
        if self.theta is not None:
            out["theta"] = list(self.theta)
        if self.adapt != "none":
            out.update(adapt=self.adapt, forgetting=self.forgetting, p0=self.p0)
        return out


def _psi(window: Sequence, Ts, term: str, ops=np):
    """psi of one term at k from r(k..k+4) (``window``); numpy or CasADi (``ops``)."""
    if term == "const":
        return 1.0
    if term == "coulomb":
        return ops.sign((window[1] - window[0]) / Ts)
    n = _ORDER[term]
    return sum(c * window[i] for i, c in enumerate(_STENCILS[n])) / Ts ** n


def basis_matrix(r: np.ndarray, N: int, Ts: float, terms: Sequence[str]) -> np.ndarray:
    """Psi, shape (N, len(terms)), from r(0..N+preview-1) by the stencils of the module docstring."""
    p = max(BF_TERMS[t] for t in terms)
    r = np.asarray(r, float)
    if r.size < N + p:
        raise ModelError(f"basis_matrix: r has {r.size} samples; {N + p} needed (N = {N}, preview {p})")
    win = [r[i:i + N] for i in range(5) if i <= p] + [np.zeros(N)] * (4 - p)
    return np.column_stack([np.broadcast_to(_psi(win, Ts, t), (N,)) for t in terms])


def fit_theta(psi: np.ndarray, target: np.ndarray) -> np.ndarray:
    """theta_ff = argmin ``||Psi theta - target||_2`` (numpy's least squares; refused where Psi has no full rank)."""
    theta, _, rank, sv = np.linalg.lstsq(psi, target, rcond=None)
    if rank < psi.shape[1]:
        raise ModelError(f"bf: the basis has rank {rank} over this reference for {psi.shape[1]} terms (singular values "
                         f"{', '.join(f'{s:.3g}' for s in sv)}); expected terms the reference excites")
    return theta


@dataclass(frozen=True)
class BasisFeedforward(Block):
    """u_ff(k) = sum_i theta_i psi_i(k), from the reference window r(k..k+preview) (module docstring).

    The stencils read r(0), r(1), ... from the first sample on, so they assume the plant already on the reference;
    an exact inverse filter starts from a zero history instead and kicks a plant at rest onto a reference that is
    already moving.  On a reference that starts at rest the two agree (tests/test_basis.py)."""

    terms: tuple[str, ...]
    theta: np.ndarray = field(repr=False)
    Ts: float = 1.0
    name: str = "feedforward"

    @property
    def preview(self) -> int:
        return max(BF_TERMS[t] for t in self.terms)

    def params(self):
        return {"theta_ff": np.asarray(self.theta, float), "Ts": np.array([float(self.Ts)])}

    def output(self, x, s, p):
        r = s["r_window"]
        window = [r[i] if i <= self.preview else 0.0 for i in range(5)]
        Ts = p["Ts"]
        u = 0.0
        for i, t in enumerate(self.terms):
            u = u + p["theta_ff"][i] * _psi(window, Ts, t, ca)
        return {"u_ff": u}

    def structure(self):
        return ("BasisFeedforward", self.name, self.terms)


@dataclass(frozen=True)
class AdaptiveBasisFeedforward(Block):
    """u_ff(k) = psi(k)^T theta(k), theta adapted by the filtered-basis RLS of the module docstring.

    ``J`` is the model's loop from u_ff to y (a strictly proper transfer function); ``theta0`` and ``P0`` the
    prior.  Records ``theta_ff_TERM`` (theta(k), the value u_ff(k) used)."""

    terms: tuple[str, ...]
    theta0: np.ndarray = field(repr=False)
    P0: np.ndarray = field(repr=False)
    J: Any = field(repr=False)
    forgetting: float = 1.0
    Ts: float = 1.0
    name: str = "feedforward"

    def __post_init__(self) -> None:
        if DirectForm.from_tf(self.J).feedthrough:
            raise ModelError("bf adapt: the loop J from u_ff to y has a direct feedthrough; expected a strictly "
                             "proper plant model")

    @property
    def preview(self) -> int:
        return max(BF_TERMS[t] for t in self.terms)

    @property
    def records(self) -> tuple[str, ...]:
        return tuple(f"theta_ff_{t}" for t in self.terms)

    def state_layout(self):
        n, nx = len(self.terms), DirectForm.from_tf(self.J).nx
        return (("theta", n), ("P", n * n), ("phi", n * nx), ("ju", nx))

    def x0(self):
        x = {k: np.zeros(m) for k, m in self.state_layout()}
        x["theta"] = np.asarray(self.theta0, float).copy()
        x["P"] = np.asarray(self.P0, float).reshape(-1, order="F").copy()
        return x

    def params(self):
        df = DirectForm.from_tf(self.J)
        return {"J_b": df.b, "J_a": df.a, "lambda": np.array([float(self.forgetting)]),
                "Ts": np.array([float(self.Ts)])}

    def _psi(self, s, p):
        r = s["r_window"]
        window = [r[i] if i <= self.preview else 0.0 for i in range(5)]
        return [_psi(window, p["Ts"], t, ca) for t in self.terms]

    def output(self, x, s, p):
        psi = self._psi(s, p)
        u = 0.0
        for i, v in enumerate(psi):
            u = u + x["theta"][i] * v
        out = {"u_ff": u}
        out.update({name: x["theta"][i] for i, name in enumerate(self.records)})
        return out

    def update(self, x, s, p):
        df = DirectForm.from_tf(self.J)
        n, nx, m = len(self.terms), df.nx, df.n
        psi = self._psi(s, p)
        windows = [x["phi"][i * nx:(i + 1) * nx] for i in range(n)]
        phi = ca.vertcat(*[DirectForm.output(w, 0.0, p["J_b"], p["J_a"], m) for w in windows])  # b[0] = 0
        ju = DirectForm.output(x["ju"], 0.0, p["J_b"], p["J_a"], m)
        z = s["e_meas"] + ju
        P = ca.reshape(x["P"], n, n)
        Pphi = P @ phi
        lam = p["lambda"]
        K = Pphi / (lam + ca.dot(phi, Pphi))
        theta = x["theta"] + K * (z - ca.dot(phi, x["theta"]))
        P_next = (P - K @ Pphi.T) / lam
        P_next = 0.5 * (P_next + P_next.T)   # keeps P symmetric against rounding over long runs
        return {"theta": theta, "P": ca.reshape(P_next, n * n, 1),
                "phi": ca.vertcat(*[DirectForm.update(w, psi[i], phi[i], m) for i, w in enumerate(windows)]),
                "ju": DirectForm.update(x["ju"], s["u_ff"], ju, m)}

    def structure(self):
        return ("AdaptiveBasisFeedforward", self.name, self.terms, DirectForm.from_tf(self.J).n)


# ---------------------------------------------------------------------------- the [bf] table
#: One line per key of ``[bf]`` (the schema reference).
BF_KEY_DOCS: dict[str, str] = {
    "terms": f"the basis terms, some of {', '.join(BF_TERMS)}",
    "theta": "theta_ff, one per term (default: fitted to the model's inverse)",
    "adapt": f"online adaptation: {', '.join(BF_ADAPT)}", "forgetting": "rls: forgetting factor in (0, 1]",
    "p0": "rls: initial covariance, > 0",
}
register_section(Section(
    "bf", lambda t, ctx: BFSettings.from_table({} if t is None else t),
    lambda s, wctx: None if s == BFSettings() else s.to_table(), "the basis-function feedforward (kind bf)",
    order=100, keys=lambda: key_rows(BFSettings, docs=BF_KEY_DOCS)))
