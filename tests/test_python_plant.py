"""Tests of the in-process WMR plant ``wmr_components.plants.PythonRobotPlant``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wmr_components.plants import WMR_DEFAULTS, PythonRobotPlant
from wmr_components.robot_model import RobotParameters, integrate


def run(plant, u_r, u_l, stop, h=0.02, tau_d=(0.0, 0.0)):
    """Step ``plant`` to ``stop`` (s) with constant inputs; return the outputs."""
    plant.initialize(0.0, h)
    plant.set_inputs({"u_r": u_r, "u_l": u_l, "tau_d_v": tau_d[0], "tau_d_w": tau_d[1]})
    n = round(stop / h)
    for k in range(n):
        plant.do_step(k * h, h)
    return plant.get_outputs()


def test_interface():
    plant = PythonRobotPlant()
    assert plant.sampled is False
    assert plant.inputs == ("u_r", "u_l", "tau_d_v", "tau_d_w")
    assert plant.outputs == ("x", "y", "theta", "v", "omega", "i_r", "i_l", "w_r", "w_l")
    plant.initialize(0.0, 0.02)
    assert set(plant.get_outputs()) == set(plant.outputs)
    assert all(value == 0.0 for value in plant.get_outputs().values())
    assert set(WMR_DEFAULTS) == {
        "r", "b", "d", "m_c", "m_w", "I_c", "I_m", "K1", "K2", "R_a", "L_a", "F_v_lin",
        "F_c_lin", "F_v_ang", "F_c_ang", "eps_sgn", "x0", "y0", "theta0", "v0", "omega0",
        "h_max",
    }
    plant.terminate()


@pytest.mark.parametrize("params", [{}, {"L_a": 0.01, "F_v_lin": 2.0, "m_c": 40.0}])
def test_matches_robot_model_integrate(params):
    plant = PythonRobotPlant(x0=0.5, theta0=0.3, v0=0.2, h_max=0.002, **params)
    p = RobotParameters.from_dict(params)
    state = [0.5, 0.0, 0.3, 0.2, 0.0] + ([0.0, 0.0] if p.L_a > 0 else [])
    plant.initialize(0.0, 0.02)
    t = 0.0
    for k, h in enumerate([0.02, 0.013, 0.1, 0.02]):
        u = (3.0 + 0.1 * k, 2.5 - 0.2 * k)
        tau_d = (1.0, -0.5 * k)
        plant.set_inputs({"u_r": u[0], "u_l": u[1], "tau_d_v": tau_d[0], "tau_d_w": tau_d[1]})
        plant.do_step(t, h)
        t += h
        state = integrate(p, state, u, h, 0.002, tau_d)
        out = plant.get_outputs()
        got = [out[name] for name in ("x", "y", "theta", "v", "omega")]
        np.testing.assert_allclose(got, state[:5], rtol=0, atol=1e-13)
        if p.L_a > 0:
            np.testing.assert_allclose([out["i_r"], out["i_l"]], state[5:], atol=1e-13)
    assert plant.time == pytest.approx(t)


def test_steady_state_paper_voltages():
    out = run(PythonRobotPlant(), 3.92, 3.29, stop=15.0)
    assert out["v"] == pytest.approx(1.5, abs=0.01)
    assert out["omega"] == pytest.approx(0.2, abs=0.01)
    p = RobotParameters()
    assert out["w_r"] == pytest.approx((out["v"] + p.b * out["omega"]) / p.r)
    assert out["w_l"] == pytest.approx((out["v"] - p.b * out["omega"]) / p.r)
    assert out["i_r"] == pytest.approx((3.92 - p.K2 / p.K1 * out["w_r"]) / p.R_a)
    assert out["i_l"] == pytest.approx((3.29 - p.K2 / p.K1 * out["w_l"]) / p.R_a)


def test_initialize_resets_and_rollback():
    plant = PythonRobotPlant()
    first = run(plant, 3.0, 3.0, stop=0.2)
    saved = plant.get_state()
    plant.do_step(0.2, 0.3)
    after = plant.get_outputs()
    plant.set_state(saved)
    plant.do_step(0.2, 0.3)
    assert plant.get_outputs() == after
    assert run(plant, 3.0, 3.0, stop=0.2) == first
    assert plant.get_outputs()["x"] > 0.0


def test_zero_step_is_a_no_op():
    plant = PythonRobotPlant(v0=1.0)
    plant.initialize(0.0, 0.02)
    before = plant.get_outputs()
    plant.do_step(0.0, 0.0)
    assert plant.get_outputs() == before


@pytest.mark.parametrize(
    ("params", "words"),
    [
        ({"r": 0.0}, ["parameter r = 0", "> 0"]),
        ({"m_c": -1.0}, ["parameter m_c = -1", "> 0"]),
        ({"L_a": -0.1}, ["parameter L_a = -0.1", ">= 0"]),
        ({"F_v_lin": -1.0}, ["parameter F_v_lin = -1", ">= 0"]),
        ({"K1": 0.0}, ["parameter K1 = 0", "> 0"]),
        ({"h_max": 0.0}, ["parameter h_max = 0", "> 0"]),
        ({"h_max": -1e-3}, ["parameter h_max = -0.001", "> 0"]),
        ({"x0": math.nan}, ["'x0'", "finite"]),
        ({"K1": math.inf}, ["'K1'", "finite"]),
        ({"b": "0.75"}, ["'b'", "real number"]),
        ({"b": True}, ["'b'", "real number"]),
        ({"mass": 38.0}, ["'mass'", "expected one of"]),
    ],
)
def test_bad_parameters_raise(params, words):
    with pytest.raises(ValueError) as info:
        PythonRobotPlant(**params)
    for word in words:
        assert word in str(info.value)


def test_bad_inputs_and_steps_raise():
    plant = PythonRobotPlant()
    plant.initialize(0.0, 0.02)
    with pytest.raises(ValueError, match="unknown input 'u'"):
        plant.set_inputs({"u": 1.0})
    with pytest.raises(ValueError, match="'u_r'.*finite"):
        plant.set_inputs({"u_r": math.nan})
    with pytest.raises(ValueError, match="h must be >= 0"):
        plant.do_step(0.0, -0.02)
    with pytest.raises(ValueError, match="step must be > 0"):
        plant.initialize(0.0, 0.0)
