"""Fuzzing the scenario parser (issue 21, part 4): hypothesis-generated documents of random keys, types and
nesting, with numbers including NaN, inf and huge values, never end in a traceback: either a valid scenario, or a
named error (toolbox.errors.ToolboxError, which the CLI turns into exit 2)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toolbox import paper
from toolbox.errors import ToolboxError
from toolbox.scenario import MAX_SAMPLES, Scenario

ROOT = Path(__file__).resolve().parent.parent
KEYS = ("Ts", "duration", "name", "plant", "num", "den", "continuous", "discretize", "theta", "kind", "value",
        "amplitude", "omega", "offset", "slope", "at", "before", "after", "switch", "controller", "kp", "kd", "kv",
        "reference", "method", "feedforward", "estimator", "bounds", "inverse", "dob", "noise", "sigma", "seed",
        "disturbance", "actuator", "limit", "params", "mass", "gain", "ode", "states", "identification", "e", "y",
        "file", "distance", "v_max", "a_max", "j_max", "dwell", "q_filter", "cutoff_hz", "order", "zzz")
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 30, 10 ** 30),
                    st.sampled_from([0.0, 1e-300, 1e308, -1e308, 1e9, 4e-3, 40.0, 1.0]))
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=12),
                    st.sampled_from(["sine", "pd", "fixed", "vpm", "seek", "zoh", "ode", "constant", "scurve"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(st.sampled_from(KEYS), inner, max_size=5)),
                      max_leaves=20)
documents = st.dictionaries(st.sampled_from(KEYS), values, max_size=8)


def _mutated(base: dict, doc: dict) -> dict:
    """The paper's fig5b with the generated keys written over it (so that many documents get deep)."""
    out = dict(base)
    out.update(doc)
    return out


def _parse(doc: dict) -> None:
    try:
        Scenario.from_dict(doc)
    except ToolboxError:
        pass


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents)
def test_random_documents_parse_or_raise_a_named_error(doc):
    _parse(doc)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents)
def test_random_changes_to_a_valid_scenario_parse_or_raise_a_named_error(doc):
    _parse(_mutated(paper.scenario_dict("fig5b"), doc))


def _leaves(d: dict, prefix=()) -> list[tuple]:
    out = []
    for k, v in d.items():
        out += _leaves(v, prefix + (k,)) if isinstance(v, dict) and v else [prefix + (k,)]
    return out


def _set(d: dict, path: tuple, value) -> None:
    for k in path[:-1]:
        if not isinstance(d.get(k), dict):   # a scalar on the way becomes a table (itself a random change)
            d[k] = {}
        d = d[k]
    d[path[-1]] = value


BASES = ("fig5b", "fig5e", "fig5d")
PATHS = sorted({p for b in BASES for p in _leaves(paper.scenario_dict(b))})


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(BASES), st.lists(st.tuples(st.sampled_from(PATHS), values), min_size=1, max_size=3),
       st.lists(st.tuples(st.sampled_from(PATHS), st.sampled_from(KEYS), values), max_size=2))
def test_random_leaf_changes_of_valid_scenarios_parse_or_raise_a_named_error(base, changes, additions):
    """Deep: 1-3 leaves of a valid scenario replaced by random values (NaN, inf, huge numbers, strings, lists,
    tables), and random keys added beside them."""
    d = paper.scenario_dict(base)
    for path, value in changes:
        _set(d, path, value)
    for path, key, value in additions:
        _set(d, path[:-1] + (key,), value)
    _parse(d)


def test_a_huge_duration_is_refused_before_any_allocation():
    """N = duration / Ts above MAX_SAMPLES (10^8, which still admits the 10^7-sample streamed run) is refused by
    name at construction, before a signal is computed."""
    import pytest

    assert MAX_SAMPLES >= 10 ** 7
    with pytest.raises(ToolboxError, match="samples"):
        paper.scenario("fig5b").with_values({"duration": 1e300})
    with pytest.raises(ToolboxError, match="samples"):
        paper.scenario("fig5b").with_values({"duration": MAX_SAMPLES * 0.004 * 1.01})
    assert paper.scenario("fig5b").with_values({"duration": 10 ** 7 * 0.004}).N == 10 ** 7


def test_the_cli_gives_exit_2_and_one_line_for_a_bad_document(tmp_path):
    doc = _mutated(paper.scenario_dict("fig5b"), {"duration": math.inf, "plant": {"num": ["x"], "den": [1e308]}})
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(doc))
    proc = subprocess.run([sys.executable, "-m", "toolbox", "show", str(path)], cwd=ROOT, capture_output=True,
                          text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and proc.stderr.strip()


def test_a_huge_table_file_is_refused_before_it_is_read(tmp_path):
    """A table file larger than 64 bytes a needed row (plus a header's slack) is refused by its size, naming it,
    before a byte of it is read."""
    import pytest

    from toolbox.core.signals import TABLE_BYTES_PER_ROW, TABLE_SLACK_BYTES

    sc = paper.scenario("fig5b").with_values({"duration": 1.0})
    path = tmp_path / "theta.csv"
    with open(path, "wb") as fh:   # sparse: the size without the disk
        fh.truncate(TABLE_BYTES_PER_ROW * sc.N + TABLE_SLACK_BYTES + 1)
    d = sc.to_dict()
    d["plant"]["theta"] = {"kind": "table", "file": str(path)}
    with pytest.raises(ToolboxError, match=r"theta.csv is \d+ bytes; expected at most"):
        Scenario.from_dict(d).theta()


# ---------------------------------------------------------------------------- sweep and design specs (issue 26)
_SWEEP_KEYS = ("base", "methods", "estimator", "axes", "name", "description", "zzz")
_DOTTED = sorted({".".join(p) for p in PATHS}) + ["bounds_width", "q_cutoff_hz", "q_d_cutoff_hz", "plant.nope",
                                                  "zzz"]
_METHODS = ["none", "fixed", "fixed+dob", "vpm+dob", "mvpm+dob", "vpm", "oracle", "ilc", "fixed+ilc", "magic", "",
            "fixed:zpetc+dob"]
_huge_ints = st.one_of(st.integers(-3, 40), st.sampled_from([10 ** 9, 10 ** 18, 2 ** 63, -10 ** 18]))
_random_axes = st.fixed_dictionaries(
    {}, optional={"random": st.sampled_from(["uniform", "loguniform", "gauss", 3]), "low": numbers, "high": numbers,
                  "n": st.one_of(_huge_ints, numbers), "seed": st.one_of(_huge_ints, numbers), "zzz": scalars})
_axis_values = st.one_of(st.lists(values, max_size=4), _random_axes, scalars)
sweep_specs = st.fixed_dictionaries(
    {}, optional={"base": st.one_of(st.sampled_from(["fig5b", "fig5d", "emps", "nope", "../x.toml", "x.toml"]),
                                    scalars),
                  "methods": st.one_of(st.lists(st.sampled_from(_METHODS), max_size=3), scalars),
                  "estimator": st.one_of(st.sampled_from(["seek", "closed_form", "qp", "rls", "nope"]), scalars),
                  "axes": st.one_of(st.dictionaries(st.sampled_from(_DOTTED), _axis_values, max_size=3), scalars),
                  "name": scalars, "zzz": values})
_DESIGN_KEYS = ("method", "parameters", "box", "train", "test", "radius", "u_weight", "max_iter", "values",
                "outer", "estimator")
_PARAMS = ["kp", "kd", "q_cutoff_hz", "q_d_cutoff_hz", "rho", "kappa"]
design_specs = st.fixed_dictionaries(
    {}, optional={"method": st.one_of(st.sampled_from(_METHODS), scalars),
                  "parameters": st.one_of(st.lists(st.sampled_from(_PARAMS), max_size=3), scalars),
                  "box": st.one_of(st.dictionaries(st.sampled_from(_PARAMS), st.one_of(
                      st.lists(numbers, max_size=3), scalars), max_size=3), scalars),
                  "train": st.one_of(st.lists(st.sampled_from(["fig5b", "fig5c", "nope", "../x.toml", "emps"]),
                                              max_size=2), scalars),
                  "test": st.one_of(st.lists(st.sampled_from(["fig5a", "nope"]), max_size=2), scalars),
                  "radius": numbers, "u_weight": numbers, "max_iter": st.one_of(_huge_ints, numbers),
                  "values": st.one_of(st.dictionaries(st.sampled_from(_DOTTED), values, max_size=2), scalars),
                  "outer": st.one_of(st.dictionaries(st.sampled_from(_DOTTED), st.one_of(
                      st.lists(values, max_size=3), scalars), max_size=2), scalars),
                  "estimator": st.one_of(st.sampled_from(["seek", "nope"]), scalars), "zzz": values})
#: Outcomes of the spec fuzzers in this process (valid, named error), for the closing note's counts.
SPEC_OUTCOMES: dict[str, list[int]] = {"sweep": [0, 0], "design": [0, 0]}


_VALID_SWEEP = {"base": "fig5b.toml", "methods": ["fixed", "vpm+dob"], "estimator": "closed_form",
                "axes": {"plant.theta.amplitude": [0.0, 0.1], "bounds_width": [0.4]}}
_VALID_DESIGN = {"method": "fixed+dob", "parameters": ["kd", "q_d_cutoff_hz"], "train": ["fig5b"], "test": ["fig5a"],
                 "radius": 0.9995, "max_iter": 2, "box": {"kd": [5.0, 20.0], "q_d_cutoff_hz": [2.0, 110.0]},
                 "values": {"method.q_d_filter": {"kind": "butterworth", "order": 2, "cutoff_hz": 62.5}}}


def _over(valid: dict, doc: dict) -> dict:
    """A valid spec with 1-3 of its entries replaced by random ones (so that many specs get deep)."""
    out = dict(valid)
    out.update(doc)
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(sweep_specs, sweep_specs.map(lambda d: _over(_VALID_SWEEP, dict(list(d.items())[:3])))))
def test_random_sweep_specs_validate_or_raise_a_named_error(spec):
    """Sweep specs of random keys, values and axes (huge n, NaN bounds, unknown methods, files outside the folder)
    are validated by Sweep.from_dict into a sweep or one named error: never a traceback, never a long stall."""
    from toolbox.run.sweep import Sweep

    try:
        Sweep.from_dict(spec, base_dir=ROOT / "studies" / "scenarios")
        SPEC_OUTCOMES["sweep"][0] += 1
    except ToolboxError:
        SPEC_OUTCOMES["sweep"][1] += 1


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(design_specs, design_specs.map(lambda d: _over(_VALID_DESIGN, dict(list(d.items())[:3])))))
def test_random_design_specs_validate_or_raise_a_named_error(spec):
    """Design specs of random keys and values are read by toolbox.design.read_spec (which runs nothing) into a
    spec or one named error."""
    from toolbox.design import read_spec

    try:
        read_spec(spec, ROOT / "studies" / "designs")
        SPEC_OUTCOMES["design"][0] += 1
    except ToolboxError:
        SPEC_OUTCOMES["design"][1] += 1
