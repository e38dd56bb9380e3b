"""The closed-loop experiment (issue 28, item 1): the log is what the loop did, checked against an independent
filter of the logged input through the plant, for both injection points and a constant-velocity ride."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from toolbox import machines, paper
from toolbox.core.systems import coefficients
from toolbox.errors import ScenarioTypeError
from toolbox.sysid import read_log, write_log
from toolbox.sysid.experiment import run_experiment

#: y of the noise-free LTI loop against lfilter of P on the logged u (the loop's own realisation against
#: scipy's direct form, from rest): equal to rounding, relative to max |y|.
Y_RTOL = 1e-9


def _w(N=2048, lines=(3, 7, 11), period=256, amp=0.01):
    k = np.arange(N)
    return amp * sum(np.sin(2 * np.pi * q * k / period + q) for q in lines)


def _quiet(sc):
    return sc.with_values({"reference": {"kind": "sine", "amplitude": 0.0, "omega": 1.0}, "method.estimator": None,
                           "plant.theta": {"kind": "constant", "value": 1.0}})


def test_an_input_injection_is_in_u_and_y_is_the_plant_on_u():
    sc = _quiet(paper.scenario("fig5b"))
    w = _w()
    lg = run_experiment(sc, w)
    assert lg.N == len(w) and lg.Ts == sc.Ts and lg.meta["inject"] == "input"
    np.testing.assert_array_equal(lg.w, w)
    b, a = coefficients(sc.plant_tf)
    b = np.concatenate([np.zeros(len(a) - len(b)), b])   # descending powers of z as powers of z^-1
    y = scipy.signal.lfilter(b, a, lg.u)
    np.testing.assert_allclose(lg.y, y, rtol=0, atol=Y_RTOL * np.max(np.abs(y)))
    assert np.max(np.abs(lg.u_ff)) == 0.0   # method none: the controller alone
    assert np.std(lg.u - w) > 0             # the controller acts on what w does


def test_a_reference_injection_is_on_r_and_reaches_the_feedforward():
    sc = _quiet(paper.scenario("fig5b"))
    w = _w()
    lg = run_experiment(sc, w, inject="reference", method="fixed")
    np.testing.assert_allclose(lg.r, w, rtol=0, atol=1e-15)
    assert np.max(np.abs(lg.u_ff)) > 0   # the fixed inverse sees r + w


def test_a_ride_on_a_constant_velocity_move_and_the_emps_encoder(tmp_path):
    q = 1e-6   # an encoder count [m]
    sc = machines.scenario("emps").with_values({"plant.params.quantization": q})
    w = _w(N=4096, period=512, amp=0.3)
    lg = run_experiment(sc, w, velocity=0.05, meta={"signal": "three sines", "period": 512})
    np.testing.assert_allclose(lg.r, 0.05 * lg.t, rtol=0, atol=1e-15)
    steps = lg.y / q
    assert q > 0 and np.max(np.abs(steps - np.round(steps))) < 1e-6   # the encoder's counts
    write_log(tmp_path, lg)
    back = read_log(tmp_path / "log.csv")
    for c in ("t", "r", "y", "u", "u_ff", "w"):
        np.testing.assert_array_equal(back.column(c), lg.column(c))
    assert back.meta["period"] == 512 and back.meta["inject"] == "input" and back.Ts == sc.Ts


@pytest.mark.parametrize("kwargs, match", [
    ({"inject": "output"}, r"inject = 'output': expected one of input, reference"),
    ({"w": np.array([1.0, np.nan, 2.0])}, r"w: expected a finite 1-D array"),
    ({"velocity": float("inf")}, r"velocity = inf: expected a finite number"),
])
def test_bad_experiments_are_refused_by_name(kwargs, match):
    args = {"w": _w(N=64), **kwargs}
    with pytest.raises(ScenarioTypeError, match=match):
        run_experiment(paper.scenario("fig5b"), **args)


# ------------------------------------------------------------------------------------------ the experiment CLI
def test_the_experiment_command_writes_a_log_that_identify_reads(tmp_path, capsys):
    """``python -m toolbox experiment`` at standstill: the log has every column, log.json the signal; identify
    fits the paper's plant from it (model within 1e-3 of P over the band: noise-free, 3 periods of 500; measured
    2.2e-4: what of the switch-on transient outlasts the dropped first period)."""
    from toolbox.cli import main
    from toolbox.sysid import estimate_frf, read_model

    out = tmp_path / "exp"
    scenario = tmp_path / "paper_plant.toml"   # fig5b with theta held at 1: the LTI plant P
    scenario.write_text(paper.scenario("fig5b").with_values({"plant.theta": {"kind": "constant", "value": 1.0}})
                        .to_toml())
    rc = main(["experiment", str(scenario), "--out", str(out), "--period", "500", "--periods", "3", "--band", "0.5,50",
               "--amplitude", "2", "--seed", "4"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "multisine of 3 x 500 samples" in text and "on standstill" in text
    lg = read_log(out / "log.csv")
    assert lg.N == 1500 and lg.meta["period"] == 500 and lg.meta["seed"] == 4 and lg.meta["inject"] == "input"
    assert lg.meta["band"] == [0.5, 50.0] and np.all(lg.r == 0.0)
    assert abs(np.sqrt(np.mean(lg.w ** 2)) - 2.0) < 1e-9
    assert main(["identify", str(out / "log.csv"), "--out", str(tmp_path / "id"), "--order", "1,2"]) == 0
    model = read_model(tmp_path / "id" / "model.toml")
    P = paper.scenario("fig5b").plant_tf
    assert model.dt == P.dt
    f = estimate_frf(lg).f_hz
    z = np.exp(2j * np.pi * f * P.dt)
    H = np.polyval(coefficients(P)[0], z) / np.polyval(coefficients(P)[1], z)
    Hm = np.polyval(coefficients(model)[0], z) / np.polyval(coefficients(model)[1], z)
    assert np.median(np.abs(Hm / H - 1)) < 1e-3


@pytest.mark.parametrize("args, match", [
    (["--band", "1"], r"--band = '1': expected 2 finite number\(s\) separated by a comma"),
    (["--band", "5,1"], r"band"),
    (["--period", "x"], r"--period = 'x': expected an integer"),
    (["--amplitude", "-1"], r"amplitude"),
    (["--velocity", "0.1", "--keep-reference"], r"--keep-reference and --velocity: give one"),
])
def test_a_bad_experiment_option_is_one_error_line(tmp_path, capsys, args, match):
    from toolbox.cli import main

    assert main(["experiment", "fig5b", "--out", str(tmp_path / "x"), "--period", "64", "--periods", "2",
                 *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert __import__("re").search(match, err)
