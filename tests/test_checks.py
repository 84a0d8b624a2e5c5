"""Shared parameter validation (wmr_components.checks) and where the components use it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wmr_components import checks
from wmr_components.base import STATE_NAMES
from wmr_components.baseline import LQRBaseline
from wmr_components.disturbances import StepDisturbance
from wmr_components.lqi import LQIBaseline
from wmr_components.nmpc import NMPCController
from wmr_components.offset_free import OffsetFreeNMPC
from wmr_components.plants import PythonRobotPlant
from wmr_components.qp import PERSISTENT, QPSolver, solve_qp
from wmr_components.references import make_trajectory, trajectory_parameter
from wmr_components.robot_model import RobotParameters


# -- the helpers -----------------------------------------------------------------------
@pytest.mark.parametrize("value", [1, 2.5, np.float64(3.0), np.int64(4), -0.0])
def test_finite_accepts_real_numbers(value):
    out = checks.finite("x", value)
    assert isinstance(out, float) and out == float(value)


@pytest.mark.parametrize("value", [True, "1", None, math.nan, math.inf, [1.0]])
def test_finite_refuses_non_numbers(value):
    with pytest.raises(ValueError, match=r"^x must be a finite number, got"):
        checks.finite("x", value)


def test_finite_range_options_and_wording():
    with pytest.raises(ValueError, match="T must be > 0, got 0"):
        checks.finite("T", 0, positive=True)
    with pytest.raises(ValueError, match="Q\\[1\\] must be >= 0, got -1"):
        checks.finite("Q[1]", -1, nonneg=True)
    with pytest.raises(ValueError, match="omega.* must be non-zero"):
        checks.finite("omega", 0.0, nonzero=True)
    with pytest.raises(ValueError, match="must be a finite real number"):
        checks.finite("K1", math.inf, what="a finite real number")


def test_integer_vector_point_bounds():
    assert checks.integer("Np", 5.0, 1) == 5
    with pytest.raises(ValueError, match="Np must be an integer, got 2.5"):
        checks.integer("Np", 2.5, 1)
    with pytest.raises(ValueError, match=r"Nc must be an integer in \[1, 5\], got 6"):
        checks.integer("Nc", 6, 1, 5)
    np.testing.assert_array_equal(checks.vector("R", 0.5, 2), [0.5, 0.5])
    with pytest.raises(ValueError, match="Q must be a list of 3 numbers"):
        checks.vector("Q", [1, 2], 3)
    with pytest.raises(ValueError, match=r"Q\[2\] must be >= 0"):
        checks.vector("Q", [1, 2, -3], 3, nonneg=True)
    assert checks.point("c", [1, 2.5]) == (1.0, 2.5)
    with pytest.raises(ValueError, match=r"two finite numbers \[x, y\] \(m\)"):
        checks.point("c", [1, math.nan])
    lo, hi = checks.voltage_bounds(-12, [12, 11])
    np.testing.assert_array_equal(hi, [12, 11])
    with pytest.raises(ValueError, match="u_min must be below u_max"):
        checks.voltage_bounds(1, [2, 0])


def test_model_and_trajectory_prefix_their_errors():
    assert checks.robot_model("model", None) == RobotParameters()
    with pytest.raises(ValueError, match="model: unknown robot parameter"):
        checks.robot_model("model", {"mass": 3})
    with pytest.raises(ValueError, match="oracle_model must be a table"):
        checks.robot_model("oracle_model", 3)
    assert trajectory_parameter(None) == make_trajectory({"kind": "circle"})
    with pytest.raises(ValueError, match="trajectory: unknown kind"):
        trajectory_parameter({"kind": "spiral"})
    with pytest.raises(ValueError, match="^trajectory: trajectory 'circle': 'radius' must"):
        trajectory_parameter({"kind": "circle", "radius": 0})


def test_boolean_and_table():
    assert checks.boolean("line_search", False) is False
    for bad in (1, 0, "true", None):
        with pytest.raises(ValueError, match="^line_search must be true or false, got"):
            checks.boolean("line_search", bad)
    assert checks.table("o", None) is None
    given = {"a": 1}
    out = checks.table("o", given)
    assert out == given and out is not given
    with pytest.raises(ValueError, match=r"^o must be a table of options, got \[1\]"):
        checks.table("o", [1], "a table of options")


def test_step_check():
    checks.check_step("X", 0.1 + 1e-12, 0.1)
    with pytest.raises(ValueError, match="X: component step 0.02 s differs from its "
                                         "sample time T = 0.1 s"):
        checks.check_step("X", 0.02, 0.1)


def test_delay_samples():
    assert checks.delay_samples("delay", 0.2, 0.1) == (0.2, 2)
    assert checks.delay_samples("delay", 0, 0.1) == (0.0, 0)
    assert checks.delay_samples("delay", 0.30000000000000004, 0.1) == (0.30000000000000004, 3)
    with pytest.raises(ValueError, match="delay 0.14 s is not a whole number of samples "
                                         "T = 0.1 s"):
        checks.delay_samples("delay", 0.14, 0.1)
    with pytest.raises(ValueError, match="delay must be >= 0"):
        checks.delay_samples("delay", -0.1, 0.1)
    with pytest.raises(ValueError, match="delay must be a finite number"):
        checks.delay_samples("delay", "0.2", 0.1)


# -- the components use them with their messages ----------------------------------------
@pytest.mark.parametrize("cls, what", [(NMPCController, "sample time"),
                                       (LQRBaseline, "design sample time"),
                                       (LQIBaseline, "design sample time"),
                                       (OffsetFreeNMPC, "sample time")])
def test_sampled_controllers_share_inputs_and_step_check(cls, what):
    ctrl = cls(predictor="oracle") if cls is NMPCController else cls()
    assert ctrl.inputs == STATE_NAMES and ctrl.outputs == ("u_r", "u_l")
    assert ctrl.sampled is True and ctrl.name == "controller"
    with pytest.raises(ValueError, match=f"{cls.__name__}: component step 0.05 s differs "
                                         f"from its {what} T = 0.1 s"):
        ctrl.initialize(0.0, 0.05)
    with pytest.raises(KeyError, match=f"{cls.__name__} has no input 'z'"):
        ctrl.set_inputs({"z": 1.0})
    ctrl.set_inputs({"x": 1.0, "omega": 2.0})
    np.testing.assert_array_equal(ctrl._state, [1.0, 0.0, 0.0, 0.0, 2.0])
    # A bad value is a bad value, not an unknown input.
    with pytest.raises(ValueError):
        ctrl.set_inputs({"x": "north"})


def test_component_messages_kept():
    with pytest.raises(ValueError, match="trajectory 'circle': 'radius' must be > 0"):
        make_trajectory({"kind": "circle", "radius": -1})
    with pytest.raises(ValueError, match="trajectory 'line': 'speed' must be a finite number"):
        make_trajectory({"kind": "line", "speed": "fast"})
    with pytest.raises(ValueError, match="trajectory 'circle': 'omega' must be non-zero"):
        make_trajectory({"kind": "circle", "omega": 0})
    with pytest.raises(ValueError, match="'center' must be a list of two finite numbers"):
        make_trajectory({"kind": "circle", "center": [1, 2, 3]})
    with pytest.raises(ValueError, match="StepDisturbance: tau_d_w must be a finite number"):
        StepDisturbance(tau_d_w=math.nan)
    with pytest.raises(ValueError, match="PythonRobotPlant: 'x0' must be a finite real number"):
        PythonRobotPlant(x0="0")
    with pytest.raises(ValueError, match="T must be > 0"):
        LQRBaseline(T=0.0)


# -- alpha: checked once, by the fuzzy predictor ------------------------------------------
def test_alpha_limits_are_the_fuzzy_predictors():
    ctrl = NMPCController(predictor="fuzzy", alpha=1.5)
    assert ctrl.predictor.alpha == 1.5
    for bad in (2.5, -0.1, "fast", math.nan):
        with pytest.raises(ValueError, match=r"^alpha: .*\[0, 2\)"):
            NMPCController(predictor="fuzzy", alpha=bad, fuzzy={"init": "rules"})
    # The oracle has no learning rate: alpha is not its business.
    NMPCController(predictor="oracle", alpha=2.5)


def test_initialize_resets_the_predictor():
    ctrl = NMPCController(predictor="fuzzy", fuzzy={"init": "rules"})
    pred = ctrl.predictor
    initial = [s.ybar.copy() for s in pred.systems]
    ctrl.initialize(0.0, 0.1)
    state = {"x": 17.5, "y": 25.0, "theta": 1.57, "v": 0.0, "omega": 0.0}
    for k in range(5):
        ctrl.set_inputs({**state, "v": 0.2 * k, "omega": 0.05 * k})
        ctrl.do_step(0.1 * k, 0.1)
    assert any(not np.array_equal(s.ybar, y0) for s, y0 in zip(pred.systems, initial))
    pred.events.append("stale note")
    ctrl.initialize(0.0, 0.1)
    for s, y0 in zip(pred.systems, initial):
        np.testing.assert_array_equal(s.ybar, y0)
    assert pred._prev is None and not pred.events and pred._kernel.key is None
    assert np.all(np.isnan(pred.last_error))


# -- qp: the persistent solver lives in QPSolver only -------------------------------------
@pytest.mark.parametrize("name", [PERSISTENT, "clarabel_persistent"])
def test_solve_qp_refuses_the_persistent_solver(name):
    with pytest.raises(ValueError, match="QPSolver"):
        solve_qp(np.eye(2), np.ones(2), -np.ones(2), np.ones(2), solver=name)
    res = QPSolver(2, name).solve(np.eye(2), 0.5 * np.ones(2), -np.ones(2), np.ones(2))
    assert res.success
    np.testing.assert_allclose(res.x, [-0.5, -0.5], atol=1e-7)
