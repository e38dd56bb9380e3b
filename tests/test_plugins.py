"""Plugins (issue 15): an estimator, a feedforward and a plant kind defined outside the toolbox
(``tests/plugin_example.py``) reach simulate(), the CLI, a 2-worker sweep (local processes and a Dask
cluster, whose workers start fresh), the paper study's table, and the compiled loop."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolbox import Scenario, paper, registry, simulate
from toolbox.errors import MethodError, ScenarioError
from toolbox.run.sweep import Sweep, run_sweep

ROOT = Path(__file__).resolve().parent.parent
#: The plugin's NLMS against the closed form on Fig. 5(b): both identify theta; NLMS lags a little.
NLMS_THETA_TOL = 5e-3


@pytest.fixture
def plugin():
    """Register the plugin's kinds for one test (the module registers them when first imported, here and not
    at collection) and remove them after, so that every other test sees the built-in registry only."""
    from . import plugin_example as plug

    kinds = (plug.NLMS, plug.FIXED_SMOOTH, plug.OFFSET_PLANT)
    for k in kinds:
        {registry.EstimatorKind: registry.register_estimator, registry.FeedforwardKind: registry.register_feedforward,
         registry.PlantKind: registry.register_plant}[type(k)](k)
    yield plug
    for k in kinds:
        registry.unregister(k)


def test_plugin_kinds_run_through_simulate(plugin):
    sc = paper.scenario("fig5b").with_values({"duration": 10.0})
    res = simulate(sc, "vpm+dob", estimator="nlms")
    cf = simulate(sc, "vpm+dob", estimator="closed_form")
    assert res.metrics["rms_theta_error"] < NLMS_THETA_TOL
    assert res.metrics["rms_e"] < 2.0 * cf.metrics["rms_e"]
    # mu is a parameter of the sample Function: another value reuses the loop and changes theta_hat
    slow = simulate(sc.with_values({"estimator.nlms.mu": 0.05}), "vpm+dob", estimator="nlms")
    assert slow.metrics["rms_theta_error"] > res.metrics["rms_theta_error"]
    # the smoothed fixed inverse: the same steady tracking as fixed, a smaller start-up kick
    plain = sc.with_values({"method.estimator": None})
    smooth, fixed = simulate(plain, "fixed_smooth"), simulate(plain, "fixed")
    assert np.max(np.abs(smooth.u_ff)) < np.max(np.abs(fixed.u_ff))
    late = smooth.t > 5.0
    assert np.sqrt(np.mean(smooth.e[late] ** 2)) < 1.5 * np.sqrt(np.mean(fixed.e[late] ** 2))
    assert np.isfinite(simulate(plain, "fixed_smooth+dob").metrics["rms_e"])


def test_plugin_plant_kind_with_its_parameters(plugin):
    d = paper.scenario_dict("fig5b")
    d["duration"] = 4.0
    del d["method"]["estimator"]
    d["plant"].update({"kind": "offset_plant", "params": {"offset": 0.05}})
    sc = Scenario.from_dict(d)
    again = Scenario.from_dict(sc.to_dict())  # the kind and its parameters survive the round trip
    assert (again.plant.kind, again.plant.parameters) == ("offset_plant", {"offset": 0.05})
    base = simulate(sc.with_values({"plant.params": {"offset": 0.0}}), "none")
    off = simulate(sc, "none")
    assert off.y[0] == pytest.approx(0.05) and base.y[0] == 0.0
    with pytest.raises(ScenarioError, match=r"plant.params: unknown key 'gain'; expected offset"):
        sc.with_values({"plant.params": {"gain": 2.0}})
    with pytest.raises(ScenarioError, match=r"plant.params: the variable_gain plant takes no parameters"):
        Scenario.from_dict({**d, "plant": {**d["plant"], "kind": "variable_gain"}})


def test_unknown_kinds_name_what_is_registered(plugin):
    with pytest.raises(MethodError, match=r"unknown feedforward 'magic'; expected one of none, fixed, .*fixed_smooth"):
        simulate("fig5b", "magic")
    with pytest.raises(ScenarioError, match=r"estimator 'kalman': expected one of seek, .*nlms"):
        simulate("fig5b", "vpm", estimator="kalman")
    with pytest.raises(ValueError, match=r"already registered"):
        registry.register_estimator(registry.EstimatorKind("nlms", plugin.nlms_step))
    with pytest.raises(ValueError, match=r"reserved"):
        registry.register_feedforward(registry.FeedforwardKind("ilc", plugin.build_fixed_smooth))


def test_plugin_in_the_paper_study_table(plugin, tmp_path):
    from toolbox.studies import paper as study

    assert "nlms" in study.Config().estimators  # the default takes every registered estimator
    cfg = study.Config(cases=("fig5b",), estimators=("closed_form", "nlms"), duration=4.0, ablation=False,
                       verdict="off")
    res = study.main(tmp_path, cfg)
    with open(tmp_path / "table.csv") as fh:
        rows = {(r["case"], r["method"], r["estimator"]) for r in csv.DictReader(fh)}
    assert ("fig5b", "vpm+dob", "nlms") in rows and ("fig5b", "vpm", "nlms") in rows
    assert any(r["estimator"] == "nlms" for r in res["rows"])


def _cli(*args, **env):
    full_env = {**os.environ, **env}
    return subprocess.run([sys.executable, "-m", "toolbox", *args], capture_output=True, text=True, cwd=ROOT,
                          env=full_env, timeout=300)


def test_plugin_through_the_cli(tmp_path):
    """--plugin MODULE: --methods takes the plugin's feedforward, --estimator its estimator; list shows them;
    VPMFF_PLUGINS does the same; a module that does not import is one error line."""
    out = tmp_path / "run"
    p = _cli("--plugin", "tests.plugin_example", "run", "fig5b", "--methods", "fixed_smooth,vpm+dob", "--estimator",
             "nlms", "--out", str(out), "--no-plot")
    assert p.returncode == 0, p.stderr
    metrics = json.loads((out / "metrics.json").read_text())["methods"]
    assert set(metrics) == {"fixed_smooth", "vpm+dob"}
    assert metrics["vpm+dob"]["rms_theta_error"] < NLMS_THETA_TOL
    listed = _cli("list", VPMFF_PLUGINS="tests.plugin_example")
    assert listed.returncode == 0 and "nlms" in listed.stdout and "fixed_smooth" in listed.stdout
    bad = _cli("--plugin", "tests.no_such_plugin", "list")
    assert bad.returncode == 2 and "error: plugin 'tests.no_such_plugin' could not be imported" in bad.stderr
    assert "Traceback" not in bad.stderr


def _plugin_sweep(tmp_path):
    return Sweep.from_dict({"base": "fig5b", "methods": ["fixed_smooth", "vpm+dob"], "estimator": "nlms",
                            "axes": {"duration": [2.0], "estimator.nlms.mu": [0.2, 0.5, 0.8]}}, tmp_path)


def test_plugin_in_a_two_worker_sweep_and_on_a_dask_cluster(plugin, tmp_path):
    """Worker processes register the plugin before they run: local processes and a Dask LocalCluster (whose
    workers start from a fresh interpreter) give the table of a serial run."""
    from dask.distributed import LocalCluster

    registry.load_plugins(["tests.plugin_example"], entry_points=False, environment=False)
    sw = _plugin_sweep(tmp_path)
    run_sweep(sw, tmp_path / "serial", workers=1, progress=False)
    run_sweep(sw, tmp_path / "pool", workers=2, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        run_sweep(sw, tmp_path / "dask", dask=cluster.scheduler_address, progress=False)

    def table(d):
        with open(d / "results.csv") as fh:
            return sorted(tuple(r.items()) for r in csv.DictReader(fh))

    serial = table(tmp_path / "serial")
    assert len(serial) == 6
    assert table(tmp_path / "pool") == serial and table(tmp_path / "dask") == serial


def test_plugin_blocks_compile(plugin):
    """The plugin's blocks are CasADi-symbolic: the compiled loop equals the VM (needs a C compiler: skipped
    without one, failed without one on CI, where the equality would be trivial)."""
    from .test_codegen import require_cc

    require_cc()
    sc = paper.scenario("fig5b").with_values({"duration": 2.0})
    vm = simulate(sc, "vpm+dob", estimator="nlms", compiled=False)
    c = simulate(sc, "vpm+dob", estimator="nlms", compiled=True)
    np.testing.assert_array_equal(vm.e, c.e)
