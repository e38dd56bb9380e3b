"""The lifted norm-optimal ILC law without cvxpy in the loop (issue 30, item 4): its update is the QP's
solution, checked against an independent formulation (the stacked least squares, numpy's lstsq), against the
cvxpy problem as written, and by the KKT conditions of the bounded case computed here from the solution."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.errors import ModelError
from toolbox.parts.ilc import ILCSettings, NormOptimalUpdate
from toolbox.run.trials import run_trials

#: The direct update against the stacked least squares (both exact: measured 9.2e-14; warm against fresh 0).
EXACT_RTOL = 1e-9
#: Against the cvxpy law (OSQP to eps 1e-9; measured 2.7e-11 unbounded, 1.1e-7 with 107 samples at the bound).
CVXPY_RTOL = 1e-6


@pytest.fixture(scope="module")
def case():
    sc = paper.scenario("fig5b").with_values({"duration": 4.0, "method.estimator": None})
    return sc, simulate(sc, "none").e_meas


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_the_unbounded_update_is_the_stacked_least_squares_solution(case):
    sc, e = case
    s = ILCSettings(law="norm_optimal", weight_du=1e-3, weight_u=1e-4)
    f = NormOptimalUpdate(sc, s, sc.N)
    u0 = 0.3 * np.sin(np.arange(sc.N) * 0.01)
    u = f(e, u0)
    # min w_e ||e - T (u - u0)||^2 + w_du ||u - u0||^2 + w_u ||u||^2 as one least-squares problem
    T, n = f.T, sc.N
    A = np.vstack([np.sqrt(f.w_e) * T, np.sqrt(f.w_du) * np.eye(n), np.sqrt(f.w_u) * np.eye(n)])
    b = np.concatenate([np.sqrt(f.w_e) * (e + T @ u0), np.sqrt(f.w_du) * u0, np.zeros(n)])
    assert _rel(u, np.linalg.lstsq(A, b, rcond=None)[0]) < EXACT_RTOL
    assert _rel(u, NormOptimalUpdate(sc, s, sc.N, backend="cvxpy")(e, u0)) < CVXPY_RTOL


@pytest.mark.parametrize("u_max", [20.0, 5.0])
def test_the_bounded_update_meets_its_kkt_conditions_and_equals_the_cvxpy_law(case, u_max):
    sc, e = case
    s = ILCSettings(law="norm_optimal", u_max=u_max)
    f = NormOptimalUpdate(sc, s, sc.N)
    u = f(e, np.zeros(sc.N))
    assert np.max(np.abs(u)) <= u_max + 1e-12
    at = np.isclose(np.abs(u), u_max, rtol=0, atol=1e-12)
    assert at.any()   # the bound acts
    # the cost's gradient 2 (H u - g), H and g formed here from T and the weights
    T = f.T
    H = f.w_e * T.T @ T + (f.w_du + f.w_u) * np.eye(sc.N)
    g = f.w_e * T.T @ e
    grad = 2.0 * (H @ u - g)
    scale = np.max(np.abs(grad))
    assert np.max(np.abs(grad[~at])) <= 1e-9 * scale            # stationary where free
    assert np.all(-grad[at] * np.sign(u[at]) >= -1e-9 * scale)  # multipliers >= 0 where bound
    assert _rel(u, NormOptimalUpdate(sc, s, sc.N, backend="cvxpy")(e, np.zeros(sc.N))) < CVXPY_RTOL


def test_a_warm_started_solve_equals_a_fresh_one(case):
    sc, e = case
    s = ILCSettings(law="norm_optimal", u_max=5.0)
    warm = NormOptimalUpdate(sc, s, sc.N)
    u1 = warm(e, np.zeros(sc.N))
    u2 = warm(0.5 * e, u1)
    assert _rel(u2, NormOptimalUpdate(sc, s, sc.N)(0.5 * e, u1)) < EXACT_RTOL


def test_a_singular_hessian_is_a_named_error(case):
    sc, _ = case
    with pytest.raises(ModelError, match=r"norm_optimal's Hessian .* is singular"):
        NormOptimalUpdate(sc, ILCSettings(law="norm_optimal", weight_du=0.0, weight_u=0.0), sc.N)


def test_long_trial_runs_show_their_progress(case, capsys):
    sc, _ = case
    r = run_trials(sc.with_values({"duration": 1.0}), "ilc:norm_optimal", trials=3, progress=True)
    err = capsys.readouterr().err.splitlines()
    assert [ln.split(",")[0] for ln in err] == [f"ILC ilc:norm_optimal: trial {j}/3" for j in (1, 2, 3)]
    assert r.rms_e[-1] < r.rms_e[0]
