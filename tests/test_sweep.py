"""Sweeps: expansion and validation, local processes, a Dask LocalCluster, interruption and resume."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolbox import paper
from toolbox.errors import ScenarioError, ScenarioKeyError
from toolbox.run.sweep import BUILTIN_SWEEPS, Sweep, load_sweep, plot_sweep, read_results, run_sweep

ROOT = Path(__file__).resolve().parent.parent


def _spec(**extra):
    spec = {"base": "fig5b", "methods": ["fixed", "fixed+dob"],
            "axes": {"plant.theta.amplitude": [0.0, 0.2], "plant.theta.omega": {"random": "loguniform", "low": 0.1,
                                                                                 "high": 10.0, "n": 3, "seed": 1}}}
    spec.update(extra)
    return spec


def _short(tmp_path, duration=2.0):
    """A base scenario file of the given duration beside the spec."""
    import tomli_w

    (tmp_path / "base.toml").write_text(tomli_w.dumps(paper.scenario("fig5b").with_values(
        {"duration": duration}).to_dict()))
    return "base.toml"


def _table(out):
    return sorted(((r["point"], r["method"]), {k: v for k, v in r.items()}) for r in read_results(out))


def test_expansion_random_axes_and_derived_axes(tmp_path):
    sw = Sweep.from_dict(_spec())
    assert len(sw.points) == 6
    again = Sweep.from_dict(_spec())
    assert sw.points == again.points  # seeded
    d = Sweep.from_dict({"base": "fig5d", "methods": ["vpm+dob"], "axes": {"bounds_width": [0.2, 0.6]}})
    assert d.scenario(d.points[1]).method.bounds.lo == pytest.approx(0.7)
    assert d.scenario(d.points[1]).method.bounds.hi == pytest.approx(1.3)
    # the Q and Q_d cutoffs as axes: a Butterworth of that cutoff (the built-ins store (44) as coefficients)
    q = Sweep.from_dict({"base": "fig5b", "methods": ["vpm+dob"],
                         "axes": {"q_cutoff_hz": [20.0, 62.5], "q_d_cutoff_hz": [110.0]}})
    sc = q.scenario(q.points[0])
    assert sc.method.q_filter.to_table()["cutoff_hz"] == 20.0 and sc.method.q_d_filter.to_table()["cutoff_hz"] == 110.0


@pytest.mark.parametrize("spec, exc, pattern", [
    (_spec(axes={"plant.theta.amplitdue": [0.1]}), ScenarioKeyError, r"unknown key 'amplitdue'"),
    (_spec(axes={"plnt.theta.amplitude": [0.1]}), ScenarioKeyError, r"unknown key 'plnt'"),
    (_spec(axes={"plant.theta.amplitude": ["big"]}), ScenarioError, r"expected a number, got 'big'"),
    (_spec(axes={"duration": [-1.0]}), ScenarioError, r"duration = -1.0"),
    (_spec(axes={"bounds_width": [3.0]}), ScenarioError, r"must be > 0"),
    (_spec(axes={"plant.theta.omega": {"random": "normal", "low": 0, "high": 1, "n": 2, "seed": 0}}),
     ScenarioKeyError, r"random = 'normal'"),
    (_spec(axes={"plant.theta.omega": {"random": "uniform", "low": 2, "high": 1, "n": 2, "seed": 0}}),
     ScenarioError, r"low = 2 must be < high = 1"),
    (_spec(methods=["fixed", "magic"]), Exception, r"unknown feedforward 'magic'"),
    (_spec(methods=["fixed+ilc"]), ScenarioError, r"learns over trials"),
    (_spec(colour="red"), ScenarioKeyError, r"sweep: unknown key 'colour'"),
    (_spec(base="nope.toml"), ScenarioError, r"neither a built-in name"),
])
def test_bad_sweeps_fail_before_anything_runs(spec, exc, pattern, tmp_path):
    with pytest.raises(exc, match=pattern):
        sw = Sweep.from_dict(spec, tmp_path)
        run_sweep(sw, tmp_path / "out", workers=1, progress=False)
    assert not (tmp_path / "out" / "results.csv").exists()


def test_local_processes_and_serial_give_the_same_table(tmp_path):
    base = _short(tmp_path)
    sw = Sweep.from_dict(_spec(base=base), tmp_path)
    run_sweep(sw, tmp_path / "serial", workers=1, progress=False)
    info = run_sweep(sw, tmp_path / "pool", workers=2, progress=False)
    assert info["ran"] == 6
    assert _table(tmp_path / "serial") == _table(tmp_path / "pool")
    rows = read_results(tmp_path / "pool")
    assert len(rows) == 12 and {"plant.theta.amplitude", "plant.theta.omega", "rms_e", "max_abs_u"} <= set(rows[0])
    assert plot_sweep(tmp_path / "pool").is_file()
    with pytest.raises(ScenarioError, match="pass --resume"):
        run_sweep(sw, tmp_path / "pool", workers=1, progress=False)


def test_dask_local_cluster_on_loopback(tmp_path):
    from dask.distributed import LocalCluster

    base = _short(tmp_path)
    sw = Sweep.from_dict(_spec(base=base), tmp_path)
    run_sweep(sw, tmp_path / "serial", workers=1, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        run_sweep(sw, tmp_path / "dask", dask=cluster.scheduler_address, progress=False)
    assert _table(tmp_path / "serial") == _table(tmp_path / "dask")


def test_interrupted_sweep_resumes_to_the_same_table(tmp_path):
    """Kill a sweep part-way (SIGKILL), --resume it, and get the table of an uninterrupted run."""
    import tomli_w

    base = _short(tmp_path, duration=120.0)  # slow enough to be caught mid-way
    spec = {"base": base, "methods": ["fixed", "vpm+dob"], "estimator": "seek",
            "axes": {"plant.theta.amplitude": [0.0, 0.05, 0.1, 0.15, 0.2], "plant.theta.omega": [0.5, 1.0, 2.0, 4.0]}}
    f = tmp_path / "sweep.toml"
    f.write_text(tomli_w.dumps(spec))
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "toolbox", "sweep", str(f), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        if len(read_results(out)) >= 6 or proc.poll() is not None:
            break
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = read_results(out)
    assert 0 < len(partial) < 40, "the sweep was not interrupted part-way"
    p = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "kept from before" in p.stdout
    full = tmp_path / "full"
    run_sweep(load_sweep(f), full, workers=1, progress=False)
    assert _table(out) == _table(full)
    assert len(read_results(out)) == 40


def test_resume_refuses_another_spec(tmp_path):
    base = _short(tmp_path)
    run_sweep(Sweep.from_dict(_spec(base=base), tmp_path), tmp_path / "o", workers=1, progress=False)
    other = Sweep.from_dict(_spec(base=base, methods=["fixed"]), tmp_path)
    with pytest.raises(ScenarioError, match="holds another sweep"):
        run_sweep(other, tmp_path / "o", workers=1, resume=True, progress=False)


def test_builtin_sweeps_load_from_the_package_data_and_the_file_path():
    """The built-in sweep specs are kept once, as package data (toolbox/sweeps/); a user's copy of one loads
    the same sweep by path."""
    for name in BUILTIN_SWEEPS:
        sw = load_sweep(name)
        assert len(sw.points) == 25 and sw.methods == ("fixed", "fixed+dob", "vpm+dob")
        by_path = load_sweep(ROOT / "toolbox" / "sweeps" / f"{name}.toml")
        assert by_path.points == sw.points and by_path.spec_hash == sw.spec_hash
    assert not (ROOT / "studies" / "sweeps").exists()


def test_cli_sweep_and_plot(tmp_path):
    import tomli_w

    base = _short(tmp_path)
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(_spec(base=base)))
    p = subprocess.run([sys.executable, "-m", "toolbox", "sweep", str(f), "--out", str(tmp_path / "o"),
                        "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "points/s" in p.stderr  # plain progress lines when not on a terminal (toolbox.core.progress)
    p = subprocess.run([sys.executable, "-m", "toolbox", "plot-sweep", str(tmp_path / "o"), "--metric", "max_abs_e"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and (tmp_path / "o" / "heatmap_max_abs_e.png").is_file()
    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(_spec(axes={"plant.theta.nope": [1.0]})))
    p = subprocess.run([sys.executable, "-m", "toolbox", "sweep", str(bad), "--out", str(tmp_path / "b")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "Traceback" not in p.stderr


# ---------------------------------------------------------------------------- issue 26: checks before the runs,
# the header from the kinds' metrics, the size bound, points by index
def test_points_are_made_by_index_from_the_axes():
    """Sweep.points is a sequence made from the axes (the last axis fastest, as itertools.product): indexing,
    negative indices, slices, len, iteration and == behave as the tuple of dicts did."""
    import itertools

    from toolbox.run.sweep import SweepPoints

    sw = Sweep.from_dict(_spec())
    axes = sw.axes
    expected = [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())]
    assert isinstance(sw.points, SweepPoints) and len(sw.points) == 6
    assert list(sw.points) == expected and [sw.points[i] for i in range(6)] == expected
    assert sw.points[-1] == expected[-1] and sw.points[1:5:2] == expected[1:5:2]
    assert sw.points == tuple(expected) and sw.points != expected[:-1]
    with pytest.raises(IndexError, match="expected 0 <= point < 6"):
        sw.points[6]


def test_validation_checks_each_axis_value_once_not_each_point(monkeypatch):
    """A 1000 x 1000 grid (10^6 points) is checked by building 2,000 scenarios (each value once against the
    base), not 10^6; nothing per point is made."""
    from toolbox.scenario import Scenario

    calls = []
    real = Scenario.with_values
    monkeypatch.setattr(Scenario, "with_values", lambda self, values: calls.append(values) or real(self, values))
    t0 = time.perf_counter()
    sw = Sweep.from_dict({"base": "fig5b", "methods": ["fixed"],
                          "axes": {"plant.theta.amplitude": [0.0003 * i for i in range(1000)],
                                   "plant.theta.omega": [0.1 + 0.001 * i for i in range(1000)]}})
    seconds = time.perf_counter() - t0
    assert len(sw.points) == 10**6 and len(calls) == 2000
    assert seconds < 30, f"validation of 10^6 points took {seconds:.1f} s"


@pytest.mark.parametrize("axes, size", [
    ({"plant.theta.omega": {"random": "uniform", "low": 0.1, "high": 1.0, "n": 10**9, "seed": 0}},
     "n = 1,000,000,000 random points"),
    ({"plant.theta.omega": {"random": "loguniform", "low": 0.1, "high": 1.0, "n": 10**18, "seed": 0}},
     "n = 1,000,000,000,000,000,000 random points"),
    ({"plant.theta.amplitude": [0.0001 * i for i in range(3000)], "plant.theta.omega": [1.0 + i for i in range(1001)]},
     r"3,000 x 1,001 = 3,003,000 points x 1 method\(s\) = 3,003,000 runs"),
])
def test_a_huge_sweep_is_refused_at_once_with_its_size(axes, size, monkeypatch):
    """The product of the axes' lengths and each random axis's n are bounded (MAX_RUNS) before any value is
    made: no np.random call of n = 10^18, no list of 10^9 points; refused in well under a second."""
    from toolbox.run.sweep import MAX_RUNS

    def no_rng(*a, **k):
        raise AssertionError("a random axis was sampled before the sweep's size was checked")

    monkeypatch.setattr("toolbox.run.sweep.spec.np.random.default_rng", no_rng)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=size) as info:
        Sweep.from_dict({"base": "fig5b", "methods": ["fixed"], "axes": axes})
    assert time.perf_counter() - t0 < 2.0
    assert f"MAX_RUNS = {MAX_RUNS:,}" in str(info.value)


@pytest.mark.parametrize("spec, exc, pattern", [
    (_spec(estimator="nope"), ScenarioKeyError, r"sweep.estimator 'nope': expected one of seek, closed_form"),
    (_spec(estimator=3), ScenarioError, r"sweep.estimator: expected a string, got 3"),
    (_spec(methods=["fixed", "fixed"]), ScenarioError, r"'fixed' is given twice"),
    (_spec(methods="fixed"), ScenarioError, r"expected a non-empty list of method names"),
    (_spec(axes={"bounds_width": [0.2], "method.bounds": [[0.5, 1.5]]}), ScenarioKeyError,
     r"'bounds_width' and 'method.bounds' both set method.bounds"),
    (_spec(axes={"plant.theta": [{"kind": "constant", "value": 1.0}], "plant.theta.amplitude": [0.1]}),
     ScenarioKeyError, r"both set plant.theta;"),
    (_spec(axes={"bounds_width": ["wide"]}), ScenarioError, r"bounds_width: expected a number, got 'wide'"),
    (_spec(axes={"plant.theta.amplitude": [0.1, "big"]}), ScenarioError,
     r"sweep.axes\['plant.theta.amplitude'\] = 'big': .*expected a number, got 'big'"),
    (_spec(axes={"": [1.0]}), ScenarioKeyError, r"axis '': expected a dotted scenario key"),
    (_spec(axes={"name": ["a\nb"]}), ScenarioError, r"holds a line break"),
    (_spec(axes={"plant.theta.omega": {"random": "uniform", "low": 0.1, "high": 1.0, "n": 0, "seed": 0}}),
     ScenarioError, r"n = 0: expected an integer >= 1"),
])
def test_bad_specs_are_refused_before_any_run(spec, exc, pattern, tmp_path):
    with pytest.raises(exc, match=pattern):
        run_sweep(Sweep.from_dict(spec, tmp_path), tmp_path / "out", workers=1, progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("axes, estimator, pattern", [
    ({"duration": [2.0]}, "nope", r"error: sweep.estimator 'nope': expected one of seek"),
    ({"plant.theta.amplitdue": [0.1]}, None, r"error: sweep.axes\['plant.theta.amplitdue'\] = 0.1: plant.theta: "
                                              r"unknown key 'amplitdue'"),
    ({"duration": [2.0, 3.0, -1.0]}, None, r"error: sweep.axes\['duration'\] = -1.0: duration = -1.0: expected a "
                                           r"number > 0"),
])
def test_cli_bad_spec_is_one_error_line_and_exit_2_before_any_run(axes, estimator, pattern, tmp_path):
    """A bad estimator, axis key or axis value: one ``error:`` line on stderr, exit 2, nothing run or written."""
    import tomli_w

    spec = {"base": "fig5b", "methods": ["fixed", "vpm+dob"], "axes": axes}
    if estimator:
        spec["estimator"] = estimator
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(spec))
    p = subprocess.run([sys.executable, "-m", "toolbox", "sweep", str(f), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and re.match(pattern, lines[0]), p.stderr
    assert not (tmp_path / "o").exists()


def test_an_unstable_combination_is_a_failed_row_and_the_sweep_goes_on(tmp_path):
    """kp = 3000 (with the base's kd = 10) and kd = 0 (with the base's kp = 4) are each stable, so the spec is
    accepted; their combination is an unstable loop: its row says failed with UnstableModelError, the others run."""
    sw = Sweep.from_dict({"base": "fig5b", "methods": ["fixed"],
                          "axes": {"duration": [2.0], "controller.kp": [4.0, 3000.0], "controller.kd": [10.0, 0.0]}})
    info = run_sweep(sw, tmp_path / "o", workers=1, progress=False)
    rows = {(r["controller.kp"], r["controller.kd"]): r for r in read_results(tmp_path / "o")}
    assert len(rows) == 4 and info["failed"] == 1
    bad = rows[(3000.0, 0.0)]
    assert bad["status"] == "failed" and bad["error"].startswith("UnstableModelError: ")
    assert all(r["status"] == "ok" for k, r in rows.items() if k != (3000.0, 0.0))


def test_an_mvpm_sweep_runs_and_reads_back(tmp_path):
    """Issue 26: every sweep with mvpm stopped at its first row ("dict contains fields not in fieldnames:
    'held_fraction', ..."). The header is now the union of what the methods' kinds declare: mvpm's diagnostics
    (MVPM_METRIC_KEYS) are columns, filled, and read_sweep types them (from the CSV and the Parquet)."""
    import numpy as np

    import toolbox
    from toolbox.core.metrics import METRIC_KEYS, THETA_METRIC_KEYS
    from toolbox.parts.mvpm import MVPM_METRIC_KEYS

    sw = Sweep.from_dict({"base": "fig5b", "methods": ["mvpm+dob"], "axes": {"duration": [2.0, 3.0]}})
    assert sw.metrics == (*METRIC_KEYS, *MVPM_METRIC_KEYS)
    info = run_sweep(sw, tmp_path / "o", workers=1, progress=False)
    assert info["failed"] == 0
    rows = read_results(tmp_path / "o")
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)
    assert all(isinstance(r[k], float) for r in rows for k in ("held_fraction", "max_zero_radius_theta_m"))
    frame = toolbox.read_sweep(tmp_path / "o")
    assert len(frame) == 2 and frame["held_fraction"].dtype == np.float64
    (tmp_path / "o" / "results.parquet").unlink()
    assert toolbox.read_sweep(tmp_path / "o")["zero_constraint_fraction"].notna().all()
    # a fixed-only sweep carries no identification columns; with vpm the estimator's are there
    assert not set(THETA_METRIC_KEYS) & set(Sweep.from_dict(_spec(methods=["fixed"])).columns)
    both = Sweep.from_dict(_spec(methods=["fixed", "vpm+dob", "mvpm"]))
    assert both.metrics == tuple(dict.fromkeys((*METRIC_KEYS, *THETA_METRIC_KEYS, *MVPM_METRIC_KEYS)))


def test_a_kind_declares_its_metrics_and_an_undeclared_one_is_a_failed_row(tmp_path):
    """A plugin kind's declared metrics are columns of the table; one that reports a metric it does not declare
    makes its rows failed, saying which (the table has no column for it), and the sweep goes on."""
    from dataclasses import dataclass

    from toolbox import registry
    from toolbox.assembly.assemble import Parts
    from toolbox.parts.feedforward import FixedFeedforward

    @dataclass(frozen=True)
    class Counted(FixedFeedforward):
        def metrics(self, signals, scenario):
            return {"peak_u_ff": float(abs(signals["u_ff"]).max())}

    def build(ctx):
        G, p = ctx.inverse()
        return Parts(Counted(tf=G, index=p))

    kinds = [registry.FeedforwardKind("counted", build, metrics=("peak_u_ff",)),
             registry.FeedforwardKind("undeclared", build)]
    for k in kinds:
        registry.register_feedforward(k)
    try:
        sw = Sweep.from_dict({"base": "fig5b", "methods": ["fixed", "counted", "undeclared"],
                              "axes": {"duration": [2.0]}})
        assert sw.metrics[-1] == "peak_u_ff"
        run_sweep(sw, tmp_path / "o", workers=1, progress=False)
    finally:
        for k in kinds:
            registry.unregister(k)
    rows = {r["method"]: r for r in read_results(tmp_path / "o")}
    assert rows["fixed"]["peak_u_ff"] == "" and rows["counted"]["peak_u_ff"] > 0
    assert rows["undeclared"]["status"] == "failed" and "peak_u_ff" in rows["undeclared"]["error"]
    with pytest.raises(ValueError, match="metric name 'point' is a column every sweep row has"):
        registry.FeedforwardKind("clash", build, metrics=("point",))
