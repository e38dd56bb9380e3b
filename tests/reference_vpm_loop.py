"""An independent reference of the whole loop of Figs. 1-3, written from the paper, sample by sample.

It imports nothing from ``toolbox`` and takes none of its arrays: it builds its own reference r
(38), theta rules (40)-(42), disturbance (43), plant switch (45), inverse z^-d P^-1 (7) and Q
filter (44) from the coefficients printed in the paper, and runs every block of Figs. 1-3 as a
plain difference equation on Python floats.  A test that compares it with the toolbox therefore
checks the toolbox's realisation, wiring, estimators, Q, F(z, theta) and DOB, not a copy of them.

Readings of the paper
---------------------
Where the paper is silent or self-contradictory this file follows the readings of the
modelling-choices table of docs/paper.md; each is made here again, in plain code:

R1  theta acts on the plant output, y(k) = theta(k) w(k) with w = P[u + d] (Section III-A: "a
    variable gain is used to tune the output"); ``acts_on = "input"``: y = P[theta (u + d)].
R2  The disturbance (43), d(k) = A cos(g y(k-1)) with y(-1) = 0, is a torque added to the plant
    input, computed from the true output.
R3  The switch P -> P' (45) at k_s = round(t_s / Ts): the difference equation takes the new
    coefficients and runs on its kept past inputs and outputs.
R4  QS (Fig. 2): phi(k) = P[v](k) with v the applied plant input u ("u"), u - u_d ("u_minus_ud"; see
    ``minus_ud_as_sum`` of :func:`simulate` for its rounding),
    or the parallel loop of Fig. 2, u_a = C[r - theta_hat phi] + u_ff, phi = P[u_a]
    ("parallel_loop"); y_a = theta phi, eps = y - y_a (10), J = eps^2 / 2 (12).
R5  The update law (19) read as descent: xi_j = kappa sign(eps_j phi) (as printed, with
    d eps / d theta = -phi, the law would climb J); ``update = "difference_sign"``: the direction
    reverses when eps_j (eps_j - eps_{j-1}) > 0, the first probe going up.
R6  Algorithm 1 with (18) and (20): the start theta(k-1) + theta_opt(k) is the argmin of J over
    theta(k-1) and m values in [lo, hi] (an even grid; every h-th sample m seeded uniform values,
    numpy's default_rng(seed), m x (N // h) draws in one call); then up to N_max evaluations of J
    in all; the cumulative increment obeys |xi| <= xi_max (the paper's phi): a step beyond it is
    saturated, evaluated, and ends the seek; iterates are projected onto [lo, hi]; the seek stops
    when |eps_j| < delta; theta(k) is the argmin over the evaluated iterates (the earliest wins a
    tie: a later iterate must be strictly better).
R7  The guard: while |phi| < guard (default 1e-3 max|r|), every estimator holds theta(k-1).
R8  The bounded closed form: theta = clip(y / phi, lo, hi).  The QP: the windowed least squares
    with a weight rho on theta - theta(k-1), solved as clip((sum phi y + rho theta(k-1)) /
    (sum phi^2 + rho), lo, hi), held while sqrt(sum phi^2) < guard.
R9  theta starts at clip(1, lo, hi) (Remark 1); Q of (22) filters theta_hat and its difference
    equation starts at rest at 1 (past inputs and outputs equal to 1).
R10 F(z, theta) of (21) with F = z^-d P^-1 on the previewed r(k + d) (Solution 2, (6)-(7)):
    "pre" u_ff = F[r(k+d) / theta_m(k)], "post" u_ff = F[r(k+d)] / theta_m(k).
R11 The DOB (26)-(27): u_d(k) = Q_d[u(k - d) - (z^-d P^-1)[y / theta_m](k)] ("pre"; "post":
    (z^-d P^-1)[y](k) / theta_m(k - d), theta_m = 1 before k = 0), where u is the total applied plant
    input including u_d (as (27); the text's u* without u_d removes half a constant d), the stray
    F(z, theta) of (26)'s second line is dropped, and u_d is added to the plant input.  The fixed
    model's DOB uses theta_m = 1.
R12 u = C[r - y] + u_ff + u_d, then the rate limit |u(k) - u(k-1)| <= rate Ts (u(-1) = 0), then
    |u| <= limit; the plant, QS and the DOB all see the applied u.
R13 The oracle references: ``oracle`` is theta_m = Q[clip(theta(k), lo, hi)], the true theta as
    the VPM could at best see it (bounded, filtered); ``oracle_raw`` is theta_m = theta(k).

Seek ties
---------
Two implementations that round differently can only part ways where a discrete decision of the
seek is taken by a margin near rounding: sign(eps phi) with eps near 0, J_a < J_b between two
iterates of nearly equal J that are materially apart, |eps| < delta, |phi| < guard and
|xi| > xi_max at the threshold.  :func:`simulate` counts every such decision whose margin is below
:data:`TIE_RTOL` of the quantities compared (``result["ties"]``); the comparison expects none.
"""

from __future__ import annotations

import math

import numpy as np

# ---------------------------------------------------------------------------- the paper's numbers
TS = 0.004                                   # below (37)
P_NUM, P_DEN = (0.7979e-5, 0.7957e-5), (1.0, -1.992, 0.992)          # (36)
P_PRIME_NUM = (0.85e-5, 0.4e-5)                                        # (45), same denominator
SWITCH_AT = 6.0                                                        # "at the 6th second"
KP, KD = 4.0, 10.0                                                     # (37)
Q_NUM, Q_DEN = (0.2929, 0.5858, 0.2929), (1.0, -1.301e-16, 0.1716)    # (44), Q = Q_d
BOUNDS = (0.8, 1.4)                                                    # Section V-A
R_AMPLITUDE, R_OMEGA = 1.4, 1.0                                        # (38)
D_AMPLITUDE, D_GAIN = 0.01, 0.2                                        # (43)

#: theta rules (40)-(42) and theta = 1, as functions of t = k Ts.
THETA_RULES = {
    "line": lambda t: 1.0 + 0.01 * t,                      # (40)
    "sine": lambda t: 1.0 + 0.1 * math.sin(1.0 * t),       # (41)
    "sine_over": lambda t: 1.0 + 0.4 * math.sin(1.0 * t),  # (42)
    "one": lambda t: 1.0,
}
#: The Fig. 5 cases (text and caption readings): theta rule, disturbance (43), switch (45).
CASES = {
    "fig5a": ("line", False, False),
    "fig5b": ("sine", False, False),
    "fig5c": ("sine_over", False, False),
    "fig5d": ("sine", True, False),
    "fig5e": ("sine", False, True),
    "fig5c_caption": ("one", True, False),
    "fig5d_caption": ("sine_over", False, False),
}

#: A seek decision taken by a relative margin below this counts as a tie (rounding is ~1e-16).
TIE_RTOL = 1e-11

#: The seek's settings (all required: the paper gives none; the comparison passes the toolbox's).
SEEK_KEYS = ("n_max", "kappa", "delta", "xi_max", "m", "h", "seed", "update")


class DiffEq:
    """y(k) = sum_l b_l u(k - l) - sum_i a_i y(k - i), normalised by den[0]; histories newest first."""

    def __init__(self, num, den, rest: float = 0.0):
        self.set(num, den)
        self.u_hist = [rest] * self.n
        self.y_hist = [rest] * self.n

    def set(self, num, den):
        den = [float(v) for v in den]
        num = [float(v) for v in num]
        self.n = len(den) - 1
        if len(num) > len(den):
            raise ValueError("improper")
        self.a = [v / den[0] for v in den[1:]]
        self.b = [0.0] * (len(den) - len(num)) + [v / den[0] for v in num]

    def out(self, u: float) -> float:
        fb = 0.0
        ff = 0.0
        for i in range(self.n):
            fb += self.a[i] * self.y_hist[i]
            ff += self.b[i + 1] * self.u_hist[i]
        return -fb + self.b[0] * u + ff

    def push(self, u: float, y: float) -> None:
        if self.n:
            self.u_hist = [u] + self.u_hist[:-1]
            self.y_hist = [y] + self.y_hist[:-1]


def preview_inverse(num, den):
    """z^-d P^-1 of (7) as (num, den) and the preview d, from P = B / A: F = A / (B z^d)."""
    num = [float(v) for v in num]
    while num and num[0] == 0.0:
        num = num[1:]
    zeros = np.roots(num) if len(num) > 1 else np.zeros(0)
    if np.any(np.abs(zeros) >= 1.0):
        raise ValueError(f"zeros {zeros} on or outside the unit circle: no stable exact inverse")
    d = len(den) - len(num)
    return (list(den), num + [0.0] * d), d


def clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def sign(x: float) -> float:
    return float((x > 0) - (x < 0))


class Ties:
    """Seek and guard decisions taken by a margin near rounding (module docstring)."""

    def __init__(self):
        self.count = 0
        self.where: list[tuple[int, str]] = []

    def check(self, k: int, what: str, margin: float, scale: float) -> None:
        if abs(margin) <= TIE_RTOL * scale:
            self.count += 1
            if len(self.where) < 20:
                self.where.append((k, what))


def seek_candidates(m: int, h: int, seed: int, N: int, lo: float, hi: float) -> list[list[float]]:
    """The m values tested at each k (R6): an even grid, random every h-th sample (k = h, 2h, ...)."""
    grid = [float(f) for f in np.linspace(0.0, 1.0, m)] if m > 1 else [0.5]
    rand = {}
    if h > 0 and m > 0:
        ks = list(range(h, N, h))
        draws = np.random.default_rng(seed).uniform(0.0, 1.0, size=(m, len(ks)))
        rand = {k: [float(draws[i, j]) for i in range(m)] for j, k in enumerate(ks)}
    return [[lo + f * (hi - lo) for f in rand.get(k, grid)] for k in range(N)] if m > 0 else [[] for _ in range(N)]


def seek(y, phi, prev, lo, hi, cands, s, ties: Ties, k: int):
    """Algorithm 1 at one sample (R5, R6): returns (theta(k), evaluations of J)."""
    scale = abs(y) + abs(prev * phi)

    def eps_of(th):
        return y - th * phi

    start, e_start = prev, eps_of(prev)
    for c in cands:
        ec = eps_of(c)
        if abs(c - start) > TIE_RTOL * (abs(c) + abs(start)):
            ties.check(k, "start argmin", abs(ec) - abs(e_start), scale)
        if 0.5 * ec * ec < 0.5 * e_start * e_start:
            start, e_start = c, ec
    best, best_J, eps = start, 0.5 * e_start * e_start, e_start
    ties.check(k, "|eps| < delta", abs(eps) - s["delta"], scale)
    steps = 1
    if abs(eps) < s["delta"]:
        return best, steps
    xi, direction, eps_prev = 0.0, 1.0, eps
    th, th_prev = start, start
    for _ in range(s["n_max"] - 1):
        if s["update"] == "gradient_sign":
            ties.check(k, "sign(eps phi)", eps, scale)
            step = s["kappa"] * sign(eps * phi)
        else:
            if abs(th - th_prev) > TIE_RTOL * (abs(th) + abs(th_prev)):  # the same iterate: deps = 0 exactly
                ties.check(k, "eps deps", abs(eps) - abs(eps_prev), scale)
            if eps * (eps - eps_prev) > 0:
                direction = -direction
            step = s["kappa"] * direction
        raw = xi + step
        ties.check(k, "|xi| > xi_max", abs(raw) - s["xi_max"], s["xi_max"])
        over = abs(raw) > s["xi_max"]
        xi = clip(raw, -s["xi_max"], s["xi_max"])
        th_prev, th = th, clip(start + xi, lo, hi)
        e_new = eps_of(th)
        J_new = 0.5 * e_new * e_new
        if abs(th - best) > TIE_RTOL * (abs(th) + abs(best)):
            ties.check(k, "argmin J (18)", abs(e_new) - math.sqrt(2.0 * best_J), scale)
        if J_new < best_J:
            best, best_J = th, J_new
        eps_prev, eps = eps, e_new
        steps += 1
        ties.check(k, "|eps| < delta", abs(e_new) - s["delta"], scale)
        if over or abs(e_new) < s["delta"]:
            break
    return best, steps


def paper_signals(case: str, N: int, preview: int):
    """r(0..N+preview-1) by (38), theta(0..N-1) by the case's rule, and the case's (43) and (45) flags."""
    rule, dist, switch = CASES[case]
    r = [R_AMPLITUDE * math.sin(R_OMEGA * (k * TS)) for k in range(N + preview)]
    theta = [THETA_RULES[rule](k * TS) for k in range(N)]
    return r, theta, dist, switch


def simulate(*, r, theta, N, feedforward="none", dob=False, estimator=None, bounds=BOUNDS, order="pre",
             qs_input="u", seek_settings=None, qp=(0.0, 1), guard=None, cos_dist=None, switch=None, limit=None,
             rate_limit=None, acts_on="output", d_ext=None, plant=(P_NUM, P_DEN), model=None,
             controller=None, q=(Q_NUM, Q_DEN), q_d=(Q_NUM, Q_DEN), Ts=TS, minus_ud_as_sum=False):
    """One run of the loop of Figs. 1-3 (module docstring for the readings).

    ``feedforward``: none | fixed | vpm | oracle | oracle_raw; ``estimator``: None | seek |
    closed_form | qp (with ``qp = (rho, window)``); ``switch``: (k_s, (num', den')); ``cos_dist``:
    (amplitude, gain) of (43); ``r`` holds N + d samples when the feedforward previews d.
    ``minus_ud_as_sum``: with ``qs_input = "u_minus_ud"`` and no actuator limits, drive QS with
    u_fb + u_ff instead of u - u_d: the same number to one rounding (CasADi's SX simplifies
    (a + b + c) - c to a + b, so that is what the toolbox computes), and a loop that amplifies
    that rounding (the closed form on Fig. 5(d): 2e-8 in theta after 40 s) needs it to compare.
    Returns the recorded signals (lists of N floats) and ``ties``.
    """
    lo, hi = bounds
    model = model if model is not None else plant
    controller = controller if controller is not None else ([KP + KD / Ts, -KD / Ts], [1.0, 0.0])  # (37)
    s = dict(seek_settings or {})
    if estimator == "seek" and sorted(s) != sorted(SEEK_KEYS):
        raise ValueError(f"the seek needs every setting {SEEK_KEYS}; got {sorted(s)}")
    (f_num, f_den), p = preview_inverse(*model)
    if feedforward == "none":
        p_ff = 0
    else:
        p_ff = p
    if len(r) < N + p_ff:
        raise ValueError(f"r has {len(r)} samples; {N + p_ff} needed")
    if guard is None:
        guard = 1e-3 * max(abs(v) for v in r[:N])
    Pl = DiffEq(*plant)
    C = DiffEq(*controller)
    M = DiffEq(*model)                        # QS's model P
    Ca = DiffEq(*controller)                  # the parallel loop's controller (R4)
    F = DiffEq(f_num, f_den)                  # the feedforward's z^-d P^-1
    Finv = DiffEq(f_num, f_den)               # the DOB's z^-d Pv^-1
    Q = DiffEq(*q, rest=1.0)                  # R9
    Qd = DiffEq(*q_d)
    u_delay = [0.0] * p
    theta_delay = [1.0] * p
    cands = seek_candidates(s["m"], s["h"], s["seed"], N, lo, hi) if estimator == "seek" else None
    rho, window = qp
    win_py, win_pp = [0.0] * (window - 1), [0.0] * (window - 1)
    ties = Ties()
    theta_prev = clip(1.0, lo, hi)
    y_prev, u_prev = 0.0, 0.0
    d_ext = d_ext if d_ext is not None else [0.0] * N
    names = ("r", "y", "e", "u", "u_fb", "u_ff", "u_d", "d", "phi", "theta_hat", "theta_m", "steps")
    out = {k: [0.0] * N for k in names}
    for k in range(N):
        if switch is not None and k == switch[0]:
            Pl.set(*switch[1])                                      # R3
        w = Pl.out(0.0)                                             # strictly proper: u(k) not needed
        y = theta[k] * w if acts_on == "output" else w              # R1
        d = d_ext[k] + (cos_dist[0] * math.cos(cos_dist[1] * y_prev) if cos_dist else 0.0)  # R2
        phi = M.out(0.0)                                            # R4
        theta_hat, steps = theta_prev, 0
        if estimator is not None:                                   # R5-R8
            if estimator == "seek":
                ties.check(k, "guard", abs(phi) - guard, max(abs(phi), guard))
                if not abs(phi) < guard:
                    theta_hat, steps = seek(y, phi, theta_prev, lo, hi, cands[k], s, ties, k)
            elif estimator == "closed_form":
                ties.check(k, "guard", abs(phi) - guard, max(abs(phi), guard))
                if not abs(phi) < guard:
                    theta_hat, steps = clip(y / phi, lo, hi), 1
            elif estimator == "qp":
                spy = phi * y + sum(win_py)
                spp = phi * phi + sum(win_pp)
                if window > 1:
                    win_py, win_pp = [phi * y] + win_py[:-1], [phi * phi] + win_pp[:-1]
                if not math.sqrt(spp) < guard:
                    theta_hat, steps = clip((spy + rho * theta_prev) / (spp + rho), lo, hi), 1
            else:
                raise ValueError(estimator)
        if feedforward == "vpm":                                    # R9
            theta_m = Q.out(theta_hat)
            q_in = theta_hat
        elif feedforward == "oracle":                               # R13
            q_in = clip(theta[k], lo, hi)
            theta_m = Q.out(q_in)
        elif feedforward == "oracle_raw":
            theta_m = theta[k]
        else:
            theta_m = 1.0
        e = r[k] - y
        u_fb = C.out(e)
        f_in = f_raw = 0.0
        if feedforward == "none":
            u_ff = 0.0
        elif feedforward == "fixed":
            f_in = r[k + p_ff]
            f_raw = u_ff = F.out(f_in)
        else:                                                       # R10
            f_in = r[k + p_ff] / theta_m if order == "pre" else r[k + p_ff]
            f_raw = F.out(f_in)
            u_ff = f_raw if order == "pre" else f_raw / theta_m
        u_d = 0.0
        if dob:                                                     # R11
            y_in = y / theta_m if order == "pre" else y
            pinv = Finv.out(y_in)
            est = pinv if order == "pre" else pinv / theta_delay[p - 1]
            w_d = u_delay[p - 1] - est
            u_d = Qd.out(w_d)
        u = u_fb + u_ff + u_d                                       # R12
        if rate_limit is not None:
            u = clip(u, u_prev - rate_limit * Ts, u_prev + rate_limit * Ts)
        if limit is not None:
            u = clip(u, -limit, limit)
        # updates, once every signal of sample k exists
        v = u + d if acts_on == "output" else theta[k] * (u + d)
        Pl.push(v, w)
        if qs_input == "u":
            M.push(u, phi)
        elif qs_input == "u_minus_ud":
            unlimited = limit is None and rate_limit is None
            M.push(u_fb + u_ff if minus_ud_as_sum and unlimited else u - u_d, phi)
        else:
            e_a = r[k] - theta_hat * phi
            u_fb_a = Ca.out(e_a)
            M.push(u_fb_a + u_ff, phi)
            Ca.push(e_a, u_fb_a)
        C.push(e, u_fb)
        if feedforward != "none":
            F.push(f_in, f_raw)
        if feedforward in ("vpm", "oracle"):
            Q.push(q_in, theta_m)
        if dob:
            Finv.push(y_in, pinv)
            Qd.push(w_d, u_d)
            u_delay = [u] + u_delay[:-1]
            theta_delay = [theta_m] + theta_delay[:-1]
        theta_prev, y_prev, u_prev = theta_hat, y, u
        for name, val in (("r", r[k]), ("y", y), ("e", e), ("u", u), ("u_fb", u_fb), ("u_ff", u_ff), ("u_d", u_d),
                          ("d", d), ("phi", phi), ("theta_hat", theta_hat), ("theta_m", theta_m), ("steps", steps)):
            out[name][k] = val
    result = {k: np.asarray(v) for k, v in out.items()}
    result["ties"] = ties
    return result


def run_case(case: str, duration: float, feedforward: str = "none", dob: bool = False, **kw):
    """A Fig. 5 case (:data:`CASES`) built from the paper's numbers, run with :func:`simulate`."""
    N = int(round(duration / TS))
    _, p = preview_inverse(P_NUM, P_DEN)
    r, theta, dist, switch = paper_signals(case, N, p)
    return simulate(r=r, theta=theta, N=N, feedforward=feedforward, dob=dob,
                    cos_dist=(D_AMPLITUDE, D_GAIN) if dist else None,
                    switch=(int(round(SWITCH_AT / TS)), (P_PRIME_NUM, P_DEN)) if switch else None, **kw)
