"""The command line, run as a user would run it (a subprocess: exit status, stdout, stderr)."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolbox.core.metrics import METRIC_KEYS, THETA_METRIC_KEYS

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "toolbox", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_run_writes_metrics_timeseries_figure_and_config(tmp_path):
    out = tmp_path / "fig5b"
    p = _cli("run", "fig5b", "--methods", "none,fixed", "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "fig5b"
    assert list(m["methods"]) == ["none", "fixed"]
    for meth in m["methods"].values():  # fig5b estimates theta (seek, observing): identification metrics too
        assert set(meth) == set(METRIC_KEYS) | set(THETA_METRIC_KEYS) | {"warnings"}
        assert meth["warnings"] == []   # the paper's case: no warning for none or fixed
    assert m["methods"]["fixed"]["rms_e"] < m["methods"]["none"]["rms_e"]
    with open(out / "timeseries.csv") as fh:
        rows = csv.reader(fh)
        header = next(rows)
        n = sum(1 for _ in rows)
    assert header[:3] == ["t", "r", "theta_true"]
    assert header[3:] == [f"{meth}/{s}" for meth in ("none", "fixed") for s in ("y", "e", "u", "u_ff", "theta_hat")]
    assert n == 10000
    assert (out / "errors.png").stat().st_size > 10_000
    man = json.loads((out / "manifest.json").read_text())
    assert man["scenarios"][0]["name"] == "fig5b" and man["scenarios"][0]["hash"] and man["packages"]["casadi"]
    # the resolved scenario reproduces the run
    p2 = _cli("run", str(out / "scenario.toml"), "--methods", "fixed", "--out", str(tmp_path / "again"),
              "--no-plot")
    assert p2.returncode == 0, p2.stderr
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    assert again["methods"]["fixed"] == m["methods"]["fixed"]


def test_estimator_option(tmp_path):
    p = _cli("run", "fig4c", "--methods", "none", "--estimator", "closed_form", "--out", str(tmp_path / "o"),
             "--no-plot")
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())["methods"]["none"]
    # rule (42), 1 + 0.4 sin t, is below 0.8 a third of each period: 31.41 % of the 40 s, where the closed form
    # sits at the bound (measured 0.3141; was 0.3 < f < 0.5)
    assert m["at_bound_fraction"] == pytest.approx(0.314, rel=0.01)
    p = _cli("run", "fig4c", "--estimator", "magic")
    assert p.returncode == 2 and "estimator 'magic'" in p.stderr


def test_run_uses_scenario_method_by_default(tmp_path):
    p = _cli("run", "fig5c_caption", "--out", str(tmp_path / "o"), "--no-plot")
    assert p.returncode == 0, p.stderr
    assert list(json.loads((tmp_path / "o" / "metrics.json").read_text())["methods"]) == ["vpm+dob"]


def test_list_and_show():
    p = _cli("list")
    assert p.returncode == 0
    assert "fig5c_caption" in p.stdout and "baselines" in p.stdout
    p = _cli("show", "fig5e")
    assert p.returncode == 0 and "[plant.switch]" in p.stdout


@pytest.mark.parametrize("args, pattern", [
    (("run", "fig9"), "unknown scenario 'fig9'"),
    (("run", "fig5b", "--methods", "fixed,magic"), "unknown feedforward 'magic'"),
    (("run", "fig5b", "--methods", "mvpm:zpetc+dob"), "takes no approximate inverse"),
    (("run", "fig5b", "--methods", "fixed,fixed"), "given twice"),
    (("run", "nope.toml"), "'nope.toml' is neither a built-in name"),
    (("study", "nope"), "unknown study 'nope'"),
])
def test_bad_input_gives_one_error_line_and_status_2(args, pattern, tmp_path):
    p = _cli(*args, cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and pattern in lines[0], p.stderr
    assert "Traceback" not in p.stderr


def test_bad_toml_files_from_the_cli(tmp_path):
    (tmp_path / "bad.toml").write_text("Ts = 0.004\nduration = -3\n")
    p = _cli("run", "bad.toml", cwd=tmp_path)
    assert p.returncode == 2 and p.stderr.startswith("error: ") and "Traceback" not in p.stderr
    (tmp_path / "broken.toml").write_text("[plant\n")
    p = _cli("run", "broken.toml", cwd=tmp_path)
    assert p.returncode == 2 and "malformed TOML" in p.stderr


def test_console_script_is_declared():
    import tomllib
    from pathlib import Path

    py = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text())
    assert py["project"]["scripts"]["vpmff"] == "toolbox.cli:main"


def test_version_names_the_toolbox_casadi_and_python_control():
    import casadi
    import control

    p = _cli("--version")
    assert p.returncode == 0, p.stderr
    first, second = p.stdout.splitlines()[:2]
    assert re.fullmatch(r"vpmff-toolbox \S+", first)
    assert second == f"casadi {casadi.__version__}, python-control {control.__version__}"


def test_metrics_json_is_strict_json_on_a_run_shorter_than_one_second(tmp_path):
    """A 0.5 s run has no sample after 1 s: its *_after_1s metrics are null, not a bare NaN that a strict parser
    (JavaScript's JSON.parse) rejects."""
    import tomli_w

    from toolbox import paper

    (tmp_path / "short.toml").write_text(tomli_w.dumps(paper.scenario("fig5b").with_values({"duration": 0.5})
                                                       .to_dict()))
    p = _cli("run", str(tmp_path / "short.toml"), "--methods", "none,vpm+dob", "--out", str(tmp_path / "o"),
             "--no-plot")
    assert p.returncode == 0, p.stderr

    def reject(name):
        raise ValueError(f"not strict JSON: {name}")

    for name in ("metrics.json", "manifest.json"):
        data = json.loads((tmp_path / "o" / name).read_text(), parse_constant=reject)
    m = json.loads((tmp_path / "o" / "metrics.json").read_text(), parse_constant=reject)["methods"]
    assert m["none"]["rms_e_after_1s"] is None and m["none"]["rms_e"] > 0
    assert data["scenarios"][0]["name"] == "fig5b"


def test_list_names_every_registered_kind():
    """`list` has a section per kind: scenarios (the machines' too), feedforwards, estimators, plants,
    controllers, inverses, ILC laws, identification modes, studies, sweeps; one line each with its doc."""
    # the registry of a fresh process, as `list` sees it (this one may hold kinds that earlier tests registered)
    code = ("import json, toolbox; from toolbox.core import registry as r; from toolbox.scenario import "
            "builtin_scenario_names as s; from toolbox.parts.estimators import IDENTIFICATIONS as i; "
            "from toolbox.parts.feedforward import INVERSES as v; from toolbox.parts.ilc import ILC_LAWS as l; "
            "print(json.dumps([s(), r.feedforward_names(), r.estimator_names(), r.plant_names(), "
            "r.controller_names(), v, l, i]))")
    expected = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                         check=True).stdout)
    p = _cli("list")
    assert p.returncode == 0, p.stderr
    lines = {ln.split()[0] for ln in p.stdout.splitlines() if ln.startswith("  ") and len(ln.split()) > 1}
    for names in expected:
        assert names and set(names) <= lines, set(names) - lines
    assert {"emps", "emps_payload", "robustness"} <= lines
    for heading in ("inverses", "ILC laws", "identification modes", "studies", "sweeps"):
        assert heading in p.stdout


def test_run_help_gives_the_method_grammar_with_examples_that_parse():
    from toolbox.assembly.methods import parse_methods

    p = _cli("run", "--help")
    assert p.returncode == 0, p.stderr
    assert "FF[:INVERSE][+dob][+ilc[:LAW]]" in p.stdout and "norm_optimal" in p.stdout and "zpetc" in p.stdout
    examples = re.findall(r"^  python -m toolbox run \S+ --methods (\S+)", p.stdout, flags=re.M)
    assert len(examples) >= 3
    for text in examples:
        assert parse_methods(text)   # each example is a method list the CLI accepts


def test_every_json_file_the_toolbox_writes_is_strict():
    """Strict JSON everywhere (issue 32, item 5): every ``json.dump``/``json.dumps`` whose text goes to a file
    (inside ``write_text``, ``write``, ``replace_file``, or ``json.dump`` itself) passes ``allow_nan=False``, as
    ``toolbox.core.jsonio.dumps`` does; the rest (hash keys, in-memory comparisons) write no file."""
    import ast

    writers = {"write_text", "write", "replace_file", "write_bytes"}
    bad = []
    for path in sorted((ROOT / "toolbox").rglob("*.py")):
        tree = ast.parse(path.read_text())

        def visit(node, inside_write):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
                is_json = (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "json"
                           and f.attr in ("dump", "dumps"))
                if is_json and (inside_write or f.attr == "dump"):
                    strict = any(k.arg == "allow_nan" and isinstance(k.value, ast.Constant) and k.value.value is False
                                 for k in node.keywords)
                    if not strict:
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno}")
                inside_write = inside_write or name in writers
            for child in ast.iter_child_nodes(node):
                visit(child, inside_write)

        visit(tree, False)
    assert not bad, "JSON written without allow_nan=False (use toolbox.core.jsonio.dumps): " + ", ".join(bad)


def test_jsonio_writes_null_for_nan_and_infinity():
    from toolbox.core import jsonio

    text = jsonio.dumps({"a": float("nan"), "b": [1.0, float("inf")], "c": np.float64("-inf"), "d": np.array([2.0,
                                                                                                              np.nan])})
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": None, "d": [2.0, None]}
