"""Sweeps: expansion and validation, local processes, a Dask LocalCluster, interruption and resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolbox import paper
from toolbox.errors import ScenarioError, ScenarioKeyError
from toolbox.sweep import BUILTIN_SWEEPS, Sweep, load_sweep, plot_sweep, read_results, run_sweep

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
    assert "runs/s" in p.stderr  # plain progress lines when not on a terminal
    p = subprocess.run([sys.executable, "-m", "toolbox", "plot-sweep", str(tmp_path / "o"), "--metric", "max_abs_e"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and (tmp_path / "o" / "heatmap_max_abs_e.png").is_file()
    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(_spec(axes={"plant.theta.nope": [1.0]})))
    p = subprocess.run([sys.executable, "-m", "toolbox", "sweep", str(bad), "--out", str(tmp_path / "b")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "Traceback" not in p.stderr
