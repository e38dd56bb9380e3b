"""The windowed, box- and zero-constrained least-squares QP: its matrices, the unrolled active-set solve in
the loop, and OSQP as the reference."""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np

from .model import MultiParameterModel
from .settings import FEAS_TOL


def constraint_rows(mpm: MultiParameterModel, b, lo, hi, R):
    """The QP's inequality constraints ``G theta <= h``, each row of unit scale: the box, then the 2^m
    zero-radius rows (normalised by ``|c_0|`` R^m, which is positive).

    Shared by the OSQP reference (numbers) and the loop's blocks (:mod:`toolbox.parts.mvpm.blocks`: CasADi
    symbols), so both solve the same problem.

    Parameters
    ----------
    mpm : MultiParameterModel
    b : sequence
        The model's numerator coefficients (numbers or CasADi symbols).
    lo, hi : sequence
        The box of theta, per parameter.
    R : float
        The zero radius.

    Returns
    -------
    G : list of list
    h : list
    """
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
    """Inverse of a 1x1..3x3 SX matrix by the adjugate, with a flag ``|det|`` > tiny (no NaN ever formed)."""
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

    from ..estimators import quiet_c_stdout

    G, h = constraint_rows(mpm, mpm.df.b, mpm.lo, mpm.hi, mpm.zero_radius)
    G, h = np.array(G, float), np.array(h, float)
    s = 1.0 / np.sqrt(np.diag(H))          # x = s * z: unit diagonal
    Hs, gs, Gs = H * np.outer(s, s), g * s, G * s[None, :]
    solver = osqp.OSQP()
    with quiet_c_stdout():
        solver.setup(P=sp.csc_matrix(np.triu(Hs)), q=-gs, A=sp.csc_matrix(Gs), l=np.full(h.size, -np.inf), u=h,
                     eps_abs=eps, eps_rel=eps, max_iter=200_000, polishing=True, verbose=False)
        res = solver.solve(raise_error=True)
    return res.x * s
