"""The compiled-loop cache on disk (issue 26, part 3 "a cache that cannot lie"; the compilers of part 4).

A library in the cache that is cut, foreign, swapped or unrecorded is compiled again with a CacheWarning and
never loaded (the runs that load it are subprocesses: the SIGBUS of a cut library would kill pytest), and the
rebuilt library gives a clean run's numbers; the folder is refused when others could write to it; its size is
bounded (least recently loaded out, hard links once); the compilers die with the process that started them.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import toolbox.core.compiled as C
import toolbox.core.loop as L
from toolbox import build_loop, cache, config, paper
from toolbox.errors import CacheError, CacheSettingError

from .test_codegen import needs_cc, require_cc

#: A rebuilt library is the same C compiled with the same flags: its numbers equal a clean run's bit for bit.
REBUILT_TOL = 0.0
#: Seconds within which a killed process's compilers (and theirs) must be gone (the sweep's bound, issue 26).
KILL_WITHIN_S = 5.0
#: The two structures of the tests (distinct libraries: each compiled alone) and their run length.
CASES = (("fig5b", "vpm+dob"), ("fig5b", "fixed"))
DURATION = 1.0
ROOT = Path(__file__).resolve().parent.parent
MB = 2**20

# One fresh process: run CASES one after the other (so each structure compiles alone, into its own library),
# save e and u of each; warnings printed with their category.
_RUN = textwrap.dedent("""
    import json, sys, warnings
    import numpy as np
    import toolbox
    warnings.simplefilter("always")
    out = {}
    for i, (case, method) in enumerate(json.loads(sys.argv[1])):
        r = toolbox.simulate(toolbox.paper.scenario(case).with_values({"duration": DURATION}), method, compiled=True)
        out[f"e{i}"], out[f"u{i}"] = r.e, r.signals["u"]
    np.savez(sys.argv[2], **out)
""").replace("DURATION", repr(DURATION))

# One fresh process: two Functions both named "loop" (as every rolled loop is) through compile_function, i.e.
# casadi.external; their values at one point saved.
_EXTERNAL = textwrap.dedent("""
    import sys, warnings
    import casadi as ca, numpy as np
    from toolbox.core.loop import compile_function
    warnings.simplefilter("always")
    def fn(k):
        x = ca.SX.sym("x", 4)
        e = x
        for i in range(60):
            e = ca.sin(e) * (k + i / 7.0) + ca.cos(e[::-1]) * 0.5
        return ca.Function("loop", [x], [e])
    out = {}
    for k in (1.0, 2.0):
        out[f"k{k:g}"] = np.array(compile_function(fn(k))(np.arange(4.0))).ravel()
    np.savez(sys.argv[1], **out)
""")


def _env(cache_dir: Path) -> dict[str, str]:
    return {**os.environ, "VPMFF_CACHE_DIR": str(cache_dir)}


def _run(cache_dir: Path, out: Path, script: str = _RUN, *args: str) -> tuple[dict[str, np.ndarray], str]:
    """Run ``script`` in a fresh process on ``cache_dir``; a crash (SIGBUS: -7) fails the test, not pytest."""
    p = subprocess.run([sys.executable, "-c", script, *args, str(out)], env=_env(cache_dir), capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, f"exit {p.returncode}: {p.stderr[-2000:]}"
    with np.load(out) as z:
        return {k: z[k] for k in z.files}, p.stderr


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert np.max(np.abs(a[k] - b[k])) <= REBUILT_TOL, k


def _target(case: str, method: str) -> Path:
    """The cache name of the structure's library, computed as compile_loops does."""
    lp = build_loop(paper.scenario(case).with_values({"duration": DURATION}), method)
    return cache.cache_dir() / f"loop_{C._digest(C._driver_source(lp.step()), C._compiler())}.so"


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A cache filled by a clean run of CASES (in a fresh folder) and that run's numbers."""
    require_cc()
    d = tmp_path_factory.mktemp("clean")
    nums, err = _run(d / "cache", d / "clean.npz", _RUN, json.dumps(CASES))
    assert "CacheWarning" not in err, err
    ext, err = _run(d / "cache_ext", d / "ext.npz", _EXTERNAL)
    assert "CacheWarning" not in err, err
    return d, nums, ext


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """A copy of the clean cache as this test's VPMFF_CACHE_DIR (each test spoils its own)."""
    monkeypatch.setenv("VPMFF_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _copy_clean(clean, dest: Path, which: str = "cache") -> Path:
    shutil.copytree(clean[0] / which, dest)
    os.chmod(dest, 0o700)
    return dest


def _truncate(path: Path, size: int) -> None:
    assert path.stat().st_size > size, "the library must be longer than the cut for the test to mean anything"
    os.truncate(path, size)   # in place, as a full disk or a killed copy leaves it: the SIGBUS case


# -- the ctypes loader (compile_loops / CompiledLoop) --
@needs_cc
@pytest.mark.parametrize("cut", [4 * 1024, 16 * 1024])
def test_a_cut_library_is_rebuilt_with_a_warning_and_gives_a_clean_runs_numbers(clean, fresh, tmp_path, cut):
    _copy_clean(clean, fresh)
    lib = _target(*CASES[0])
    _truncate(lib, cut)
    got, err = _run(fresh, tmp_path / "got.npz", _RUN, json.dumps(CASES))
    assert "CacheWarning" in err and f"{cut} bytes where" in err, err
    _same(got, clean[1])
    cache.read(lib)   # whole again, and matching its record


@needs_cc
def test_a_foreign_library_exporting_the_expected_symbol_is_rebuilt_not_loaded(clean, fresh, tmp_path):
    """The other structure's C renamed to this structure's symbols: a valid library that the old cache would have
    loaded and run, giving the other structure's numbers silently."""
    _copy_clean(clean, fresh)
    lib = _target(*CASES[0])
    digest = lib.stem.split("_", 1)[1]
    other = build_loop(paper.scenario(CASES[1][0]).with_values({"duration": DURATION}), CASES[1][1])
    src = tmp_path / "foreign.c"
    src.write_text(C._renamed(C._driver_source(other.step()), digest))
    subprocess.run([C._compiler(), *L.DRIVER_CFLAGS, str(src), "-o", str(tmp_path / "foreign.so"), "-lm"], check=True)
    genuine = cache.read(lib)
    shutil.copyfile(tmp_path / "foreign.so", lib)   # the record stays the genuine library's
    # the attack is real: loaded unchecked, the foreign library has the symbol, runs, and gives other numbers
    sc = paper.scenario(CASES[0][0]).with_values({"duration": DURATION})
    this = build_loop(sc, CASES[0][1])
    F = this.step()
    sizes = (F.size1_in(0), F.size1_in(1), F.size1_in(2), F.size1_out(1))
    outs = []
    for image in (genuine, cache.Image(lib, lib.read_bytes(), "unchecked")):
        drv = L.CompiledLoop(lib, sizes, f"vpmff_run_{digest}", image=image)
        outs.append(L._run_compiled(drv, [this], sc.N, [None])[0].states)
    assert not np.array_equal(*outs)
    with pytest.raises(cache.RejectedLibrary, match="SHA-256|bytes where"):
        cache.read(lib)
    got, err = _run(fresh, tmp_path / "got.npz", _RUN, json.dumps(CASES))
    assert "CacheWarning" in err and lib.name in err, err
    _same(got, clean[1])
    cache.read(lib)


@needs_cc
def test_two_swapped_libraries_are_both_rebuilt(clean, fresh, tmp_path):
    _copy_clean(clean, fresh)
    a, b = (_target(*c) for c in CASES)
    assert a.read_bytes() != b.read_bytes(), "the two structures must have libraries of their own"
    a.rename(tmp_path / "a.so")
    b.rename(a)
    (tmp_path / "a.so").rename(b)
    got, err = _run(fresh, tmp_path / "got.npz", _RUN, json.dumps(CASES))
    assert a.name in err and b.name in err and err.count("CacheWarning") >= 2, err
    _same(got, clean[1])
    cache.read(a), cache.read(b)


@needs_cc
def test_a_library_without_its_record_or_with_anothers_is_rebuilt(clean, fresh, tmp_path):
    _copy_clean(clean, fresh)
    a, b = (_target(*c) for c in CASES)
    a.with_suffix(".json").unlink()
    shutil.copyfile(b, a)   # b's library and record copied together under a's name
    shutil.copyfile(b.with_suffix(".json"), a.with_suffix(".json"))
    b.with_suffix(".json").unlink()
    got, err = _run(fresh, tmp_path / "got.npz", _RUN, json.dumps(CASES))
    assert "no record" in err and f"its record is that of {b.name!r}" in err, err
    _same(got, clean[1])


# -- the casadi.external loader (compile_function) --
def _external_libs(d: Path) -> list[Path]:
    libs = sorted(d.glob("loop_*.so"))
    assert len(libs) == 2
    return libs


@needs_cc
@pytest.mark.parametrize("spoil", ["cut4k", "cut16k", "foreign", "swapped"])
def test_compile_function_rebuilds_a_spoilt_library(clean, fresh, tmp_path, spoil):
    d = _copy_clean(clean, fresh, "cache_ext")
    a, b = _external_libs(d)
    if spoil.startswith("cut"):
        _truncate(a, {"cut4k": 4096, "cut16k": 16384}[spoil])
    elif spoil == "foreign":   # the other Function's library (symbol "loop" too) under this one's name
        shutil.copyfile(b, a)
        # what the old cache did: load it, and get the other Function's numbers
        before = ca.external("loop", str(a))
        k1, k2 = (v.tobytes() for v in clean[2].values())
        assert k1 != k2 and np.array(before(np.arange(4.0))).ravel().tobytes() in (k1, k2)
    else:
        a.rename(tmp_path / "a.so")
        b.rename(a)
        (tmp_path / "a.so").rename(b)
    got, err = _run(fresh, tmp_path / "got.npz", _EXTERNAL)
    assert "CacheWarning" in err and a.name in err, err
    _same(got, clean[2])
    cache.read(a), cache.read(b)


# -- what is loaded is what was checked --
@needs_cc
def test_the_checked_bytes_are_loaded_not_the_file_read_again(clean, fresh):
    """Both loaders get the bytes that were hashed: spoiling the file after the check changes nothing, and on
    Linux the library is mapped from a memfd."""
    d = _copy_clean(clean, fresh, "cache_ext")
    a, b = _external_libs(d)
    image = cache.read(a)
    a.write_bytes(b"\0" * 100)   # after the check, before the load
    f = cache.load(image, lambda p: ca.external("loop", p))
    x = np.arange(4.0)
    assert np.array(f(x)).ravel().tobytes() in {v.tobytes() for v in clean[2].values()}
    lib = cache.load(image, ctypes.CDLL)
    assert lib.loop is not None
    if sys.platform.startswith("linux"):
        maps = Path("/proc/self/maps").read_text()
        assert f"/memfd:{a.name}" in maps
    assert not list(d.glob(".load.*")), "the load links are removed once loaded"


@needs_cc
def test_a_library_is_hashed_once_per_process(monkeypatch, tmp_path):
    monkeypatch.setenv("VPMFF_CACHE_DIR", str(tmp_path / "cache"))
    L.clear_cache()
    sc = paper.scenario("fig5b").with_values({"duration": DURATION})
    lp = build_loop(sc, "vpm+dob")
    (drv,) = L.compile_loops([lp])
    assert drv is not None

    def no_reads(path):
        raise AssertionError(f"read {path} again")

    monkeypatch.setattr(cache, "read", no_reads)
    assert L.compile_loops([lp]) == [drv]
    lp.run(sc.N)
    L.clear_cache()


@needs_cc
def test_compiled_loop_checks_a_path_it_is_given(monkeypatch, tmp_path):
    """CompiledLoop(path) reads and checks the file itself: an unrecorded library is refused; one the caller
    built outside the cache loads only through cache.image_of, which says so."""
    monkeypatch.setenv("VPMFF_CACHE_DIR", str(tmp_path / "cache"))
    L.clear_cache()
    lp = build_loop(paper.scenario("fig5b").with_values({"duration": DURATION}), "vpm+dob")
    (drv,) = L.compile_loops([lp])
    F = lp.step()
    sizes = (F.size1_in(0), F.size1_in(1), F.size1_in(2), F.size1_out(1))
    symbol = f"vpmff_run_{drv.path.stem.split('_', 1)[1]}"
    assert L.CompiledLoop(drv.path, sizes, symbol)._fn is not None   # recorded: checked and loaded
    outside = tmp_path / "mine.so"
    shutil.copyfile(drv.path, outside)
    with pytest.raises(cache.RejectedLibrary, match="no record"):
        L.CompiledLoop(outside, sizes, symbol)
    assert L.CompiledLoop(outside, sizes, symbol, image=cache.image_of(outside))._fn is not None
    L.clear_cache()


# -- the folder --
@needs_cc
def test_the_cache_folder_is_created_private_and_leaves_no_lock_files(tmp_path, monkeypatch):
    d = tmp_path / "new" / "cache"
    monkeypatch.setenv("VPMFF_CACHE_DIR", str(d))
    L.clear_cache()
    lps = [build_loop(paper.scenario(c).with_values({"duration": DURATION}), m) for c, m in CASES]
    assert all(L.compile_loops(lps))
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    names = sorted(p.name for p in d.iterdir())
    assert names and not [n for n in names if n.endswith((".lock", ".tmp")) or n.startswith((".load", "batch_"))]
    assert {n.rsplit(".", 1)[1] for n in names} == {"so", "json"}
    L.clear_cache()


def _refusal(d: Path, *parts: str) -> None:
    with pytest.raises(CacheError) as info:
        cache.ensure_dir(d)
    msg = str(info.value)
    assert isinstance(info.value, PermissionError) and str(d) in msg
    for part in parts:
        assert part in msg, msg


def test_a_cache_folder_others_can_write_is_refused(tmp_path):
    d = tmp_path / "c"
    d.mkdir(mode=0o700)
    cache.ensure_dir(d)   # the check can pass
    for mode, who in ((0o777, "group and others"), (0o770, "group"), (0o703, "others")):
        os.chmod(d, mode)
        _refusal(d, f"mode {mode:#o}", who, f"chmod 700 {d}", "VPMFF_CACHE_DIR")
    os.chmod(d, 0o755)   # readable by others is fine: only writing plants a library
    cache.ensure_dir(d)


def test_a_cache_folder_owned_by_someone_else_is_refused(tmp_path, monkeypatch):
    d = tmp_path / "c"
    d.mkdir(mode=0o700)
    me = os.geteuid()
    monkeypatch.setattr(cache, "_euid", lambda: me + 1)   # as another user sees this folder
    _refusal(d, f"owned by uid {me}", f"(uid {me + 1})", "VPMFF_CACHE_DIR")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="chown to another user needs root")
def test_a_cache_folder_chowned_to_another_user_is_refused(tmp_path):
    d = tmp_path / "c"
    d.mkdir(mode=0o700)
    os.chown(d, 65534, 65534)
    _refusal(d, "owned by uid 65534", "not by this user (uid 0)")


@needs_cc
def test_a_run_on_a_bad_cache_folder_gives_one_error_line_and_exit_2(tmp_path):
    d = tmp_path / "c"
    d.mkdir()
    os.chmod(d, 0o777)
    p = subprocess.run([sys.executable, "-m", "toolbox", "run", "fig5b", "--no-plot", "--out", str(tmp_path / "o")],
                       env=_env(d), capture_output=True, text=True, timeout=300)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), p.stderr
    assert str(d) in lines[0] and "chmod 700" in lines[0] and "Traceback" not in p.stderr
    assert not list(d.iterdir()), "nothing was written to the refused folder"


# -- the size bound --
def _fake(d: Path, name: str, size: int, targets: int = 1) -> list[Path]:
    """A "library" of ``size`` bytes stored as a build would store it (records, hard links)."""
    d.mkdir(mode=0o700, exist_ok=True)
    built = d / f"batch_{name}.tmp.so"
    built.write_bytes(os.urandom(size))
    paths = [d / f"{name}{i}_{'0' * 24}.so" for i in range(targets)]
    cache.store(built, paths, "test")
    built.unlink()
    return paths


def _used(path: Path, t: float) -> None:
    """Set the access record (the record's mtime) to ``t`` and the library's own mtime to the opposite order,
    so that pruning by the library's times would pick other files."""
    os.utime(path.with_suffix(".json"), (t, t))
    os.utime(path, (2e9 - t, 2e9 - t))


def test_prune_removes_the_least_recently_loaded_first(tmp_path):
    d = tmp_path / "c"
    libs = [_fake(d, n, 100_000)[0] for n in "abcd"]
    for i, lib in enumerate(libs):
        _used(lib, 1e9 + 100 * i)
    cache.touch(libs[0])   # a load now: a is the most recent
    total = cache.usage(d)["bytes"]
    r = cache.prune(max_mb=(total - 150_000) / MB, directory=d)   # two of 100 kB must go
    assert r["removed"] == 2 and r["bytes"] <= total - 150_000
    assert [p.exists() for p in libs] == [True, False, False, True]
    assert not libs[1].with_suffix(".json").exists() and not libs[2].with_suffix(".json").exists()
    assert r["bytes"] == cache.usage(d)["bytes"]


def test_hard_linked_libraries_count_once(tmp_path):
    d = tmp_path / "c"
    names = _fake(d, "batch", 300_000, targets=3)
    u = cache.usage(d)
    records = sum(p.with_suffix(".json").stat().st_size for p in names)
    assert (u["libraries"], u["files"], u["bytes"]) == (3, 1, 300_000 + records)
    assert names[0].stat().st_nlink == 3
    # within a bound that holds the file once (not three times): nothing goes
    assert cache.prune(max_mb=(300_000 + records + 10) / MB, directory=d)["removed"] == 0
    # under it: removing a name frees nothing until the last one, so all three go
    r = cache.prune(max_mb=200_000 / MB, directory=d)
    assert r["removed"] == 3 and r["bytes"] == 0 and not list(d.glob("*.so"))


def test_the_bound_follows_the_setting_and_refuses_bad_values(tmp_path, monkeypatch):
    monkeypatch.delenv("VPMFF_CACHE_MAX_MB", raising=False)
    assert cache.max_bytes() == int(cache.DEFAULT_MAX_MB * MB)
    monkeypatch.setenv("VPMFF_CACHE_MAX_MB", "0.25")
    assert cache.max_bytes() == MB // 4
    d = tmp_path / "c"
    for n in "abcd":
        _fake(d, n, 100_000)
    assert cache.prune(directory=d)["bytes"] <= MB // 4 < 400_000
    assert cache.usage(d)["libraries"] == 2
    with config.use(cache_max_mb=1.5):   # the config entry comes before the environment
        assert cache.max_bytes() == int(1.5 * MB)
    for bad in ("abc", "-1", "nan", "inf", "1e400"):
        monkeypatch.setenv("VPMFF_CACHE_MAX_MB", bad)
        with pytest.raises(CacheSettingError, match=f"VPMFF_CACHE_MAX_MB = {bad!r}: expected .* >= 0"):
            cache.max_bytes()
    p = subprocess.run([sys.executable, "-m", "toolbox", "cache", "info"], env={**_env(d), "VPMFF_CACHE_MAX_MB": "x"},
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [
        "error: VPMFF_CACHE_MAX_MB = 'x': expected the cache's size bound in MB, a number >= 0 (default "
        f"{cache.DEFAULT_MAX_MB:g})"]


def test_prune_leaves_a_library_whose_lock_is_held_and_sweeps_stale_leftovers(tmp_path):
    d = tmp_path / "c"
    a, b = (_fake(d, n, 100_000)[0] for n in "ab")
    _used(a, 1e9)
    _used(b, 1e9 + 1)
    stale, live = d / "loop_x.1.2.new.tmp", d / "loop_y.1.2.new.tmp"
    stale.write_bytes(b"x")
    live.write_bytes(b"x")
    os.utime(stale, (time.time() - 2 * cache.STALE_SECONDS,) * 2)
    (d / "orphan_000.json").write_text("{}")   # a record whose library is gone
    (d / "old_000.lock").write_text("")        # a lock file a killed holder left
    with cache.locked([a]):   # a is being built by "another process"
        r = cache.prune(max_mb=0, directory=d)
        assert a.exists() and not b.exists() and r["removed"] == 1
    assert not stale.exists() and live.exists()
    assert not (d / "orphan_000.json").exists() and not (d / "old_000.lock").exists()
    assert not list(d.glob("*.lock"))


# -- locks --
def test_the_lock_excludes_while_holders_remove_their_lock_files(tmp_path):
    """Eight threads take one library's lock 40 times each, every holder unlinking the lock file as it releases
    (so waiters keep finding a lock on a file no longer at the path): never two holders at once."""
    lib = tmp_path / "loop_x.so"
    inside, clashes, rounds = [0], [], 40

    def work():
        for _ in range(rounds):
            with cache.locked([lib]):
                inside[0] += 1
                if inside[0] != 1:
                    clashes.append(inside[0])
                time.sleep(0.0005)
                inside[0] -= 1

    threads = [threading.Thread(target=work) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert clashes == []
    assert not (tmp_path / "loop_x.lock").exists()


def test_a_waiter_that_gets_an_unlinked_lock_file_takes_the_new_one(tmp_path):
    lib = tmp_path / "loop_x.so"
    path = tmp_path / "loop_x.lock"
    holder = cache._acquire(path)
    got = []
    t = threading.Thread(target=lambda: got.append(cache._acquire(path)))
    t.start()
    time.sleep(0.2)
    assert not got   # waiting on the holder's file
    cache._release(path, holder)   # unlinks, then releases: the waiter retries on a fresh file
    t.join(10)
    (fd,) = got
    st, fst = os.stat(path), os.fstat(fd)
    assert (st.st_dev, st.st_ino) == (fst.st_dev, fst.st_ino)
    with cache._try_locked(lib) as mine:
        assert not mine   # it really holds the lock at the path
    cache._release(path, fd)
    assert not path.exists()


# -- the CLI --
def _cli(d: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "toolbox", "cache", *args], env=_env(d), capture_output=True,
                          text=True, timeout=120)


def test_cache_info_prune_clear_from_the_cli(tmp_path):
    d = tmp_path / "c"
    _fake(d, "a", 200_000, targets=2)
    b = _fake(d, "b", 100_000)[0]
    _used(b, 1e9)   # b is the least recent
    u = cache.usage(d)
    p = _cli(d, "info")
    assert p.returncode == 0, p.stderr
    assert f"cache folder: {d}" in p.stdout
    assert f"libraries: {u['libraries']} ({u['files']} files), {u['bytes']} bytes" in p.stdout
    assert f"{int(cache.DEFAULT_MAX_MB * MB)} bytes" in p.stdout and "mode 0o700: ok" in p.stdout
    p = _cli(d, "prune", "--max-mb", str(250_000 / MB))
    assert p.returncode == 0 and "removed 1 libraries" in p.stdout, p.stderr
    assert not b.exists() and cache.usage(d)["libraries"] == 2
    p = _cli(d, "prune", "--max-mb", "lots")
    assert p.returncode == 2 and p.stderr.startswith("error: --max-mb = 'lots'")
    p = _cli(d, "clear")
    assert p.returncode == 0 and "removed 2 libraries" in p.stdout, p.stderr
    assert list(d.iterdir()) == []
    os.chmod(d, 0o777)
    p = _cli(d, "info")
    assert p.returncode == 2 and "mode 0o777: refused" in p.stdout
    assert p.stderr.strip().splitlines()[-1].startswith("error: the cache folder") and "chmod 700" in p.stderr
    p = _cli(d, "clear")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "chmod 700" in p.stderr


# -- the compilers end with their parent --
_SLOW_CC = """#!/bin/sh
# a "compiler" that starts a child of its own (as cc starts cc1) and takes its time
echo $$ > "{d}/cc.pid"
sleep 120 &
echo $! > "{d}/cc1.pid"
wait
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:   # a zombie is dead: its parent (here init, after the kill) has just not reaped it yet
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return not sys.platform.startswith("linux")


@pytest.mark.skipif(os.name != "posix", reason="process groups")
def test_a_killed_process_takes_its_compilers_and_theirs_with_it(tmp_path):
    cc = tmp_path / "slowcc"
    cc.write_text(_SLOW_CC.format(d=tmp_path))
    cc.chmod(0o755)
    code = ("import toolbox; toolbox.simulate(toolbox.paper.scenario('fig5b').with_values({'duration': 1.0}), "
            "'vpm+dob', compiled=True)")
    proc = subprocess.Popen([sys.executable, "-c", code], env={**_env(tmp_path / "cache"), "CC": str(cc)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "cc1.pid").exists() or not (tmp_path / "cc1.pid").read_text().strip():
            assert time.monotonic() < deadline and proc.poll() is None, "the compiler never started"
            time.sleep(0.05)
        pids = [int((tmp_path / f).read_text()) for f in ("cc.pid", "cc1.pid")]
        assert all(_alive(p) for p in pids)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + KILL_WITHIN_S
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [p for p in pids if _alive(p)], "a compiler outlived the killed process"
    finally:
        if proc.poll() is None:
            proc.kill()
        for f in ("cc.pid", "cc1.pid"):   # whatever the verdict, leave nothing running
            try:
                os.kill(int((tmp_path / f).read_text()), signal.SIGKILL)
            except (FileNotFoundError, ValueError, ProcessLookupError):
                pass


def test_a_sweep_on_a_bad_cache_folder_stops_once_before_any_row(tmp_path, monkeypatch):
    """A cache folder others could write stops a (compiled) sweep with one error line, not a failed row each."""
    import os

    from toolbox import cli

    bad = tmp_path / "cache"
    bad.mkdir()
    os.chmod(bad, 0o777)
    monkeypatch.setenv("VPMFF_CACHE_DIR", str(bad))
    monkeypatch.setenv("VPMFF_COMPILED", "1")
    spec = tmp_path / "s.toml"
    spec.write_text('base = "fig5b"\nmethods = ["fixed"]\n[axes]\n"plant.theta.amplitude" = [0.1, 0.2]\n')
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"]) == 2
    assert not (tmp_path / "o" / "results.csv").exists()
