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
form: RMS 8.1e-5 for "pre" against 1.9e-2 for "post").  With the DOB and the seek the same
ablation is mixed: "post" does better on Fig. 5(a), (b), (d) (1.04e-4 against 1.77e-4 on (b))
and worse on (c), (e) (2.3e-3 against 8.4e-4 on (e)); the default stays the order that is
exact for the feedforward, and the README reports both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import casadi as ca
import control
import numpy as np

from ..core.blocks import Block, LTIBlock
from ..core.filters import CutoffDesign, FilterSpec
from ..core.schema import check_int, check_number, check_string, check_table
from ..core.systems import DirectForm, coefficients, relative_degree, split_zeros
from ..errors import ModelError, UnstableModelError

__all__ = ["INVERSES", "INVERSE_DOCS", "INVERSE_ORDERS", "Q_PLACEMENTS", "DEFAULT_INVERSE_ORDER", "DEFAULT_ZERO_RADIUS",
           "THETA_SOURCES", "FIRSettings", "exact_inverse", "approximate_inverse", "fir_inverse",
           "FixedFeedforward", "ZeroFeedforward", "ThetaModel", "VPMFeedforward"]

#: Inverse kinds a method may name (``fixed:zpetc``...).
INVERSES = ("exact", "zpetc", "zmetc", "npz_ignore", "fir")
#: One line on each inverse (``python -m toolbox list``).
INVERSE_DOCS = {
    "exact": "z^-d P^-1, eq. (7): every zero inside zero_radius (refused otherwise)",
    "zpetc": "zero-phase error tracking, eq. (8): the uncancelable zeros' reversed polynomial, unit DC gain",
    "zmetc": "zero-magnitude error tracking: each uncancelable zero replaced by its reciprocal",
    "npz_ignore": "the uncancelable zeros dropped, the DC gain kept",
    "fir": "an optimal FIR inverse with preview by least squares / QP ([method.fir])",
}
assert tuple(INVERSE_DOCS) == INVERSES
#: Zeros with ``|z|`` < radius are cancelable (default 1.0: those strictly inside the unit circle).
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
        ``model`` has zeros that are not cancelable (``|z|`` >= ``radius``; by default on or
        outside the unit circle).
    """
    num, den = coefficients(model)
    key = (num.tobytes(), den.tobytes(), model.dt, float(radius))
    if key in _EXACT:  # the loops of a study invert the same few models thousands of times
        return _EXACT[key]
    if not np.any(num):
        raise ModelError(f"{name}: numerator is identically zero; a model with zero gain has no inverse")
    _, unc = split_zeros(model, radius)
    if unc.size:
        zs = ", ".join(f"{z:.6g}" for z in unc)
        where = "on or outside the unit circle" if radius == 1.0 else f"at |z| >= zero_radius = {radius}"
        # ZMETC refuses a zero on the circle (approximate_inverse), so it is offered only where it can run; the
        # ZOH of a double integrator (a motion axis) puts its zero at z = -1 exactly
        on_circle = bool(np.any(np.abs(np.abs(unc) - 1.0) <= ZMETC_CIRCLE_TOL))
        use = ("inverse = 'zpetc' or 'npz_ignore' (zmetc cannot mirror a zero on the unit circle, such as the "
               "z = -1 of a double integrator's ZOH)" if on_circle else "inverse = 'zpetc', 'zmetc' or 'npz_ignore'")
        raise UnstableModelError(
            f"{name}: zeros {zs} lie {where}, so the exact inverse z^-d P^-1 would be unstable or ring; "
            f"expected cancelable zeros only (use an approximate inverse: {use})"
        )
    d = relative_degree(model)
    F = control.tf(den, np.concatenate([num, np.zeros(d)]), model.dt)
    _EXACT[key] = (F, d)
    while len(_EXACT) > 256:  # oldest first out
        _EXACT.pop(next(iter(_EXACT)))
    return F, d


#: exact_inverse results by (numerator, denominator, Ts, radius); successes only (an error names its model).
_EXACT: dict[tuple, tuple[control.TransferFunction, int]] = {}


def _tf_from_zinv(n: np.ndarray, d: np.ndarray, dt: float) -> control.TransferFunction:
    """N(z^-1) / D(z^-1) as a transfer function in descending powers of z."""
    L = max(n.size, d.size)
    return control.tf(np.concatenate([n, np.zeros(L - n.size)]), np.concatenate([d, np.zeros(L - d.size)]), dt)


def approximate_inverse(model: control.TransferFunction, kind: str = "zpetc", radius: float = DEFAULT_ZERO_RADIUS,
                        name: str = "model", fir: FIRSettings | None = None,
                        reference: np.ndarray | None = None) -> tuple[control.TransferFunction, int]:
    """A causal (approximate) inverse G_c of ``model`` and its preview p: u_ff(k) = G_c[r](k + p).

    With P(z^-1) = z^-d B^a(z^-1) B^u(z^-1) / A(z^-1) (Tomizuka 1987), B^u holding the zeros
    with ``|z|`` >= ``radius`` (s of them, B^u monic in z^-1) and B^u*(z^-1) = z^-s B^u(z) its
    coefficient-reversed polynomial:

    ``exact``      G_c = A / B,                                 p = d   (only if s = 0)
    ``zpetc``      G_c = A B^u* / (B^a [B^u(1)]^2),             p = d + s   (eq. (8))
    ``zmetc``      G_c = A / (B^a B^u*),                        p = d   (zeros strictly off the circle)
    ``npz_ignore`` G_c = A / (B^a B^u(1)),                      p = d

    Then z^p G_c P is ``1``, ``|B^u(e^jw)|^2 / B^u(1)^2`` (real, non-negative: zero phase
    error), ``B^u / B^u*`` (all-pass: zero magnitude error) and ``B^u / B^u(1)`` respectively,
    each of unit DC gain.  The poles of G_c are the cancelable zeros (and, for ZMETC, the
    mirrored ones 1/z_j), so G_c is stable whenever the cancelable zeros are inside the circle.

    ``fir``        G_c = the optimal FIR filter of :func:`fir_inverse` with the settings ``fir``
                   (:class:`FIRSettings`; ``radius`` plays no part), p = ``fir.preview``; with
                   ``fir.u_max`` the bound applies on ``reference`` (r(k), k = 0..N+p-1).
    """
    if kind not in INVERSES:
        raise ModelError(f"inverse = {kind!r}: expected one of {', '.join(INVERSES)}")
    if not radius > 0:
        raise ModelError(f"zero_radius = {radius!r}: expected a number > 0")
    if kind == "exact":
        return exact_inverse(model, name, radius)
    if kind == "fir":
        f = fir if fir is not None else FIRSettings()
        out = fir_inverse(model, f.taps, f.preview, f.w_max, f.n_freq, f.u_max,
                          reference if f.u_max is not None else None, f.grid, f.w_min)
        return out["tf"], out["preview"]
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


# ---------------------------------------------------------------------------- optimal FIR inverse
@dataclass(frozen=True)
class FIRSettings:
    """``[method] fir = {taps, preview, w_max, w_min, grid, n_freq, u_max}``: the optimal FIR inverse
    (:func:`fir_inverse`).

    ``taps`` (default 30) and ``preview`` (default 10 samples) size the filter; ``w_max`` [rad/s] is the
    top of the fitted band (default pi / (2 Ts), half the Nyquist frequency: above it the inverse of
    a servo plant only amplifies noise); ``grid`` "log" (default, from ``w_min``, default w_max / 1000)
    or "linear"; ``n_freq`` grid points (default 400); ``u_max``, if given,
    bounds ``|u_ff|`` on the scenario's reference (then the design is a QP).  The defaults suit the
    unstable-zero study's plant (a stable-zero tail of a few samples, an unstable zero at -3.4
    whose mirrored response decays by 3.4 per sample); a plant with slower zeros needs more taps.
    """

    taps: int = 30
    preview: int = 10
    w_max: float | None = None
    w_min: float | None = None
    grid: str = "log"
    n_freq: int = 400
    u_max: float | None = None

    def __post_init__(self) -> None:
        check_string(self.grid, "method.fir.grid", ("log", "linear"))
        for key, lo in (("taps", 1), ("preview", 0), ("n_freq", 10)):
            check_int(getattr(self, key), f"method.fir.{key}", minimum=lo)
        for key in ("w_max", "w_min", "u_max"):
            if getattr(self, key) is not None:
                check_number(getattr(self, key), f"method.fir.{key}", positive=True)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str = "method.fir") -> FIRSettings:
        return cls(**dict(check_table(table, where, tuple(cls.__dataclass_fields__))))

    def to_table(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}


def _fir_bounded(M: np.ndarray, b: np.ndarray, c: np.ndarray, U: np.ndarray, u_max: float, x0: np.ndarray
                 ) -> tuple[np.ndarray, str]:
    """:func:`fir_inverse`'s QP with the bound active: min ``|M x - b|^2`` s.t. c . x = 1 and ``|U x|`` <= u_max (U x is
    u_ff on the reference), warm-started at the unbounded solution ``x0``; the solution and its status.  An
    inaccurate end (OSQP's, on an ill-conditioned FIR basis) is one UserWarning saying how far the bound holds."""
    import warnings

    import cvxpy as cp

    x = cp.Variable(x0.size)
    x.value = x0
    prob = cp.Problem(cp.Minimize(cp.sum_squares(M @ x - b)), [c @ x == 1, cp.abs(U @ x) <= u_max])
    with warnings.catch_warnings():  # an inaccurate end is reported below, in our words
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver=cp.OSQP, eps_abs=1e-8, eps_rel=1e-8, max_iter=100_000, polishing=True,
                   polish_refine_iter=20, warm_start=True)
    if x.value is None:
        raise ModelError(f"fir: the QP with |u_ff| <= {u_max} failed ({prob.status})")
    xv, status = np.asarray(x.value), f"{prob.status} (QP, |u_ff| bound active)"
    if prob.status != cp.OPTIMAL:
        excess = float(np.max(np.abs(U @ xv)) / u_max - 1.0)
        # stacklevel 3: the warning names fir_inverse's caller
        warnings.warn(f"fir: OSQP ended the |u_ff| <= {u_max:g} QP with status {prob.status!r} (the FIR "
                      f"basis is ill-conditioned); the bound holds to {max(excess, 0.0):.1e} relative and "
                      "the objective may be above the optimum", UserWarning, stacklevel=3)
    return xv, status


def fir_inverse(model, taps: int, preview: int, w_max: float | None = None, n_freq: int = 400,
                u_max: float | None = None, reference: np.ndarray | None = None, grid: str = "log",
                w_min: float | None = None) -> dict[str, Any]:
    """The FIR feedforward with ``taps`` taps and ``preview`` samples of preview that minimises the
    tracking error over a frequency grid, as a QP (cvxpy, solved with OSQP):

        min_h  sum_k ``|P(e^jw_k) H(e^jw_k) e^(j w_k p) - 1|^2``,   w_k on [w_min, w_max],
        s.t.   unit DC gain, and ``|u_ff|`` <= u_max on ``reference`` (if given),

    with H(z) = sum_i h_i z^-i and u_ff(k) = H[r](k + p).  ``grid = "log"`` (the default) spaces the
    w_k logarithmically from ``w_min`` (default w_max / 1000): equal weight per decade, where tracking
    references live; ``"linear"`` spaces them evenly on (0, w_max], which spends the taps on the upper
    band (measured on the unstable-zero study's plant with 30 taps, 10 of preview: the linear fit is
    near-equiripple at 1e-5 and worse than ZPETC at 1 rad/s, 5.5e-6 against 2.8e-6).  Integrators of
    the model (poles at z = 1) are factored out: H = (1 - z^-1)^q H~, so that P H stays finite at DC
    and the DC gain is exactly 1.
    For plants with unstable zeros this is the optimal causal-with-preview alternative to ZPETC, ZMETC
    and NPZ-ignore.  Returns the filter (``tf``, descending powers of z), the preview, the coefficients
    and the objective.
    """
    if isinstance(taps, bool) or not isinstance(taps, (int, np.integer)) or taps < 1:
        raise ModelError(f"fir: taps = {taps!r}: expected an integer >= 1")
    if isinstance(preview, bool) or not isinstance(preview, (int, np.integer)) or preview < 0:
        raise ModelError(f"fir: preview = {preview!r}: expected an integer >= 0")
    taps, preview = int(taps), int(preview)
    Ts = model.dt
    num, den = coefficients(model)
    poles = np.roots(den) if den.size > 1 else np.zeros(0)
    at_one = np.abs(poles - 1.0) < 1e-6
    q = int(np.sum(at_one))
    if taps <= q:
        raise ModelError(f"fir: {taps} taps cannot hold the model's {q} integrator zero(s); expected taps > {q}")
    w_max = w_max if w_max is not None else 0.5 * np.pi / Ts
    if not 0 < w_max <= np.pi / Ts:
        raise ModelError(f"fir: w_max = {w_max!r} rad/s: expected 0 < w_max <= pi/Ts = {np.pi / Ts:.6g}")
    den_t = np.real(np.poly(poles[~at_one])) * den[0] if (~at_one).any() else np.array([den[0]])
    Pt = control.tf(num, den_t, Ts)                    # P = Pt / (z - 1)^q = Pt / (z^q (1 - z^-1)^q)
    if grid not in ("log", "linear"):
        raise ModelError(f"fir: grid = {grid!r}: expected 'log' or 'linear'")
    if grid == "log":
        w_min = w_min if w_min is not None else w_max / 1000.0
        if not 0 < w_min < w_max:
            raise ModelError(f"fir: w_min = {w_min!r} rad/s: expected 0 < w_min < w_max = {w_max:.6g}")
        w = np.geomspace(w_min, w_max, n_freq)
    else:
        w = np.linspace(w_max / n_freq, w_max, n_freq)
    z = np.exp(1j * w * Ts)
    Ptw = np.asarray(Pt(z)).ravel() / z ** q
    m = taps - q
    A = (Ptw * z ** preview)[:, None] * np.exp(-1j * np.outer(w * Ts, np.arange(m)))
    scale = 1.0 / np.median(np.abs(Ptw))               # h~ = scale * x: a well-scaled problem
    Ar, Ai = np.real(A) * scale, np.imag(A) * scale
    M = np.vstack([Ar, Ai])
    b = np.concatenate([np.ones(n_freq), np.zeros(n_freq)])
    dc = float(np.real(np.asarray(Pt(1.0)).ravel()[0]))
    c = np.full(m, dc * scale)                          # unit DC gain: c . x = 1
    diff = np.poly(np.ones(q)) if q else np.array([1.0])  # (1 - z^-1)^q
    # without the |u_ff| bound the QP is an equality-constrained least-squares problem: solve its KKT
    # system exactly (OSQP stalls on it: the FIR basis over a band-limited grid is ill-conditioned)
    K = np.block([[2 * M.T @ M, c[:, None]], [c[None, :], np.zeros((1, 1))]])
    sol = np.linalg.lstsq(K, np.concatenate([2 * M.T @ b, [1.0]]), rcond=None)[0]
    xv, status = sol[:m], "optimal (KKT solve)"
    if u_max is not None:
        if reference is None:
            raise ModelError("fir: u_max needs the reference the bound applies to")
        r = np.asarray(reference, float)
        # u_ff(k) = sum_i h_i r(k + p - i), h = conv(diff, h~): a linear map of x
        Hmap = np.column_stack([np.convolve(diff, np.eye(m)[j]) for j in range(m)])   # taps x m
        rp = np.concatenate([np.zeros(taps - 1), r])
        R = np.lib.stride_tricks.sliding_window_view(rp, taps)[:, ::-1][preview: r.size]  # rows: k = 0..N-1
        U = R @ Hmap * scale
        if np.max(np.abs(U @ xv)) > u_max:  # the bound is active: solve the QP
            xv, status = _fir_bounded(M, b, c, U, u_max, xv)
    ht = xv * scale
    h = np.convolve(diff, ht)
    tf = control.tf(h, np.concatenate([[1.0], np.zeros(taps - 1)]), Ts)
    return {"tf": tf, "preview": preview, "h": h, "objective": float(np.sum((M @ xv - b) ** 2)), "status": status,
            "w": w}


@dataclass(frozen=True)
class FixedFeedforward(LTIBlock):
    """u_ff = (z^-d M^-1)[r](k + d): the traditional method of Fig. 1, with model M.

    The filter starts at rest and reads r(k + p) from k = 0, so r(0..p-1) never reach it: with a
    reference that starts moving at k = 0 the first output packs the start into one kick.  That is
    the better start for a plant at rest (measured on Fig. 5(b) with ZPETC, p = 2: pre-rolling the
    filter over r(0..p-1) instead raised RMS e from 0.0120 to 0.0146, because the impulse that
    matches the plant's velocity to the reference's is spent before k = 0).
    """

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

    def nominal_feedforward(self):
        return self.tf, self.index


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
#: Where theta_m comes from (:class:`ThetaModel`).
THETA_SOURCES = ("estimate", "oracle", "one")


@dataclass(frozen=True)
class ThetaModel(CutoffDesign, Block):
    """The theta the feedforward and the DOB use, ``theta_m``.

    ``source``:

    ``"estimate"``
        theta_m = Q[theta_hat] (Q of (22), started at rest at 1 so that theta_m(0) = 1), or
        theta_hat itself when Q acts on u_ff (``q`` is None).
    ``"oracle"``
        A *reference*, not a bound: the true theta fed through the same path as the estimate.
        ``values`` holds the true theta at k + ``oracle_preview`` as the caller prepared it:
        clipped to the bounds for the method ``oracle`` (then ``q`` is the VPM's Q, so theta_m is
        what a perfect estimator would give), raw for ``oracle_raw`` (``q`` None).  With a
        preview, ``now`` holds the same signal at k, ``theta_now``, for the DOB: its y(k) carries
        the gain of sample k; it passes through its own copy of Q.
    ``"one"``
        theta_m = 1 (the fixed model).

    With Q, the block declares Q's cutoff ``q_cutoff_hz`` (key ``method.q_filter``) as a design parameter
    when ``filter_spec`` is a 2nd-order Butterworth (:class:`toolbox.core.filters.CutoffDesign`).
    """

    source: str
    q: control.TransferFunction | None = field(default=None, repr=False)
    values: np.ndarray | None = field(default=None, repr=False)
    now: np.ndarray | None = field(default=None, repr=False)  # oracle with preview: theta_true(k) for the DOB
    name: str = "theta_model"
    filter_spec: FilterSpec | None = field(default=None, repr=False)   # what Q was designed from (its cutoff)
    Ts: float | None = None

    cutoff = ("q_cutoff_hz", "method.q_filter", "b", "a")
    design_names = {"q_cutoff_hz": "the cutoff of Q on theta (22)"}

    def __post_init__(self) -> None:
        if self.source not in THETA_SOURCES:
            raise ModelError(f"theta model: source = {self.source!r}; expected one of {', '.join(THETA_SOURCES)}")
        if self.source == "oracle" and self.values is None:
            raise ModelError("theta model: the oracle needs values (the true theta at k + preview)")

    def _n(self) -> int:
        return DirectForm.from_tf(self.q).n if self.q is not None and self.source != "one" else 0

    def _filtered(self) -> bool:
        return self._n() > 0

    def state_layout(self):
        n = self._n()
        if not n:
            return ()
        return (("q", 2 * n),) + ((("q_now", 2 * n),) if self.now is not None else ())

    def x0(self):
        return {k: np.ones(n) for k, n in self.state_layout()}  # at rest at theta = 1

    def params(self):
        if self._n():
            df = DirectForm.from_tf(self.q)
            return {"b": df.b, "a": df.a}
        return {}

    def exogenous(self):
        if self.source != "oracle":
            return {}
        return {"theta_oracle": 1, **({"theta_oracle_now": 1} if self.now is not None else {})}

    def signals(self, N):
        if self.source != "oracle":
            return {}
        out = {"theta_oracle": np.asarray(self.values[:N], float)[None, :]}
        if self.now is not None:
            out["theta_oracle_now"] = np.asarray(self.now[:N], float)[None, :]
        return out

    def _inputs(self, s):
        """(state name, input signal, output name) of each filtered theta."""
        if self.source == "estimate":
            return (("q", s["theta_hat"], "theta_m"),)
        out = [("q", s["theta_oracle"], "theta_m")]
        if self.now is not None:  # F needs theta(k + preview), the DOB's y(k) carries theta(k)
            out.append(("q_now", s["theta_oracle_now"], "theta_now"))
        return tuple(out)

    def output(self, x, s, p):
        if self.source == "one":
            return {"theta_m": ca.SX(1.0)}
        n = self._n()
        return {out: (DirectForm.output(x[st], v, p["b"], p["a"], n) if n else v) for st, v, out in self._inputs(s)}

    def update(self, x, s, p):
        n = self._n()
        if self.source == "one" or not n:
            return {}
        return {st: DirectForm.update(x[st], v, s[out], n) for st, v, out in self._inputs(s)}

    def structure(self):
        return ("ThetaModel", self.name, self.source, self._n(), self.now is not None)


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

    def nominal_feedforward(self):
        return (self.F * self.q_uff if self.q_uff is not None else self.F), self.preview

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
