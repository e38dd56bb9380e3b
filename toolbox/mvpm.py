"""A multi-parameter variable parameter model: Pv(z, theta) with a vector theta (the paper's future work).

The paper's Pv = theta P (eq. (13)) has one gain.  A single gain cannot describe a change of the
numerator's *shape*, as in Fig. 5(e) where P -> P' (45) moves the zero from -0.997 to -0.47: the
single-gain estimate then explains y by a wrong gain, often at a bound.  Here each chosen
numerator coefficient of (35) gets its own gain::

    Pv(z, theta) = (c_0 z^m + c_1 z^(m-1) + ... + c_m) / (a_0 z^n + ... + a_n),
    c_i = theta_j b_i  if b_i is the j-th chosen parameter, else c_i = b_i,

so theta = 1 is the model P and theta_j = theta for all j (every coefficient chosen) is the
paper's single gain on the output.  The denominator stays fixed: varying it would make y
non-linear in theta (output error) or bias the fit with noise (equation error).

Identification (``[mvpm]``; per sample, inside the rolled loop)
---------------------------------------------------------------
y is linear in theta: ``y(k) = phi_0(k) + sum_j theta_j phi_j(k)`` with regressors
``phi_j = (beta_i q_i(z) / (z^d A))[u]`` (q_i the numerator basis, below) from one filter
``v = (1/A)[u]`` (in the z basis ``phi_j(k) = b_i v(k - d - i)``, d = n - m >= 1: known at k before
u(k)), driven by the measured plant input (QS's ``u``; ``u_minus_ud`` as in :mod:`toolbox.vpm`).
theta(k) solves the box-constrained windowed least-squares QP::

    min  1/2 sum_{l<W} (y(k-l) - phi_0(k-l) - phi(k-l)' theta)^2 + rho/2 s_W |theta - theta(k-1)|^2
    s.t. lo_j <= theta_j <= hi_j,
         sgn(c_0) c_0 R^m >= sum_{i>=1} |c_i| R^(m-i)          (2^m linear inequalities)

where H_W is the window's Gram matrix and s_W = theta(k-1)' H_W theta(k-1) / |theta(k-1)|^2 its
curvature along the current parameters (the energy of the predicted output per unit theta), so
``rho`` is relative to the data in the direction that sets the gain (``rho > 0`` keeps the QP
strictly convex when the regressors are collinear, as for a slow reference, and pulls an
unidentifiable direction to its last value).  Scaling by the trace of H_W instead froze the gain
where the coefficients nearly cancel (the study's lead plant in the z basis, b_1 = -0.98 b_0: the
trace is the energy of the difference direction, the gain's is 10^-4 of it, and the estimate
stayed at 1.03 while theta(k) swept 0.9 to 1.1).

The numerator basis (``basis``) matters for conditioning.  In the z basis a gain scales each
coefficient b_i of (35); where the coefficients nearly cancel (an integrating plant with a slow zero,
B = b_0 (z - 0.98)) the DC gain is their small difference and the regressors are nearly collinear.
The ``"delta"`` basis writes B = sum_i beta_i (z - 1)^(m-i), so beta_m = B(1) carries the DC gain by
itself: a gain per delta coefficient is the same model family shifted to a better-conditioned
parameterisation (see :class:`MVPMSettings` for the measurements behind the default).

The last constraint (c_i the z-coefficients, linear in theta in either basis) is sufficient
(Rouche's theorem: |c_0 z^m| > |sum c_i z^(m-i)| on |z| = R) for every zero of the model to lie
inside the radius R = ``zero_radius`` < 1, and exact for m = 1 (|c_1| <= R |c_0|); it keeps the
frozen-theta inverse F(z, theta) stable.  While the window carries no signal (sqrt(tr H_W) < guard) theta
is held.

The solve is CasADi's own SX graph (nothing in the loop calls Python): an **unrolled active-set
enumeration**.  For a strictly convex QP the optimum is the equality-constrained minimiser of
some set of at most n linearly independent active constraints, so the feasible candidate of
least cost over every such set is the exact optimum; with n <= 3 parameters and at most 2^m + 2n
constraints that is at most a few hundred small closed-form solves.  :func:`osqp_reference` solves
the same QP with OSQP from Python (the check and the benchmark).

Feedforward and DOB
-------------------
The identification model is output-side: y(k) = sum_i c_i(k) v(k - d - i) with v = (1/A)[u], the
gains applied at the output sample (as the paper's theta acts on y).  Its exact inverse with preview d
is the time-varying recursion ``c_0(k) v(k) = r(k + d) - sum_{i>=1} c_i(k) v(k - i)``, then
``u_ff(k) = A(q^-1)[v](k)``: its "denominator" is the theta-dependent numerator, frozen at k, and with
every c_i = theta b_i it is P^-1[r / theta], the single-gain ``"pre"`` order of
:mod:`toolbox.feedforward`.  (The recursion ``c_0(k) u(k) = A r(k + d) - sum c_i(k) u(k - i)``, the
inverse of an input-side model, is off by the variation of theta times A applied to y, which for the
integrating plant is 100 times the signal: measured on Fig. 5(b), mvpm with W = 10, RMS e 1.9e-2
against 2.95e-4 for the output-side form.)  theta_m = Q[theta_hat] componentwise (Q of (22), at rest
at 1).  The DOB's ``z^-d Pv^-1[y]`` is the same recursion on y_meas; u_d = Q_d[u(k - d) - z^-d Pv^-1[y]]
as in :mod:`toolbox.dob`.  Q may overshoot and carry theta_m out of the feasible set: theta_m is
projected back onto it (:class:`MVPMThetaModel`; ``projected_fraction`` counts the samples), and
the run reports the largest model-zero radius of theta_hat and theta_m.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import control
import numpy as np

from .blocks import Block
from .dob import dob_lti
from .errors import ModelError, ScenarioKeyError, ScenarioTypeError
from .feedforward import exact_inverse
from .metrics import AT_BOUND_TOL  # one at-bound tolerance for the single gain and every mvpm parameter
from .schema import check_int, check_number, check_string, check_table
from .systems import DirectForm, coefficients, relative_degree, shift_window

__all__ = ["mvpm_metrics", "run_metrics", "MVPMSettings", "MultiParameterModel", "MAX_PARAMETERS", "MVPMIdentification",
           "MVPMEstimator", "MVPMThetaModel", "MVPMFeedforward", "MVPMDisturbanceObserver", "qp_matrices",
           "osqp_reference", "active_set_solve", "zero_radius_of", "true_parameters", "AT_BOUND_TOL"]

#: The unrolled active-set solve enumerates subsets of constraints: kept to n <= 3 parameters.
MAX_PARAMETERS = 3
#: Most active sets the unrolled solve may enumerate (its SX graph grows with their number).
MAX_ACTIVE_SETS = 2000
#: Feasibility tolerance of a candidate (constraints are normalised to unit scale).
FEAS_TOL = 1e-10


@dataclass(frozen=True)
class MVPMSettings:
    """The ``[mvpm]`` table.

    ``parameters``: names ``b0`` .. ``bm`` of the numerator coefficients of (35) that vary (default:
    all of them; at most :data:`MAX_PARAMETERS`).  ``bounds``: one ``[lo, hi]`` per parameter
    (default: ``[method] bounds`` for each).  ``basis``: ``"delta"`` (default) or ``"z"``
    (:class:`MultiParameterModel`).  ``window`` W >= 1 samples (default 10), ``rho`` > 0 (relative,
    default 1e-2), ``zero_radius`` R in (0, 1), ``shape_rho`` >= 0: a relative weight on the spread of
    theta about its mean, s_W |theta - mean(theta)|^2, a prior that the numerator keeps the
    model's shape unless the data says otherwise (default 0: none).

    The defaults were chosen on the ``multi_vpm`` study (RMS e after the switch, mvpm without the
    DOB, W in {10, 25, 50} x rho in {1e-3, 1e-2} x both bases): W = 10 is best or near it on every
    case (the window lags a varying theta: Fig. 5(b) 2.95e-4 at W = 10, 1.23e-3 at W = 50); the z
    basis is fragile where the coefficients nearly cancel (the lead plant, b_1 = -0.98 b_0: 1.5e-2 at
    rho = 1e-3, 3.7e-3 at 1e-2), the delta basis is not (2.3e-3 to 3.3e-3 over the grid) and matches
    the z basis on the paper's plant (Fig. 5(b), (e) within 1 %).
    """

    parameters: tuple[str, ...] | None = None
    bounds: tuple[tuple[float, float], ...] | None = None
    window: int = 10
    rho: float = 1e-2
    zero_radius: float = 0.999
    shape_rho: float = 0.0
    basis: str = "delta"

    def __post_init__(self) -> None:
        if self.parameters is not None:
            if not self.parameters or not all(isinstance(p, str) for p in self.parameters):
                raise ScenarioTypeError(f"mvpm.parameters = {self.parameters!r}: expected a non-empty list of "
                                        "names 'b0' .. 'bm'")
            if len(set(self.parameters)) != len(self.parameters):
                raise ScenarioKeyError(f"mvpm.parameters = {list(self.parameters)!r}: a parameter is named twice")
        if self.bounds is not None:
            for j, b in enumerate(self.bounds):
                if len(b) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in b):
                    raise ScenarioTypeError(f"mvpm.bounds[{j}] = {b!r}: expected [lo, hi]")
                lo, hi = float(b[0]), float(b[1])
                if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                    raise ScenarioTypeError(f"mvpm.bounds[{j}] = [{lo}, {hi}]: expected finite lo < hi")
        check_string(self.basis, "mvpm.basis", BASES)
        check_int(self.window, "mvpm.window", minimum=1)
        check_number(self.rho, "mvpm.rho", positive=True)   # > 0: the QP's strict convexity
        check_number(self.shape_rho, "mvpm.shape_rho", nonnegative=True)
        check_number(self.zero_radius, "mvpm.zero_radius", interval=(0.0, 1.0, "()"))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str = "mvpm") -> MVPMSettings:
        t = dict(check_table(table, where, tuple(cls.__dataclass_fields__)))
        if "parameters" in t:
            if isinstance(t["parameters"], (str, bytes)) or not hasattr(t["parameters"], "__iter__"):
                raise ScenarioTypeError(f"{where}.parameters = {t['parameters']!r}: expected a list of names")
            t["parameters"] = tuple(t["parameters"])
        if "bounds" in t:
            b = t["bounds"]
            if isinstance(b, (str, bytes, Mapping)) or not hasattr(b, "__iter__"):
                raise ScenarioTypeError(f"{where}.bounds = {b!r}: expected a list of [lo, hi]")
            t["bounds"] = tuple(tuple(x) if hasattr(x, "__iter__") and not isinstance(x, (str, bytes)) else (x,)
                                for x in b)
        return cls(**t)

    def to_table(self) -> dict[str, Any]:
        out: dict[str, Any] = {"window": int(self.window), "rho": float(self.rho),
                               "zero_radius": float(self.zero_radius), "shape_rho": float(self.shape_rho),
                               "basis": self.basis}
        if self.parameters is not None:
            out["parameters"] = list(self.parameters)
        if self.bounds is not None:
            out["bounds"] = [list(b) for b in self.bounds]
        return out


#: Numerator bases: "z", B = sum_i beta_i z^(m-i) (beta_i = b_i, the coefficients of (35));
#: "delta", B = sum_i beta_i (z - 1)^(m-i) (beta_m = B(1) sets the DC gain).
BASES = ("z", "delta")


def basis_matrix(basis: str, m: int) -> np.ndarray:
    """Q with Q[l, i] = the coefficient of z^(m-l) in the i-th basis polynomial (z^(m-i) or (z - 1)^(m-i))."""
    Q = np.zeros((m + 1, m + 1))
    for i in range(m + 1):
        poly = np.poly(np.ones(m - i)) if basis == "delta" else np.eye(m - i + 1)[0]
        Q[i:, i] = poly
    return Q


@dataclass(frozen=True)
class MultiParameterModel:
    """The model P, the numerator basis, which basis coefficients vary, and the box.

    B(z) = sum_i g_i beta_i q_i(z) with q_i = z^(m-i) (``basis = "z"``: beta_i = b_i, names ``b0`` ..
    ``bm``) or (z - 1)^(m-i) (``"delta"``: names ``beta0`` .. ``betam``), g_i = theta_j for the j-th
    chosen coefficient and 1 otherwise.  Built by :meth:`from_settings`, which validates the names
    against P's numerator and the box against the zero-radius constraint at theta = 1.
    """

    model: control.TransferFunction = field(repr=False)
    names: tuple[str, ...]
    index: tuple[int, ...]         # basis index i of each parameter
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    zero_radius: float
    basis: str = "z"

    @classmethod
    def from_settings(cls, model: control.TransferFunction, settings: MVPMSettings,
                      default_bounds=None) -> MultiParameterModel:
        num, den = coefficients(model)
        d = relative_degree(model)
        if d < 1:
            raise ModelError(f"mvpm: the model must be strictly proper (relative degree {d}); phi(k) must not "
                             "depend on u(k)")
        m = num.size - 1
        prefix = "b" if settings.basis == "z" else "beta"
        all_names = tuple(f"{prefix}{i}" for i in range(m + 1))
        names = settings.parameters if settings.parameters is not None else all_names
        for nm in names:
            if nm not in all_names:
                what = "b0 z^m + ... + bm" if settings.basis == "z" else "beta0 (z-1)^m + ... + betam"
                raise ScenarioKeyError(f"mvpm.parameters: {nm!r} is not a numerator coefficient of the model in "
                                       f"basis {settings.basis!r} ({what} with m = {m}); expected names in "
                                       f"{', '.join(all_names)} (the denominator is fixed)")
        if len(names) > MAX_PARAMETERS:
            raise ScenarioKeyError(f"mvpm.parameters: {len(names)} parameters; the unrolled active-set solve takes "
                                   f"at most {MAX_PARAMETERS}")
        n_sets = sum(math.comb(2 * len(names) + (2 ** m if m else 0), k) for k in range(len(names) + 1))
        if n_sets > MAX_ACTIVE_SETS:
            raise ScenarioKeyError(f"mvpm: {len(names)} parameters on a numerator of degree m = {m} give "
                                   f"{2 * len(names)} box and {2 ** m} zero-radius constraints, {n_sets} active sets "
                                   f"to enumerate in the loop; expected at most {MAX_ACTIVE_SETS} (fewer parameters "
                                   "or a lower-order model)")
        idx = [int(nm[len(prefix):]) for nm in names]
        beta = np.linalg.solve(basis_matrix(settings.basis, m), num)
        if any(abs(beta[i]) <= 1e-14 * np.max(np.abs(num)) for i in idx):
            bad = [names[j] for j, i in enumerate(idx) if abs(beta[i]) <= 1e-14 * np.max(np.abs(num))]
            raise ModelError(f"mvpm: coefficient(s) {', '.join(bad)} of the model are zero; a gain on them has no "
                             "effect")
        if settings.bounds is not None:
            if len(settings.bounds) != len(names):
                raise ScenarioTypeError(f"mvpm.bounds: {len(settings.bounds)} pairs for {len(names)} parameters "
                                        f"({', '.join(names)}); expected one [lo, hi] per parameter")
            lo, hi = tuple(float(b[0]) for b in settings.bounds), tuple(float(b[1]) for b in settings.bounds)
        elif default_bounds is not None:
            lo, hi = (float(default_bounds.lo),) * len(names), (float(default_bounds.hi),) * len(names)
        else:
            raise ScenarioKeyError("mvpm: no bounds; give [mvpm] bounds = [[lo, hi], ...] or [method] bounds")
        if 0 in idx:
            j = idx.index(0)
            if lo[j] <= 0:
                raise ScenarioTypeError(f"mvpm.bounds for {names[j]} = [{lo[j]}, {hi[j]}]: expected lo > 0 (the "
                                        "leading coefficient must keep its sign, or the relative degree changes)")
        out = cls(model=model, names=tuple(names), index=tuple(idx), lo=lo, hi=hi,
                  zero_radius=float(settings.zero_radius), basis=settings.basis)
        if zero_radius_of(out, np.clip(np.ones(len(names)), lo, hi)) >= 1.0:
            raise ModelError("mvpm: the model's zeros at theta = clip(1) lie on or outside the unit circle; the "
                             "time-varying inverse needs a minimum-phase model")
        return out

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def df(self) -> DirectForm:
        return DirectForm.from_tf(self.model)

    @property
    def d(self) -> int:
        return relative_degree(self.model)

    @property
    def m(self) -> int:
        return coefficients(self.model)[0].size - 1

    @property
    def Q(self) -> np.ndarray:
        return basis_matrix(self.basis, self.m)

    def structure(self) -> tuple:
        return (self.df.n, self.d, self.m, self.index, self.basis)

    def beta(self, b) -> list:
        """The basis coefficients of the (DirectForm-normalised) model numerator, for numpy or SX ``b``."""
        Qi = np.linalg.inv(self.Q)
        bz = [b[self.d + lag] for lag in range(self.m + 1)]
        return [sum((Qi[i, r] * bz[r] for r in range(self.m + 1) if Qi[i, r] != 0.0), 0.0 * bz[0])
                for i in range(self.m + 1)]

    def linear_in_theta(self, w, b) -> tuple[list, Any]:
        """sum_l w_l c_l(theta) as (coefficients on theta_j, constant), for weights w on c_0 .. c_m."""
        beta, Q = self.beta(b), self.Q
        row, const = [0.0] * self.n, 0.0
        for i in range(self.m + 1):
            a = sum((w[r] * Q[r, i] for r in range(self.m + 1) if Q[r, i] != 0.0), 0.0) * beta[i]
            if i in self.index:
                row[self.index.index(i)] = a
            else:
                const = const + a
        return row, const

    def coefficients_at(self, theta, b) -> list:
        """c_0 .. c_m (z-coefficients, DirectForm-normalised) at theta, for numpy or SX ``theta`` and ``b``."""
        beta, Q = self.beta(b), self.Q
        g = [theta[self.index.index(i)] * beta[i] if i in self.index else beta[i] for i in range(self.m + 1)]
        return [sum((Q[r, i] * g[i] for i in range(self.m + 1) if Q[r, i] != 0.0), 0.0 * g[0])
                for r in range(self.m + 1)]

    def regressors(self, v, b) -> tuple[list, Any]:
        """phi_j (one per parameter) and phi_0 (the fixed part) with y = phi_0 + sum_j theta_j phi_j,
        from the history v(k-1..k-n) of v = (1/A)[u]."""
        beta, Q, d = self.beta(b), self.Q, self.d
        parts = [beta[i] * sum((Q[r, i] * v[d + r - 1] for r in range(self.m + 1) if Q[r, i] != 0.0), 0.0)
                 for i in range(self.m + 1)]
        phi = [parts[i] for i in self.index]
        phi0 = sum((parts[i] for i in range(self.m + 1) if i not in self.index), 0.0 * parts[0])
        return phi, phi0


def zero_radius_of(mpm: MultiParameterModel, theta: np.ndarray) -> float:
    """The largest |zero| of Pv(z, theta) (numpy)."""
    c = np.array(mpm.coefficients_at(np.asarray(theta, float), mpm.df.b), float)
    return float(np.max(np.abs(np.roots(c)))) if c.size > 1 else 0.0


def _constraints(mpm: MultiParameterModel, b, lo, hi, R):
    """Rows G (list of lists) and h with G theta <= h, each row of unit scale: the box, then the 2^m
    zero-radius rows (normalised by |c_0| R^m, which is positive)."""
    n = mpm.n
    G, h = [], []
    for j in range(n):
        e = [0.0] * n
        e[j] = -1.0
        G.append(e)
        h.append(-lo[j])
        e = [0.0] * n
        e[j] = 1.0
        G.append(e)
        h.append(hi[j])
    m, d = mpm.m, mpm.d
    if m >= 1:
        b0 = b[d]
        sgn = ca.sign(b0) if isinstance(b0, (ca.SX, ca.MX)) else float(np.sign(b0))
        scale = sgn * b0 * R ** m
        # row for sign pattern s:  -sgn c_0 R^m + sum_i s_i c_i R^(m-i) <= 0, each c linear in theta
        for signs in itertools.product((1.0, -1.0), repeat=m):
            w = [(-sgn * R ** m if i == 0 else signs[i - 1] * R ** (m - i)) / scale for i in range(m + 1)]
            row, const = mpm.linear_in_theta(w, b)
            G.append(row)
            h.append(-const)
    return G, h


def _inv_small(M):
    """Inverse of a 1x1..3x3 SX matrix by the adjugate, with a flag |det| > tiny (no NaN ever formed)."""
    k = M.shape[0]
    if k == 1:
        det = M[0, 0]
        ok = ca.fabs(det) > 1e-300
        return ca.SX(1.0) / ca.if_else(ok, det, 1.0), ok, det
    if k == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        adj = ca.vertcat(ca.horzcat(M[1, 1], -M[0, 1]), ca.horzcat(-M[1, 0], M[0, 0]))
    else:
        c = [[None] * 3 for _ in range(3)]
        for i in range(3):
            for j in range(3):
                r = [x for x in range(3) if x != i]
                s = [x for x in range(3) if x != j]
                c[i][j] = (-1) ** (i + j) * (M[r[0], s[0]] * M[r[1], s[1]] - M[r[0], s[1]] * M[r[1], s[0]])
        det = M[0, 0] * c[0][0] + M[0, 1] * c[0][1] + M[0, 2] * c[0][2]
        adj = ca.vertcat(*[ca.horzcat(*[c[j][i] for j in range(3)]) for i in range(3)])
    scale = ca.mmax(ca.fabs(M)) ** k
    ok = ca.fabs(det) > 1e-12 * scale + 1e-300
    return adj / ca.if_else(ok, det, 1.0), ok, det


def active_set_solve(H, g, G, h, fallback):
    """argmin 1/2 x'Hx - g'x s.t. G x <= h, H (n x n, SX) positive definite, G a list of rows (SX or
    float), by enumerating every set of at most n constraints (module docstring).  ``fallback``: a
    feasible point (theta(k-1)) kept when no candidate is feasible and better.  Returns (x, n_active)."""
    n = H.shape[0]
    Hinv, _, _ = _inv_small(H)
    xu = ca.mtimes(Hinv, g)
    Gm = [ca.vertcat(*[ca.SX(v) if not isinstance(v, ca.SX) else v for v in row]).T for row in G]
    hv = [ca.SX(v) if not isinstance(v, ca.SX) else v for v in h]
    nc = len(Gm)

    def cost(x):
        return 0.5 * ca.mtimes([x.T, H, x]) - ca.dot(g, x)

    def feasible(x):
        ok = ca.SX(1)
        for i in range(nc):
            ok = ca.logic_and(ok, ca.mtimes(Gm[i], x) - hv[i] <= FEAS_TOL * (1 + ca.fabs(hv[i])))
        return ok

    best, best_j, best_na = fallback, cost(fallback), ca.SX(-1)
    # pairs (lo_j, hi_j) are rows 2j and 2j + 1: never active together
    for k in range(0, n + 1):
        for S in itertools.combinations(range(nc), k):
            if any(2 * j in S and 2 * j + 1 in S for j in range(n)):
                continue
            if k == 0:
                x, ok = xu, ca.SX(1)
            else:
                A = ca.vertcat(*[Gm[i] for i in S])
                b = ca.vertcat(*[hv[i] for i in S])
                Minv, ok, _ = _inv_small(ca.mtimes([A, Hinv, A.T]))
                x = xu - ca.mtimes([Hinv, A.T, Minv, ca.mtimes(A, xu) - b])
            jx = cost(x)
            take = ca.logic_and(ca.logic_and(ok, feasible(x)), jx < best_j)
            best = ca.if_else(take, x, best)
            best_j = ca.if_else(take, jx, best_j)
            best_na = ca.if_else(take, k, best_na)
    return best, best_na


def qp_matrices(mpm: MultiParameterModel, phi_win: np.ndarray, target_win: np.ndarray, theta_prev: np.ndarray,
                rho: float, shape_rho: float = 0.0):
    """H, g (1/2 x'Hx - g'x) of the windowed LS with the relative regulariser, from window data
    (rows: samples): what the in-loop solve minimises, in numpy, for :func:`osqp_reference`."""
    Phi = np.atleast_2d(np.asarray(phi_win, float))
    t = np.asarray(target_win, float).ravel()
    H0 = Phi.T @ Phi
    n = mpm.n
    tp = np.asarray(theta_prev, float)
    sw = float(tp @ H0 @ tp) / (float(tp @ tp) + 1e-300)
    reg = rho * sw + 1e-300
    shape = shape_rho * sw * (np.eye(n) - np.ones((n, n)) / n)
    return H0 + reg * np.eye(n) + shape, Phi.T @ t + reg * np.asarray(theta_prev, float)


def osqp_reference(mpm: MultiParameterModel, H: np.ndarray, g: np.ndarray, eps: float = 1e-10) -> np.ndarray:
    """The same QP solved by OSQP called from Python (scaled to unit Hessian diagonal), polished."""
    import osqp
    import scipy.sparse as sp

    from .estimators import quiet_c_stdout

    G, h = _constraints(mpm, mpm.df.b, mpm.lo, mpm.hi, mpm.zero_radius)
    G, h = np.array(G, float), np.array(h, float)
    s = 1.0 / np.sqrt(np.diag(H))          # x = s * z: unit diagonal
    Hs, gs, Gs = H * np.outer(s, s), g * s, G * s[None, :]
    solver = osqp.OSQP()
    with quiet_c_stdout():
        solver.setup(P=sp.csc_matrix(np.triu(Hs)), q=-gs, A=sp.csc_matrix(Gs), l=np.full(h.size, -np.inf), u=h,
                     eps_abs=eps, eps_rel=eps, max_iter=200_000, polishing=True, verbose=False)
        res = solver.solve(raise_error=True)
    return res.x * s


# ---------------------------------------------------------------------------- blocks
@dataclass(frozen=True)
class MVPMIdentification(Block):
    """QS for the vector theta: ``mvpm_phi`` (n) and ``mvpm_phi0`` (the fixed coefficients' part)."""

    mpm: MultiParameterModel
    qs_input: str = "u"
    name: str = "mvpm_qs"

    def __post_init__(self) -> None:
        if self.qs_input not in ("u", "u_minus_ud"):
            raise ScenarioKeyError(f"method.qs_input = {self.qs_input!r}: mvpm supports 'u' and 'u_minus_ud'")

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
        u = s["u"] - s["u_d"] if self.qs_input == "u_minus_ud" and "u_d" in s else s["u"]
        vk = u - ca.dot(p["a"], x["v"])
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
        G, h = _constraints(self.mpm, p["b"], [p["lo"][j] for j in range(n)], [p["hi"][j] for j in range(n)],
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
    |z| = 1.095, an unstable inverse at those samples).  ``q`` None: theta_m = theta_hat."""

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
        G, h = _constraints(self.mpm, p["model_b"], [p["lo"][j] for j in range(n)], [p["hi"][j] for j in range(n)],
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
class MVPMDisturbanceObserver(Block):
    """u_d = Q_d[u(k - d) - (z^-d Pv(theta_m(k))^-1)[y_meas](k)], as :class:`toolbox.dob.DisturbanceObserver`
    with the time-varying inverse."""

    mpm: MultiParameterModel
    q_d: control.TransferFunction = field(repr=False)
    name: str = "dob"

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


def true_parameters(scenario, mpm: MultiParameterModel, theta_true: np.ndarray) -> np.ndarray | None:
    """The theta that makes Pv equal the plant at each sample, shape (N, n), where it exists: the plant
    (and P' after a switch) has the model's denominator and numerator degree, and y = theta(k) P[u]
    scales every coefficient, so c_i = theta(k) b_plant_i.  None otherwise (then no
    ``rms_parameter_error`` is reported)."""
    num_m, den_m = coefficients(mpm.model)
    plants = [(0, scenario.plant_tf)]
    if scenario.plant.switch is not None:
        plants.append((scenario.switch_k, scenario.switch_tf))
    out = np.empty((theta_true.size, mpm.n))
    for start, P in plants:
        num, den = coefficients(P)
        if den.size != den_m.size or num.size != num_m.size or not np.allclose(den / den[0], den_m / den_m[0],
                                                                                rtol=0, atol=1e-9):
            return None
        Q = mpm.Q
        ratio = np.linalg.solve(Q, num / den[0]) / np.linalg.solve(Q, num_m / den_m[0])
        out[start:] = np.outer(theta_true[start:], ratio[list(mpm.index)])
    return out


def mvpm_metrics(result) -> dict[str, float]:
    """:func:`run_metrics` of a :class:`~toolbox.simulate.Result`."""
    return run_metrics(result.signals, result.scenario)


def run_metrics(signals, scenario) -> dict[str, float]:
    """The model-validity diagnostics of an mvpm run: the share of samples with any parameter at a box
    bound (``at_bound_fraction``, as the single-gain VPM reports it), with the zero-radius constraint
    active, with theta held (no signal); the largest model-zero radius of theta_hat and of theta_m
    (Q may overshoot the polytope); the RMS parameter error where the true parameters exist
    (:func:`true_parameters`)."""
    sc = scenario
    mpm = sc.mvpm_model()
    sig = signals
    th = np.column_stack([sig[f"theta_hat_{nm}"] for nm in mpm.names])
    tm = np.column_stack([sig[f"theta_m_{nm}"] for nm in mpm.names])

    def max_zero_radius(T):
        if mpm.m == 0:
            return 0.0
        b = mpm.df.b
        C = np.column_stack([np.asarray(c, float) * np.ones(T.shape[0])
                             for c in mpm.coefficients_at([T[:, j] for j in range(mpm.n)], b)])
        if mpm.m == 1:
            return float(np.max(np.abs(C[:, 1] / C[:, 0])))
        step = max(1, T.shape[0] // 2000)   # np.roots per sample: a subsample for long runs
        return float(max(np.max(np.abs(np.roots(row))) for row in C[::step]))

    out = {"at_bound_fraction": float(np.mean(sig["mvpm_at_bound"])),
           "zero_constraint_fraction": float(np.mean(sig["mvpm_zero_active"])),
           "held_fraction": float(np.mean(sig["mvpm_held"])),
           "projected_fraction": float(np.mean(sig["mvpm_projected"])),
           "max_zero_radius_theta_hat": max_zero_radius(th),
           "max_zero_radius_theta_m": max_zero_radius(tm)}
    true = true_parameters(sc, mpm, np.asarray(sig["theta_true"]))
    if true is not None:
        out["rms_parameter_error"] = float(np.sqrt(np.mean((th - true) ** 2)))
    return out
