"""Continuous-time python-control models in Python (issue 28, item 5): a continuous ``control.TransferFunction`` or
``StateSpace`` given as the plant, the model or the controller is discretised at the scenario's Ts (ZOH for plants
and models, Tustin for controllers, ``discretize`` to choose); without a Ts, or not SISO, it is a named error.

Each discrete model is compared with python-control's own ``sample_system`` of the same continuous model.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from toolbox import simulate
from toolbox.errors import ModelError, SamplingTimeError, ScenarioKeyError
from toolbox.scenario import Scenario

Ts = 1e-3
#: The discrete coefficients against control.sample_system's (same algorithm underneath: measured 0 to 1e-15).
COEFF_RTOL = 1e-12
P_S = control.tf([1.0], [0.01, 1.0, 0.0])            # a motor: 1 / (s (0.01 s + 1))
C_S = control.tf([2.0, 1.0], [0.001, 1.0])           # a lead: (2 s + 1) / (0.001 s + 1)
R = {"kind": "sine", "amplitude": 1.0, "omega": 5.0}


def _coeffs(tf):
    return np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)


def _same(a, b):
    (na, da), (nb, db) = _coeffs(a), _coeffs(b)
    scale = db[0]
    return (np.allclose(na / da[0], nb / scale, rtol=COEFF_RTOL, atol=COEFF_RTOL)
            and np.allclose(da / da[0], db / scale, rtol=COEFF_RTOL, atol=COEFF_RTOL))


def _sc(**tables):
    return Scenario.from_dict({"Ts": Ts, "duration": 0.3, "reference": R, **tables})


@pytest.mark.parametrize("plant", [P_S, control.ss(P_S)], ids=["TransferFunction", "StateSpace"])
def test_a_continuous_plant_is_sampled_by_zoh_at_the_scenarios_Ts(plant):
    sc = _sc(plant=plant, controller=C_S)
    assert sc.plant_tf.dt == Ts and _same(sc.plant_tf, control.sample_system(P_S, Ts, "zoh"))


def test_a_continuous_controller_is_sampled_by_tustin_unless_its_table_says():
    sc = _sc(plant=P_S, controller=C_S)
    assert _same(sc.controller_tf, control.sample_system(C_S, Ts, "tustin"))
    sc = _sc(plant=P_S, controller={"kind": "tf", "tf": control.ss(C_S), "discretize": "zoh"})
    assert _same(sc.controller_tf, control.sample_system(C_S, Ts, "zoh"))
    assert not _same(sc.controller_tf, control.sample_system(C_S, Ts, "tustin"))


def test_a_continuous_model_and_a_two_dof_controller_are_sampled_too():
    M_S = control.tf([1.1], [0.012, 1.0, 0.0])
    sc = _sc(plant=P_S, controller={"kind": "two_dof", "e": {"tf": C_S}, "y": {"tf": C_S * 0.5}}, model=M_S)
    assert _same(sc.model_tf, control.sample_system(M_S, Ts, "zoh"))
    Ce, Cy = sc.controller_parts
    assert _same(Ce, control.sample_system(C_S, Ts, "tustin")) and _same(Cy, control.sample_system(C_S * 0.5, Ts,
                                                                                                    "tustin"))


def test_a_continuous_scenario_writes_its_continuous_tables_and_reads_back_the_same_loop():
    sc = _sc(plant=P_S, controller=C_S, method={"feedforward": "fixed", "dob": True})
    d = sc.to_dict()
    assert d["plant"]["discretize"] == "zoh" and d["plant"]["continuous"]["den"] == [0.01, 1.0, 0.0]
    assert d["controller"]["discretize"] == "tustin" and d["controller"]["continuous"]["num"] == [2.0, 1.0]
    again = Scenario.from_dict(d)
    assert _coeffs(again.plant_tf)[0].tobytes() == _coeffs(sc.plant_tf)[0].tobytes()
    assert _coeffs(again.controller_tf)[1].tobytes() == _coeffs(sc.controller_tf)[1].tobytes()
    # the same loop as the one given its discrete models by hand
    disc = _sc(plant=control.sample_system(P_S, Ts, "zoh"), controller=control.sample_system(C_S, Ts, "tustin"),
               method={"feedforward": "fixed", "dob": True})
    a, b = simulate(sc, "fixed+dob"), simulate(disc, "fixed+dob")
    assert np.allclose(a.e, b.e, rtol=1e-9, atol=1e-12)


def test_without_a_Ts_a_continuous_plant_is_a_named_error():
    with pytest.raises(SamplingTimeError, match=r"missing required key 'Ts': the plant is a continuous-time"):
        Scenario.from_dict({"duration": 0.3, "reference": R, "plant": P_S, "controller": C_S})
    with pytest.raises(SamplingTimeError, match=r"missing required key 'Ts': the plant is a continuous-time"):
        Scenario.from_dict({"duration": 0.3, "reference": R, "plant": {"tf": control.ss(P_S)}, "controller": C_S})
    # a discrete plant gives its own Ts
    sc = Scenario.from_dict({"duration": 0.3, "reference": R, "plant": control.sample_system(P_S, Ts),
                             "controller": C_S})
    assert sc.Ts == Ts


def test_a_mimo_model_or_a_stray_discretize_is_a_named_error():
    mimo = control.tf([[[1.0]], [[1.0]]], [[[1.0, 1.0]], [[1.0, 2.0]]])
    with pytest.raises(ModelError, match=r"plant: expected a SISO model, got a TransferFunction with 2 outputs x 1"):
        _sc(plant=mimo, controller=C_S)
    with pytest.raises(ScenarioKeyError, match=r"plant.discretize: only valid together with"):
        _sc(plant={"tf": control.sample_system(P_S, Ts), "discretize": "zoh"}, controller=C_S)
    with pytest.raises(Exception, match=r"plant.discretize = 'cubic'"):
        _sc(plant={"tf": P_S, "discretize": "cubic"}, controller=C_S)
