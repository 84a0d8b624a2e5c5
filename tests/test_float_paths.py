"""The float fast paths compute the same formulas as their numpy originals.

``steady_state_voltages_float``, ``feedforward_float`` and ``Trajectory.at_float`` exist
because numpy's per-call cost dominates on single instants; they must agree with
``steady_state_voltages``, ``feedforward_voltages`` and ``Trajectory.at`` to round-off.
"""

from __future__ import annotations

import numpy as np
import pytest
from wmr_components.baseline import LQRBaseline
from wmr_components.references import feedforward_float, feedforward_voltages, make_trajectory
from wmr_components.robot_model import (
    RobotParameters,
    steady_state_voltages,
    steady_state_voltages_float,
)

TOL = 1e-12
MODELS = {
    "nominal": RobotParameters(),
    "friction": RobotParameters(F_v_lin=5.0, F_c_lin=4.0, F_v_ang=2.0, F_c_ang=1.5,
                                eps_sgn=0.01, m_c=25.2, I_c=10.94, K1=8.64, K2=2.074),
}
TRAJECTORIES = {
    "circle": {"kind": "circle"},
    "circle_cw": {"kind": "circle", "center": [1.0, -2.0], "radius": 3.0, "omega": -0.4,
                  "phase": 0.7},
    "figure_eight": {"kind": "figure_eight", "center": [1.0, 2.0], "amplitude": 4.0,
                     "omega": 0.3},
    "line": {"kind": "line", "start": [1.0, -1.0], "heading": 0.6, "speed": 1.3},
}
TIMES = np.linspace(0.0, 40.0, 97)


def close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.all(np.abs(a - b) <= TOL * np.maximum(1.0, np.abs(b)))


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("tau", [(0.0, 0.0), (40.0, 8.0), (-3.0, 1.5)])
def test_steady_state_voltages_float_equals_numpy(model, tau):
    p = MODELS[model]
    for v, w in [(1.5, 0.2), (0.0, 0.0), (-1.0, 0.8), (0.005, -0.003), (3.0, -2.0)]:
        ref = steady_state_voltages(p, v, w, tau)
        assert close(steady_state_voltages_float(p, v, w, *tau), ref), (v, w)


@pytest.mark.parametrize("kind", sorted(TRAJECTORIES))
def test_at_float_equals_at(kind):
    traj = make_trajectory(TRAJECTORIES[kind])
    vec = traj.at(TIMES)
    for i, t in enumerate(TIMES.tolist()):
        r = traj.at_float(t)
        assert set(r) == set(vec)
        assert all(isinstance(x, float) for x in r.values())
        for key, value in r.items():
            assert close(value, vec[key][i]), (key, t)


@pytest.mark.parametrize("kind", sorted(TRAJECTORIES))
@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("tau", [(0.0, 0.0), (40.0, 8.0)])
def test_feedforward_float_equals_numpy(kind, model, tau):
    traj, p = make_trajectory(TRAJECTORIES[kind]), MODELS[model]
    vec = feedforward_voltages(traj.at(TIMES), p, tau)
    for i, t in enumerate(TIMES.tolist()):
        assert close(feedforward_float(traj.at_float(t), p, *tau), vec[i]), t


@pytest.mark.parametrize("kind", ["circle", "figure_eight", "line"])
def test_baseline_float_step_equals_numpy_formulas(kind):
    """LQRBaseline.do_step (float path) gives what the numpy formulas give."""
    ctrl = LQRBaseline(trajectory=TRAJECTORIES[kind], model=MODELS["friction"],
                       design_point=[1.5, 0.2])
    ctrl.initialize(0.0, 0.1)
    rng = np.random.default_rng(4)
    for t in (0.0, 3.3, 17.1):
        r = ctrl.trajectory.at(t)
        state = np.array([r["x"], r["y"], r["theta"], r["v"], r["omega"]], dtype=float)
        state += rng.normal(scale=[0.3, 0.3, 0.2, 0.1, 0.05])
        dx, dy = float(r["x"]) - state[0], float(r["y"]) - state[1]
        c, s = np.cos(state[2]), np.sin(state[2])
        e = np.array([c * dx + s * dy, -s * dx + c * dy,
                      np.angle(np.exp(1j * (float(r["theta"]) - state[2]))),
                      state[3] - float(r["v"]), state[4] - float(r["omega"])])
        u = np.clip(feedforward_voltages(r, ctrl.model) - ctrl.K @ e, -12.0, 12.0)
        np.testing.assert_allclose(ctrl.error(state, t), e, rtol=0, atol=1e-12)
        ctrl.set_inputs(dict(zip(ctrl.inputs, state.tolist(), strict=True)))
        ctrl.do_step(t, 0.1)
        out = ctrl.get_outputs()
        np.testing.assert_allclose([out["u_r"], out["u_l"]], u, rtol=0, atol=1e-10)
