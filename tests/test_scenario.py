"""toolbox.scenario: the schema, its round trip, and a table of bad inputs with the error each gets."""

from __future__ import annotations

import tomllib
from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import toolbox
from toolbox import Scenario, load_scenario, paper, simulate, validate
from toolbox.errors import (
    AlgebraicLoopError,
    ImproperModelError,
    MethodError,
    ModelError,
    SamplingTimeError,
    ScenarioError,
    ScenarioFileNotFoundError,
    ScenarioKeyError,
    ScenarioTypeError,
    TableFileError,
    UnstableModelError,
    UntrustedPathError,
)
from toolbox.parts.mvpm import model_of

ISSUE_EXAMPLE = """
name = "fig5b"
Ts = 0.004
duration = 40.0
[plant]
num = [0.7979e-5, 0.7957e-5]
den = [1.0, -1.992, 0.992]
theta_acts_on = "output"
[plant.theta]
kind = "sine"
offset = 1.0
amplitude = 0.1
omega = 1.0
[plant.switch]
at = 6.0
num = [0.85e-5, 0.4e-5]
den = [1.0, -1.992, 0.992]
[disturbance]
kind = "output_cosine"
amplitude = 0.01
gain = 0.2
[reference]
kind = "sine"
amplitude = 1.4
omega = 1.0
[controller]
kind = "pd"
kp = 4.0
kd = 10.0
[method]
feedforward = "fixed"
"""


def _base() -> dict:
    return paper.scenario_dict("fig5b")


def test_issue_schema_example_loads(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(ISSUE_EXAMPLE)
    sc = Scenario.from_toml(f)
    assert sc.name == "fig5b" and sc.N == 10000 and sc.switch_k == 1500
    assert sc.disturbance.kind == "output_cosine"
    simulate(sc.with_values({"duration": 6.4}))


@pytest.mark.parametrize("name", paper.SCENARIOS)
def test_builtin_round_trip(name, tmp_path):
    """TOML -> object -> TOML -> object is the identity."""
    sc = paper.scenario(name)
    text = sc.to_toml()
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    again = Scenario.from_toml(f)
    assert again == sc
    assert again.to_toml() == text


def test_table_files_relative_to_toml(tmp_path):
    """Tables resolve against the TOML file's folder; one outside it (``..``) is refused unless its folder is
    allowed (toolbox.core.trust); outputs record each file by its relative path and SHA-256, which a reload checks."""
    N = 250
    sub = tmp_path / "sub"
    sub.mkdir()
    (tmp_path / "theta.csv").write_text("theta\n" + "\n".join(str(1.0 + 0.001 * k) for k in range(N)) + "\n")
    (sub / "d.csv").write_text("\n".join("0.01" for _ in range(N)))
    (sub / "r.csv").write_text("r\n" + "\n".join(str(np.sin(0.004 * k)) for k in range(N + 1)))
    d = _base()
    d.update(duration=1.0, disturbance={"kind": "table", "file": "d.csv"},
             reference={"kind": "table", "file": "r.csv"})
    d["plant"]["theta"] = {"kind": "table", "file": "../theta.csv"}
    import tomli_w

    f = sub / "s.toml"
    f.write_text(tomli_w.dumps(d))
    with pytest.raises(UntrustedPathError, match=r"plant.theta.file = '../theta.csv': the file lies outside"):
        Scenario.from_toml(f)
    with toolbox.config.use(allowed_dirs=[tmp_path]):
        sc = Scenario.from_toml(f)
        np.testing.assert_allclose(sc.theta(), 1.0 + 0.001 * np.arange(N))
        res = simulate(sc, "fixed")  # reference table: N + 1 rows (preview d = 1)
        assert res.r[5] == pytest.approx(np.sin(0.02))
        # one file of N + max(p) rows serves every method: the rows past N + p are ignored (issue 32, item 6)
        np.testing.assert_array_equal(simulate(sc, "none").r, res.r)
        # the TOML written beside results names each file as written, with its SHA-256, and reloads in its folder
        recorded = sc.to_dict(file_hashes=True)
        assert recorded["reference"]["file"] == "r.csv" and len(recorded["reference"]["sha256"]) == 64
        g = sub / "recorded.toml"
        g.write_text(sc.to_toml(file_hashes=True))
        assert Scenario.from_toml(g).to_dict(file_hashes=True) == recorded
        # a file that changed since is refused by its recorded hash, naming both
        (sub / "d.csv").write_text("\n".join("0.02" for _ in range(N)))
        with pytest.raises(TableFileError, match=r"d.csv has SHA-256 [0-9a-f]{64}; the scenario records"):
            Scenario.from_toml(g)


def test_reference_table_needs_at_least_n_plus_p_rows(tmp_path):
    """The one length rule (issue 32, item 6): a reference table needs at least N + p rows (p the method's
    preview) and the rows past them are ignored; theta and disturbance tables stay at exactly N. A short file's
    message states the rule with N and p."""
    N = 250
    (tmp_path / "r.csv").write_text("\n".join(str(np.sin(0.004 * k)) for k in range(N + 40)))
    (tmp_path / "short.csv").write_text("\n".join("0.0" for _ in range(N)))
    (tmp_path / "theta.csv").write_text("\n".join("1.0" for _ in range(N + 1)))
    d = _base()
    d.update(duration=1.0, reference={"kind": "table", "file": "r.csv"})
    sc = Scenario.from_dict(d, base_dir=tmp_path)
    runs = {m: simulate(sc, m) for m in ("none", "fixed", "vpm+dob")}
    sine = Scenario.from_dict({**d, "reference": {"kind": "sine", "amplitude": 1.0, "omega": 1.0}})
    for m, res in runs.items():
        np.testing.assert_array_equal(res.r, np.sin(0.004 * np.arange(N)))
        assert res.r.size == N and simulate(sine, m).r.size == N
    d["reference"] = {"kind": "table", "file": "short.csv"}
    with pytest.raises(TableFileError, match=r"short.csv has 250 rows; expected at least 251 \(N \+ p with "
                                             r"N = duration/Ts = 250 and p = 1.*rows past N \+ p are ignored"):
        simulate(Scenario.from_dict(d, base_dir=tmp_path), "fixed")
    simulate(Scenario.from_dict(d, base_dir=tmp_path), "none")   # p = 0: exactly N will do
    d["plant"]["theta"] = {"kind": "table", "file": "theta.csv"}
    with pytest.raises(TableFileError, match=r"theta.csv has 251 rows; expected 250 \(one per sample"):
        Scenario.from_dict(d, base_dir=tmp_path)


def test_continuous_plant_is_discretised_with_python_control():
    d = _base()
    d["plant"] = {"continuous": {"num": [1.0], "den": [1.0, 2.0, 0.0]}, "discretize": "zoh",
                  "theta": {"kind": "constant", "value": 1.0}}
    sc = Scenario.from_dict(d)
    np.testing.assert_allclose(sc.plant.model.num, paper.P_NUM, rtol=5e-4)
    assert "continuous" in sc.to_dict()["plant"]
    assert Scenario.from_dict(sc.to_dict()) == sc


def test_python_transfer_functions_are_accepted():
    P = control.tf(list(paper.P_NUM), list(paper.P_DEN), paper.TS)
    C = control.tf([4 + 10 / 0.004, -10 / 0.004], [1, 0], paper.TS)
    sc = Scenario.from_dict({"duration": 2.0, "plant": P, "controller": C,
                             "reference": {"kind": "sine", "amplitude": 1.4, "omega": 1.0}})
    assert sc.Ts == paper.TS
    ref = paper.scenario("fig5b").with_values({"duration": 2.0, "plant.theta": {"kind": "constant", "value": 1.0}})
    np.testing.assert_allclose(simulate(sc).y, simulate(ref).y, rtol=1e-12, atol=1e-15)


def test_with_values_sets_dotted_keys_and_revalidates():
    sc = paper.scenario("fig5b").with_values({"plant.theta.amplitude": 0.3, "noise.sigma": 1e-5})
    assert sc.plant.theta.as_dict()["amplitude"] == 0.3
    assert sc.noise.sigma == 1e-5 and sc.noise.seed == 0
    with pytest.raises(ScenarioKeyError, match="unknown key 'slope' for kind 'sine'"):
        paper.scenario("fig5b").with_values({"plant.theta.slope": 1.0})


def test_load_scenario_names_and_paths(tmp_path):
    assert load_scenario("fig5e").plant.switch is not None
    with pytest.raises(ScenarioKeyError, match="unknown scenario 'fig9'; expected a built-in name"):
        load_scenario("fig9")
    with pytest.raises(ScenarioFileNotFoundError, match="not found"):
        load_scenario(tmp_path / "missing.toml")


def _set(path: str, value):
    """A bad-input row: the fig5b dict with one dotted key set (None deletes it)."""
    def make():
        d = _base()
        node = d
        parts = path.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        if value is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
        return d
    return make


BAD = [
    ("top-level unknown key", _set("colour", "red"), ScenarioKeyError, r"scenario: unknown key 'colour'"),
    ("missing reference", _set("reference", None), ScenarioKeyError, r"missing required key 'reference'"),
    ("missing controller", _set("controller", None), ScenarioKeyError, r"missing required key 'controller'"),
    ("missing Ts", _set("Ts", None), ScenarioKeyError, r"missing required key 'Ts'"),
    ("Ts zero", _set("Ts", 0.0), ScenarioTypeError, r"Ts = 0.0: expected a number > 0"),
    ("Ts string", _set("Ts", "fast"), ScenarioTypeError, r"Ts: expected a number, got 'fast'"),
    ("duration negative", _set("duration", -1.0), ScenarioTypeError, r"duration = -1.0: expected a number > 0"),
    ("duration zero", _set("duration", 0), ScenarioTypeError, r"duration = 0: expected a number > 0"),
    ("duration off grid", _set("duration", 1.001), ScenarioError, r"not a whole number of samples"),
    ("duration nan", _set("duration", float("nan")), ScenarioTypeError, r"duration: expected a finite number"),
    ("plant unknown key", _set("plant.gain", 2.0), ScenarioKeyError, r"plant: unknown key 'gain'"),
    ("plant missing model", _set("plant.num", None), ScenarioKeyError, r"plant: missing required key"),
    ("plant non-causal", _set("plant.num", [1.0, 2.0, 3.0, 4.0]), ImproperModelError,
     r"plant: improper \(non-causal\)"),
    ("plant nan coefficient", _set("plant.num", [float("nan"), 1.0]), ScenarioTypeError,
     r"plant.num\[0\]: expected a finite number"),
    ("plant biproper", _set("plant.num", [1.0, 0.5, 0.1]), AlgebraicLoopError, r"relative degree 0"),
    ("plant unstable", _set("plant.den", [1.0, -2.5, 1.0]), UnstableModelError,
     r"plant: unstable model.*allow_unstable = true"),
    ("plant triple integrator", _set("plant.den", [1.0, -3.0, 3.0, -1.0]), UnstableModelError,
     r"3 poles at z = 1"),   # a double integrator is accepted (tests/test_bad_inputs.py)
    ("theta_acts_on bad", _set("plant.theta_acts_on", "middle"), ScenarioKeyError,
     r"plant.theta_acts_on = 'middle': expected one of output, input"),
    ("allow_unstable not bool", _set("plant.allow_unstable", "yes"), ScenarioTypeError, r"expected true or false"),
    ("theta kind unknown", _set("plant.theta.kind", "wobble"), ScenarioKeyError, r"plant.theta.kind = 'wobble'"),
    ("theta missing setting", _set("plant.theta.omega", None), ScenarioKeyError,
     r"plant.theta: missing required key 'omega'"),
    ("theta wrong type", _set("plant.theta.amplitude", "big"), ScenarioTypeError,
     r"plant.theta.amplitude: expected a number, got 'big'"),
    ("theta bool", _set("plant.theta.amplitude", True), ScenarioTypeError, r"expected a number, got True"),
    ("switch missing at", _set("plant.switch", {"num": [1e-5, 1e-5], "den": [1.0, -1.992, 0.992]}),
     ScenarioKeyError, r"plant.switch: missing required key 'at'"),
    ("switch after end", _set("plant.switch", {"at": 99.0, "num": [1e-5, 1e-5], "den": [1.0, -1.992, 0.992]}),
     ScenarioError, r"plant.switch.at = 99.0: expected a time in \[0, duration"),
    ("switch other order", _set("plant.switch", {"at": 1.0, "num": [1e-5], "den": [1.0, -1.992, 0.992, 0.0]}),
     ModelError, r"P' has denominator degree 3, P has 2"),
    ("disturbance kind", _set("disturbance.kind", "gust"), ScenarioKeyError, r"disturbance.kind = 'gust'"),
    ("reference missing kind", _set("reference", {"amplitude": 1.0}), ScenarioKeyError,
     r"reference: missing required key 'kind'"),
    ("multisine lengths", _set("reference", {"kind": "multisine", "amplitudes": [1.0, 2.0], "omegas": [1.0]}),
     ScenarioTypeError, r"reference.omegas: 1 values; expected 2"),
    ("scurve negative", _set("reference", {"kind": "scurve", "distance": 1.0, "v_max": -1.0, "a_max": 1.0,
                                           "j_max": 1.0}), ScenarioTypeError, r"reference.v_max = -1.0"),
    ("controller kind", _set("controller.kind", "pid"), ScenarioKeyError, r"controller.kind = 'pid'"),
    ("controller improper", _set("controller", {"kind": "tf", "num": [1.0, 1.0, 1.0], "den": [1.0, 0.0]}),
     ImproperModelError, r"controller: improper"),
    ("controller pd unknown key", _set("controller.ki", 1.0), ScenarioKeyError, r"controller: unknown key 'ki'"),
    ("method unknown feedforward", _set("method.feedforward", "magic"), ScenarioKeyError,
     r"method.feedforward = 'magic'"),
    ("mvpm with an approximate inverse",
     lambda: {**_base(), "method": {**_base()["method"], "feedforward": "mvpm", "inverse": "zpetc"}},
     MethodError, r"mvpm inverts Pv\(z, theta\) exactly"),
    ("method unknown key", _set("method.estimator2", "x"), ScenarioKeyError, r"method: unknown key 'estimator2'"),
    ("noise negative", _set("noise", {"sigma": -1.0}), ScenarioTypeError,
     r"noise.sigma = -1.0: expected a number >= 0"),
    ("noise seed float", _set("noise", {"sigma": 1.0, "seed": 1.5}), ScenarioTypeError, r"noise.seed"),
    ("model improper", _set("model", {"num": [1.0, 2.0, 3.0, 4.0], "den": [1.0, 0.5]}), ImproperModelError,
     r"model: improper"),
    ("discretize without continuous", _set("plant.discretize", "zoh"), ScenarioKeyError,
     r"plant.discretize: only valid together with plant.continuous"),
    ("table file missing", _set("plant.theta", {"kind": "table", "file": "/nonexistent/theta.csv"}),
     ScenarioFileNotFoundError, r"plant.theta: table file '/nonexistent/theta.csv' not found"),
]


@pytest.mark.parametrize("label, make, exc, pattern", BAD, ids=[b[0] for b in BAD])
def test_bad_scenarios_raise_named_errors(label, make, exc, pattern):
    """Refused by reading the scenario or by the validation step beneath the assembly (its models)."""
    with pytest.raises(exc, match=pattern):
        validate(Scenario.from_dict(make()))


def test_unstable_plant_accepted_when_allowed():
    d = _base()
    d["plant"]["den"] = [1.0, -2.01, 1.01]
    d["plant"]["allow_unstable"] = True
    assert Scenario.from_dict(d).plant.allow_unstable


def test_dt_mismatch_between_models_is_refused():
    C = control.tf([1.0, -0.5], [1.0, 0.0], 0.001)
    d = _base()
    d["controller"] = C
    with pytest.raises(SamplingTimeError,
                       match=r"controller: sampling time dt=0.001 does not match the loop's Ts=0.004"):
        Scenario.from_dict(d)


def test_malformed_toml(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("Ts = 0.004\n[plant\nnum = 1")
    with pytest.raises(ScenarioError, match="malformed TOML"):
        Scenario.from_toml(f)


@pytest.mark.parametrize("content, pattern", [
    ("", r"is empty"),
    ("theta\n", r"is empty"),
    ("1.0\n2.0, 3.0\n", r"line 2, column 1: expected one column, found 2"),
    ("1.0\nabc\n", r"line 2, column 1: 'abc' is not a number"),
    ("1.0\n  " + "x" * 500 + "\n", r"line 2, column 3: 'x{20}\.\.\. is not a number$"),   # quoted short
    (b"1.0\n\xff\xfe2.0\n", r"line 2, column 1: bytes that are not UTF-8"),
    ("1.0\nnan\n", r"non-finite"),
    ("1.0\n2.0\n", r"has 2 rows; expected 250"),
])
def test_bad_table_files(tmp_path, content, pattern):
    (tmp_path / "t.csv").write_bytes(content if isinstance(content, bytes) else content.encode())
    d = _base()
    d["duration"] = 1.0
    d["plant"]["theta"] = {"kind": "table", "file": "t.csv"}
    with pytest.raises(TableFileError, match=pattern):
        Scenario.from_dict(d, base_dir=tmp_path)


_finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(amp=_finite, theta_amp=st.floats(-0.95, 0.95), omega=st.floats(0.01, 50), kp=st.floats(0.1, 20),
       kd=st.floats(0.0, 20), acts=st.sampled_from(["output", "input"]), sigma=st.floats(0, 1e-3),
       seed=st.integers(0, 2**31), ref=st.sampled_from(["sine", "multisine", "scurve"]))
def test_round_trip_property(amp, theta_amp, omega, kp, kd, acts, sigma, seed, ref):
    d = _base()
    # theta = 1 + a sin(...) with |a| < 1 stays a positive gain (theta <= 0 is refused: test_bad_inputs)
    d["plant"]["theta"] = {"kind": "sine", "offset": 1.0, "amplitude": theta_amp, "omega": omega, "phase": 0.1}
    d["plant"]["theta_acts_on"] = acts
    d["controller"] = {"kind": "pd", "kp": kp, "kd": kd}
    d["noise"] = {"sigma": sigma, "seed": seed}
    d["reference"] = {
        "sine": {"kind": "sine", "amplitude": amp, "omega": omega},
        "multisine": {"kind": "multisine", "amplitudes": [amp, 1.0], "omegas": [omega, 2.0]},
        "scurve": {"kind": "scurve", "distance": 1.0, "v_max": 1.0, "a_max": 2.0, "j_max": 20.0, "dwell": 0.5},
    }[ref]
    sc = Scenario.from_dict(d)
    again = Scenario.from_dict(tomllib.loads(sc.to_toml()))
    assert again == sc


def test_studies_folder_scenarios_match_builtins():
    """studies/scenarios/*.toml are copies of the built-ins for users to edit; they must not go stale."""
    folder = Path(__file__).resolve().parent.parent / "studies" / "scenarios"
    files = sorted(folder.glob("*.toml"))
    assert {f.stem for f in files} == set(paper.SCENARIOS)
    for f in files:
        assert Scenario.from_toml(f) == paper.scenario(f.stem), f.name


def test_derived_models_are_computed_once_and_signals_are_read_only():
    """A Scenario holds data: its models and signals are built once, when first asked for, and kept."""
    from toolbox import paper

    sc = paper.scenario("fig5e")
    for name in ("plant_tf", "switch_tf", "model_tf", "controller_tf", "q_tf", "q_d_tf", "t"):
        assert getattr(sc, name) is getattr(sc, name), name
    assert sc.theta() is sc.theta() and model_of(sc) is model_of(sc)
    with pytest.raises(ValueError):
        sc.theta()[0] = 2.0
    other = sc.with_values({"plant.theta.amplitude": 0.2})
    assert other.theta() is not sc.theta() and other.theta()[100] != sc.theta()[100]
