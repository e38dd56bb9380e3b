"""The rolled CasADi loop against the independent plain loop of ``reference_loop.py``."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toolbox import Scenario, build_loop, paper, simulate
from toolbox.core.loop import Loop
from toolbox.core.systems import coefficients
from toolbox.parts.feedforward import exact_inverse

from .reference_loop import simulate_reference

#: Two exact implementations of one difference equation differ by rounding only.
MATCH_RTOL = 1e-10


def _reference_of(sc: Scenario, method: str):
    res = simulate(sc, method)
    ff, preview = None, 0
    if method == "fixed":
        F, preview = exact_inverse(sc.model_tf)
        ff = coefficients(F)
    r = np.concatenate([res.r, [np.nan] * 0])
    if preview:
        from toolbox.core.signals import reference_signal

        r = reference_signal(sc.reference, sc.N, preview, sc.Ts)
    dist = sc.disturbance.as_dict()
    noise = sc.noise.sample(sc.N) if sc.noise else None
    ref = simulate_reference(
        plant=coefficients(sc.plant_tf), controller=coefficients(sc.controller_tf), N=sc.N, r=r,
        theta=sc.theta(), acts_on=sc.plant.theta_acts_on, ff=ff, preview=preview,
        d_ext=sc.disturbance_exogenous(),
        cos_dist=(dist["amplitude"], dist["gain"]) if sc.disturbance.kind == "output_cosine" else None,
        noise=noise,
        switch=(sc.switch_k, coefficients(sc.switch_tf)) if sc.plant.switch else None,
    )
    return res, ref


def _assert_match(res, ref):
    for name in ("y", "e", "u", "u_ff", "d"):
        # e = r - y is computed from y: its rounding is relative to |y|, not to |e|
        scale = max(np.max(np.abs(ref["y" if name == "e" else name])), 1e-300)
        err = np.max(np.abs(res.signals[name] - ref[name]))
        assert err <= MATCH_RTOL * scale, f"{name}: max diff {err:.3e} vs scale {scale:.3e}"


@pytest.mark.parametrize("case", ["fig5a", "fig5b", "fig5c", "fig5d", "fig5e", "fig5c_caption"])
@pytest.mark.parametrize("method", ["none", "fixed"])
def test_paper_cases_match_plain_loop(case, method):
    sc = paper.scenario(case).with_values({"duration": 8.0})
    _assert_match(*_reference_of(sc, method))


@pytest.mark.parametrize("acts_on", ["output", "input"])
def test_switch_noise_disturbance_and_theta_placement_match_plain_loop(acts_on):
    sc = paper.scenario("fig5e").with_values({
        "duration": 8.0,
        "plant.theta_acts_on": acts_on,
        "disturbance": {"kind": "output_cosine", "amplitude": 0.05, "gain": 3.0},
        "noise": {"sigma": 1e-4, "seed": 7},
        "reference": {"kind": "multisine", "amplitudes": [1.0, 0.2], "omegas": [1.0, 7.0], "phases": [0.0, 0.3]},
    })
    _assert_match(*_reference_of(sc, "fixed"))


def test_plant_switch_keeps_history_so_output_is_continuous():
    """Section V-B: at the switch the new coefficients act on the kept past inputs and outputs."""
    sc = paper.scenario("fig5e").with_values({"duration": 8.0})
    res = simulate(sc, "fixed")
    k = sc.switch_k
    assert k == 1500
    jumps = np.abs(np.diff(res.y))
    assert jumps[k - 1] < 1.5 * np.median(jumps[k - 50:k - 1])  # no step in y at the switch (measured 1.03x; was 10x)
    # the switch matters afterwards: the same run without it differs from sample k on, not before
    no_sw = simulate(paper.scenario("fig5b").with_values({"duration": 8.0}), "fixed")
    np.testing.assert_array_equal(res.y[:k], no_sw.y[:k])
    assert np.max(np.abs(res.y[k + 1:] - no_sw.y[k + 1:])) > 1e-2  # was 1e-6; measured 0.041


@st.composite
def _plants(draw):
    n = draw(st.integers(1, 3))
    poles = [draw(st.floats(-0.95, 0.999)) for _ in range(n)]
    m = draw(st.integers(0, n - 1))
    zeros = [draw(st.floats(-0.9, 0.9)) for _ in range(m)]
    gain = draw(st.floats(0.01, 2.0))
    return list(gain * np.poly(zeros)) if m else [gain], list(np.poly(poles))


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")  # control.feedback with C = 0
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plant=_plants(), kp=st.floats(0.0, 0.5), ki=st.floats(-0.3, 0.3),
       th=st.floats(0.5, 1.5), acts=st.sampled_from(["output", "input"]))
def test_random_plants_match_plain_loop(plant, kp, ki, th, acts):
    """Random plants and controllers whose frozen-theta closed loop is stable (an unstable loop amplifies
    the two implementations' different rounding exponentially, which says nothing about either)."""
    import control
    from hypothesis import assume

    num, den = plant
    for g in (min(th, 2 - th), max(th, 2 - th)):
        cl = control.feedback(g * control.tf(num, den, 0.01) * control.tf([kp, ki], [1.0, -0.5], 0.01), 1)
        assume(np.max(np.abs(cl.poles()), initial=0.0) < 0.999)
    sc = Scenario.from_dict({
        "Ts": 0.01, "duration": 2.0,
        "plant": {"num": num, "den": den, "theta_acts_on": acts,
                  "theta": {"kind": "sine", "offset": 1.0, "amplitude": th - 1.0, "omega": 2.0}},
        "reference": {"kind": "sine", "amplitude": 1.0, "omega": 3.0},
        "controller": {"kind": "tf", "num": [kp, ki], "den": [1.0, -0.5]},
    })
    _assert_match(*_reference_of(sc, "fixed"))


def test_sample_function_is_built_once_per_structure():
    """A run with other numbers (theta rule, gains, coefficients) reuses the cached CasADi Function."""
    a = build_loop(paper.scenario("fig5b"), "fixed")
    b = build_loop(paper.scenario("fig5b").with_values({"plant.theta.amplitude": 0.3, "controller.kp": 7.0}),
                   "fixed")
    assert a.key == b.key
    assert a.step() is b.step()



def test_cases_that_differ_only_in_data_share_one_structure():
    """Issue 17: a switch (45), the output feedback of (43) or noise, present or absent, are data of one
    graph (the main job built 159 structures, 38 with this); the output-map switch and theta on the input
    are other equations, so other graphs.  Sharing changes no bit: tests/test_reference_vpm_loop.py holds the
    runs to the independent reference exactly, and the paper study's table.csv is unchanged."""
    a = build_loop(paper.scenario("fig5b"), "vpm+dob", "seek")
    for case, values in (("fig5d", {}), ("fig5e", {}), ("fig5b", {"noise": {"sigma": 1e-4, "seed": 1}})):
        other = build_loop(paper.scenario(case).with_values(values), "vpm+dob", "seek")
        assert other.key == a.key, case
        assert other.step() is a.step()
    for values in ({"plant.switch.form": "output_map"}, {"plant.theta_acts_on": "input"}):
        assert build_loop(paper.scenario("fig5e").with_values(values), "vpm+dob", "seek").key != a.key, values


def test_rolled_function_is_one_mapaccum_call():
    loop = build_loop(paper.scenario("fig5b"), "fixed")
    R = loop.rolled(100)
    assert isinstance(R, ca.Function)
    assert R.size_in(1) == (sum(s.stop - s.start for s in loop.exo_index.values()), 100)


def test_named_initial_state_and_state_trajectory():
    sc = paper.scenario("fig5b").with_values({"duration": 1.0})
    loop = build_loop(sc, "none")
    assert set(loop.state_index) == {"plant.lti", "plant.y_prev", "qs.model", "estimator.theta", "controller.x"}
    assert set(build_loop(sc.with_values({"method.estimator": None}), "none").state_index) == {
        "plant.lti", "plant.y_prev", "controller.x"}
    res = simulate(sc, "none", x0={"plant.lti": [0.5, 0.5, 0.0, 0.0]})
    assert res.state("plant.lti").shape == (sc.N + 1, 4)
    assert res.y[0] == pytest.approx(sc.theta()[0] * (1.992 * 0.5 - 0.992 * 0.5))
    with pytest.raises(KeyError, match="unknown state"):
        simulate(sc, "none", x0={"plant.nope": [0.0]})


def test_loop_refuses_unknown_signals():
    from toolbox.core.blocks import Sum
    from toolbox.errors import ModelError

    with pytest.raises(ModelError, match="reads signal 'nope'"):
        Loop((Sum("s", "out", ((1.0, "nope"),)),), ("out",)).step()


def _same_run(a, b) -> None:
    assert a.signals.keys() == b.signals.keys()
    for name in a.signals:
        np.testing.assert_array_equal(a.signals[name], b.signals[name], err_msg=name)
    np.testing.assert_array_equal(a.states, b.states)


def _rms(res):
    return res.metrics["rms_e"]


@pytest.mark.parametrize("compiled", [False, True])
def test_simulate_many_equals_simulate_bit_for_bit(compiled):
    """Issue 17: runs of one structure rolled by one driver call, in this process or two workers, give what
    simulate() gives, bit for bit; a diverged run comes back as its SimulationError and the others go on."""
    from toolbox import Run, simulate_many
    from toolbox.errors import SimulationError

    short = {"duration": 7.0}
    diverges = paper.scenario("fig5b").with_values({   # 40 s: overflows to inf (7 s only to 1e200)
        "plant.den": [1.0, -2.5, 1.5], "plant.allow_unstable": True, "controller.kp": 0.0,
        "controller.kd": 0.0, "controller.allow_unstable_loop": True, "method.estimator": None})
    runs = [Run(paper.scenario(c).with_values(short), m, e) for c in ("fig5b", "fig5d", "fig5e")
            for m, e in (("fixed+dob", None), ("vpm+dob", "seek"), ("vpm", "closed_form"))]
    runs.insert(4, Run(diverges, "fixed", None))
    alone = []
    for r in runs:
        try:
            alone.append(simulate(r.scenario, r.method, estimator=r.estimator, compiled=compiled))
        except SimulationError as exc:
            alone.append(exc)
    many = simulate_many(runs, compiled=compiled)
    for a, b in zip(alone, many):
        if isinstance(a, SimulationError):
            assert isinstance(b, SimulationError) and str(b) == str(a)
        else:
            _same_run(a, b)
    two = simulate_many(runs, reduce=_rms, workers=2, compiled=compiled)
    assert isinstance(alone[4], SimulationError)
    assert two[:4] == [_rms(a) for a in alone[:4]]
    assert isinstance(two[4], SimulationError)
    assert two[5:] == [_rms(a) for a in alone[5:]]
    with pytest.raises(ValueError, match="workers = 0"):
        simulate_many(runs, workers=0)


def test_run_loops_batches_one_structure_into_one_driver_call(monkeypatch):
    """Loops of one structure (fig5b and fig5e differ in data only) go through one call of the C driver."""
    import toolbox.core.loop as L

    from .test_codegen import require_cc

    require_cc()
    loops = [build_loop(paper.scenario(c).with_values({"duration": 7.0}), "vpm+dob", "seek")
             for c in ("fig5b", "fig5d", "fig5e")]
    calls = []
    real = L.CompiledLoop.__call__
    monkeypatch.setattr(L.CompiledLoop, "__call__", lambda self, W, *a: calls.append(W.shape[0]) or
                        real(self, W, *a))
    raws = L.run_loops(loops, 1750, compiled=True)
    assert calls == [3]
    for lp, raw in zip(loops, raws):
        alone = lp.run(1750, compiled=False)
        for name in raw.signals:
            np.testing.assert_array_equal(raw.signals[name], alone.signals[name], err_msg=name)
