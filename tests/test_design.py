"""Design by optimisation: AD gradients through the rolled loop against finite differences; IPOPT tuning."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from toolbox import design, paper
from toolbox.errors import ScenarioKeyError

#: AD gradient vs Richardson-extrapolated central differences (issue: 1e-5 relative)
GRAD_RTOL = 1e-5
#: FD steps, relative to each value: 2% and 1%, combined by Richardson extrapolation.  Smaller steps
#: drown in the cost's rounding noise (the kp direction changes the cost by 1e-11 at h = 1e-4).
FD_STEP = 0.02


def _richardson(f, x, i, h):
    def central(step):
        e = np.zeros_like(x)
        e[i] = step * x[i]
        return (f(x + e) - f(x - e)) / (2 * e[i])
    return (4 * central(h / 2) - central(h)) / 3


#: eq. (44) as the design it is (a filter given by coefficients has no cutoff to differentiate)
Q_62_5 = {"kind": "butterworth", "order": 2, "cutoff_hz": 62.5}


@pytest.mark.parametrize("method, extra, names", [
    ("oracle_raw+dob", {}, ["kp", "kd"]),
    ("vpm+dob", {"method.estimator": "qp", "estimator": {"qp": {"rho": 0.05}}, "method.q_filter": Q_62_5},
     ["kp", "kd", "q_cutoff_hz", "rho"]),
])
def test_ad_gradient_matches_finite_differences_on_fig5b(method, extra, names):
    """The gradient of RMS(e) through the whole rolled run of Fig. 5(b) (the qp estimator with rho > 0, or the
    oracle: no sign or argmin on the path) matches central differences for every component with
    |g_i| > 1e-8 ||g||."""
    sc = paper.scenario("fig5b").with_values(extra)
    J = design.cost_function(sc, method, names)
    x = np.array([p.value for p in design.design_parameters(sc, method, names).values()])
    g = np.asarray(J(x)[1]).ravel()

    def f(v):
        return float(J(v)[0])

    checked = 0
    for i in range(len(names)):
        if abs(g[i]) > 1e-8 * np.linalg.norm(g):
            fd = _richardson(f, x, i, FD_STEP)
            assert abs(fd - g[i]) <= GRAD_RTOL * abs(g[i]), (names[i], g[i], fd)
            checked += 1
    assert checked >= 2


def test_butter2_is_scipy_butter():
    import casadi as ca

    for fc in (2.0, 20.0, 62.5, 110.0):
        b, a = design.butter2(ca.DM(fc), 0.004)
        bs, as_ = scipy.signal.butter(2, fc, fs=250.0)
        np.testing.assert_allclose(np.asarray(b).ravel(), bs, atol=1e-14)
        np.testing.assert_allclose(np.asarray(a).ravel(), as_[1:] / as_[0], atol=1e-14)


def test_non_smooth_settings_are_refused_with_a_pointer_to_grid_search():
    with pytest.raises(ScenarioKeyError, match=r"'kappa' is not a smooth parameter.*grid_search"):
        design.cost_function(paper.scenario("fig5b"), "vpm+dob", ["kappa"])
    with pytest.raises(ScenarioKeyError, match=r"the qp estimator's rho is not part of this loop"):
        design.gradient(paper.scenario("fig5b"), "vpm+dob", ["rho"])


def test_tune_by_ipopt_lowers_the_training_cost_and_keeps_the_loop_stable():
    train = [paper.scenario("fig5b").with_values({"duration": 4.0, "method.q_d_filter":
                                                  {"kind": "butterworth", "order": 2, "cutoff_hz": 10.0}})]
    test = [paper.scenario("fig5e").with_values({"duration": 8.0, "method.q_d_filter":
                                                 {"kind": "butterworth", "order": 2, "cutoff_hz": 10.0}})]
    res = design.tune(train, test, "fixed+dob", ["kd", "q_d_cutoff_hz"],
                      box={"kd": (5.0, 20.0), "q_d_cutoff_hz": (2.0, 100.0)}, radius=0.9995, max_iter=6)
    assert res.train_after[0] < res.train_before[0]
    assert res.radius_after <= 0.9995 + 1e-9
    assert np.all(res.optimum >= [5.0, 2.0]) and np.all(res.optimum <= [20.0, 100.0])
    assert len(res.test_after) == 1 and np.isfinite(res.test_after[0])


def test_grid_search_for_non_smooth_settings():
    scs = [paper.scenario("fig5c").with_values({"duration": 4.0})]
    out = design.grid_search(scs, "vpm+dob", {"bounds_width": [0.4, 1.0], "estimator.seek.kappa": [1e-3, 1e-2]})
    assert len(out["rows"]) == 4
    assert out["best"]["mean_rms_e"] == min(r["mean_rms_e"] for r in out["rows"])


def test_design_cli(tmp_path):
    import json
    import subprocess
    import sys

    import tomli_w

    spec = {"method": "fixed+dob", "parameters": ["kd"], "train": ["short.toml"], "box": {"kd": [5.0, 15.0]},
            "max_iter": 3}
    short = paper.scenario("fig5b").with_values({"duration": 2.0})
    (tmp_path / "short.toml").write_text(tomli_w.dumps(short.to_dict()))
    f = tmp_path / "d.toml"
    f.write_text(tomli_w.dumps(spec))
    p = subprocess.run([sys.executable, "-m", "toolbox", "design", str(f), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    res = json.loads((tmp_path / "o" / "design.json").read_text())
    assert 5.0 <= res["optimum"][0] <= 15.0 and res["train_after"][0] <= res["train_before"][0]
    f.write_text(tomli_w.dumps({**spec, "parameters": ["kappa"], "box": {"kappa": [0, 1]}}))
    p = subprocess.run([sys.executable, "-m", "toolbox", "design", str(f), "--out", str(tmp_path / "o2")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "not a smooth parameter" in p.stderr


def _uz_plant():
    from toolbox.studies import unstable_zero as uz

    return uz.scenario(uz.Config(duration=2.0), "sine (41)")


def test_fir_inverse_is_optimal_has_unit_dc_gain_and_beats_zpetc_in_band():
    """The FIR inverse of the unstable-zero servo: unit DC gain (its integrator factored out), no feasible
    perturbation lowers the objective (optimality of the equality-constrained least squares), and in
    the design band its error |z^p G P - 1| is below ZPETC's (which is optimal only in phase)."""
    from toolbox.analysis import freq_response
    from toolbox.parts.feedforward import approximate_inverse

    sc = _uz_plant()
    P, Ts = sc.plant_tf, sc.Ts
    out = design.fir_inverse(P, taps=30, preview=10, w_max=300.0)
    G, p = out["tf"], out["preview"]
    # DC: P = num / ((z - 1) den~) and h = (1 - z^-1) * h~, so the DC gain is num(1) / den'(1) * sum(h~)
    from toolbox.core.systems import coefficients

    num, den = coefficients(P)
    h_tilde = np.cumsum(out["h"])[:-1]
    assert abs(np.polyval(num, 1.0) / np.polyval(np.polyder(den), 1.0) * np.sum(h_tilde) - 1.0) < 1e-9
    w = out["w"]
    z = np.exp(1j * w * Ts)
    err_fir = np.abs(freq_response(G * P, w, Ts) * z ** p - 1)
    Gz, pz = approximate_inverse(P, "zpetc")
    err_z = np.abs(freq_response(Gz * P, w, Ts) * z ** pz - 1)
    assert np.sqrt(np.mean(err_fir ** 2)) < 1.5e-3 * np.sqrt(np.mean(err_z ** 2))  # was 0.01; measured 4.8e-4
    # optimality: random perturbations along the constraint (sum of h~ fixed) never lower the objective

    def objective(h):
        Gh = np.polyval(h[::-1], 1 / z)  # sum h_i z^-i
        return float(np.sum(np.abs(np.asarray(P(z)).ravel() * Gh * z ** p - 1) ** 2))

    base = objective(out["h"])
    rng = np.random.default_rng(0)
    for _ in range(20):
        d = rng.standard_normal(29)
        d -= d.mean()
        dh = np.convolve([1.0, -1.0], d) * 1e-3 * np.max(np.abs(out["h"]))
        assert objective(out["h"] + dh) >= base * (1 - 1e-9)


def test_fir_inverse_qp_respects_a_bound_on_u_ff():
    from toolbox.core.signals import reference_signal

    sc = _uz_plant()
    r = reference_signal(sc.reference, sc.N, 8, sc.Ts)
    free = design.fir_inverse(sc.plant_tf, taps=20, preview=8, w_max=200.0, u_max=1e6, reference=r)
    peak = np.max(np.abs(np.convolve(r, free["h"])[8: 8 + sc.N]))
    bounded = design.fir_inverse(sc.plant_tf, taps=20, preview=8, w_max=200.0, u_max=0.5 * peak, reference=r)
    u = np.convolve(r, bounded["h"])[8: 8 + sc.N]
    assert np.max(np.abs(u)) <= 0.5 * peak * (1 + 1e-5)
    assert "QP" in bounded["status"] and bounded["objective"] >= free["objective"]
