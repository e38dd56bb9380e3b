"""Sweeps that survive faults (issue 21, part 1): a run that raises, a worker killed mid-sweep, a results file cut
mid-write, and a second sweep on the same folder."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolbox.errors import ScenarioError
from toolbox.sweep import Sweep, read_results, run_sweep

ROOT = Path(__file__).resolve().parent.parent


def _spec(n: int = 12, extra: dict | None = None) -> dict:
    return {"name": "faults", "base": "fig5b", "methods": ["fixed", "vpm+dob"], "estimator": "closed_form",
            "axes": {"duration": [2.0], "plant.theta.amplitude": [0.01 * (i + 1) for i in range(n)], **(extra or {})}}


def _table(out: Path) -> list[tuple]:
    """The rows without their order (workers finish in any order)."""
    return sorted(tuple(sorted((k, str(v)) for k, v in r.items())) for r in read_results(out))


def test_a_run_that_raises_is_a_failed_row_and_the_sweep_goes_on(tmp_path):
    """A point whose measurement noise (sigma 1e306) overflows the loop raises SimulationError in its runs: its
    rows say ``failed`` with the error, the other points run, the CLI exits 3 with a summary, and --resume runs
    the failed points again (still failing, still recorded once)."""
    spec = _spec(2, {"noise.sigma": [0.0, 1e306]})
    path = tmp_path / "faults.toml"
    import tomli_w

    path.write_text(tomli_w.dumps(spec))
    out = tmp_path / "out"
    cli = [sys.executable, "-m", "toolbox", "sweep", str(path), "--out", str(out), "--workers", "1"]
    proc = subprocess.run(cli, cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert "run(s) failed" in proc.stderr
    rows = read_results(out)
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(rows) == 8 and len(failed) == 4
    assert all(r["noise.sigma"] == 1e306 and "SimulationError" in r["error"] for r in failed)
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows if r["noise.sigma"] == 0.0)
    again = subprocess.run(cli + ["--resume"], cwd=ROOT, capture_output=True, text=True)
    assert again.returncode == 3 and len(read_results(out)) == 8


def test_a_killed_worker_is_replaced_and_the_table_equals_an_uninterrupted_run(tmp_path):
    """SIGKILL of a local worker process in the middle of a 2-worker sweep: its tasks run again on a new pool
    and the sweep ends by itself (exit 0) with the same table as an uninterrupted run."""
    import psutil

    spec = _spec(60)
    ref = tmp_path / "ref"
    run_sweep(Sweep.from_dict(spec), ref, workers=1, progress=False)
    path = tmp_path / "faults.toml"
    import tomli_w

    path.write_text(tomli_w.dumps(spec))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "toolbox", "sweep", str(path), "--out", str(out),
                             "--workers", "2"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    deadline = time.time() + 120
    while killed is None and time.time() < deadline and proc.poll() is None:
        rows = len(read_results(out)) if (out / "results.csv").is_file() else 0
        workers = [c for c in psutil.Process(proc.pid).children(recursive=True)
                   if "python" in c.name().lower() and "resource_tracker" not in " ".join(c.cmdline())]
        if rows >= 4 and workers:
            killed = workers[0].pid
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.02)
    stdout, stderr = proc.communicate(timeout=300)
    assert killed is not None, "the sweep ended before a worker could be killed"
    assert proc.returncode == 0, stderr
    assert "a worker process died" in stderr
    assert _table(out) == _table(ref)


def test_a_cut_last_line_is_recomputed_on_resume(tmp_path):
    """A results file whose last line was cut mid-write, inside its last number (the cell count intact): --resume
    sees the missing final newline, drops the line and computes that point again."""
    spec = Sweep.from_dict(_spec(4))
    ref = tmp_path / "ref"
    run_sweep(spec, ref, workers=1, progress=False)
    out = tmp_path / "out"
    run_sweep(spec, out, workers=1, progress=False)
    text = (out / "results.csv").read_text()
    cut = text.rstrip("\n")
    cut = cut[:cut.rfind(",") + 3]     # inside the last cell: same number of cells, no newline
    (out / "results.csv").write_text(cut)
    assert len(read_results(out)) == len(read_results(ref)) - 1
    run_sweep(spec, out, workers=1, resume=True, progress=False)
    assert _table(out) == _table(ref)
    with open(out / "results.csv") as fh:
        assert len(list(csv.reader(fh))) == len(read_results(ref)) + 1


def test_a_second_sweep_on_the_same_folder_is_refused(tmp_path):
    """The lock file (pid, host): a live sweep's lock refuses a second sweep; a stale one from this host is taken
    over with a warning; one from another host is refused, naming the host."""
    spec = Sweep.from_dict(_spec(1))
    out = tmp_path / "out"
    out.mkdir()
    lock = out / ".sweep.lock"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock.write_text(json.dumps({"pid": sleeper.pid, "host": socket.gethostname()}))
        with pytest.raises(ScenarioError, match=f"another sweep \\(pid {sleeper.pid}\\)"):
            run_sweep(spec, out, workers=1, progress=False)
    finally:
        sleeper.kill()
        sleeper.wait()
    with pytest.warns(RuntimeWarning, match="stale lock"):
        run_sweep(spec, out, workers=1, progress=False)
    assert not lock.exists()
    lock.write_text(json.dumps({"pid": 1, "host": "elsewhere.example"}))
    with pytest.raises(ScenarioError, match="host 'elsewhere.example'"):
        run_sweep(spec, out, workers=1, resume=True, progress=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_dask_worker_lost_mid_sweep(tmp_path):
    """The deployment a user runs: a real ``dask scheduler`` and two ``dask worker`` processes on loopback,
    started here.  One worker's process tree (nanny and worker, so it does not just restart) is killed part-way;
    the scheduler gives its tasks to the other worker, the sweep completes, and the table equals an
    uninterrupted run's."""
    import psutil

    dask_cli = Path(sys.executable).with_name("dask")
    if not dask_cli.is_file():
        pytest.skip("the dask command is not installed (pip install 'vpmff-toolbox[dask]')")
    spec = _spec(60)
    ref = tmp_path / "ref"
    run_sweep(Sweep.from_dict(spec), ref, workers=1, progress=False)
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([str(dask_cli), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(1.0)
        for _ in range(2):
            procs.append(subprocess.Popen([str(dask_cli), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                           "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from dask.distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        path = tmp_path / "faults.toml"
        import tomli_w

        path.write_text(tomli_w.dumps(spec))
        out = tmp_path / "out"
        sweep = subprocess.Popen([sys.executable, "-m", "toolbox", "sweep", str(path), "--out", str(out), "--dask",
                                  address], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        killed = False
        deadline = time.time() + 120
        while not killed and time.time() < deadline and sweep.poll() is None:
            if (out / "results.csv").is_file() and len(read_results(out)) >= 4:
                tree = psutil.Process(procs[1].pid)
                for p in [*tree.children(recursive=True), tree]:
                    p.kill()
                killed = True
            time.sleep(0.02)
        stdout, stderr = sweep.communicate(timeout=300)
        assert killed, "the sweep ended before a worker could be killed"
        assert sweep.returncode == 0, stderr
        assert _table(out) == _table(ref)
    finally:
        for p in procs:
            try:
                for c in psutil.Process(p.pid).children(recursive=True):
                    c.kill()
            except psutil.NoSuchProcess:
                pass
            p.kill()
            p.wait()
