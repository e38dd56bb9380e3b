"""The table of bad inputs (issue: reliability): each row is an input, the toolbox exception class it must
raise (toolbox.errors, each subclassing the builtin it refines) and a regex the message must match.
Rows that are files also go through the CLI: one line ``error: ...`` on stderr, exit status 2."""

from __future__ import annotations

import copy
import math
import re

import control
import numpy as np
import pytest
import tomli_w

from toolbox import Scenario, cli, paper, simulate, validate
from toolbox.core.filters import FilterSpec
from toolbox.core.systems import as_tf
from toolbox.errors import (
    ImproperModelError,
    MethodError,
    ModelError,
    SamplingTimeError,
    ScenarioError,
    ScenarioFileNotFoundError,
    ScenarioKeyError,
    ScenarioTypeError,
    TableFileError,
    ToolboxError,
    UnstableModelError,
)
from toolbox.parts.dob import DisturbanceObserver
from toolbox.parts.estimators import Bounds


def _sc(**dotted):
    """The fig5b scenario dict with dotted keys set (a value of None deletes the key)."""
    d = paper.scenario_dict("fig5b")
    for key, val in dotted.items():
        node = d
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        if val is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = val
    return d


SCENARIO_ROWS = [  # (id, scenario dict, exception, regex); also written to a TOML file and run by the CLI
    ("non-causal plant", _sc(**{"plant.num": [1.0, 2.0, 3.0, 4.0]}), ImproperModelError, r"plant: improper \(non-causal\)"),
    ("improper controller", _sc(controller={"kind": "tf", "num": [1, 2, 3], "den": [1, 0.5]}), ImproperModelError,
     r"controller: improper"),
    ("nan in plant", _sc(**{"plant.num": [math.nan, 1.0]}), ScenarioTypeError, r"plant.num\[0\]: expected a finite number"),
    ("inf in plant", _sc(**{"plant.den": [1.0, math.inf, 0.99]}), ScenarioTypeError, r"plant.den\[1\]: expected a finite"),
    ("Ts zero", _sc(Ts=0.0), ScenarioTypeError, r"Ts = 0.0: expected a number > 0"),
    ("Ts negative", _sc(Ts=-0.004), ScenarioTypeError, r"Ts = -0.004"),
    ("bounds inverted", _sc(**{"method.bounds": [1.4, 0.8]}), ScenarioError, r"lower 1.4 must be < upper 0.8"),
    ("bounds equal", _sc(**{"method.bounds": [1.0, 1.0]}), ScenarioError, r"lower 1.0 must be < upper 1.0"),
    ("bounds zero", _sc(**{"method.bounds": [0.0, 1.4]}), ScenarioError, r"lower 0.0 must be > 0"),
    ("bounds negative", _sc(**{"method.bounds": [-1.0, 1.4]}), ScenarioError, r"lower -1.0 must be > 0"),
    ("bounds wrong shape", _sc(**{"method.bounds": [0.8]}), ScenarioTypeError, r"method.bounds: expected \[lo, hi\]"),
    ("Q without unit DC gain", _sc(**{"method.q_filter": {"num": [0.3], "den": [1.0, -0.5]}}), ModelError,
     r"method.q_filter: DC gain Q\(1\) = 0.6"),
    ("Q_d without unit DC gain", _sc(**{"method.q_d_filter": {"num": [2.0], "den": [1.0]}}), ModelError,
     r"method.q_d_filter: DC gain Q\(1\) = 2"),
    ("Q_d unstable", _sc(**{"method.q_d_filter": {"num": [-0.5], "den": [1.0, -1.5]}}), ModelError,
     r"method.q_d_filter: unstable model"),
    ("Q unstable", _sc(**{"method.q_filter": {"num": [-0.5], "den": [1.0, -1.5]}}), UnstableModelError,
     r"method.q_filter: unstable model, poles 1.5"),
    ("Q on the unit circle", _sc(**{"method.q_filter": {"num": [0.0, 1.0], "den": [1.0, -1.0]}}), ModelError,
     r"poles on the unit circle|DC gain"),
    ("unstable plant", _sc(**{"plant.den": [1.0, -2.5, 1.2]}), UnstableModelError, r"allow_unstable = true"),
    # a double integrator (a motion axis) is accepted (test_a_double_integrator_is_accepted); three are not
    ("triple integrator", _sc(**{"plant.den": [1.0, -3.0, 3.0, -1.0]}), UnstableModelError,
     r"poles 1, 1, 1 \(3 poles at z = 1, more than the 2 of a double integrator\)"),
    ("repeated pole at z = -1", _sc(**{"plant.den": [1.0, 2.0, 1.0]}), UnstableModelError,
     r"repeated on the unit circle away from z = 1"),
    ("unknown top key", _sc(colour="red"), ScenarioKeyError, r"scenario: unknown key 'colour'"),
    ("unknown plant key", _sc(**{"plant.gain": 2.0}), ScenarioKeyError, r"plant: unknown key 'gain'"),
    ("unknown theta setting", _sc(**{"plant.theta.amplitdue": 0.1}), ScenarioKeyError, r"unknown key 'amplitdue'"),
    ("unknown estimator key", _sc(estimator={"seek": {"steps": 3}}), ScenarioKeyError, r"estimator.seek: unknown key 'steps'"),
    ("wrong type kp", _sc(**{"controller.kp": "four"}), ScenarioTypeError, r"controller.kp: expected a number, got 'four'"),
    ("wrong type theta", _sc(**{"plant.theta.omega": [1.0]}), ScenarioTypeError, r"plant.theta.omega: expected a number"),
    ("bool as number", _sc(duration=True), ScenarioTypeError, r"duration: expected a number, got True"),
    ("missing reference", _sc(reference=None), ScenarioKeyError, r"missing required key 'reference'"),
    ("missing theta setting", _sc(**{"plant.theta.offset": None}), ScenarioKeyError, r"missing required key 'offset'"),
    ("missing den", _sc(**{"plant.den": None}), ScenarioKeyError, r"plant: missing required key 'den'"),
    ("duration zero", _sc(duration=0.0), ScenarioTypeError, r"duration = 0.0: expected a number > 0"),
    ("duration negative", _sc(duration=-5.0), ScenarioTypeError, r"duration = -5.0"),
    ("duration off the grid", _sc(duration=1.0001), ScenarioError, r"not a whole number of samples"),
    ("N_max below 1", _sc(estimator={"seek": {"n_max": 0}}), ScenarioTypeError, r"estimator.seek.n_max = 0"),
    ("negative noise sigma", _sc(noise={"sigma": -1e-3}), ScenarioTypeError, r"noise.sigma = -0.001: expected a number >= 0"),
    ("unknown feedforward", _sc(**{"method.feedforward": "magic"}), ScenarioKeyError, r"method.feedforward = 'magic'"),
    ("unknown inverse", _sc(**{"method.inverse": "pseudo"}), ScenarioKeyError, r"method.inverse = 'pseudo'"),
    ("unknown estimator", _sc(**{"method.estimator": "kalman"}), ScenarioKeyError, r"method.estimator = 'kalman'"),
    ("zero radius above 1", _sc(**{"method.zero_radius": 1.5}), ScenarioTypeError, r"zero_radius = 1.5"),
    ("fir no taps", _sc(**{"method.fir": {"taps": 0}}), ScenarioTypeError, r"method.fir.taps = 0: expected an integer >= 1"),
    ("fir unknown key", _sc(**{"method.fir": {"tap": 10}}), ScenarioKeyError, r"method.fir: unknown key 'tap'"),
    ("theta reaches zero", _sc(**{"plant.theta": {"kind": "sine", "offset": 1.0, "amplitude": 1.5, "omega": 1.0}}),
     ScenarioError, r"plant.theta = -0.000759686 at t = 3.872 s \(sample 968\); expected theta > 0"),
    ("fir band past Nyquist", _sc(**{"method.fir": {"w_max": 1000.0}}), ScenarioTypeError,
     r"method.fir.w_max = 1000.0 rad/s: expected at most pi/Ts"),
    ("fir bad grid", _sc(**{"method.fir": {"grid": "octave"}}), ScenarioKeyError, r"method.fir.grid = 'octave'"),
    ("mvpm unknown parameter", _sc(mvpm={"parameters": ["a1"]}), ScenarioKeyError,
     r"mvpm.parameters: 'a1' is not a numerator coefficient .*\(the denominator is fixed\)"),
    ("mvpm bounds per parameter", _sc(mvpm={"bounds": [[0.5, 1.5]]}), ScenarioTypeError,
     r"mvpm.bounds: 1 pairs for 2 parameters"),
    ("mvpm leading bound not positive", _sc(mvpm={"bounds": [[-0.5, 1.5], [0.5, 1.5]]}), ScenarioTypeError,
     r"mvpm.bounds for beta0 = \[-0.5, 1.5\]: expected lo > 0"),
    ("mvpm zero radius 1", _sc(mvpm={"zero_radius": 1.0}), ScenarioTypeError, r"mvpm.zero_radius = 1.0: expected a number in \(0, 1\)"),
    ("mvpm window 0", _sc(mvpm={"window": 0}), ScenarioTypeError, r"mvpm.window = 0: expected an integer >= 1"),
    ("mvpm unknown basis", _sc(mvpm={"basis": "chebyshev"}), ScenarioKeyError, r"mvpm.basis = 'chebyshev'"),
    ("switch form unknown", _sc(**{"plant.switch": {"at": 1.0, "num": [0.85e-5, 0.4e-5], "den": [1.0, -1.992, 0.992],
                                                    "form": "magic"}}), ScenarioKeyError, r"plant.switch.form = 'magic'"),
    ("output-map switch with another denominator",
     _sc(**{"plant.switch": {"at": 1.0, "num": [0.85e-5, 0.4e-5], "den": [1.0, -1.9, 0.95], "form": "output_map"}}),
     ModelError, r"form = 'output_map' changes only the numerator"),
    ("unstable nominal loop", _sc(**{"controller.kp": -10.0}), UnstableModelError, r"nominal closed loop .* unstable"),
    ("switch order", _sc(**{"plant.switch": {"at": 1.0, "num": [1e-5], "den": [1.0, 0.1, 0.1, 0.1]}}), ModelError,
     r"P' has denominator degree 3"),
    ("missing table file", _sc(**{"plant.theta": {"kind": "table", "file": "nonexistent/theta.csv"}}),
     ScenarioFileNotFoundError, r"table file '.*/nonexistent/theta.csv' not found"),
    ("actuator limit negative", _sc(actuator={"limit": -3.0}), ScenarioTypeError, r"actuator.limit = -3.0"),
    ("ilc unknown law", _sc(ilc={"law": "magic"}), ScenarioKeyError, r"ilc.law = 'magic'"),
    ("bf unknown term", _sc(bf={"terms": ["acc", "position"]}), ScenarioKeyError, r"bf.terms: unknown term 'position'"),
    ("bf theta per term", _sc(bf={"terms": ["acc", "vel"], "theta": [1.0]}), ScenarioTypeError,
     r"bf.theta has 1 values for 2 terms"),
    ("bf unknown adapt", _sc(bf={"adapt": "lms"}), ScenarioKeyError, r"bf.adapt = 'lms'"),
    ("bf forgetting above 1", _sc(bf={"adapt": "rls", "forgetting": 1.5}), ScenarioTypeError,
     r"bf.forgetting = 1.5: expected a number in \(0, 1\]"),
    ("bf p0 zero", _sc(bf={"adapt": "rls", "p0": 0.0}), ScenarioTypeError, r"bf.p0 = 0.0: expected a number > 0"),
    ("ilc weight_dtheta negative", _sc(ilc={"weight_dtheta": -1.0}), ScenarioTypeError, r"ilc.weight_dtheta = -1.0"),
    ("ilc max_condition zero", _sc(ilc={"max_condition": 0.0}), ScenarioTypeError, r"ilc.max_condition = 0.0"),
    ("ilc bf without error weight", _sc(ilc={"law": "bf", "weight_e": 0.0}), ScenarioTypeError,
     r"ilc.weight_e = 0 with law 'bf'"),
    # a feedforward from a file (issue 29)
    ("table feedforward without its table", _sc(**{"method.feedforward": "table"}), ScenarioKeyError,
     r"method feedforward = 'table' replays \[feedforward\] file"),
    ("feedforward file and values", _sc(**{"method.feedforward": "table"}, feedforward={"file": "u.csv",
                                                                                        "values": [1.0]}),
     ScenarioKeyError, r"feedforward: expected one of 'file'"),
    ("feedforward values short", _sc(**{"method.feedforward": "table"}, feedforward={"values": [0.0] * 5}),
     ScenarioTypeError, r"feedforward.values: 5 values; expected 10000"),
    ("feedforward values not numbers", _sc(**{"method.feedforward": "table"}, feedforward={"values": ["a", "b"]}),
     ScenarioTypeError, r"feedforward.values: expected a list of finite numbers"),
    ("feedforward sha256 with values", _sc(**{"method.feedforward": "table"},
                                           feedforward={"values": [0.0], "sha256": "0" * 64}),
     ScenarioKeyError, r"feedforward.sha256: only valid with feedforward.file"),
    ("feedforward file missing", _sc(**{"method.feedforward": "table"}, feedforward={"file": "nope.csv"}),
     ScenarioFileNotFoundError, r"feedforward: table file '.*nope.csv' not found"),
]

TABLE_ROWS = [  # (id, table file content, exception, regex): theta tables of a 1 s run (250 rows)
    ("empty table", "", TableFileError, r"is empty"),
    ("header only", "theta\n", TableFileError, r"is empty"),
    ("wrong length", "1.0\n" * 10, TableFileError, r"has 10 rows; expected 250"),
    ("two columns", "1.0, 2.0\n" * 250, TableFileError, r"expected one column, found 2"),
    ("non-numeric cell", "1.0\n" * 5 + "abc\n" + "1.0\n" * 244, TableFileError, r"'abc' is not a number"),
]


def _api_rows():
    P = control.tf([0.7979e-5, 0.7957e-5], [1, -1.992, 0.992], 0.004)
    return [
        ("dt mismatch", lambda: Scenario.from_dict({**_sc(), "controller": control.tf([1.0], [1.0, 0.0], 0.001)}),
         SamplingTimeError, r"controller: sampling time dt=0.001 does not match the loop's Ts=0.004"),
        ("continuous model", lambda: as_tf(control.tf([1], [1, 1]), "plant"), SamplingTimeError, r"continuous-time"),
        ("dt unspecified", lambda: as_tf(([1], [1, 0.5], True), "plant"), SamplingTimeError, r"dt=True"),
        ("improper tf", lambda: as_tf(control.tf([1, 2, 3], [1, 0.5], 0.1), "plant"), ImproperModelError,
         r"numerator degree 2 > denominator degree 1"),
        ("bounds object inverted", lambda: Bounds(2.0, 1.0), ScenarioError, r"lower 2.0 must be < upper 1.0"),
        ("DOB on an unstable zero", lambda: DisturbanceObserver(
            model=control.tf([1.0, 1.5], [1.0, -1.5, 0.56], 0.01),
            q_d=FilterSpec("butterworth", order=2, cutoff_hz=10.0).tf(0.01)),
         UnstableModelError, r"DOB: .*supply an approximate inverse"),
        ("exact inverse of an unstable zero", lambda: simulate(Scenario.from_dict({
            **_sc(), "plant": {"num": [1e-5, 1.5e-5], "den": [1.0, -1.992, 0.992]}}), "fixed"),
         UnstableModelError, r"zeros -1.5 lie on or outside the unit circle"),
        ("unknown method name", lambda: simulate(paper.scenario("fig5b"), "vpn+dob"), MethodError,
         r"unknown feedforward 'vpn'"),
        ("method grammar", lambda: simulate(paper.scenario("fig5b"), "fixed+dob+dob"), MethodError,
         r"expected FF\[:INVERSE\]\[\+dob\]"),
        ("vpm without estimator", lambda: simulate(Scenario.from_dict(_sc(**{"method.estimator": None})), "vpm"),
         ScenarioError, r"vpm needs an estimator"),
        ("oracle without bounds", lambda: simulate(Scenario.from_dict(
            _sc(**{"method.estimator": None, "method.bounds": None})), "oracle"),
         ScenarioError, r"the oracle clips the true theta to \[method\] bounds .* use 'oracle_raw'"),
        ("u_ilc of the wrong length", lambda: simulate(paper.scenario("fig5b"), "fixed", u_ilc=np.zeros(5)),
         ToolboxError, r"u_ilc has shape \(5,\); expected \(10000,\)"),
        ("unknown state name", lambda: simulate(paper.scenario("fig5b"), "fixed", x0={"plant.nope": [0.0]}),
         KeyError, r"unknown state 'plant.nope'"),
        ("plant given as P with the wrong Ts", lambda: Scenario.from_dict({**_sc(), "plant": {"tf": control.tf(
            [1.0], [1.0, -0.5], 0.01)}}), SamplingTimeError, r"plant: sampling time dt=0.01"),
        ("scenario name unknown", lambda: simulate("fig9"), ScenarioKeyError, r"unknown scenario 'fig9'"),
        ("P used as a tf", lambda: as_tf(P * control.tf([1, 0, 0], [1], 0.004), "plant"), ImproperModelError,
         r"improper"),
    ]


SWEEP_ROWS = [  # (id, sweep spec, exception, regex)
    ("sweep axis on an unknown key", {"base": "fig5b", "methods": ["fixed"], "axes": {"plant.theta.nope": [1.0]}},
     ScenarioKeyError, r"unknown key 'nope'"),
    ("sweep axis on an unknown table", {"base": "fig5b", "methods": ["fixed"], "axes": {"plnt.x": [1.0]}},
     ScenarioKeyError, r"unknown key 'plnt'"),
    ("sweep random axis kind", {"base": "fig5b", "methods": ["fixed"],
                                "axes": {"plant.theta.omega": {"random": "gauss", "low": 0, "high": 1, "n": 2,
                                                               "seed": 0}}},
     ScenarioKeyError, r"random = 'gauss'"),
    ("sweep unknown method", {"base": "fig5b", "methods": ["magic"], "axes": {"plant.theta.omega": [1.0]}},
     MethodError, r"unknown feedforward 'magic'"),
    ("sweep bad value", {"base": "fig5b", "methods": ["fixed"], "axes": {"duration": [0.0]}},
     ScenarioTypeError, r"duration = 0.0"),
]


def _ode(ode):
    return _sc(duration=0.4, method={"feedforward": "none"},
               plant={"kind": "ode", "num": [1e-5, 0.9e-5], "den": [1.0, -1.992, 0.992],
                      "params": {"ode": ode, "states": 2}})


TRUST_ROWS = [  # (id, files {name: content}, CLI arguments (the scenario is s.toml), exception pattern) (issue 26)
    ("code in an untrusted module", {"s.toml": _ode("evilmod:axis"), "evilmod.py": "raise SystemExit(9)\n"},
     [], r"module 'evilmod', which is not trusted, so it was not imported; if you trust it, pass --allow-import"),
    ("a builtin named as the ODE", {"s.toml": _ode("os:system")}, ["--allow-import", "os"],
     r"plant.params.ode = 'os:system': expected a plain Python function"),
    ("an ODE name of the wrong shape", {"s.toml": _ode("os.system")}, [],
     r"plant.params.ode = 'os.system': expected 'package.module:function'"),
    ("a table outside the folder", {"s.toml": _sc(duration=1.0, **{"plant.theta": {"kind": "table",
                                                                                  "file": "../t.csv"}})}, [],
     r"plant.theta.file = '../t.csv': the file lies outside the data file's folder"),
    ("an absolute table path", {"s.toml": _sc(duration=1.0, **{"plant.theta": {"kind": "table",
                                                                              "file": "/etc/hostname"}})}, [],
     r"plant.theta.file = '/etc/hostname': the file lies outside"),
    ("a table whose hash changed", {"s.toml": _sc(duration=1.0, **{"plant.theta": {
        "kind": "table", "file": "t.csv", "sha256": "0" * 64}}), "t.csv": "1.0\n" * 250}, [],
     r"t.csv has SHA-256 [0-9a-f]{64}; the scenario records 0{64}"),
    ("a table line that is not UTF-8", {"s.toml": _sc(duration=1.0, **{"plant.theta": {"kind": "table",
                                                                                      "file": "t.csv"}}),
                                        "t.csv": b"1.0\n\xff\n"}, [], r"t.csv line 2, column 1: bytes that are not UTF-8"),
    ("a scenario file that is not UTF-8", {"s.toml": b"Ts = 0.004\nname = '\xff'\n"}, [],
     r"malformed TOML: bytes that are not UTF-8 at line 2, column 9"),
    ("a run over the memory bound", {"s.toml": _sc(duration=400.0)}, ["--max-memory", "10"],
     r"needs about [\d.]+ MiB \(N = 100000 samples .*the bound VPMFF_MAX_MEMORY_MB \(or --max-memory\) is 10 MiB"),
    ("a memory bound that is no number", {"s.toml": _sc()}, ["--max-memory", "-1"],
     r"--max-memory = '-1': expected a number of MiB > 0"),
    ("one sample over MAX_SAMPLES", {"s.toml": _sc(duration=400_000.004)}, [],
     r"is 100000001 samples; expected at most MAX_SAMPLES = 100000000 a run"),
]


@pytest.mark.parametrize("label, files, args, pattern", TRUST_ROWS, ids=[r[0] for r in TRUST_ROWS])
def test_bad_trust_input(label, files, args, pattern, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VPMFF_MAX_MEMORY_MB", "")   # the CLI sets it for its workers: restored after the test
    inner = tmp_path / "inner"
    inner.mkdir()
    (tmp_path / "t.csv").write_text("1.0\n" * 250)
    for name, content in files.items():
        data = tomli_w.dumps(content).encode() if isinstance(content, dict) else content
        (inner / name).write_bytes(data.encode() if isinstance(data, str) else data)
    monkeypatch.chdir(inner)   # where `import evilmod` would succeed: nothing may import it
    line = _cli_one_line(capsys, [*args, "run", "s.toml", "--out", str(tmp_path / "o"), "--no-plot"])
    assert re.search(pattern, line), line
    assert len(line) < 600 and not (tmp_path / "o").exists()


def test_the_table_has_at_least_40_rows():
    assert len(SCENARIO_ROWS) + len(TABLE_ROWS) + len(_api_rows()) + len(SWEEP_ROWS) + len(TRUST_ROWS) >= 50


def test_error_classes_subclass_the_builtins():
    assert issubclass(ScenarioKeyError, KeyError) and issubclass(ScenarioKeyError, ValueError)
    assert issubclass(ScenarioTypeError, TypeError) and issubclass(ModelError, ValueError)
    assert issubclass(ScenarioFileNotFoundError, FileNotFoundError)


def test_the_paper_plant_is_accepted():
    Scenario.from_dict(_sc())  # its integrator (a pole at 1.000000000000002) is a simple pole on the circle


@pytest.mark.parametrize("plant", [
    {"den": [1.0, -2.0, 1.0]},                                                   # (z - 1)^2
    {"den": [1.0, -2.3, 1.6, -0.3]},                                             # (z - 1)^2 (z - 0.3)
    {"continuous": {"num": [1.0], "den": [0.05, 0.0, 0.0]}, "discretize": "zoh"},   # 1/(m s^2), its ZOH
], ids=["double", "double with a lag", "continuous 1/(m s^2)"])
def test_a_double_integrator_is_accepted(plant):
    """A motion axis from force to position: a double pole at z = 1 needs no allow_unstable (the fig5b PD
    stabilises it at every theta of the bounds)."""
    d = _sc(**{f"plant.{k}": None for k in ("num", "den")})
    d["plant"].update(plant if "continuous" in plant else {"num": [0.7979e-5, 0.7957e-5], **plant})
    sc = validate(Scenario.from_dict(d))
    assert not sc.plant.allow_unstable


def _cli_one_line(capsys, argv):
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("error: ") and "Traceback" not in err[0], err
    return err[0]


@pytest.mark.parametrize("label, data, exc, pattern", SCENARIO_ROWS, ids=[r[0] for r in SCENARIO_ROWS])
def test_bad_scenario(label, data, exc, pattern, tmp_path, capsys):
    with pytest.raises(exc, match=pattern):   # the reading or the validation step beneath the assembly
        validate(Scenario.from_dict(copy.deepcopy(data)))
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(data))
    line = _cli_one_line(capsys, ["run", str(f), "--out", str(tmp_path / "o"), "--no-plot"])
    import re

    assert re.search(pattern, line), line


@pytest.mark.parametrize("label, content, exc, pattern", TABLE_ROWS, ids=[r[0] for r in TABLE_ROWS])
def test_bad_table_file(label, content, exc, pattern, tmp_path, capsys):
    (tmp_path / "theta.csv").write_text(content)
    data = _sc(duration=1.0, **{"plant.theta": {"kind": "table", "file": "theta.csv"}})
    with pytest.raises(exc, match=pattern):
        Scenario.from_dict(data, base_dir=tmp_path)
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(data))
    assert re.search(pattern, _cli_one_line(capsys, ["run", str(f), "--out", str(tmp_path / "o"), "--no-plot"]))


@pytest.mark.parametrize("row", _api_rows(), ids=[r[0] for r in _api_rows()])
def test_bad_api_call(row):
    label, call, exc, pattern = row
    with pytest.raises(exc, match=pattern):
        call()


@pytest.mark.parametrize("label, spec, exc, pattern", SWEEP_ROWS, ids=[r[0] for r in SWEEP_ROWS])
def test_bad_sweep(label, spec, exc, pattern, tmp_path, capsys):
    from toolbox.run.sweep import Sweep

    with pytest.raises(exc, match=pattern):
        Sweep.from_dict(spec)
    f = tmp_path / "sweep.toml"
    f.write_text(tomli_w.dumps(spec))
    assert re.search(pattern, _cli_one_line(capsys, ["sweep", str(f), "--out", str(tmp_path / "o")]))
    assert not (tmp_path / "o" / "results.csv").exists()


def test_cli_missing_files_and_malformed_toml(tmp_path, capsys):
    _cli_one_line(capsys, ["run", str(tmp_path / "missing.toml")])
    (tmp_path / "broken.toml").write_text("[plant\n")
    assert "malformed TOML" in _cli_one_line(capsys, ["run", str(tmp_path / "broken.toml")])
    _cli_one_line(capsys, ["sweep", str(tmp_path / "missing_sweep.toml"), "--out", str(tmp_path / "o")])
    _cli_one_line(capsys, ["run", "fig5b", "--methods", "vpn"])
