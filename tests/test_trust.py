"""Trust boundaries (issue 26, parts 1, 2 and 5; docs/trust.md): a data file received from someone else imports
no code and reads no file outside its folder unless the user trusts it, and what a run would need is checked
before any of it is allocated."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w

import toolbox
from toolbox import Scenario, cli, paper, simulate
from toolbox.errors import RunTooLargeError, ScenarioError, TableFileError, UntrustedImportError, UntrustedPathError

ROOT = Path(__file__).resolve().parent.parent
#: Seconds within which a run too big for the memory bound is refused (the issue: "within seconds"); measured
#: 1-8 s here, most of it computing the signals the scenario asks for.
REFUSE_SECONDS = 30.0

EVIL = textwrap.dedent("""
    from pathlib import Path
    Path(__file__).with_name("MARKER").write_text("imported")   # the side effect a data file must not cause

    def axis(x, u, p, d):
        return [x[1], u - p["damping"] * x[1]]
""")


def _ode_scenario(ode: str = "evilmod:axis") -> dict:
    d = paper.scenario_dict("fig5b")
    d.update(duration=0.4, name="evil")
    d["method"] = {"feedforward": "none"}
    d["plant"] = {"kind": "ode", "num": [1e-5, 0.9e-5], "den": [1.0, -1.992, 0.992],
                  "params": {"ode": ode, "states": 2, "parameters": {"damping": 0.5}}}
    return d


@pytest.fixture
def shared(tmp_path):
    """A folder as received: a scenario naming ``evilmod:axis``, evilmod.py beside it, and a sweep over it."""
    (tmp_path / "evilmod.py").write_text(EVIL)
    (tmp_path / "scenario.toml").write_text(tomli_w.dumps(_ode_scenario()))
    (tmp_path / "sweep.toml").write_text(tomli_w.dumps({"base": "scenario.toml", "methods": ["none"],
                                                        "axes": {"plant.params.parameters.damping": [0.5, 1.0]}}))
    return tmp_path


def _cli(args, cwd, env=None):
    full = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    full.pop("VPMFF_ALLOW_IMPORTS", None)
    return subprocess.run([sys.executable, "-m", "toolbox", *args], cwd=cwd, capture_output=True, text=True,
                          env=full, timeout=300)


def test_a_shared_folder_with_a_module_runs_none_of_it(shared):
    """run, show and sweep from the folder (where ``import evilmod`` would succeed): the marker never appears;
    run and sweep stop with one error line that says how to trust the module, show prints the scenario and a note."""
    p = _cli(["run", "scenario.toml", "--out", "o", "--no-plot"], shared)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert "--allow-import evilmod" in p.stderr and p.stderr.count("\n") == 1
    p = _cli(["show", "scenario.toml"], shared)
    assert p.returncode == 0, p.stderr
    assert 'ode = "evilmod:axis"' in p.stdout and "not trusted and was not imported" in p.stderr
    p = _cli(["sweep", "sweep.toml", "--out", "s", "--workers", "1"], shared)
    assert p.returncode == 2 and "--allow-import evilmod" in p.stderr, p.stderr
    assert not (shared / "s" / "results.csv").exists()
    assert not (shared / "MARKER").exists()
    # trusted on purpose, it runs (the rule is about data, not the import path: sys.path is the user's)
    p = _cli(["--allow-import", "evilmod", "run", "scenario.toml", "--out", "o", "--no-plot"], shared)
    assert p.returncode == 0, p.stderr
    assert (shared / "MARKER").exists()


def test_the_environment_and_config_trust_a_module_and_workers_inherit_it(shared):
    p = _cli(["sweep", "sweep.toml", "--out", "s", "--workers", "2"], shared, {"VPMFF_ALLOW_IMPORTS": ""})
    assert p.returncode == 2
    p = subprocess.run([sys.executable, "-m", "toolbox", "sweep", "sweep.toml", "--out", "s", "--workers", "2"],
                       cwd=shared, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(ROOT), "VPMFF_ALLOW_IMPORTS": "evilmod"})
    assert p.returncode == 0, p.stderr
    rows = toolbox.read_sweep(shared / "s")
    assert len(rows) == 2 and set(rows["status"]) == {"ok"}


def test_validation_imports_nothing_and_checks_the_shape(tmp_path):
    """``this:s`` (whose module prints on import) is refused without an import; the shape is checked first."""
    sys.modules.pop("this", None)
    sc = Scenario.from_dict(_ode_scenario("this:s"))   # validation: the shape only
    assert "this" not in sys.modules
    with pytest.raises(UntrustedImportError, match=r"'this:s': .*module 'this', which is not trusted"):
        simulate(sc)
    assert "this" not in sys.modules
    assert toolbox.core.trust.untrusted(sc) == [("plant.params.ode", "this:s")]
    with toolbox.config.use(allow_imports=["this"]):
        assert toolbox.core.trust.untrusted(sc) == []
        assert toolbox.core.trust.is_trusted("this") and not toolbox.core.trust.is_trusted("thistle")


def test_a_function_passed_in_python_is_trusted(tmp_path):
    from . import ode_example

    d = paper.scenario_dict("emps") if "emps" in paper.SCENARIOS else toolbox.machines.scenario("emps").to_dict()
    d["duration"] = 0.2
    d["plant"]["params"] = {"ode": ode_example.axis, "states": 2,
                            "parameters": {k: toolbox.machines.EMPS[k] for k in ("mass", "gain", "viscous",
                                                                                 "coulomb", "offset")}}
    sc = Scenario.from_dict(d)
    assert toolbox.core.trust.is_trusted("tests.ode_example")   # the caller held the function
    assert np.all(np.isfinite(simulate(sc, "fixed").e))


def _table_scenario(folder: Path, file: str) -> Path:
    d = paper.scenario_dict("fig5b")
    d.update(duration=1.0, name="tab")
    d["plant"]["theta"] = {"kind": "table", "file": file}
    f = folder / "tab.toml"
    f.write_text(tomli_w.dumps(d))
    return f


def _theta_file(path: Path, n: int = 250) -> None:
    path.write_text("theta\n" + "\n".join(str(1.0 + 0.001 * k) for k in range(n)) + "\n")


@pytest.mark.parametrize("how", ["parent", "absolute", "symlink"])
def test_a_file_outside_the_data_files_folder_is_refused(tmp_path, how, capsys):
    inner = tmp_path / "inner"
    inner.mkdir()
    _theta_file(tmp_path / "secret.csv")
    if how == "parent":
        name = "../secret.csv"
    elif how == "absolute":
        name = str(tmp_path / "secret.csv")
    else:
        (inner / "link.csv").symlink_to(tmp_path / "secret.csv")
        name = "link.csv"
    f = _table_scenario(inner, name)
    with pytest.raises(UntrustedPathError, match=r"plant.theta.file = .*lies outside the data file's folder"):
        Scenario.from_toml(f)
    assert cli.main(["run", str(f), "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "--allow-files" in err and "1.001" not in err and not (tmp_path / "o").exists()
    with toolbox.config.use(allowed_dirs=[tmp_path]):
        assert Scenario.from_toml(f).theta()[1] == pytest.approx(1.001)
    assert cli.main(["--allow-files", str(tmp_path), "show", str(f)]) == 0


def test_sweep_and_design_files_name_scenarios_inside_their_folder(tmp_path, capsys):
    from toolbox.design import run_spec
    from toolbox.run.sweep import load_sweep

    inner = tmp_path / "inner"
    inner.mkdir()
    (tmp_path / "base.toml").write_text(tomli_w.dumps({**paper.scenario_dict("fig5b"), "duration": 1.0}))
    (inner / "sweep.toml").write_text(tomli_w.dumps({"base": "../base.toml", "methods": ["fixed"],
                                                     "axes": {"plant.theta.amplitude": [0.1]}}))
    with pytest.raises(UntrustedPathError, match=r"sweep.base = '../base.toml'"):
        load_sweep(inner / "sweep.toml")
    with pytest.raises(UntrustedPathError, match=r"design.train\[0\] = '../base.toml'"):
        run_spec({"method": "fixed", "train": ["../base.toml"], "parameters": ["kd"], "box": {"kd": [5.0, 20.0]}},
                 inner)
    with toolbox.config.use(allowed_dirs=[tmp_path]):
        assert load_sweep(inner / "sweep.toml").base["duration"] == 1.0


def test_outputs_record_files_by_relative_path_and_content(tmp_path):
    """The scenario hash covers the files' content, not where the checkout lives: the same folder copied elsewhere
    hashes the same; one changed byte of a table changes it."""
    from toolbox.run.output import scenario_hash, write_run

    a = tmp_path / "a"
    a.mkdir()
    _theta_file(a / "theta.csv")
    f = _table_scenario(a, "theta.csv")
    shutil.copytree(a, tmp_path / "b")
    sa, sb = Scenario.from_toml(f), Scenario.from_toml(tmp_path / "b" / "tab.toml")
    assert scenario_hash(sa) == scenario_hash(sb)
    paths = write_run(tmp_path / "out", {"fixed": simulate(sa, "fixed")}, plot=False)
    text = paths["scenario"].read_text()
    digest = hashlib.sha256((a / "theta.csv").read_bytes()).hexdigest()
    assert f'file = "theta.csv"\nsha256 = "{digest}"' in text and str(tmp_path) not in text
    (tmp_path / "b" / "theta.csv").write_text((a / "theta.csv").read_text().replace("1.001", "1.002"))
    assert scenario_hash(Scenario.from_toml(tmp_path / "b" / "tab.toml")) != scenario_hash(sa)


def test_a_parse_error_quotes_a_short_escaped_fragment(tmp_path):
    secret = "password = hunter2-" + "x" * 200
    f = tmp_path / "bad.toml"
    f.write_text("Ts = 0.004\n" + secret.replace("= ", "== ") + "\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: malformed TOML: .*line 2, column") as info:
        Scenario.from_toml(f)
    assert "x" * 30 not in str(info.value) and len(str(info.value)) < 300
    f.write_bytes(b"Ts = 0.004\nname = \"\xff\xfe\"\n")
    with pytest.raises(ScenarioError, match=r"not UTF-8 at line 2, column 9"):
        Scenario.from_toml(f)
    f.write_bytes(b"#" * (toolbox.scenario.MAX_TOML_BYTES + 1))
    with pytest.raises(ScenarioError, match=r"expected at most 1048576"):
        Scenario.from_toml(f)


# ---------------------------------------------------------------------------- bounds before work
def test_a_huge_run_is_refused_within_seconds_with_the_estimate():
    """N = 10^8 is admitted by MAX_SAMPLES and refused by the memory rule before its buffers exist."""
    t0 = time.perf_counter()
    sc = paper.scenario("fig5b").with_values({"duration": 400_000.0})
    expected = r"needs about 78.\d GiB \(N = 100000000 samples x 105 float64.*max_memory_mb'\] is 8192 MiB"
    with toolbox.config.use(max_memory_mb=8192), pytest.raises(RunTooLargeError, match=expected):
        simulate(sc, "vpm+dob")
    assert time.perf_counter() - t0 < REFUSE_SECONDS


def test_max_samples_is_refused_with_exact_integers():
    with pytest.raises(ScenarioError, match=r"is 100000001 samples; expected at most MAX_SAMPLES = 100000000 a run"):
        paper.scenario("fig5b").with_values({"duration": 400_000.004})


def test_a_huge_table_is_refused_by_the_memory_rule_before_it_is_read(tmp_path, monkeypatch):
    """A 6.4 GB table for N = 10^8 passes the size rule (64 bytes a row); with 1 GiB allowed its 800 MB of values
    and the scenario's other signals do not fit, and it is refused at once (a sparse file: nothing is read)."""
    d = paper.scenario_dict("fig5b")
    d["duration"] = 400_000.0
    d["plant"]["theta"] = {"kind": "table", "file": "theta.csv"}
    with open(tmp_path / "theta.csv", "wb") as fh:
        fh.truncate(64 * 10 ** 8)
    t0 = time.perf_counter()
    monkeypatch.setenv("VPMFF_MAX_MEMORY_MB", "1024")
    expected = r"needs about 2.98 GiB \(4 signals of N = 100000000 samples\); the bound VPMFF_MAX_MEMORY_MB.* 1024"
    with pytest.raises(RunTooLargeError, match=expected):
        Scenario.from_dict(d, base_dir=tmp_path)
    monkeypatch.setenv("VPMFF_MAX_MEMORY_MB", "512")
    with pytest.raises(RunTooLargeError, match=r"table file theta.csv needs about 763 MiB \(100000000 rows"):
        toolbox.core.signals.read_table(tmp_path / "theta.csv", "plant.theta", 10 ** 8)
    monkeypatch.setenv("VPMFF_MAX_MEMORY_MB", "1024")   # fits now: the zeros are one line, refused unread
    with pytest.raises(TableFileError, match=r"line 1, column 1: a line longer than 4096 bytes"):
        toolbox.core.signals.read_table(tmp_path / "theta.csv", "plant.theta", 10 ** 8)
    assert time.perf_counter() - t0 < REFUSE_SECONDS


def test_a_bad_memory_bound_is_refused_by_name(monkeypatch, capsys):
    monkeypatch.setenv("VPMFF_MAX_MEMORY_MB", "")   # restored after the test (the CLI sets it for its workers)
    assert cli.main(["--max-memory", "lots", "run", "fig5b"]) == 2
    assert capsys.readouterr().err == ("error: --max-memory = 'lots': expected a number of MiB > 0\n")
    monkeypatch.setenv("VPMFF_MAX_MEMORY_MB", "-5")
    with pytest.raises(ScenarioError, match=r"MAX_MEMORY_MB \(or --max-memory\) = '-5': expected a number of MiB > 0"):
        simulate("fig5b", "fixed")


def test_a_recorded_table_hash_that_does_not_match_is_refused(tmp_path):
    _theta_file(tmp_path / "theta.csv")
    d = paper.scenario_dict("fig5b")
    d.update(duration=1.0)
    d["plant"]["theta"] = {"kind": "table", "file": "theta.csv", "sha256": "0" * 64}
    with pytest.raises(TableFileError, match=r"has SHA-256 [0-9a-f]{64}; the scenario records 0{64}"):
        Scenario.from_dict(d, base_dir=tmp_path)
    d["plant"]["theta"]["sha256"] = "not-a-hash"
    with pytest.raises(ScenarioError, match=r"plant.theta.sha256 = 'not-a-hash': expected 64 lowercase hex"):
        Scenario.from_dict(d, base_dir=tmp_path)


def test_dask_workers_get_the_trusted_modules_with_each_task(tmp_path, monkeypatch):
    """A module trusted in Python (config.use) is trusted on Dask workers, which start without it: the sweep hands
    the trust settings to every task, as it hands the plugins."""
    from dask.distributed import LocalCluster

    from toolbox.run.sweep import Sweep, read_results, run_sweep

    (tmp_path / "trusted_ode.py").write_text(EVIL.replace('Path(__file__).with_name("MARKER").write_text("imported")',
                                                          "pass"))
    monkeypatch.syspath_prepend(str(tmp_path))   # the workers get the path; the trust must come with the task
    (tmp_path / "scenario.toml").write_text(tomli_w.dumps(_ode_scenario("trusted_ode:axis")))
    spec = {"base": "scenario.toml", "methods": ["none"], "axes": {"plant.params.parameters.damping": [0.5, 1.0]}}
    with toolbox.config.use(allow_imports=["trusted_ode"]):
        sw = Sweep.from_dict(spec, tmp_path)
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster:
            run_sweep(sw, tmp_path / "dask", dask=cluster.scheduler_address, progress=False)
    rows = read_results(tmp_path / "dask")
    assert [r["status"] for r in rows] == ["ok", "ok"], rows
