"""The ILC law ``nlp`` (issue 30, item 1): norm-optimal ILC on the nominal model as a CasADi NLP.

Each claim is computed two ways: the NLP's step against the lifted norm-optimal law's closed form (an LTI
plant, output correction, no regularisation, matched weights), the correction against a disturbance injected
into the model's own loop, the solution's KKT conditions from the NLP's expressions differentiated here.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest

from toolbox import machines, paper, simulate
from toolbox.errors import ModelError, ScenarioError
from toolbox.parts.ilc import ILCSettings, NLPSettings, NormOptimalUpdate
from toolbox.run.nlp_ilc import NLPUpdate
from toolbox.run.trials import run_trials
from toolbox.scenario import Scenario

#: One nlp step against the lifted step (issue 30: 1e-6; measured 6.7e-13 with IPOPT's tol 1e-12).
LIFTED_RTOL = 1e-6
#: The actuator limit on the model (issue 30: 1e-9; bound_relax_factor = 0).
LIMIT_ATOL = 1e-9
#: The correction against the injected disturbance (issue 30: 1e-6).
CORRECTION_RTOL = 1e-6
#: The KKT residuals relative to the objective's gradient (IPOPT's tol 1e-10 here), and the complementarity
#: lambda_i (limit - |u_i|) of the objective scaled to order one (measured 5.5e-11: the barrier's end).
KKT_RTOL, COMPLEMENTARITY = 1e-6, 1e-8


def _fig5b(**values):
    return paper.scenario("fig5b").with_values({"duration": 2.0, "method.estimator": None, **values})


def test_one_nlp_step_equals_the_lifted_norm_optimal_step_on_an_lti_plant():
    sc = _fig5b()
    res = simulate(sc, "none")
    lifted = NormOptimalUpdate(sc, ILCSettings(law="norm_optimal", weight_du=1e-3), sc.N)
    u_lifted = lifted(res.e_meas, np.zeros(sc.N))
    s = ILCSettings(law="nlp", nlp=NLPSettings(weight_dt=lifted.w_du, relative=False, tol=1e-12))
    nl = NLPUpdate(sc, s, sc.N)
    u = nl.update(res.r, res.y_meas, res.u, np.zeros(sc.N))
    assert np.linalg.norm(u - u_lifted) / np.linalg.norm(u_lifted) < LIFTED_RTOL


@pytest.fixture(scope="module")
def limited():
    """fig5b with the drive limited to |u| <= 3 (the unconstrained step needs more): one nlp step."""
    sc = _fig5b(actuator={"limit": 3.0})
    res = simulate(sc, "none")
    nl = NLPUpdate(sc, ILCSettings(law="nlp", nlp=NLPSettings(tol=1e-10)), sc.N)
    nl.update(res.r, res.y_meas, res.u, np.zeros(sc.N))
    return nl


def test_the_limit_holds_on_the_model(limited):
    u = limited.last["u"]
    assert np.max(np.abs(u)) <= 3.0 + LIMIT_ATOL
    assert np.sum(np.abs(u) >= 3.0 - 1e-6) >= 10   # and it acts


def test_the_ipopt_solution_satisfies_its_kkt_conditions(limited):
    nlp, last = limited.nlp, limited.last
    lam = ca.MX.sym("lam", nlp["g"].size1())
    grad = ca.Function("grad", [nlp["x"], nlp["p"], lam], [ca.gradient(nlp["f"] + ca.dot(lam, nlp["g"]), nlp["x"]),
                                                          ca.gradient(nlp["f"], nlp["x"]), nlp["g"]])
    gl, gf, g = (np.asarray(v, float).ravel() for v in grad(last["x"], last["p"], last["lam_g"]))
    scale = np.max(np.abs(gf))
    assert np.max(np.abs(gl + last["lam_x"])) <= KKT_RTOL * scale              # stationarity
    nx_N = limited.loop.nx * limited.N
    assert np.max(np.abs(g[:nx_N])) <= 1e-9                                   # the dynamics' gaps
    u, lg = g[nx_N:], last["lam_g"][nx_N:]
    assert np.all(np.abs(u) <= 3.0 + LIMIT_ATOL)
    slack = 3.0 - np.abs(u)
    assert np.all(lg * np.sign(u) >= -KKT_RTOL * scale)          # a multiplier pushes towards its own bound
    assert np.max(np.abs(lg) * slack) <= COMPLEMENTARITY          # lambda_i (3 - |u_i|) ~ 0
    assert np.sum(np.abs(lg) > 1e-3 * scale) >= 10               # and the bound acts


@pytest.mark.parametrize("case", ["lti", "emps"])
def test_the_correction_recovers_a_known_additive_output_disturbance(case):
    """Noise-free: the model's own loop with an output disturbance alpha (a slow sine plus a step) gives y and u;
    the correction from (y, u) alone is alpha."""
    sc = _fig5b() if case == "lti" else machines.scenario("emps").with_values({"duration": 1.0,
                                                                               "method.estimator": None})
    nl = NLPUpdate(sc, ILCSettings(law="nlp"), sc.N)
    t = np.arange(sc.N) * sc.Ts
    alpha = 1e-3 * np.sin(3 * t) + 2e-4 * (t > 0.5)
    W = nl._W0.copy()
    exo = nl.loop.exo_index
    W[exo["noise"], :] = alpha
    W[exo["u_ff_table"], :] = 0.1 * np.sin(5 * t)
    _, out = nl.loop.rolled(sc.N)(nl._x0, W, nl._p0)
    out = np.asarray(out, float)
    rec = nl.loop.record
    y_meas, u = out[rec.index("y_meas")], out[rec.index("u")]
    got = nl.correction(y_meas, u)
    assert np.linalg.norm(got - alpha) / np.linalg.norm(alpha) < CORRECTION_RTOL


def test_the_correction_is_regularised_by_its_first_difference():
    sc = _fig5b()
    res = simulate(sc.with_values({"noise": {"sigma": 1e-3, "seed": 1}}), "none")
    raw = NLPUpdate(sc, ILCSettings(law="nlp"), sc.N).correction(res.y_meas, res.u)
    smooth = NLPUpdate(sc, ILCSettings(law="nlp", nlp=NLPSettings(regularization=100.0)), sc.N).correction(
        res.y_meas, res.u)
    assert np.std(np.diff(smooth)) < 0.2 * np.std(np.diff(raw))
    assert abs(smooth.mean() - raw.mean()) < 1e-9   # (I + lambda D^T D) keeps the mean


def test_nlp_learns_within_the_limit_where_the_lifted_law_cannot():
    sc = _fig5b(duration=4.0, actuator={"limit": 3.0})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nlp = run_trials(sc, "ilc:nlp", trials=4, progress=False)
        lifted = run_trials(sc, "ilc:norm_optimal", trials=4, progress=False)
    assert nlp.rms_e[-1] < 0.8 * lifted.rms_e[-1] and nlp.rms_e[-1] < 0.8 * nlp.rms_e[0]


def test_nlp_with_the_dob_is_refused_by_name():
    with pytest.raises(ModelError, match=r"the law 'nlp' does not model the DOB"):
        run_trials(_fig5b(), "ilc:nlp+dob", trials=2)


def test_the_nlp_table_reads_and_writes_and_names_a_bad_key():
    d = _fig5b().to_dict()
    d["ilc"] = {"law": "nlp", "nlp": {"weight_dt": 0.01, "correction": "none", "regularization": 2.0}}
    sc = Scenario.from_dict(d)
    assert sc.ilc.nlp == NLPSettings(weight_dt=0.01, correction="none", regularization=2.0)
    assert Scenario.from_dict(sc.to_dict()).ilc == sc.ilc
    d["ilc"]["nlp"] = {"weight_dz": 1.0}
    with pytest.raises(ScenarioError, match=r"ilc.nlp: unknown key 'weight_dz'"):
        Scenario.from_dict(d)
    d["ilc"]["nlp"] = {"correction": "state"}
    with pytest.raises(ScenarioError, match=r"ilc.nlp.correction = 'state'"):
        Scenario.from_dict(d)


def test_nlp_runs_through_learn_with_its_warm_start_kept_in_the_state(tmp_path):
    """learn(law="nlp") twice through files: the second call starts from the warm start the first stored, and
    gives what one NLPUpdate carried in this process gives."""
    from toolbox.learning import learn, read_state, run_machine, write_state
    from toolbox.sysid import write_log

    sc = _fig5b(**{"method.feedforward": "none", "method.dob": False, "actuator": {"limit": 3.0}})
    path = tmp_path / "axis.toml"
    path.write_text(sc.to_toml())
    log0 = run_machine(path, seed=0)
    write_log(tmp_path / "t0.csv", log0)
    got0 = learn(path, tmp_path / "t0.csv", law="nlp")
    write_state(tmp_path / "state", got0.state)
    st = read_state(tmp_path / "state")
    assert st.nlp_x is not None and st.nlp_lam_g is not None and st.law == "nlp"
    log1 = run_machine(path, got0.u_ff, seed=0)
    write_log(tmp_path / "t1.csv", log1)
    got1 = learn(path, tmp_path / "t1.csv", law="nlp", state=tmp_path / "state")
    nl = NLPUpdate(Scenario.from_dict({**sc.to_dict(), "duration": sc.duration}), ILCSettings(law="nlp"), sc.N)
    u0 = nl.update(log0.r, log0.y, log0.u, log0.u_ff)
    u1 = nl.update(log1.r, log1.y, log1.u, log1.u_ff)
    np.testing.assert_allclose(got0.u_ff, u0, rtol=0, atol=1e-12 * np.max(np.abs(u0)))
    np.testing.assert_allclose(got1.u_ff, u1, rtol=0, atol=1e-9 * np.max(np.abs(u1)))
    assert np.max(np.abs(nl.last["u"])) <= 3.0 + LIMIT_ATOL and got1.predicted_rms_e < got0.predicted_rms_e * 1.5


# ---------------------------------------------------------------------------- the input correction, gILC's tutorial
#: ||e|| of gILC's tutorial (meco-group/gilc python/examples/b_tutorial1.py, run as it is with CasADi 3.8.2 beside
#: benchmarks/bench_gilc.py, which measured the toolbox's trials equal to these to 5 digits): an independent
#: implementation of the same two NLPs, so a change of either problem or of the Euler model shows here.
GILC_NORM_E = (159.73, 24.524, 3.0069, 0.14027, 0.0040917)


def _pendulum(tmp_path, trials=5):
    from toolbox import config
    np.savetxt(tmp_path / "reference.csv", machines.pendulum_reference(), fmt="%.17g")
    with config.use(allow_imports=["toolbox.machines"]):
        return Scenario.from_dict(machines.pendulum_scenario_dict("reference.csv", trials=trials), base_dir=tmp_path)


def test_pendulum_euler_model_is_gilcs_discrete_map(tmp_path):
    """integrator = "euler", substeps = 1: the plant is x(k+1) = x(k) + Ts f(x(k), u(k)), y(k) = x1(k), stepped
    here by hand in numpy (gILC's invpen.f)."""
    from toolbox import config
    sc = _pendulum(tmp_path)
    t = np.arange(sc.N) * sc.Ts
    u_ff = 0.5 * np.sin(2 * t) + 0.2
    with config.use(allow_imports=["toolbox.machines"]):
        res = simulate(sc.with_values({"method.feedforward": "table", "feedforward": {"values": list(u_ff)}}), "table")
    P = machines.PENDULUM
    J, x = P["I"] + P["m"] * P["L"] ** 2, np.zeros(2)
    y = np.empty(sc.N)
    for k in range(sc.N):
        y[k] = x[0]
        x = np.array([x[0] + sc.Ts * x[1],
                      x[1] + sc.Ts / J * (-P["c"] * x[1] - 9.81 * P["m"] * P["L"] * np.sin(x[0]) + u_ff[k])])
    assert np.max(np.abs(res.y - y)) < 1e-12 * np.max(np.abs(y))


def test_the_input_correction_recovers_a_known_additive_input_disturbance(tmp_path):
    """Noise-free, gILC's pendulum: the model run open loop on u plus a known input disturbance alpha gives y; the
    input correction from (y, u) alone is alpha, on the samples that reach y within the trial (all but the last
    two, the relative degree: no data determines those).  (Not fig5b: its zero at -0.997 makes the deconvolution
    ill-conditioned, module docstring of toolbox.run.nlp_ilc.)"""
    from toolbox import config
    sc = _pendulum(tmp_path)
    with config.use(allow_imports=["toolbox.machines"]):
        nl = NLPUpdate(sc, replace_nlp(sc.ilc, tol=1e-12), sc.N)
        t = np.arange(sc.N) * sc.Ts
        alpha = 0.05 * np.sin(3 * t) + 0.02 * (t > 0.5)
        u = 0.3 * np.sin(5 * t)
        y = nl._open_loop(u, alpha)
        got = nl.correction(y, u)
    assert np.linalg.norm(got[:-2] - alpha[:-2]) / np.linalg.norm(alpha) < CORRECTION_RTOL


def replace_nlp(s: ILCSettings, **changes) -> ILCSettings:
    import dataclasses
    return dataclasses.replace(s, nlp=dataclasses.replace(s.nlp, **changes))


def test_gilc_tutorial_two_nlps_reproduce_gilcs_trials(tmp_path):
    """gILC's tutorial posed to ilc:nlp (toolbox.machines.pendulum_scenario_dict: its model with the 1 % wrong
    mass and 5 % wrong damping as model_params, the input correction, no input weights, the first trial the plan
    on the model): ||e|| of the 5 trials equals gILC's own run (GILC_NORM_E) to 1e-4 relative."""
    from toolbox import config
    sc = _pendulum(tmp_path)
    with config.use(allow_imports=["toolbox.machines"]):
        res = run_trials(sc, "ilc:nlp", progress=False)
    got = [m["norm_e"] for m in res.metrics]
    np.testing.assert_allclose(got, GILC_NORM_E, rtol=1e-4)


def test_nlp_settings_refuse_what_they_cannot_do(tmp_path):
    with pytest.raises(ModelError, match=r"only an ODE plant has \[plant.params\]"):
        NLPUpdate(_fig5b(), ILCSettings(law="nlp", nlp=NLPSettings.from_table({"model_params": {"mass": 2.0}})), 100)
    d = _fig5b().to_dict()
    d["ilc"] = {"law": "nlp", "nlp": {"first": "plan"}}
    with pytest.raises(ModelError, match=r"first = 'plan' plans the whole feedforward"):
        run_trials(Scenario.from_dict(d), "fixed+ilc:nlp", trials=2, progress=False)
    d["ilc"]["nlp"] = {"first": "later"}
    with pytest.raises(ScenarioError, match=r"ilc.nlp.first = 'later'"):
        Scenario.from_dict(d)
    d["ilc"]["nlp"] = {"scaling": "unit"}
    with pytest.raises(ScenarioError, match=r"ilc.nlp.scaling = 'unit'"):
        Scenario.from_dict(d)
    d["ilc"]["nlp"] = {"model_params": 3}
    with pytest.raises(ScenarioError, match=r"ilc.nlp.model_params = 3: expected a table"):
        Scenario.from_dict(d)
    d["ilc"]["nlp"] = {"first": "plan", "model_params": {"parameters": {"m": 0.4}}}
    sc = Scenario.from_dict(d)
    assert Scenario.from_dict(sc.to_dict()).ilc == sc.ilc and sc.ilc.nlp.model_table == {"parameters": {"m": 0.4}}
