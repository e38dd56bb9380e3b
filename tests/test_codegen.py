"""The compiled rolled loop and the generated C controller against the CasADi VM simulation."""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolbox import codegen, paper, simulate
from toolbox.core.loop import compile_function

#: compiled and VM evaluate the same expression graph: identical here; the issue's bound is 1e-12
COMPILED_TOL = 1e-12
HAS_CC = any(shutil.which(c) for c in ("cc", "gcc", "clang"))
#: On CI (``CI=true``) a missing compiler fails the compiled-loop and codegen tests instead of skipping them: a
#: skip there would hide a broken codegen (CI machines have a compiler).
IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")
NO_CC = "no C compiler (cc, gcc or clang) on this machine"


def needs_cc(fn):
    """Skip the test without a C compiler, or fail it when CI is set."""
    if HAS_CC:
        return fn
    if not IN_CI:
        return pytest.mark.skip(reason=NO_CC)(fn)

    @functools.wraps(fn)
    def fail(*args, **kwargs):
        pytest.fail(f"CI=true and {NO_CC}: the compiled loop and codegen would go untested")

    return fail


def require_cc() -> None:
    """Inside a test: skip without a C compiler, or fail when CI is set."""
    if not HAS_CC:
        (pytest.fail if IN_CI else pytest.skip)(f"{NO_CC}" + (" (CI=true)" if IN_CI else ""))


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VPMFF_CACHE_DIR", str(tmp_path / "cache"))


@needs_cc
@pytest.mark.parametrize("case, method", [("fig5b", "vpm+dob"), ("fig5d", "fixed:zpetc+dob"), ("fig5e", "vpm")])
def test_compiled_loop_matches_the_vm(case, method):
    sc = paper.scenario(case).with_values({"method.zero_radius": 0.99} if "zpetc" in method else {})
    vm = simulate(sc, method)
    c = simulate(sc, method, compiled=True)
    for name, v in vm.signals.items():
        assert np.max(np.abs(c.signals[name] - v)) <= COMPILED_TOL * max(1.0, np.max(np.abs(v))), name


@needs_cc
def test_compiled_loop_is_cached_on_disk(tmp_path):
    import time

    from toolbox.core.loop import clear_cache

    clear_cache()  # forget the in-process Functions: the disk cache is what is tested
    sc = paper.scenario("fig5b")
    simulate(sc, "vpm+dob", compiled=True)
    libs = list((tmp_path / "cache").glob("*.so"))
    assert len(libs) == 1
    mtime = libs[0].stat().st_mtime
    time.sleep(0.01)
    # another process finds the same library and compiles nothing
    code = ("import toolbox; toolbox.simulate(toolbox.paper.scenario('fig5b'), 'vpm+dob', compiled=True)")
    subprocess.run([sys.executable, "-c", code], check=True, env={**__import__("os").environ})
    assert [p.stat().st_mtime for p in (tmp_path / "cache").glob("*.so")] == [mtime]


def test_no_compiler_falls_back_to_the_vm_with_one_warning(monkeypatch):
    import toolbox.core.compiled as L

    monkeypatch.setattr(L, "_compiler", lambda: None)
    monkeypatch.setattr(L, "_WARNED", set())
    import casadi as ca

    x = ca.SX.sym("x")
    f = ca.Function("f_nocc", [x], [2 * x])
    with pytest.warns(L.CompilerWarning, match="no C compiler"):
        g = compile_function(f)
    assert g is f
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        compile_function(f)  # once only


@needs_cc
def test_generated_c_controller_reproduces_the_simulation(tmp_path):
    """Fig. 5(d), vpm+dob with the 20-step seek: the generated C controller, fed the recorded measurements,
    reproduces every controller signal of the simulation to 1e-12 over 10,000 samples."""
    sc = paper.scenario("fig5d")
    res = simulate(sc, "vpm+dob")
    gen = codegen.generate(sc, tmp_path / "c", "vpm+dob")
    codegen.replay_inputs(res, gen).astype("<f8").tofile(tmp_path / "in.bin")
    exe = codegen.compile_harness(gen)
    p = subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin"), "3"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "ns per step" in p.stdout
    out = np.fromfile(tmp_path / "out.bin").reshape(-1, len(gen.outputs))
    assert out.shape[0] == sc.N
    for i, name in enumerate(gen.outputs):
        ref = res.signals[name]
        assert np.max(np.abs(out[:, i] - ref)) <= COMPILED_TOL * max(1.0, np.max(np.abs(ref))), name


def test_codegen_cli_and_refusals(tmp_path):
    p = subprocess.run([sys.executable, "-m", "toolbox", "codegen", "fig5b", "--out", str(tmp_path / "g")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "g" / "vpmff_controller.h").read_text().count("VPMFF_IN_Y_MEAS") >= 1
    p = subprocess.run([sys.executable, "-m", "toolbox", "codegen", "fig5b", "--out", str(tmp_path / "o"),
                        "--method", "oracle"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "oracle references, which read the true theta" in p.stderr


@needs_cc
def test_generated_c_controller_with_the_multi_parameter_vpm(tmp_path):
    """mvpm+dob on Fig. 5(e) (issue 10 item 4): the in-loop active-set QP, the projection of Q[theta] and
    the time-varying inverses as C reproduce the simulation's controller signals to 1e-12."""
    sc = paper.scenario("fig5e").with_values({"mvpm": {"bounds": [[0.5, 1.6], [0.3, 1.6]]}})
    res = simulate(sc, "mvpm+dob")
    gen = codegen.generate(sc, tmp_path / "c", "mvpm+dob")
    assert "theta_hat_beta0" in gen.outputs and "mvpm_at_bound" in gen.outputs
    codegen.replay_inputs(res, gen).astype("<f8").tofile(tmp_path / "in.bin")
    exe = codegen.compile_harness(gen)
    p = subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin"), "1"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = np.fromfile(tmp_path / "out.bin").reshape(-1, len(gen.outputs))
    for i, name in enumerate(gen.outputs):
        ref = res.signals[name]
        assert np.max(np.abs(out[:, i] - ref)) <= COMPILED_TOL * max(1.0, np.max(np.abs(ref))), name


@needs_cc
def test_compiled_is_the_default_and_a_failing_compiler_falls_back_to_the_vm_once(monkeypatch):
    """Issue 17: with a C compiler the loop compiles by default (VPMFF_COMPILED=0 turns it off); a compiler that
    fails gives one CompilerWarning and the VM's numbers."""
    import warnings

    import toolbox.core.compiled as C
    import toolbox.core.loop as L
    from toolbox import config

    assert config.compiled_default()
    monkeypatch.setenv("VPMFF_COMPILED", "0")
    assert not config.compiled_default()
    monkeypatch.delenv("VPMFF_COMPILED")
    sc = paper.scenario("fig5b").with_values({"duration": 1.0})
    vm = simulate(sc, "vpm+dob", compiled=False)
    L.clear_cache()
    monkeypatch.setattr(C, "_WARNED", set())
    monkeypatch.setenv("CC", "false")   # a "compiler" that always fails
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = simulate(sc, "vpm+dob")
        simulate(sc.with_values({"controller.kp": 30.0}), "vpm+dob")
    msgs = [w for w in caught if issubclass(w.category, L.CompilerWarning)]
    assert len(msgs) == 1 and "failed" in str(msgs[0].message)
    np.testing.assert_array_equal(a.e, vm.e)
    L.clear_cache()


@needs_cc
def test_a_foreign_library_under_a_loop_name_is_compiled_again(tmp_path):
    """A library in the cache that is cut or of another layout (no such symbol) is replaced, not loaded: a fresh
    process finds garbage under the structure's name, compiles it again and gives the VM's numbers."""
    import os

    code = ("import sys, numpy as np, toolbox; sc = toolbox.paper.scenario('fig5b').with_values({'duration': 1.0}); "
            "np.save(sys.argv[1], toolbox.simulate(sc, 'vpm+dob', compiled=True).e)")
    env = {**os.environ}
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "a.npy")], check=True, env=env)
    (lib,) = (tmp_path / "cache").glob("loop_*.so")
    lib.unlink()
    lib.write_bytes(b"not a library")   # a new file: the name, not the inode, another process loaded
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "b.npy")], check=True, env=env)
    sc = paper.scenario("fig5b").with_values({"duration": 1.0})
    np.testing.assert_array_equal(np.load(tmp_path / "b.npy"), simulate(sc, "vpm+dob", compiled=False).e)
    assert lib.read_bytes()[:4] == b"\x7fELF"


def test_ci_fails_instead_of_skipping_without_a_compiler(tmp_path):
    """With CI=true and no compiler on the PATH the compiled-loop tests fail; without CI they skip."""
    node = "tests/test_codegen.py::test_compiled_loop_is_cached_on_disk"
    root = Path(__file__).resolve().parent.parent
    base = {k: v for k, v in os.environ.items() if k not in ("CC", "CI")}
    base.update({"PATH": str(tmp_path), "VPMFF_CACHE_DIR": str(tmp_path / "cache")})
    ci = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", node],
                        cwd=root, env={**base, "CI": "true"}, capture_output=True, text=True)
    assert ci.returncode != 0 and "CI=true and no C compiler" in ci.stdout
    local = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", node],
                           cwd=root, env=base, capture_output=True, text=True)
    assert local.returncode == 0 and "1 skipped" in local.stdout
