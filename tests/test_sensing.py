"""What the controller measures: wmr_components.sensing (noise, delay, wheel odometry)."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from wmr_components.robot_model import RobotParameters, integrate, wheel_speeds
from wmr_components.sensing import Delay, SensorNoise, WheelOdometry
from wmr_cosim import Simulation, load_scenario
from wmr_cosim.scenario.schema import parse_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SIGNALS = ("x", "y", "theta", "v", "omega")


def _steps(comp, inputs: list[dict], h: float = 0.1) -> list[dict]:
    comp.initialize(0.0, h)
    out = []
    for k, values in enumerate(inputs):
        comp.set_inputs(values)
        comp.do_step(k * h, h)
        out.append(comp.get_outputs())
    return out


# -- SensorNoise ---------------------------------------------------------------------
def test_noise_has_the_sigma_and_bias_asked_for():
    sigma = {"x": 0.001, "y": 0.002, "theta": 0.0, "v": 0.01, "omega": 0.02}
    noise = SensorNoise(sigma=sigma, bias={"v": 0.5}, seed=3)
    truth = dict(zip(SIGNALS, (1.0, 2.0, 3.0, 4.0, 5.0), strict=True))
    out = _steps(noise, [truth] * 4000)
    for name in SIGNALS:
        err = np.array([o[name] for o in out]) - truth[name]
        bias = 0.5 if name == "v" else 0.0
        assert np.mean(err) == pytest.approx(bias, abs=4 * sigma[name] / math.sqrt(4000) + 1e-15)
        assert np.std(err) == pytest.approx(sigma[name], rel=0.05, abs=1e-15)
    # theta has sigma 0: passed exactly.
    assert all(o["theta"] == 3.0 for o in out)


def test_noise_is_reproducible_per_seed_and_restarts_at_initialize():
    a, b, c = SensorNoise(sigma=0.01, seed=7), SensorNoise(sigma=0.01, seed=7), \
        SensorNoise(sigma=0.01, seed=8)
    inputs = [dict.fromkeys(SIGNALS, 1.0)] * 20
    ra, rb, rc = _steps(a, inputs), _steps(b, inputs), _steps(c, inputs)
    assert ra == rb and ra != rc
    assert _steps(a, inputs) == ra  # a second run of one object: the same draws


def test_noise_quantum_and_named_signals():
    q = SensorNoise(signals=["w_r"], sigma=0.0, quantum={"w_r": 0.25})
    assert q.inputs == q.outputs == ("w_r",)
    out = _steps(q, [{"w_r": 1.13}, {"w_r": -0.4}])
    assert [o["w_r"] for o in out] == [1.25, -0.5]
    listed = SensorNoise(signals=["a", "b"], sigma=[0.0, 1.0], seed=1)
    assert listed.sigma == {"a": 0.0, "b": 1.0}


@pytest.mark.parametrize("kwargs, words", [
    ({"sigma": {"v": -1.0}}, ["SensorNoise: sigma.v", ">= 0"]),
    ({"sigma": {"z": 1.0}}, ["sigma names signal(s) ['z']", "signals are"]),
    ({"sigma": [1.0, 2.0]}, ["sigma must be a list of 5 numbers"]),
    ({"quantum": {"x": -0.1}}, ["quantum.x", ">= 0"]),
    ({"seed": -1}, ["seed must be an integer >= 0"]),
    ({"seed": 1.5}, ["seed must be an integer"]),
    ({"signals": []}, ["signals must be a non-empty list"]),
    ({"signals": ["x", "x"]}, ["names 'x' twice"]),
    ({"signals": ["x y"]}, ["signals must be names"]),
])
def test_noise_refuses_bad_parameters(kwargs, words):
    with pytest.raises(ValueError) as info:
        SensorNoise(**kwargs)
    for w in words:
        assert w in str(info.value)


def test_noise_parameters_change_during_a_run():
    noise = SensorNoise(sigma=0.0)
    noise.initialize(0.0, 0.1)
    noise.set_parameters({"bias": {"x": 1.0}})
    noise.set_inputs(dict.fromkeys(SIGNALS, 0.0))
    noise.do_step(0.0, 0.1)
    assert noise.get_outputs()["x"] == 1.0
    with pytest.raises(ValueError, match="sigma.v must be >= 0"):
        noise.set_parameters({"sigma": {"v": -1.0}})
    assert noise.bias["x"] == 1.0  # a refused change changes nothing
    with pytest.raises(ValueError, match="cannot set \\['signals'\\]"):
        noise.set_parameters({"signals": ["x"]})
    with pytest.raises(KeyError, match="no input 'z'"):
        noise.set_inputs({"z": 1.0})


# -- Delay -----------------------------------------------------------------------------
def test_delay_by_steps_and_by_seconds():
    d = Delay(steps=3, initial={"u_r": -1.0})
    out = _steps(d, [{"u_r": float(k), "u_l": 10.0 + k} for k in range(6)], h=0.02)
    assert [o["u_r"] for o in out] == [-1.0, -1.0, -1.0, 0.0, 1.0, 2.0]
    assert [o["u_l"] for o in out] == [0.0, 0.0, 0.0, 10.0, 11.0, 12.0]
    s = Delay(delay=0.2)
    s.initialize(0.0, 0.02)
    assert s.n_steps == 10
    zero = Delay()
    assert [o["u_r"] for o in _steps(zero, [{"u_r": 4.0, "u_l": 0.0}])] == [4.0]


def test_delay_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="not both"):
        Delay(steps=1, delay=0.1)
    with pytest.raises(ValueError, match="steps must be an integer >= 0"):
        Delay(steps=-1)
    with pytest.raises(ValueError, match="not a whole number of the component step"):
        Delay(delay=0.15).initialize(0.0, 0.1)
    with pytest.raises(ValueError, match="cannot change during a run"):
        Delay(steps=1).set_parameters({"steps": 2})


def test_delay_in_a_scenario_delays_the_plant_input_exactly(tmp_path):
    """Voltage steps through a 0.2 s delay: the plant sees them 0.2 s late, to the tick."""
    text = '''name = "d"
connections = [["src.u_r", "delay.u_r"], ["src.u_l", "delay.u_l"],
               ["delay.u_r", "plant.u_r"], ["delay.u_l", "plant.u_l"]]
[simulation]
stop_time = 1.0
base_step = 0.02
order = ["src", "delay", "plant"]
[components.src]
type = "components.sources:Schedule"
step = 0.02
parameters = { times = [0.0, 0.3], u_r = [1.0, 5.0], u_l = [2.0, -3.0] }
[components.delay]
type = "components.sensing:Delay"
step = 0.02
parameters = { delay = 0.2 }
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
'''
    path = tmp_path / "d.toml"
    path.write_text(text)
    res = Simulation.from_file(path).run(progress=False)
    t, u = res.time, res["delay.u_r"]
    np.testing.assert_array_equal(u[t < 0.2 - 1e-9], 0.0)
    np.testing.assert_array_equal(u[(t > 0.2 - 1e-9) & (t < 0.5 - 1e-9)], 1.0)
    np.testing.assert_array_equal(u[t > 0.5 - 1e-9], 5.0)
    np.testing.assert_array_equal(res["src.u_r"][t > 0.3 - 1e-9], 5.0)


# -- WheelOdometry -----------------------------------------------------------------------
def _drive(odo: WheelOdometry, p: RobotParameters, u, seconds: float, h: float = 0.02):
    """The numpy plant under constant voltages, with the odometry reading its wheels."""
    state = np.zeros(5)
    state[:3] = odo.pose0
    odo.initialize(0.0, h)
    n = int(round(seconds / h))
    for k in range(n + 1):
        w_r, w_l = wheel_speeds(p, state[3], state[4])
        odo.set_inputs({"w_r": float(w_r), "w_l": float(w_l)})
        odo.do_step(k * h, h)
        if k < n:
            state = integrate(p, state, u, h, h_max=0.005)
    return state, odo.get_outputs()


@pytest.mark.parametrize("u", [(6.0, 6.0), (6.0, 3.0), (-4.0, 5.0)])
def test_odometry_follows_the_plant(u):
    p = RobotParameters()
    odo = WheelOdometry(counts_per_rev=4096, x0=1.0, y0=2.0, theta0=0.3)
    state, out = _drive(odo, p, np.array(u), 5.0)
    # Dead reckoning from 4096 counts per revolution over 5 s: millimetres.
    assert math.hypot(out["x"] - state[0], out["y"] - state[1]) < 5e-3
    assert abs(out["theta"] - state[2]) < 2e-3
    # Velocities: the mean over the last step, within a count per step and the change
    # of the speed over half a step.
    per_count = 2 * math.pi * p.r / 4096 / 0.02
    assert abs(out["v"] - state[3]) < per_count + 1e-3
    assert abs(out["omega"] - state[4]) < per_count / p.b + 1e-3


def test_odometry_quantises_to_counts():
    p = RobotParameters()
    coarse = WheelOdometry(counts_per_rev=16)
    fine = WheelOdometry(counts_per_rev=65536)
    _, c = _drive(coarse, p, np.array([6.0, 6.0]), 2.0)
    state, f = _drive(fine, p, np.array([6.0, 6.0]), 2.0)
    assert c["counts_r"] == float(int(c["counts_r"]))
    # One count of a 16-count encoder is 5.9 cm of travel: velocities come in steps of
    # 2.9 m/s over 0.02 s, the position is within a count.
    step = 2 * math.pi * p.r / 16
    assert abs(c["x"] - state[0]) <= step + 1e-9
    assert abs(f["x"] - state[0]) < 1e-3
    assert min(abs(c["v"] - k * step / 0.02) for k in range(-2, 10)) < 1e-9


def test_odometry_refuses_bad_parameters():
    with pytest.raises(ValueError, match="counts_per_rev must be an integer >= 1"):
        WheelOdometry(counts_per_rev=0)
    with pytest.raises(ValueError, match="model: unknown robot parameter"):
        WheelOdometry(model={"mass": 1.0})
    with pytest.raises(KeyError, match="no input 'v'"):
        WheelOdometry().set_inputs({"v": 1.0})
    odo = WheelOdometry()
    odo.set_parameters({"counts_per_rev": 1024})
    assert odo.counts_per_rev == 1024
    with pytest.raises(ValueError, match="cannot set"):
        odo.set_parameters({"x0": 1.0})


def _odometry_case1() -> dict:
    """paper_case1 with the controller fed by wheel odometry instead of the plant state."""
    d = copy.deepcopy(load_scenario(SCENARIOS / "paper_case1.toml").data)
    d["name"] = "case1_odometry"
    d["connections"] = [c for c in d["connections"] if not c[0].startswith("plant.")]
    d["connections"] += [["plant.w_r", "odometry.w_r"], ["plant.w_l", "odometry.w_l"]]
    d["connections"] += [[f"odometry.{s}", f"controller.{s}"] for s in SIGNALS]
    plant = d["components"]["plant"]["parameters"]
    d["components"]["odometry"] = {
        "type": "components.sensing:WheelOdometry", "step": 0.02,
        "parameters": {"counts_per_rev": 4096, "x0": plant["x0"], "y0": plant["y0"],
                       "theta0": plant["theta0"]}}
    d["simulation"]["order"] = ["reference", "odometry", "controller", "plant"]
    d["simulation"]["stop_time"] = 20.0
    return d


def test_nmpc_fed_by_wheel_odometry_tracks_the_circle():
    """What a real robot measures: v, omega and the pose from 4096-count encoders. The
    adaptive fuzzy NMPC still brings the (true) robot onto the circle: the odometry
    drifts only with the quantisation."""
    d = _odometry_case1()
    res = Simulation(parse_scenario(d, str(SCENARIOS / "paper_case1.toml"))).run(
        progress=False)
    assert res.ok, res.metrics.get("error")
    assert res.metrics["mse_position"] < 1e-4, res.metrics["mse_position"]
    odo_err = np.hypot(res["odometry.x"] - res["plant.x"], res["odometry.y"] - res["plant.y"])
    assert odo_err[-1] < 0.02
