"""One file per kind (issue 27): a controller kind (tests/plugin_pid.py) and a feedforward with its own TOML
table (tests/plugin_scaled_ff.py), each written as a user would, with no edit elsewhere, run through
simulate, the CLI, a sweep, the compiled loop, codegen, the schema and design."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from toolbox import Scenario, paper, registry, simulate, validate
from toolbox.core.sections import schema, section
from toolbox.errors import ScenarioError
from toolbox.run.sweep import Sweep, run_sweep

ROOT = Path(__file__).resolve().parent.parent
PLUGINS = "tests.plugin_pid,tests.plugin_scaled_ff"
#: PID with ki = 0 against the built-in PD: one controller written two ways (another pole-zero pair at z = 1,
#: cancelled), so equal to rounding, not bit for bit.
PD_PID_RTOL = 1e-9
#: A constant input disturbance under PD leaves a steady error (d / kp here); with integral action it decays: after
#: 60 s (ki = 0.5) below this fraction of PD's (measured 1.0e-6 against 1.2e-2).
PID_STEADY_RATIO = 1e-3


@pytest.fixture
def kinds():
    from . import plugin_pid, plugin_scaled_ff

    registry.register_controller(plugin_pid.PID_KIND)
    registry.register_feedforward(plugin_scaled_ff.SCALED)
    yield plugin_pid, plugin_scaled_ff
    registry.unregister(plugin_pid.PID_KIND)
    registry.unregister(plugin_scaled_ff.SCALED)


def _pid(kp=4.0, ki=0.0, kd=10.0):
    return {"kind": "pid", "kp": kp, "ki": ki, "kd": kd}


def test_a_plugin_controller_through_simulate(kinds):
    """ki = 0 is the paper's PD (37); with ki > 0 a constant input disturbance leaves no steady error."""
    base = paper.scenario("fig5b").with_values({"duration": 10.0})
    pd = simulate(base, "fixed+dob")
    pid0 = simulate(base.with_values({"controller": _pid()}), "fixed+dob")
    np.testing.assert_allclose(pid0.e, pd.e, rtol=PD_PID_RTOL, atol=PD_PID_RTOL * np.max(np.abs(pd.e)))
    dist = {"duration": 60.0, "disturbance": {"kind": "constant", "value": 0.05}, "reference":
            {"kind": "sine", "amplitude": 0.0, "omega": 1.0}, "method.estimator": None}
    pd_d = simulate(base.with_values(dist), "none")
    pid_d = simulate(base.with_values({**dist, "controller": _pid(ki=0.5)}), "none")
    assert abs(pd_d.e[-1]) > 1e-3 and abs(pid_d.e[-1]) < PID_STEADY_RATIO * abs(pd_d.e[-1])
    sc = base.with_values({"controller": _pid(ki=0.5)})
    assert Scenario.from_dict(sc.to_dict()).controller == sc.controller   # the table survives the round trip
    with pytest.raises(ScenarioError, match=r"controller.ki = -1.0: expected a number >= 0"):
        base.with_values({"controller": _pid(ki=-1.0)})
    with pytest.raises(ScenarioError, match=r"controller: missing required key 'ki' for kind 'pid'"):
        base.with_values({"controller": {"kind": "pid", "kp": 1.0, "kd": 1.0}})


def test_a_plugin_feedforward_reads_its_own_table(kinds):
    base = paper.scenario("fig5b").with_values({"duration": 10.0, "method.estimator": None})
    assert "scaled_ff" not in base.to_dict()   # at its defaults the table is not written: hashes hold
    np.testing.assert_array_equal(simulate(base, "scaled").e, simulate(base, "fixed").e)   # gain 1: fixed
    half = base.with_values({"scaled_ff": {"gain": 0.5}})
    assert half.to_dict()["scaled_ff"] == {"gain": 0.5} and half.scaled_ff.gain == 0.5
    r_half, r_fixed = simulate(half, "scaled"), simulate(base, "fixed")
    np.testing.assert_allclose(r_half.u_ff, 0.5 * r_fixed.u_ff, rtol=1e-12, atol=1e-12 * np.max(np.abs(r_fixed.u_ff)))
    with pytest.raises(ScenarioError, match=r"scaled_ff.gain = -1.0: expected a number > 0"):
        base.with_values({"scaled_ff": {"gain": -1.0}})
    with pytest.raises(ScenarioError, match=r"scaled_ff: unknown key 'gian'"):
        base.with_values({"scaled_ff": {"gian": 1.0}})
    names = [t["name"] for t in schema()["tables"]]
    assert names[-1] == "scaled_ff"   # the schema reference shows the plugin's table once it is loaded


def test_unloading_the_plugin_removes_its_table(kinds):
    _, ff = kinds
    registry.unregister(ff.SCALED)
    assert section("scaled_ff") is None
    with pytest.raises(ScenarioError, match=r"unknown key 'scaled_ff'"):
        Scenario.from_dict({**paper.scenario_dict("fig5b"), "scaled_ff": {"gain": 0.5}})
    registry.register_feedforward(ff.SCALED)
    assert section("scaled_ff") is not None


def test_the_plugin_kinds_compile_and_match_the_vm(kinds):
    from .test_codegen import require_cc

    require_cc()
    sc = paper.scenario("fig5b").with_values({"duration": 2.0, "controller": _pid(ki=0.5),
                                               "scaled_ff": {"gain": 0.9}})
    validate(sc)
    for method in ("scaled+dob", "vpm+dob"):
        np.testing.assert_array_equal(simulate(sc, method, compiled=False).e, simulate(sc, method, compiled=True).e)


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "toolbox", *args], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "VPMFF_PLUGINS": PLUGINS}, timeout=600)


def _scenario_file(tmp_path) -> Path:
    d = paper.scenario_dict("fig5b")
    d.update(duration=2.0, controller=_pid(ki=0.5), scaled_ff={"gain": 0.9})
    d["method"] = {**d["method"], "feedforward": "scaled", "dob": True}
    f = tmp_path / "pid.toml"
    f.write_text(tomli_w.dumps(d))
    return f


def test_the_plugin_kinds_through_the_cli_codegen_and_a_sweep(tmp_path):
    f = _scenario_file(tmp_path)
    run = _cli("run", str(f), "--out", str(tmp_path / "run"), "--no-plot")
    assert run.returncode == 0, run.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())["methods"]
    assert set(metrics) == {"scaled+dob"} and np.isfinite(metrics["scaled+dob"]["rms_e"])
    shown = _cli("show", str(f))
    assert shown.returncode == 0 and 'kind = "pid"' in shown.stdout and "[scaled_ff]" in shown.stdout
    gen = _cli("codegen", str(f), "--out", str(tmp_path / "gen"))
    assert gen.returncode == 0, gen.stderr
    assert (tmp_path / "gen" / "vpmff_controller.c").is_file()
    listed = _cli("list")
    assert "pid" in listed.stdout and "scaled" in listed.stdout
    spec = tmp_path / "sweep.toml"
    spec.write_text(tomli_w.dumps({"base": "pid.toml", "methods": ["scaled", "fixed"],
                                   "axes": {"scaled_ff.gain": [0.5, 1.0], "controller.ki": [0.0, 0.5]}}))
    sw = _cli("sweep", str(spec), "--out", str(tmp_path / "sw"), "--workers", "2")
    assert sw.returncode == 0, sw.stderr
    with open(tmp_path / "sw" / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and {r["status"] for r in rows} == {"ok"}
    # gain 1 is the fixed inverse: its rows equal fixed's at the same ki
    by = {(r["method"], r["scaled_ff.gain"], r["controller.ki"]): float(r["rms_e"]) for r in rows}
    for ki in ("0.0", "0.5"):
        assert by[("scaled", "1.0", ki)] == by[("fixed", "1.0", ki)]


def test_the_plugin_sweep_in_python_has_its_axes_checked(kinds, tmp_path):
    f = _scenario_file(tmp_path)
    with pytest.raises(ScenarioError, match=r"scaled_ff.gain = 0.0: expected a number > 0"):
        Sweep.from_dict({"base": f.name, "methods": ["scaled"], "axes": {"scaled_ff.gain": [0.0, 1.0]}}, tmp_path)
    sw = Sweep.from_dict({"base": f.name, "methods": ["scaled"], "axes": {"scaled_ff.gain": [0.8, 0.9]}}, tmp_path)
    run_sweep(sw, tmp_path / "o", workers=1, progress=False)
    assert len(list(csv.DictReader(open(tmp_path / "o" / "results.csv")))) == 2


#: The design's AD gradient against central finite differences (h = 1e-4 x), relative: measured 3.6e-6 on kp,
#: 4.3e-5 on ki, 7.5e-7 on kd (fig5b, 4 s, fixed+dob; the difference quotient's error, not the AD's).
GRADIENT_RTOL = 1e-4


def test_design_tunes_the_plugin_controllers_gains(kinds):
    """The PID's block declares kp, ki and kd: design's AD gradient equals finite differences of the simulated
    cost, and IPOPT lowers the cost within the box."""
    from toolbox import design

    sc = paper.scenario("fig5b").with_values({"duration": 4.0, "controller": _pid(ki=0.5),
                                              "method.estimator": None})
    assert set(design.design_parameters(sc, "fixed+dob")) >= {"kp", "ki", "kd"}
    names, x = ["kp", "ki", "kd"], [4.0, 0.5, 10.0]
    g = design.gradient(sc, "fixed+dob", names, x)
    for i, n in enumerate(names):
        h = 1e-4 * x[i]
        up, dn = list(x), list(x)
        up[i] += h
        dn[i] -= h
        fd = (design.gradient(sc, "fixed+dob", names, up)["cost"] -
              design.gradient(sc, "fixed+dob", names, dn)["cost"]) / (2 * h)
        assert g["gradient"][i] == pytest.approx(fd, rel=GRADIENT_RTOL), n
    res = design.tune([sc], [], "fixed+dob", ["ki", "kd"], {"ki": (0.0, 2.0), "kd": (5.0, 20.0)}, max_iter=5)
    assert res.train_after[0] <= res.train_before[0]
