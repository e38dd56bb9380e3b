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
import warnings
from pathlib import Path

import pytest

from toolbox.errors import ScenarioError
from toolbox.run.sweep import Sweep, read_results, run_sweep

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

    # 1,500 points: long enough to be caught running (a batched task of 2 s runs takes a few ms)
    spec = _spec(60, {"plant.theta.omega": [0.5 + 0.1 * i for i in range(25)]})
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
    sees the missing final newline, drops the line with a warning naming it and computes that run again."""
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
    with pytest.warns(RuntimeWarning, match=r"line 9 \(row 8\): cut mid-write \(no newline at its end\); dropped, "
                                            "and its run computed again"):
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
    # 1,500 points: long enough to be caught running (a batched task of 2 s runs takes a few ms)
    spec = _spec(60, {"plant.theta.omega": [0.5 + 0.1 * i for i in range(25)]})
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


# ---------------------------------------------------------------------------- issue 26, part 4: sweeps that lose
# nothing (workers end with the sweep, no results file truncated, every kept row checked)
def _live(pid: int) -> bool:
    """The process exists and is not a zombie (here PID 1 does not reap orphans: a dead one stays a zombie)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    state = next((line.split()[1] for line in status.splitlines() if line.startswith("State:")), "?")
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_sweep_leaves_no_live_worker(tmp_path):
    """SIGKILL of a 2-worker sweep (the CLI in a subprocess) while its workers run: within 5 s no worker process
    is alive (each asked the kernel for SIGKILL at its parent's death: toolbox.core.procs.die_with_parent, the pool's
    initializer).  Before, both kept running as orphans for over 60 s."""
    import psutil
    import tomli_w

    spec = _spec(90, {"duration": [600.0]})   # ~15 s of runs: the workers are busy when the sweep dies
    path = tmp_path / "slow.toml"
    path.write_text(tomli_w.dumps(spec))
    proc = subprocess.Popen([sys.executable, "-m", "toolbox", "sweep", str(path), "--out", str(tmp_path / "out"),
                             "--workers", "2"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    deadline = time.time() + 120
    try:
        while time.time() < deadline and proc.poll() is None:
            kids = [c for c in psutil.Process(proc.pid).children(recursive=True) if "python" in c.name().lower()]
            if len(kids) >= 2 and all(c.cpu_times().user > 0.3 for c in kids[:2]):   # running, not starting
                workers = [c.pid for c in kids]
                break
            time.sleep(0.05)
        assert workers, "the sweep's workers did not start"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        t0 = time.time()
        while any(_live(p) for p in workers) and time.time() - t0 < 5.0:
            time.sleep(0.05)
        alive = [p for p in workers if _live(p)]
        print(f"{len(workers)} worker processes, all ended {time.time() - t0:.2f} s after the SIGKILL")
    finally:
        for p in workers:   # the test's own clean-up of what it started, should the check fail
            if _live(p):
                os.kill(p, signal.SIGKILL)
    assert not alive, f"worker(s) {alive} still alive 5 s after the sweep was killed"


def _synthetic(tmp_path: Path, n_bad: int = 3) -> tuple[Sweep, Path, list[bytes]]:
    """A results.csv of 400 points x 3 methods as a sweep writes it (made up metrics: nothing is simulated), its
    last ``n_bad`` lines spoiled (not UTF-8, a point off the grid, a line cut mid-write): 1,200 - n_bad finished
    rows, returned as their bytes."""
    import io
    import random

    sw = Sweep.from_dict({"base": "fig5b", "methods": ["fixed", "fixed+dob", "vpm+dob"], "estimator": "closed_form",
                          "axes": {"plant.theta.amplitude": [0.01 * i for i in range(20)],
                                   "plant.theta.omega": [0.1 * (i + 1) for i in range(20)]}})
    rng = random.Random(0)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=sw.columns, restval="")
    w.writeheader()
    lines = [buf.getvalue().encode()]
    for i, pt in enumerate(sw.points):
        for m in sw.methods:
            buf.seek(0)
            buf.truncate()
            w.writerow({"point": i, "method": m, **pt, **{k: rng.random() for k in sw.metrics[:9]},
                        "status": "ok", "error": ""})
            lines.append(buf.getvalue().encode())
    bad = [lines[-3].replace(b",ok,", b",\xff\xfeok,"), lines[-2].replace(b"399,", b"400,", 1), lines[-1][:-9]]
    rows = lines[1:len(lines) - n_bad]
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_bytes(b"".join(lines[:len(lines) - n_bad] + bad[3 - n_bad:]))
    return sw, out, rows


def test_a_kill_at_any_instant_of_the_resume_repair_keeps_every_finished_row(tmp_path, monkeypatch):
    """Issue 26: --resume rewrote results.csv by truncating it first, and a kill during the rewrite left 32 of 1,197
    finished rows.  Now the repair writes a new file, fsyncs it and renames it over the old one.  The repair runs
    in a forked child killed (os._exit, which like SIGKILL flushes nothing) before each of its file operations
    (open, each write, fsync, close, rename, the folder's fsync) and in the middle of each write; after every
    kill the file holds every one of the 1,197 finished rows, byte for byte, and a repair after it completes."""
    from toolbox.run.sweep import results as sweep_results

    sw, out, finished = _synthetic(tmp_path)
    path = out / "results.csv"
    original = path.read_bytes()
    monkeypatch.setattr(sweep_results, "CHUNK_BYTES", 4096)   # ~70 writes of the 280 kB kept: many instants
    ops = ("open", "write", "fsync", "close", "replace")

    def in_child(kill_at: int | None, half: bool) -> int:
        """Fork; the child repairs and dies at file operation ``kill_at`` (its exit status: the operations seen)."""
        pid = os.fork()
        if pid == 0:   # the child: never returns
            try:
                count = [0]

                def hook(name, real):
                    def wrapped(*a, **k):
                        count[0] += 1
                        if count[0] == kill_at:
                            if half and name != "write":
                                os._exit(96)   # inside an operation that is not a write: no instant of its own
                            if half:
                                real(a[0], bytes(a[1])[:len(a[1]) // 2])
                            os._exit(99)
                        return real(*a, **k)
                    return wrapped

                for name in ops:
                    setattr(os, name, hook(name, getattr(os, name)))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    sweep_results.repair_results(path, sw, sw.columns)
                os._exit(min(count[0], 98))
            finally:
                os._exit(97)
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])

    n_ops = in_child(None, False)
    assert 50 < n_ops < 98, n_ops
    instants = 0
    for kill_at in range(1, n_ops + 1):
        for half in (False, True):
            path.write_bytes(original)
            status = in_child(kill_at, half)
            if status == 96:
                continue
            assert status == 99
            instants += 1
            lines = set(path.read_bytes().splitlines(keepends=True))
            kept = sum(1 for r in finished if r in lines)
            assert kept == len(finished), f"killed at operation {kill_at} (half={half}): {kept} of {len(finished)}"
    # the repair after a kill before the rename (a stale .partial beside) completes: the finished rows, once each
    path.write_bytes(original)
    assert in_child(n_ops // 2, True) == 99 and path.read_bytes() == original
    assert (out / ".results.csv.partial").is_file()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        done = sweep_results.repair_results(path, sw, sw.columns)
    said = [str(w.message) for w in caught]
    assert len(said) == 3 and all(f"line {n} (row {n - 1}): {why}" in m for n, why, m in zip(
        (1199, 1200, 1201), ("not UTF-8", "point = 400: expected 0 <= point < 400", "cut mid-write"), said)), said
    assert path.read_bytes().splitlines(keepends=True)[1:] == finished and done.sum() == len(finished)
    assert instants > 100
    print(f"{instants} kill instants ({n_ops} file operations: before each, and inside each write): "
          f"{len(finished)} of {len(finished)} finished rows kept every time")


def _bad_line(kind: str, line: str) -> bytes:
    cells = next(csv.reader([line]))
    if kind == "not UTF-8":
        return line.encode()[:10] + b"\xff\xfe\xfa" + line.encode()[10:] + b"\r\n"
    if kind == "point garbage":
        cells[0] = "garbage"
    elif kind == "point off the grid":
        cells[0] = "7"
    elif kind == "metric xyz":
        cells[4] = "xyz"
    elif kind == "unknown method":
        cells[1] = "vpm+magic"
    elif kind == "status":   # the columns end status, error, warnings
        cells[-3] = "fine"
    elif kind == "axis value":
        cells[3] = "0.5"
    buf = __import__("io").StringIO()
    csv.writer(buf).writerow(cells)
    return buf.getvalue().encode()


_BAD = {"not UTF-8": r"not UTF-8 \(byte 0xff at column 11\)",
        "point garbage": r"point = 'garbage': expected an integer",
        "point off the grid": r"point = 7: expected 0 <= point < 2 \(the points of the grid\)",
        "metric xyz": r"rms_e = 'xyz': expected a number \(nan where it does not apply\) or an empty cell",
        "unknown method": r"method = 'vpm\+magic': expected one of the sweep's methods \(fixed, vpm\+dob\)",
        "status": r"status = 'fine': expected one of ok, failed",
        "axis value": r"plant.theta.amplitude = '0.5': expected point 1's value '0.02'"}


@pytest.fixture(scope="module")
def finished_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    sw = Sweep.from_dict(_spec(2))
    run_sweep(sw, d / "ref", workers=1, progress=False)
    return sw, d / "ref"


@pytest.mark.parametrize("kind", list(_BAD))
def test_a_bad_last_line_is_recomputed_with_a_warning_naming_it(kind, finished_sweep, tmp_path):
    """Issue 26: a last line of non-UTF-8 bytes gave a UnicodeDecodeError traceback, ``point = garbage`` a
    ValueError, and ``status = ok`` with a metric ``xyz`` was kept.  Now read_results and read_sweep drop such a
    row with a warning naming its line and why (no exception), and --resume computes that run again: the table
    equals the uninterrupted one."""
    import shutil

    import toolbox

    sw, ref = finished_sweep
    out = tmp_path / "out"
    shutil.copytree(ref, out)
    (out / "results.parquet").unlink()
    lines = (out / "results.csv").read_bytes().splitlines(keepends=True)
    lines[-1] = _bad_line(kind, lines[-1].decode().rstrip("\r\n"))
    (out / "results.csv").write_bytes(b"".join(lines))
    where = rf"line {len(lines)} \(row {len(lines) - 1}\): "
    with pytest.warns(RuntimeWarning, match=where + _BAD[kind] + "; dropped"):
        assert len(read_results(out)) == 3
    with pytest.warns(RuntimeWarning, match=where):
        assert len(toolbox.read_sweep(out)) == 3
    with pytest.warns(RuntimeWarning, match=where + _BAD[kind] + "; dropped, and its run computed again"):
        info = run_sweep(sw, out, workers=1, resume=True, progress=False)
    assert info["ran"] == 1 and info["kept"] == 1
    assert _table(out) == _table(ref)


def test_cli_resume_of_a_non_utf8_last_line_has_no_traceback(finished_sweep, tmp_path):
    import shutil

    import tomli_w

    sw, ref = finished_sweep
    out = tmp_path / "out"
    shutil.copytree(ref, out)
    with open(out / "results.csv", "ab") as fh:
        fh.write(b"1,fixed,\xff\xff garbage\r\n")
    spec = tmp_path / "faults.toml"
    spec.write_text(tomli_w.dumps(sw.spec))
    p = subprocess.run([sys.executable, "-m", "toolbox", "sweep", str(spec), "--out", str(out), "--workers", "1",
                        "--resume"], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr and "line 6 (row 5): not UTF-8 (byte 0xff at column 9)" in p.stderr
    assert _table(out) == _table(ref)


def test_read_results_never_raises_on_a_garbage_file(tmp_path):
    import toolbox

    out = tmp_path / "out"
    out.mkdir()
    (out / "sweep.json").write_bytes(b"\xff{not json")
    for content in (b"", b"point,meth", b"\xff\xfe\x00garbage\n1,2\n", b"a,b,c\n1,2,3\n", b"point,method\n\x00\x00\n",
                    b'point,method\n"1,fixed\n'):
        (out / "results.csv").write_bytes(content)
        with warnings.catch_warnings(record=True):
            warnings.simplefilter("always")
            assert read_results(out) == []
            assert toolbox.read_sweep(out).empty


def test_resume_refuses_a_file_of_another_header(finished_sweep, tmp_path):
    """--resume keeps an old results.csv only if its header is this sweep's; otherwise it refuses, naming the
    difference, and leaves the file as it was."""
    import shutil

    sw, ref = finished_sweep
    out = tmp_path / "out"
    shutil.copytree(ref, out)
    text = (out / "results.csv").read_bytes()
    for old, new, pattern in ((b"mean_estimator_steps,", b"", r"missing column\(s\) mean_estimator_steps"),
                              (b"rms_e,", b"rms_e,held_fraction,", r"column\(s\) held_fraction not in this sweep"),
                              (b"rms_e,max_abs_e,", b"max_abs_e,rms_e,", r"the same columns in another order")):
        spoiled = text.replace(old, new, 1)
        (out / "results.csv").write_bytes(spoiled)
        with pytest.raises(ScenarioError, match=r"--resume: .* has another header than this sweep's \(" + pattern):
            run_sweep(sw, out, workers=1, resume=True, progress=False)
        assert (out / "results.csv").read_bytes() == spoiled
