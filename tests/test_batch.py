"""Batched runs (:mod:`toolbox.run.batch`) against the per-run path: equal bit for bit (issue 31).

The per-run path is ``simulate(base.with_values(point), method).metrics``: a new scenario each point.  The
batch builds each distinct model value once and sets the signal tables' columns itself, so every point here
mixes signal values (theta's rule, the noise) with model values (a gain, a derived Q_d cutoff), and some points
fail (theta <= 0; an unstable loop) where the per-run path fails.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import toolbox
from toolbox.core.axes import scenario_values
from toolbox.core.metrics import theta_metrics, theta_metrics_batch, tracking_metrics, tracking_metrics_batch
from toolbox.run.batch import SIGNAL_TABLES, batch_metrics, split_values

METHODS = ("vpm+dob", "fixed+dob", "none")


def _base():
    return toolbox.load_scenario("fig5b").with_values({"duration": 2.0, "method.estimator": "closed_form"})


POINTS = [
    {"plant.theta.amplitude": 0.0, "plant.theta.omega": 0.5},
    {"plant.theta.amplitude": 0.25, "plant.theta.omega": 3.0, "noise": {"sigma": 1e-4, "seed": 7}},
    {"plant.theta.amplitude": 0.25, "plant.theta.omega": 3.0, "controller.kp": 6.0},
    {"plant.theta.amplitude": 0.1, "q_d_cutoff_hz": 40.0, "noise.sigma": 1e-5, "noise.seed": 3},
    {"plant.theta.amplitude": 1.5, "plant.theta.omega": 3.0},          # theta <= 0: refused, as the scenario does
    {"plant.theta.amplitude": 0.1, "controller.kd": -40.0},            # an unstable loop: refused
    {"plant.theta.amplitude": 0.1, "plant.theta.omega": 2.0, "controller.kp": 6.0},
]


def _per_run(base, point, method, compiled, estimator=None):
    try:
        sc = base.with_values(scenario_values(point))
        if not toolbox.parse_method(method).kind.needs_estimator:
            sc = sc.with_values({"method.estimator": None})
        return dict(toolbox.simulate(sc, method, compiled=compiled, estimator=estimator).metrics)
    except Exception as exc:  # noqa: BLE001
        return exc


def _same(a, b) -> bool:
    if isinstance(a, Exception) or isinstance(b, Exception):
        return type(a) is type(b) and str(a) == str(b)
    return json.dumps(a) == json.dumps(b)   # every float exactly (NaN as NaN), and the key order


@pytest.mark.parametrize("compiled", [False, True], ids=["vm", "compiled"])
def test_batch_equals_per_run_bit_for_bit(compiled):
    base = _base()
    got = batch_metrics(base, [scenario_values(p) for p in POINTS], METHODS, compiled=compiled)
    for point, row in zip(POINTS, got):
        for method, metrics in zip(METHODS, row):
            want = _per_run(base, point, method, compiled)
            assert _same(metrics, want), (point, method, metrics, want)
    assert isinstance(got[4][0], toolbox.errors.ScenarioError) and "expected theta > 0" in str(got[4][0])
    assert isinstance(got[5][0], toolbox.errors.ModelError)
    assert all(isinstance(m, dict) for m in got[1])


def test_tracking_and_theta_metrics_batch_equal_per_run():
    rng = np.random.default_rng(0)
    e, u, uff = (rng.standard_normal((5, 1203)) for _ in range(3))
    for r, m in enumerate(tracking_metrics_batch(e, u, uff, 0.004)):
        assert json.dumps(m) == json.dumps(tracking_metrics({"e": e[r], "u": u[r], "u_ff": uff[r]}, 0.004))
    short = tracking_metrics_batch(e[:, :100], u[:, :100], uff[:, :100], 0.004)   # no sample after 1 s: NaN
    assert math.isnan(short[0]["rms_e_after_1s"])
    bounds = _base().method.bounds
    th, tt, steps = 1 + 0.3 * rng.standard_normal((4, 800)), 1 + 0.2 * rng.standard_normal((4, 800)), \
        rng.integers(0, 20, (4, 800)).astype(float)
    th = np.clip(th, bounds.lo, bounds.hi)
    for r, m in enumerate(theta_metrics_batch(th, tt, bounds, steps)):
        assert json.dumps(m) == json.dumps(theta_metrics(th[r], tt[r], bounds, steps[r]))


def test_split_values_declares_signal_tables_only():
    sig, model = split_values({"plant.theta.omega": 2.0, "noise.sigma": 1e-4, "controller.kp": 3.0})
    assert sig == {"plant.theta": {"plant.theta.omega": 2.0}, "noise": {"noise.sigma": 1e-4}}
    assert model == {"controller.kp": 3.0}
    # a model value that holds a signal table: nothing is split
    assert split_values({"plant": {"num": [1.0]}, "plant.theta.omega": 2.0})[0] == {}
    assert set(SIGNAL_TABLES) == {"plant.theta", "noise"}



def test_guard_runs_points_the_plain_way_when_a_column_is_not_the_declared_signal(monkeypatch):
    """A plant that packs theta_true otherwise than theta(k) (here: the declared signal is wrong) must not get
    the batch's column: the guard sends its points the plain way, and the numbers still equal the per-run path."""
    import toolbox.run.batch as B

    real = B.SIGNAL_TABLES["plant.theta"]
    fake = B.SignalTable("plant.theta", "theta_true", lambda table, sc: 2.0 * real.make(table, sc))
    monkeypatch.setitem(B.SIGNAL_TABLES, "plant.theta", fake)
    B._CACHE.clear()
    base = _base()
    points = [{"plant.theta.amplitude": 0.2, "plant.theta.omega": 2.0}]
    got = batch_metrics(base, points, ("vpm+dob",), compiled=False)
    assert _same(got[0][0], _per_run(base, points[0], "vpm+dob", False))
    B._CACHE.clear()


def _sweep_spec():
    return {"base": "fig5b", "methods": ["vpm+dob", "fixed+dob"], "estimator": "closed_form",
            "axes": {"duration": [2.0], "plant.theta.amplitude": [0.0, 0.3],
                     "plant.theta.omega": {"random": "loguniform", "low": 0.1, "high": 10.0, "n": 2, "seed": 1},
                     "controller.kp": [4.0, 7.0], "noise.sigma": [0.0, 1e-4]}}


def _rows_equal_per_run(out):
    from toolbox.run.sweep import read_results

    rows = read_results(out)
    assert len(rows) == 16 * 2
    base = toolbox.load_scenario("fig5b")
    axes = ("duration", "plant.theta.amplitude", "plant.theta.omega", "controller.kp", "noise.sigma")
    for row in rows:
        point = {k: row[k] for k in axes}
        want = _per_run(base, point, row["method"], None, "closed_form" if row["method"] == "vpm+dob" else None)
        got = {k: row[k] for k in want}
        assert json.dumps(got) == json.dumps(want), (point, row["method"])
    return rows


@pytest.mark.parametrize("workers", [1, 2])
def test_sweep_rows_equal_the_per_run_path(tmp_path, workers):
    """A sweep over signal and model axes, on 1 and 2 local workers: every metric of results.csv equals
    simulate(base.with_values(point)) bit for bit (through the CSV: floats are written by repr)."""
    from toolbox.run.sweep import Sweep, run_sweep

    sw = Sweep.from_dict(_sweep_spec())
    run_sweep(sw, tmp_path / "out", workers=workers, progress=False)
    _rows_equal_per_run(tmp_path / "out")


def test_sweep_on_dask_equals_the_per_run_path(tmp_path):
    from dask.distributed import LocalCluster

    from toolbox.run.sweep import Sweep, run_sweep

    sw = Sweep.from_dict(_sweep_spec())
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        run_sweep(sw, tmp_path / "dask", dask=cluster.scheduler_address, progress=False)
    _rows_equal_per_run(tmp_path / "dask")


def test_points_in_several_batches_give_the_same_metrics(monkeypatch):
    import toolbox.run.batch as B

    base = _base()
    values = [scenario_values(p) for p in POINTS]
    whole = batch_metrics(base, values, METHODS, compiled=False)
    monkeypatch.setattr(B, "POINTS_PER_BATCH", 2)
    B._CACHE.clear()
    parts = batch_metrics(base, values, METHODS, compiled=False)
    assert all(_same(a, b) for ra, rb in zip(whole, parts) for a, b in zip(ra, rb))


def test_a_batch_that_breaks_runs_its_runs_one_by_one(monkeypatch):
    """A driver call that raises for one run's inputs does not lose the others: each runs alone and only the
    bad one is its exception."""
    import toolbox.run.batch as B

    real = B.run_packed

    base = _base()
    B._CACHE.clear()
    points = [{"controller.kp": 4.0}, {"controller.kp": 6.0}, {"controller.kp": 5.0}]
    bad, ok = (B._prepare_model(base, B._base_key(base), base.to_dict(), {"controller.kp": kp}, "fixed", None, True)
               for kp in (6.0, 4.0))
    k = int(np.flatnonzero(bad.p != ok.p)[0])   # a parameter kp sets

    def flaky(loop, W, p, x0, compiled=None, **kw):
        if W.shape[0] > 1 or p[0, k] == bad.p[k]:
            raise toolbox.errors.ModelError("driver failed (code 1)")
        return real(loop, W, p, x0, compiled, **kw)

    monkeypatch.setattr(B, "run_packed", flaky)
    got = batch_metrics(base, points, ("fixed",), compiled=False)
    assert isinstance(got[1][0], toolbox.errors.ModelError)
    assert all(isinstance(got[i][0], dict) and _same(got[i][0], _per_run(base, points[i], "fixed", False))
               for i in (0, 2))
    B._CACHE.clear()
