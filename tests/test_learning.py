"""Learning on a machine from its logs (issue 29): ``learn`` + ``machine`` through files equal ``run_trials`` in
the process, the ``table`` feedforward replays a learned u_ff, bad logs and foreign states are named errors.

The two sides are computed apart: ``run_trials`` runs its trials in one process with the learned input in the
loop; the file path runs the machine (``python -m toolbox machine``, its own process in one test), writes the log
as a CSV, reads it back, and learns from it (``python -m toolbox learn``) with a state folder between trials.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from toolbox import paper
from toolbox.cli import main
from toolbox.errors import ScenarioError, ScenarioKeyError, TableFileError, UntrustedPathError
from toolbox.learning import StateError, learn, read_state, run_machine
from toolbox.run.simulate import simulate
from toolbox.run.trials import run_trials
from toolbox.sysid import read_log, write_log

ROOT = Path(__file__).resolve().parent.parent
TRIALS = 8
#: norm_optimal through files against run_trials: each solve starts afresh in its own process (run_trials warm
#: starts OSQP), both to eps 1e-9: the trials' RMS e agree to this relative tolerance (measured 5.2e-7).
NORM_OPTIMAL_RTOL = 1e-5
#: With the DOB the machine adds u_ff before u_d, run_trials its learned input after it: equal to rounding
#: (measured: max |y - y_ref| 8.4e-14 of max |y| over 4 trials).
DOB_RTOL = 1e-12


def _scenario(tmp_path: Path, dob: bool = False, name: str = "axis") -> Path:
    """The paper's plant and PD on a move out and back that ends at rest (so r held past the end is r), noise on
    y (seed 3), no estimator; written as a file the CLI reads."""
    sc = paper.scenario("fig5b").with_values({
        "name": name, "duration": 6.0, "method.estimator": None, "method.feedforward": "none", "method.dob": dob,
        "noise": {"sigma": 1e-4, "seed": 3}, "bf.theta": [0.0, 0.0],
        "reference": {"kind": "scurve", "distance": 1.0, "v_max": 1.0, "a_max": 2.0, "j_max": 50.0, "dwell": 0.5}})
    path = tmp_path / f"{name}.toml"
    path.write_text(sc.to_toml())
    return path


def _files_loop(scenario: Path, tmp_path: Path, law: str, trials: int = TRIALS, dob: bool = False,
                seed: str = "3") -> list[Path]:
    """machine -> log -> learn -> u_ff.csv -> machine ..., through the CLI in this process; the logs."""
    logs, ff, state = [], [], []
    for j in range(trials):
        log = tmp_path / f"trial{j}.csv"
        dob_flag = ["--dob"] if dob else []
        assert main(["machine", str(scenario), *ff, "--log", str(log), "--seed", seed, *dob_flag]) == 0
        out = tmp_path / f"learn{j}"
        assert main(["learn", str(scenario), "--log", str(log), "--out", str(out), "--law", law, *state]) == 0
        logs.append(log)
        ff, state = ["--ff", str(out / "u_ff.csv")], ["--state", str(out / "state")]
    return logs


@pytest.mark.parametrize("law, method", [("inverse", "ilc:inverse"), ("ptype", "ilc:ptype"), ("bf", "bf+ilc:bf")])
def test_learn_and_machine_through_files_equal_run_trials_bit_for_bit(tmp_path, capsys, law, method):
    scenario = _scenario(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # ptype's condition is not met on this loop: both sides warn alike
        logs = _files_loop(scenario, tmp_path, law)
        ref = run_trials(str(scenario), method, trials=TRIALS)
    for j, log in enumerate(logs):
        lg = read_log(log)
        assert np.array_equal(lg.y, ref.trials[j].y_meas), (law, j)
        assert np.array_equal(lg.u, ref.trials[j].u), (law, j)
    if law == "bf":
        st = read_state(tmp_path / f"learn{TRIALS - 1}" / "state")
        assert np.array_equal(st.theta_ff, ref.theta_ff[-1])
    assert ref.rms_e[-1] < ref.rms_e[0]
    capsys.readouterr()


def test_norm_optimal_through_files_equals_run_trials_within_the_solvers_tolerance(tmp_path, capsys):
    scenario = _scenario(tmp_path)
    logs = _files_loop(scenario, tmp_path, "norm_optimal", trials=4)
    ref = run_trials(str(scenario), "ilc:norm_optimal", trials=4)
    rms = [float(np.sqrt(np.mean((read_log(p).r - read_log(p).y) ** 2))) for p in logs]
    np.testing.assert_allclose(rms, [float(np.sqrt(np.mean(t.e_meas ** 2))) for t in ref.trials],
                               rtol=NORM_OPTIMAL_RTOL)
    assert rms[-1] < 0.05 * rms[0]
    capsys.readouterr()


def test_with_the_dob_the_files_equal_run_trials_to_rounding(tmp_path, capsys):
    scenario = _scenario(tmp_path, dob=True)
    logs = _files_loop(scenario, tmp_path, "inverse", trials=4, dob=True)
    ref = run_trials(str(scenario), "ilc:inverse+dob", trials=4)
    for j, log in enumerate(logs):
        y = read_log(log).y
        np.testing.assert_allclose(y, ref.trials[j].y_meas, rtol=0, atol=DOB_RTOL * np.max(np.abs(y)))
    capsys.readouterr()


def test_the_machine_as_its_own_process_writes_the_log_of_the_trial(tmp_path):
    """``python -m toolbox machine`` in a fresh process: the same log as run_machine here, bit for bit."""
    scenario = _scenario(tmp_path)
    ff = tmp_path / "u_ff.csv"
    np.savetxt(ff, 0.5 * np.sin(np.arange(1500) * 0.01), fmt="%.17g", header="u_ff", comments="")
    out = tmp_path / "proc.csv"
    subprocess.run([sys.executable, "-m", "toolbox", "machine", str(scenario), "--ff", str(ff), "--log", str(out),
                    "--seed", "9"], check=True, cwd=tmp_path, capture_output=True, text=True)
    lg, here = read_log(out), run_machine(scenario, ff, seed=9)
    assert np.array_equal(lg.y, here.y) and np.array_equal(lg.u_ff, here.u_ff) and np.array_equal(lg.u, here.u)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["seed"] == 9 and meta["dob"] is False and len(meta["ff"]["sha256"]) == 64
    # a fresh seed draws fresh noise; the same seed the same
    assert not np.array_equal(run_machine(scenario, ff, seed=10).y, lg.y)


# ------------------------------------------------------------------------------------------ the table feedforward
def test_a_table_feedforward_replays_the_fixed_feedforward_bit_for_bit(tmp_path):
    """[method] feedforward = "table": the fixed feedforward's u_ff written to a file and replayed, with and
    without the DOB, gives the same run."""
    sc = paper.scenario("fig5b").with_values({"method.estimator": None})
    replay = sc.with_values({"method.feedforward": "table", "feedforward": {"file": "u_ff.csv"}})
    (tmp_path / "replay.toml").write_text(replay.to_toml())
    for m in ("fixed", "fixed+dob"):
        ref = simulate(sc, m)
        np.savetxt(tmp_path / "u_ff.csv", ref.u_ff, fmt="%.17g", header="u_ff", comments="")
        got = simulate(str(tmp_path / "replay.toml"), m.replace("fixed", "table"))
        assert np.array_equal(got.e, ref.e) and np.array_equal(got.u, ref.u), m


@pytest.mark.parametrize("table, err, match", [
    ({"file": "u_ff.csv", "values": [1.0]}, ScenarioKeyError, r"feedforward: expected one of 'file'"),
    ({}, ScenarioKeyError, r"feedforward: expected one of 'file'"),
    ({"values": [1.0, float("nan")]}, Exception, r"feedforward.values"),
    ({"file": "../outside.csv"}, UntrustedPathError, r"feedforward.file = '../outside.csv': the file lies outside"),
])
def test_a_bad_feedforward_table_is_a_named_error(tmp_path, table, err, match):
    from toolbox import validate
    from toolbox.scenario import Scenario

    d = paper.scenario("fig5b").to_dict()
    d["method"]["feedforward"] = "table"
    d["feedforward"] = table
    with pytest.raises(err, match=match):
        validate(Scenario.from_dict(d, base_dir=tmp_path), ["table"])


def test_a_feedforward_of_the_wrong_length_is_refused_before_the_run(tmp_path):
    from toolbox import validate

    sc = paper.scenario("fig5b").with_values({"method.feedforward": "table", "feedforward": {"values": [0.0] * 7}})
    with pytest.raises(Exception, match=r"feedforward.values: 7 values; expected 10000"):
        validate(sc, ["table"])


# ------------------------------------------------------------------------------------------ bad logs and states
@pytest.fixture()
def one_trial(tmp_path):
    scenario = _scenario(tmp_path)
    log = tmp_path / "t.csv"
    write_log(log, run_machine(scenario, seed=3))
    return scenario, log


def _edit(log: Path, tmp_path: Path, fn) -> Path:
    import csv

    rows = list(csv.DictReader(log.open()))
    rows = fn(rows)
    out = tmp_path / "bad.csv"
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return out


@pytest.mark.parametrize("fn, err, match", [
    (lambda rows: [{k: v for k, v in r.items() if k != "u_ff"} for r in rows], TableFileError,
     r"log: missing column 'u_ff'; learn needs the feedforward the trial applied"),
    (lambda rows: [{k: v for k, v in r.items() if k != "r"} for r in rows], TableFileError, r"missing column 'r'"),
    (lambda rows: [{**r, "y": "nan"} if i == 7 else r for i, r in enumerate(rows)], TableFileError,
     r"column 'y' row 8: non-finite value"),
    (lambda rows: [{**r, "t": str(float(r["t"]) * 2)} for r in rows], TableFileError,
     r"its t steps by Ts = 0.008 s; the scenario's Ts = 0.004 s"),
    (lambda rows: [{**r, "t": "0.5"} if i == 100 else r for i, r in enumerate(rows)], TableFileError,
     r"column 't' is not uniform"),
])
def test_a_bad_log_is_a_named_error(one_trial, tmp_path, fn, err, match):
    scenario, log = one_trial
    with pytest.raises(err, match=match):
        learn(scenario, _edit(log, tmp_path, fn))


def test_a_state_of_another_law_scenario_or_length_is_refused(one_trial, tmp_path):
    scenario, log = one_trial
    assert main(["learn", str(scenario), "--log", str(log), "--out", str(tmp_path / "l")]) == 0
    state = tmp_path / "l" / "state"
    with pytest.raises(StateError, match=r"its law is 'inverse', this one's 'ptype'"):
        learn(scenario, log, law="ptype", state=state)
    other = _scenario(tmp_path, name="other_axis")
    with pytest.raises(StateError, match=r"its scenario hash is"):
        learn(other, log, state=state)
    short = _edit(log, tmp_path, lambda rows: rows[:1000])
    with pytest.raises(StateError, match=r"its log length N is 1500, this one's 1000"):
        learn(scenario, short, state=state)
    np.save(state / "u_ff.npy", np.zeros(1500), allow_pickle=False)
    with pytest.raises(StateError, match=r"u_ff.npy does not hash to what state.json records"):
        learn(scenario, log, state=state)
    with pytest.raises(StateError, match=r"no state.json"):
        learn(scenario, log, state=tmp_path)


def test_a_log_from_a_loop_with_another_dob_flag_is_refused(tmp_path):
    scenario = _scenario(tmp_path)
    log = tmp_path / "t.csv"
    write_log(log, run_machine(scenario, seed=3, dob=True))
    with pytest.raises(ScenarioError, match=r"the machine ran with dob = True \(log.json\); the learner's scenario "
                                            r"says \[method\] dob = False"):
        learn(scenario, log)


def test_the_learner_needs_no_reference_and_reports_the_convergence_check(one_trial, tmp_path):
    """A scenario file without [reference] and duration: the log's are used; the first step checks the
    condition (the inverse law on the exact model: sup ~ 0)."""
    import tomllib

    scenario, log = one_trial
    d = tomllib.loads(scenario.read_text())
    d.pop("reference")
    d.pop("duration")
    bare = tmp_path / "bare.toml"
    bare.write_text(tomli_w.dumps(d))
    got = learn(bare, log)
    same = learn(scenario, log)
    assert np.array_equal(got.u_ff, same.u_ff)
    assert got.bound["holds"] and got.bound["sup"] < 1e-6 and got.state.trial == 1
    assert "predicted next trial on the model" in got.report and got.predicted_rms_e < got.rms_e
