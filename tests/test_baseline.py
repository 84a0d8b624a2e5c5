"""The python-control LQR baseline."""

import math

import numpy as np
import pytest
from wmr_components.baseline import LQRBaseline, error_model
from wmr_components.robot_model import RobotParameters, derivatives

try:
    from closed_loop import Q0, run_closed_loop
except ImportError:  # tests collected as a package
    from tests.closed_loop import Q0, run_closed_loop


def test_error_model_velocity_rows():
    p = RobotParameters()
    A, B = error_model(p, 1.5, 0.2)
    m, inertia = p.mass, p.inertia
    # Voltage gains of eq. (10): K1 / (r m) on v, +-K1 b / (r I) on omega.
    np.testing.assert_allclose(B[3], [p.K1 / (p.r * m)] * 2, rtol=1e-6)
    np.testing.assert_allclose(B[4], [p.K1 * p.b / (p.r * inertia), -p.K1 * p.b / (p.r * inertia)],
                               rtol=1e-6)
    np.testing.assert_allclose(B[:3], 0.0)
    # Kinematic rows of the linearised unicycle error.
    np.testing.assert_allclose(A[:3], [[0, 0.2, 0, -1, 0], [-0.2, 0, 1.5, 0, 0], [0, 0, 0, 0, -1]])
    assert A[3, 3] == pytest.approx(-(2 * p.K2 / p.r**2) / m, rel=1e-6)


def test_error_model_matches_nonlinear_error_dynamics():
    """d/dt of the Kanayama error of a slightly perturbed robot, versus A s + B du."""
    p = RobotParameters()
    ctrl = LQRBaseline(model={})
    A, B = error_model(p, 1.5, 0.2)
    t = 3.0
    r = ctrl.trajectory.at(t)
    u_ref = ctrl.trajectory.voltages(t, p)
    rng = np.random.default_rng(0)
    delta = rng.normal(size=5) * 1e-4
    du = rng.normal(size=2) * 1e-3
    state = np.array([r["x"], r["y"], r["theta"], r["v"], r["omega"]]) + delta
    h = 1e-6
    f = derivatives(p, state, u_ref + du)
    e0 = ctrl.error(state, t)
    e1 = ctrl.error(state + h * f, t + h)
    np.testing.assert_allclose((e1 - e0) / h, A @ e0 + B @ du, atol=1e-6)


def test_gain_stabilises_the_sampled_model():
    ctrl = LQRBaseline()
    assert ctrl.K.shape == (2, 5)
    closed = ctrl.sys_d.A - ctrl.sys_d.B @ ctrl.K
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0
    assert ctrl.sys_d.dt == pytest.approx(0.1)


def test_baseline_stabilises_paper_circle(wmr_fmu):
    ctrl = LQRBaseline(trajectory={"kind": "circle"}, model={})
    res = run_closed_loop(ctrl, plant=RobotParameters(), x0=Q0, stop_time=30.0, fmu=wmr_fmu)
    err = res.position_error
    assert err[0] > 1.5
    assert np.all(np.isfinite(res.states))
    assert np.max(err) <= err[0] + 0.1  # bounded: no large excursion on the way
    # Converging: each mark below the previous one until the error is tiny; below 1 nm
    # the plant's integration round-off, not the controller, moves it (1e-15 .. 1e-13 m).
    marks = [err[int(round(t / 0.1))] for t in (0, 5, 10, 20, 30)]
    assert all(b < a or b < 1e-9 for a, b in zip(marks[:-1], marks[1:], strict=True))
    assert res.mse_position < 1e-6
    assert np.all(np.abs(res.u[:-1]) <= 12.0 + 1e-12)
    assert len(ctrl.step_times) == len(res.t) - 1


def test_baseline_is_not_adaptive_under_model_error(wmr_fmu):
    """With a wrong model the fixed gain and feed-forward leave a steady error (no integral
    action, no adaptation): bounded but not zero."""
    ctrl = LQRBaseline(model={"m_c": 30.0, "K1": 6.5})
    res = run_closed_loop(ctrl, plant=RobotParameters(), stop_time=30.0, fmu=wmr_fmu)
    assert res.mse_position < 0.5
    assert res.mse_position > 1e-8


@pytest.mark.parametrize("kwargs, words", [
    ({"Q": [1, 2, 3]}, ["Q", "5 numbers"]),
    ({"R": [0.0, 1.0]}, ["R", "> 0"]),
    ({"u_min": 1, "u_max": 1}, ["u_min"]),
    ({"trajectory": {"kind": "circle", "radius": 0}}, ["trajectory", "radius"]),
    ({"design_point": [0.0, 0.0]}, ["design_point"]),
])
def test_bad_parameters(kwargs, words):
    with pytest.raises(ValueError) as info:
        LQRBaseline(**kwargs)
    for w in words:
        assert w in str(info.value)


def test_component_interface():
    ctrl = LQRBaseline()
    assert ctrl.sampled and ctrl.inputs == ("x", "y", "theta", "v", "omega")
    ctrl.initialize(0.0, 0.1)
    ctrl.set_inputs({"x": 17.5, "y": 25.0, "theta": math.pi / 2, "v": 1.5, "omega": 0.2})
    ctrl.do_step(0.0, 0.1)
    out = ctrl.get_outputs()
    # On the reference: exactly the feed-forward.
    assert out["u_r"] == pytest.approx(3.9195, abs=1e-4)
    assert out["u_l"] == pytest.approx(3.2895, abs=1e-4)
    with pytest.raises(ValueError, match="T = 0.1"):
        ctrl.initialize(0.0, 0.05)
