"""System identification from logs (issue 28, items 1-4): excitation signals, the FRF, the parametric fits and
``python -m toolbox identify``.

The test data are simulated here with ``scipy.signal.lfilter`` (closed loops as the polynomial ratios P S, S and
C S), independently of the toolbox's loop.  Every tolerance is a named constant with the value measured when it
was set.
"""

from __future__ import annotations

import hashlib
import json
import warnings

import control
import numpy as np
import pytest
import scipy.signal

from toolbox.cli import main
from toolbox.errors import ScenarioKeyError, ScenarioTypeError, TableFileError
from toolbox.sysid import (
    ClosedLoopBiasWarning,
    crest_factor,
    estimate_frf,
    fit,
    fit_frf,
    fit_oe,
    identify,
    log_chirp,
    multisine,
    read_log,
    read_model,
    write_log,
)

Ts = 1e-3
#: The noise-free FRF against the true response at the lines (brief: 1e-3; measured 3.8e-14 open loop, 1.1e-12
#: closed loop).
FRF_NOISE_FREE_RTOL = 1e-3
#: A noise-free fit's coefficients against the true ones (brief: 1e-6; measured 1.5e-14 discrete, 1.7e-12 with
#: the integrator and the delay folded out, 1.6e-12 OE).
COEFF_ATOL = 1e-6
#: The noisy closed-loop experiment: noise on y of this fraction of y's RMS (brief: >= 5e-4).
NOISE_FRACTION = 1e-2
#: ... the model's response against the truth over the excited band: median (brief 1 %; measured 0.026 %) and
#: 90th percentile (brief 3 %; measured 0.090 %); the FRF's median (brief 2 %; measured 0.85 %).
MODEL_MEDIAN_RTOL, MODEL_P90_RTOL, FRF_MEDIAN_RTOL = 0.01, 0.03, 0.02
#: ... the variance is calibrated: mean |FRF - truth|^2 / variance (1 ideally; measured 1.06).
VARIANCE_RATIO_RANGE = (0.7, 1.4)
#: The multisine's crest factor after the swapping (measured 1.64 on 407 lines from random phases; 3.4 before).
CREST_MAX = 1.75
#: Welch on a closed loop with heavy noise (twice y's noise-free RMS): the indirect estimate's median relative error
#: (measured 0.063) and the direct one's, biased (measured 0.41).
INDIRECT_MEDIAN_RTOL, DIRECT_MEDIAN_MIN = 0.1, 0.3


# ------------------------------------------------------------------------------------------ test systems
def _pad(num, den):
    return np.concatenate([np.zeros(len(den) - len(num)), num])


def motion_plant(delay: int = 0):
    """1/(s (tau s + 1)) * K wn^2 / (s^2 + 2 zeta wn s + wn^2), ZOH at Ts, times z^-delay: (num, den) in z."""
    tau, wn, zeta = 0.005, 2 * np.pi * 120, 0.05
    Pc = control.tf([100.0 * wn ** 2], np.polymul([tau, 1, 0], [1, 2 * zeta * wn, wn ** 2]))
    Pd = control.sample_system(Pc, Ts, "zoh")
    return Pc, np.asarray(Pd.num[0][0]), np.concatenate([Pd.den[0][0], np.zeros(delay)])


def controller():
    """A PD (zero at 2 Hz) with a lowpass at 20 Hz, Tustin: crossover near 5 Hz, gain margin 6.7."""
    Cd = control.sample_system(control.tf([0.11 * 0.08, 0.11], [1 / (2 * np.pi * 20), 1]), Ts, "tustin")
    return np.asarray(Cd.num[0][0]), np.asarray(Cd.den[0][0])


def closed_loop(w, noise, plant=None):
    """u = S (w - C n), y = P S w + S n: the plant held by :func:`controller`, w at the plant input, n on y."""
    nP, dP = plant if plant is not None else motion_plant()[1:]
    nC, dC = controller()
    dcl = np.polyadd(np.polymul(dP, dC), np.polymul(nP, nC))
    assert np.max(np.abs(np.roots(dcl))) < 1.0

    def lf(num, x):
        return scipy.signal.lfilter(_pad(num, dcl), dcl, x)

    u = lf(np.polymul(dP, dC), w) - lf(np.polymul(nC, dP), noise)
    y = lf(np.polymul(nP, dC), w) + lf(np.polymul(dP, dC), noise)
    return u, y


def open_loop(num, den, u):
    return scipy.signal.lfilter(_pad(num, den), den, u)


def truth(num, den, f_hz):
    z = np.exp(2j * np.pi * np.asarray(f_hz) * Ts)
    return np.polyval(num, z) / np.polyval(den, z)


STABLE_NUM = np.array([0.2, -0.1, 0.05, 0.01])
STABLE_DEN = np.real(np.poly([0.9 * np.exp(0.3j), 0.9 * np.exp(-0.3j), 0.7, 0.5]))


def _t(n):
    return np.arange(n) * Ts


def motion_experiment(noise_fraction: float, periods: int = 9, period: int = 2000, seed: int = 3):
    """The closed-loop periodic experiment: w a multisine 0.5 .. 200 Hz, noise on y (seeded)."""
    ms = multisine(period, Ts=Ts, band=(0.5, 200.0), periods=periods, seed=seed)
    w = ms.signal
    y0 = closed_loop(w, np.zeros_like(w))[1]
    n = np.random.default_rng(seed + 100).normal(0.0, noise_fraction * np.sqrt(np.mean(y0 ** 2)), len(w))
    u, y = closed_loop(w, n)
    return {"t": _t(len(w)), "r": np.zeros_like(w), "u": u, "y": y, "w": w}, ms


# ------------------------------------------------------------------------------------------ excitation
def test_the_multisine_is_periodic_excites_its_lines_only_and_has_a_low_crest_factor():
    ms = multisine(4096, Ts=Ts, band=(0.5, 100.0), periods=3, seed=1, amplitude=0.3)
    P = ms.period
    assert len(ms.signal) == 3 * P and np.array_equal(ms.signal[:P], ms.signal[2 * P:])
    assert ms.f_hz.min() >= 0.5 and ms.f_hz.max() <= 100.0 and len(ms.lines) == 407
    assert np.sqrt(np.mean(ms.signal ** 2)) == pytest.approx(0.3, rel=1e-12)
    X = np.abs(np.fft.rfft(ms.signal[:P]))
    off = np.setdiff1d(np.arange(len(X)), ms.lines)
    assert X[off].max() < 1e-12 * X[ms.lines].min()
    assert np.ptp(X[ms.lines]) < 1e-9 * X[ms.lines].max()          # flat
    assert ms.crest_factor == pytest.approx(crest_factor(ms.signal)) and ms.crest_factor < CREST_MAX
    assert crest_factor(multisine(4096, Ts=Ts, band=(0.5, 100.0), iterations=0, seed=1).signal) > 3.0
    peak = multisine(1024, lines=[3, 5, 7], scale="peak", amplitude=2.0, seed=None)
    assert np.max(np.abs(peak.signal)) == pytest.approx(2.0, rel=1e-12)
    again = multisine(4096, Ts=Ts, band=(0.5, 100.0), periods=3, seed=1, amplitude=0.3)
    assert np.array_equal(again.signal, ms.signal)
    assert not np.array_equal(multisine(4096, Ts=Ts, band=(0.5, 100.0), seed=2).signal, ms.signal[:P])
    assert ms.meta["period"] == P and ms.meta["lines"] == [int(k) for k in ms.lines] and ms.meta["Ts"] == Ts
    sch = multisine(4096, Ts=Ts, band=(0.5, 100.0), phases="schroeder")
    assert sch.crest_factor < CREST_MAX


def test_the_log_chirp_sweeps_its_band_from_zero():
    c = log_chirp(2.0, 200.0, 4.0, Ts, amplitude=0.5)
    assert len(c.signal) == 4000 and abs(c.signal[0]) < 1e-12 and np.max(np.abs(c.signal)) <= 0.5
    # a log sweep spends (f2 - f1) T / ln(f2 / f1) cycles (a linear one would spend (f1 + f2) T / 2 = 404)
    crossings = np.count_nonzero(np.diff(np.signbit(c.signal[1:])))
    assert crossings == pytest.approx(2 * (200.0 - 2.0) * 4.0 / np.log(100.0), abs=3)
    with pytest.raises(ScenarioTypeError, match="Nyquist"):
        log_chirp(2.0, 600.0, 1.0, Ts)


@pytest.mark.parametrize("kwargs, match", [
    ({"band": (300.0, 100.0)}, "f1 <= f2"),
    ({"band": (600.0, 700.0)}, "holds no line"),
    ({"lines": [0, 3]}, r"lines\[0\]"),
    ({"lines": [3, 3]}, "twice"),
    ({"band": (1.0, 2.0), "lines": [3]}, "one of"),
    ({"band": (1.0, 2.0), "scale": "max"}, "scale"),
])
def test_a_bad_multisine_is_a_named_error(kwargs, match):
    with pytest.raises((ScenarioTypeError, ScenarioKeyError), match=match):
        multisine(1000, Ts=Ts, **kwargs)


# ------------------------------------------------------------------------------------------ the FRF
def test_the_noise_free_frf_is_the_true_response_at_the_lines_open_and_closed_loop():
    ms = multisine(1024, Ts=Ts, band=(1.0, 450.0), periods=3, seed=1)
    y = open_loop(STABLE_NUM, STABLE_DEN, ms.signal)
    frf = estimate_frf({"t": _t(len(y)), "u": ms.signal, "y": y}, period=1024)
    assert frf.variance is not None and frf.coherence is None and frf.averages == 2
    assert np.max(np.abs(frf.response / truth(STABLE_NUM, STABLE_DEN, frf.f_hz) - 1)) < FRF_NOISE_FREE_RTOL
    assert frf.frd.dt == Ts and np.allclose(frf.frd.omega, 2 * np.pi * frf.f_hz)
    assert np.array_equal(frf.lines, ms.lines)

    data, ms = motion_experiment(0.0, periods=4)
    _, nP, dP = motion_plant()
    frf = estimate_frf(read_log(data, ms.meta))
    assert "indirect" in frf.method and frf.averages == 3
    assert np.max(np.abs(frf.response / truth(nP, dP, frf.f_hz) - 1)) < FRF_NOISE_FREE_RTOL
    # the first period holds the loop's switch-on transient: kept, it leaks into the lines
    kept = estimate_frf(read_log(data, ms.meta), transient_periods=0)
    assert np.max(np.abs(kept.response / truth(nP, dP, kept.f_hz) - 1)) > 10 * FRF_NOISE_FREE_RTOL


def test_the_noisy_closed_loop_experiment_gives_the_plant_within_the_issue_bounds():
    """An integrator, a motor lag and a resonance (zeta = 0.05) in closed loop, w at the plant input, noise of
    NOISE_FRACTION of y's RMS on y, 8 periods averaged (9 logged, the first dropped as the transient)."""
    data, ms = motion_experiment(NOISE_FRACTION)
    _, nP, dP = motion_plant()
    frf = estimate_frf(read_log(data, ms.meta))
    assert frf.averages == 8
    G = truth(nP, dP, frf.f_hz)
    assert np.median(np.abs(frf.response / G - 1)) < FRF_MEDIAN_RTOL
    ratio = np.mean(np.abs(frf.response - G) ** 2 / frf.variance)
    assert VARIANCE_RATIO_RANGE[0] < ratio < VARIANCE_RATIO_RANGE[1]
    for ft in (fit_frf(frf, 3, 4), fit_frf(frf, 3, 4, integrators=1), fit_frf(frf)):
        rel = np.abs(ft.response(frf.f_hz) / G - 1)
        assert (ft.nb, ft.na) == (3, 4) and ft.stable
        assert np.median(rel) < MODEL_MEDIAN_RTOL and np.percentile(rel, 90) < MODEL_P90_RTOL, ft.method


def test_without_w_a_closed_loop_log_gives_the_bias_warning_and_an_open_loop_log_does_not():
    data, ms = motion_experiment(NOISE_FRACTION, periods=3)
    no_w = {k: v for k, v in data.items() if k != "w"}
    with pytest.warns(ClosedLoopBiasWarning, match="biased"):
        est = estimate_frf(read_log(no_w, ms.meta))
    assert "direct" in est.method
    with pytest.warns(ClosedLoopBiasWarning):   # the log says so, whatever its columns
        estimate_frf(read_log({k: no_w[k] for k in ("t", "u", "y")}, {**ms.meta, "loop": "closed"}))
    ol = multisine(1024, Ts=Ts, band=(1.0, 400.0), periods=2)
    y = open_loop(STABLE_NUM, STABLE_DEN, ol.signal)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        estimate_frf({"t": _t(len(y)), "u": ol.signal, "y": y}, period=1024, transient_periods=0)
        estimate_frf(read_log(data, ms.meta))   # w logged: the indirect estimate, no warning


def test_welch_with_w_is_not_biased_by_the_fed_back_noise_and_the_direct_estimate_is():
    """Non-periodic: white w at the plant input, heavy noise on y (its power fed back through C dominates u at
    low frequency): csd(w, y) / csd(w, u) stays on the plant, S_uy / S_uu goes to -1/C."""
    rng = np.random.default_rng(5)
    N = 2 ** 16
    w = rng.normal(0.0, 1.0, N)
    y0 = closed_loop(w, np.zeros(N))[1]
    n = rng.normal(0.0, 2.0 * np.std(y0), N)
    u, y = closed_loop(w, n)
    _, nP, dP = motion_plant()
    data = {"t": _t(N), "r": np.zeros(N), "u": u, "y": y}
    ind = estimate_frf({**data, "w": w}, nperseg=1024)
    assert ind.coherence is not None and ind.variance is None and "csd(w,y)/csd(w,u)" in ind.method
    band = (ind.f_hz >= 1.0) & (ind.f_hz <= 20.0)
    assert np.median(np.abs(ind.response / truth(nP, dP, ind.f_hz) - 1)[band]) < INDIRECT_MEDIAN_RTOL
    with pytest.warns(ClosedLoopBiasWarning):
        direct = estimate_frf(data, nperseg=1024)
    assert np.median(np.abs(direct.response / truth(nP, dP, direct.f_hz) - 1)[band]) > DIRECT_MEDIAN_MIN


def test_welch_on_an_open_loop_chirp_has_the_response_and_a_high_coherence():
    c = log_chirp(5.0, 300.0, 16.0, Ts)
    y = open_loop(STABLE_NUM, STABLE_DEN, c.signal)
    est = estimate_frf({"t": _t(len(y)), "u": c.signal, "y": y}, nperseg=512)
    band = (est.f_hz > 10) & (est.f_hz < 250)
    assert np.median(est.coherence[band]) > 0.99
    assert np.median(np.abs(est.response / truth(STABLE_NUM, STABLE_DEN, est.f_hz) - 1)[band]) < 0.02


# ------------------------------------------------------------------------------------------ bad logs
def _good(n=3000):
    ms = multisine(1000, Ts=Ts, band=(1.0, 300.0), periods=n // 1000)
    return {"t": _t(len(ms.signal)), "u": ms.signal, "y": open_loop(STABLE_NUM, STABLE_DEN, ms.signal)}


@pytest.mark.parametrize("change, match", [
    (lambda d: d.pop("y"), "missing column 'y'"),
    (lambda d: d["u"].__setitem__(7, np.nan), "column 'u' row 8: non-finite"),
    (lambda d: d["t"].__setitem__(slice(100, None), d["t"][100:] + 0.5 * Ts), "not uniform"),
    (lambda d: d["u"].__setitem__(slice(None), 1.5), "column 'u' is constant"),
    (lambda d: d.__setitem__("w", np.zeros_like(d["u"])), "column 'w' is zero"),
])
def test_a_bad_log_is_a_named_error(change, match):
    d = _good()
    change(d)
    with pytest.raises(TableFileError, match=match):
        estimate_frf(d, period=1000)


def test_a_log_shorter_than_a_period_and_a_bad_period_are_named_errors():
    d = _good()
    with pytest.raises(TableFileError, match="too short for one period of 4000"):
        estimate_frf(d, period=4000)
    with pytest.raises(TableFileError, match="transient_periods"):
        estimate_frf({k: v[:1500] for k, v in d.items()}, period=1000)
    with pytest.raises(ScenarioTypeError, match="period"):
        estimate_frf(d, period=1.5)
    with pytest.raises(TableFileError, match="column 'u' is constant"):
        fit_oe({**d, "u": np.zeros(3000)}, 1, 2)


# ------------------------------------------------------------------------------------------ fits
def test_the_fit_recovers_a_known_4th_order_plant_and_selects_its_order():
    ms = multisine(1024, Ts=Ts, band=(1.0, 450.0), periods=3, seed=1)
    frf = estimate_frf({"t": _t(3072), "u": ms.signal, "y": open_loop(STABLE_NUM, STABLE_DEN, ms.signal)},
                       period=1024)
    ft = fit_frf(frf, 3, 4)
    assert np.max(np.abs(ft.num - STABLE_NUM)) < COEFF_ATOL and np.max(np.abs(ft.den - STABLE_DEN)) < COEFF_ATOL
    assert ft.stable and ft.unstable_poles.size == 0 and isinstance(ft.tf, control.TransferFunction)
    chosen = fit_frf(frf)
    assert (chosen.nb, chosen.na) == (3, 4) and set(chosen.criterion["table"]) >= {"0,1", "3,4", "7,8"}
    assert np.max(np.abs(chosen.den - STABLE_DEN)) < COEFF_ATOL


def test_the_motion_plant_with_a_delay_and_a_fixed_integrator_is_recovered_and_counted_stable():
    Pc, nP, dP = motion_plant(delay=2)
    ms = multisine(2000, Ts=Ts, band=(0.5, 300.0), periods=3, seed=1)
    frf = estimate_frf({"t": _t(6000), "u": ms.signal, "y": open_loop(nP, dP, ms.signal)}, period=2000)
    ft = fit_frf(frf, 3, 4, delay=2, integrators=1)
    assert np.max(np.abs(ft.num - nP)) < COEFF_ATOL and np.max(np.abs(ft.den - dP)) < COEFF_ATOL
    assert ft.den[-2:].tolist() == [0.0, 0.0] and ft.stable        # the delay folded in; z = 1 is no instability
    free = fit_frf(frf, 3, 4, delay=2)
    assert free.stable and np.max(np.abs(free.den - dP)) < COEFF_ATOL
    # continuous: 1 / (s (tau s + 1)) * wn^2 / (...), no zeros, sampled by ZOH with the delay
    cont = fit_frf(frf, 0, 4, delay=2, integrators=1, continuous=True)
    c_den = np.asarray(Pc.den[0][0]) / Pc.den[0][0][0]
    assert np.allclose(cont.continuous.den[0][0], c_den, rtol=COEFF_ATOL)
    assert cont.continuous.num[0][0][-1] == pytest.approx(Pc.num[0][0][-1] / Pc.den[0][0][0], rel=COEFF_ATOL)
    assert np.max(np.abs(cont.den - dP)) < COEFF_ATOL


def test_an_unstable_fit_is_flagged():
    den = np.real(np.poly([1.05, 0.5]))
    frf_src = multisine(512, Ts=Ts, band=(5.0, 400.0), periods=1, seed=0)
    z = np.exp(1j * 2 * np.pi * frf_src.f_hz * Ts)
    from toolbox.sysid.frf import FRFEstimate

    G = np.polyval([1.0], z) / np.polyval(den, z)
    frf = FRFEstimate(frd=control.FrequencyResponseData(G, 2 * np.pi * frf_src.f_hz, dt=Ts), f_hz=frf_src.f_hz,
                      coherence=None, variance=None, lines=frf_src.lines, method="synthetic", Ts=Ts, period=512,
                      averages=1)
    ft = fit_frf(frf, 0, 2)
    assert not ft.stable and ft.unstable_poles.real == pytest.approx([1.05], rel=1e-9)


def test_the_output_error_fit_recovers_the_plant_and_warns_in_closed_loop():
    ms = multisine(1024, Ts=Ts, band=(1.0, 450.0), periods=3, seed=1)
    ft = fit({"t": _t(3072), "u": ms.signal, "y": open_loop(STABLE_NUM, STABLE_DEN, ms.signal)}, 3, 4,
             method="oe")
    assert ft.method.startswith("oe") and ft.stable
    assert np.max(np.abs(ft.num - STABLE_NUM)) < COEFF_ATOL and np.max(np.abs(ft.den - STABLE_DEN)) < COEFF_ATOL
    data, ms = motion_experiment(NOISE_FRACTION)
    with pytest.warns(ClosedLoopBiasWarning, match="output-error"):
        oe = fit_oe(read_log(data, ms.meta), 3, 4, integrators=1)
    _, nP, dP = motion_plant()
    rel = np.abs(oe.response(ms.f_hz) / truth(nP, dP, ms.f_hz) - 1)
    assert np.median(rel) < MODEL_MEDIAN_RTOL


@pytest.mark.parametrize("kwargs, match", [
    ({"nb": 4, "na": 4}, "nb < na"),
    ({"nb": 3}, "both nb and na"),
    ({"nb": 1, "na": 2, "integrators": 3}, "integrators"),
    ({"nb": 1, "na": 2, "delay": -1}, "delay"),
    ({"nb": 1, "na": 2, "method": "arx"}, "method"),
])
def test_bad_fit_options_are_named_errors(kwargs, match):
    with pytest.raises((ScenarioTypeError, ScenarioKeyError), match=match):
        fit(_good(), period=1000, **kwargs)


# ------------------------------------------------------------------------------------------ the CLI
@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    d = tmp_path_factory.mktemp("log")
    data, ms = motion_experiment(NOISE_FRACTION, periods=5)
    csv_path, _ = write_log(d, read_log(data, ms.meta))
    return csv_path


def test_identify_writes_the_model_bit_for_bit_and_its_files(logged, tmp_path, capsys):
    out = tmp_path / "id"
    assert main(["identify", str(logged), "--out", str(out), "--order", "3,4", "--integrators", "1"]) == 0
    assert "nb = 3, na = 4" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} == {"model.toml", "frf.csv", "report.md", "fit.png", "manifest.json"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = identify(logged, tmp_path / "again", order=(3, 4), integrators=1, plot=False)
    tf = read_model(out / "model.toml")
    assert np.array_equal(tf.num[0][0], again.fit.num) and np.array_equal(tf.den[0][0], again.fit.den)
    assert tf.dt == read_log(logged).Ts
    assert (out / "frf.csv").read_text().splitlines()[0] == "f_hz,re,im,variance"
    rows = np.loadtxt(out / "frf.csv", delimiter=",", skiprows=1)
    assert np.array_equal(rows[:, 1] + 1j * rows[:, 2], again.frf.response)
    man = json.loads((out / "manifest.json").read_text())
    assert man["log"]["sha256"] == hashlib.sha256(logged.read_bytes()).hexdigest()
    assert man["settings"]["order"] == [3, 4] and man["packages"]["control"] == control.__version__
    assert "Poles" in (out / "report.md").read_text()


def test_identify_oe_and_the_warning_line(logged, tmp_path, capsys):
    assert main(["identify", str(logged), "--out", str(tmp_path / "oe"), "--order", "3,4", "--integrators", "1",
                 "--method", "oe"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warning: output-error fit of a closed-loop log")
    assert "warning: output-error" in (tmp_path / "oe" / "report.md").read_text()


@pytest.mark.parametrize("make, args, match", [
    (lambda p: p.write_text("t,u\n0,1\n"), [], "missing column 'y'"),
    (lambda p: p.write_text("t,u,y\n" + "".join(f"{k * 1e-3},{1.0},{k}\n" for k in range(100))), [],
     "column 'u' is constant"),
    (lambda p: p.write_text("t,u,y\n" + "".join(f"{k * 1e-3},nan,0\n" for k in range(100))), [], "non-finite"),
    (None, ["--order", "4,3"], "nb < na"),
    (None, ["--order", "x"], "--order"),
    (None, ["--delay", "two"], "--delay"),
    (None, ["--period", "100000"], "too short for one period"),
    (None, ["--method", "arx"], "method"),
])
def test_a_bad_log_or_option_is_one_error_line_and_exit_2(logged, tmp_path, capsys, make, args, match):
    path = logged
    if make is not None:
        path = tmp_path / "bad.csv"
        make(path)
    assert main(["identify", str(path), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and match in err[0], err


def test_read_model_refuses_a_bad_file(tmp_path):
    p = tmp_path / "model.toml"
    p.write_text("Ts = 0.001\n[model]\nnum = [1.0]\n")
    with pytest.raises(ScenarioKeyError, match="den"):
        read_model(p)
    p.write_text("Ts = 0.001\n[model]\nnum = [1.0]\nden = [1.0, -0.5]\ngain = 2\n")
    with pytest.raises(ScenarioKeyError, match="gain"):
        read_model(p)
