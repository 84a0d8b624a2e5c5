"""Behaviour off the paper's easy case, and the baselines with integral action.

Fast tests check the mechanisms (multi-start, delay compensation, the Kalman law, the
disturbance observer, the LQI, run-time parameter changes, the coverage grid) on short
runs; the tests marked ``slow`` are the full 60 s must-show runs of the scenarios.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from wmr_components.baseline import LQRBaseline, predict_over_delay
from wmr_components.disturbances import StepDisturbance
from wmr_components.fuzzy.predictor import FuzzyPredictor
from wmr_components.lqi import LQIBaseline
from wmr_components.nmpc import NMPCController
from wmr_components.offset_free import OffsetFreeNMPC
from wmr_components.predictors import DisturbanceObserverPredictor, OraclePredictor
from wmr_components.references import ReferenceComponent
from wmr_components.robot_model import RobotParameters, integrate, steady_state_voltages
from wmr_cosim import Simulation, load_scenario
from wmr_cosim.scenario.schema import parse_scenario

from wmr_experiments.report import HIGH_SPEED, ROBUST_SETTINGS, coverage_grid, scenario_variant

try:
    from closed_loop import run_closed_loop
except ImportError:  # tests collected as a package
    from tests.closed_loop import run_closed_loop

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
#: Case 1's plant (Table 3 plus friction) and the controller's approximate model.
PLANT = RobotParameters(F_v_lin=5.0, F_c_lin=4.0, F_v_ang=2.0, F_c_ang=1.5, eps_sgn=0.01)
MODEL = {"m_c": 25.2, "I_c": 10.94, "K1": 8.64, "K2": 2.074}
CIRCLE = {"kind": "circle", "center": [10.0, 25.0], "radius": 7.5, "omega": 0.2}


def run_file(name: str, *overrides: str, stop_time: float | None = None):
    over = list(overrides)
    if stop_time is not None:
        over.append(f"simulation.stop_time={stop_time}")
    return Simulation.from_file(SCENARIOS / f"{name}.toml", overrides=over).run(progress=False)


def run_data(data: dict, source: str):
    return Simulation(parse_scenario(copy.deepcopy(data), source)).run(progress=False)


# -- multi-start and the long horizon --------------------------------------------------
def test_start_candidates_are_within_bounds_and_named():
    ctrl = NMPCController(predictor="oracle", Np=15, Nc=3, multistart=2,
                          u_min=[-12, -10], u_max=[12, 11])
    cands = dict(ctrl.start_candidates(0.0))
    assert list(cands) == ["reference", "spin_left", "spin_right", "spin_left_long",
                           "spin_right_long", "forward", "reverse"]
    for z in cands.values():
        assert z.shape == (6,)
        assert np.all(z >= np.tile([-12, -10], 3)) and np.all(z <= np.tile([12, 11], 3))
    # Spinning left: right wheel forward, left wheel back, on the first move.
    np.testing.assert_array_equal(cands["spin_left"][:2], [12.0, -10.0])
    np.testing.assert_array_equal(cands["spin_right_long"][:4], [-12.0, 11.0, -12.0, 11.0])


def test_velocity_weights_enter_the_errors_and_the_terminal_weight_the_last_sample():
    ctrl = NMPCController(predictor="oracle", Np=4, Qv=[10.0, 1.0], terminal_weight=5.0)
    assert ctrl._nerr == 5 and ctrl._qw.shape == (20,)
    np.testing.assert_array_equal(ctrl._qw[:5], [50.0, 30.0, 1.0, 10.0, 1.0])
    np.testing.assert_array_equal(ctrl._qw[-5:], [250.0, 150.0, 5.0, 50.0, 5.0])
    lin = ctrl.linearise([19.0, 24.0, math.pi / 2, 0.0, 0.0], 0.0, np.zeros(2))
    assert lin["G"].shape == (20, 2) and lin["e0"].shape == (20,)
    # The paper's cost: pose errors only, equal weights.
    assert NMPCController(predictor="oracle")._nerr == 3


@pytest.mark.parametrize("kwargs, words", [
    ({"Qv": [1.0]}, ["Qv must be a list of 2 numbers"]),
    ({"Qv": [-1.0, 0.0]}, ["Qv[0]", ">= 0"]),
    ({"terminal_weight": -1.0}, ["terminal_weight must be >= 0"]),
    ({"multistart": 9}, ["multistart must be an integer in [0, 7]"]),
    ({"delay": 0.15}, ["delay 0.15 s is not a whole number of samples"]),
    ({"delay": -0.1}, ["delay must be >= 0"]),
    ({"predictor": "offset-free", "observer": {"gain": 2.0}}, ["observer: gain", "(0, 1]"]),
    ({"predictor": "offset-free", "observer": {"speed": 1}}, ["unknown option(s) ['speed']"]),
    ({"predictor": "fuzzy", "observer": {"gain": 0.5}}, ["observer: not used by predictor"]),
])
def test_new_nmpc_parameters_are_checked(kwargs, words):
    kwargs = {"predictor": "oracle", **kwargs}
    with pytest.raises(ValueError) as info:
        NMPCController(**kwargs)
    for w in words:
        assert w in str(info.value)


def test_multistart_turns_round_where_the_paper_settings_reverse(wmr_fmu):
    """Facing away from the circle: with the robust settings the robot turns round and
    drives forward within a few seconds; with the paper's it reverses along the circle.
    8 s on the plant FMU, the adaptive fuzzy model of case 1."""
    start = (19.0, 24.0, -math.pi / 2)
    robust = NMPCController(trajectory=CIRCLE, model=MODEL, solver="clarabel-persistent",
                            **ROBUST_SETTINGS)
    paper = NMPCController(trajectory=CIRCLE, model=MODEL, solver="clarabel-persistent")
    r = run_closed_loop(robust, plant=PLANT, x0=start, stop_time=8.0, settle_time=4.0,
                        h_max=0.01, fmu=wmr_fmu)
    p = run_closed_loop(paper, plant=PLANT, x0=start, stop_time=8.0, settle_time=4.0,
                        h_max=0.01, fmu=wmr_fmu)
    late = r.t >= 4.0
    assert np.all(r.states[late, 3] > 0), "robust settings still reverse after 4 s"
    assert np.all(p.states[late, 3] < 0), "the paper's settings were expected to reverse"
    assert r.position_error[-1] < 0.05


# -- known delay -------------------------------------------------------------------------
class _Recorder:
    """A predictor that records what it was told (wraps the oracle)."""

    def __init__(self, model):
        self.inner = OraclePredictor(model)
        self.observed = []

    def observe(self, state, u_prev):
        self.observed.append(np.array(u_prev))

    def predict(self, state, u_seq):
        return self.inner.predict(state, u_seq)

    def rollout(self, state, u_seq):
        return self.inner.rollout(state, u_seq)


def test_delayed_nmpc_learns_from_the_voltages_in_effect():
    """With a delay of two samples the predictor is told, at sample k, the voltages sent
    at k - 3 (those in effect over [k - 1, k)), zeros before."""
    rec = _Recorder(RobotParameters())
    ctrl = NMPCController(predictor=rec, delay=0.2)
    ctrl.initialize(0.0, 0.1)
    sent = []
    for k in range(6):
        ctrl.set_inputs({"x": 19.0, "y": 24.0, "theta": math.pi / 2, "v": 0.1 * k,
                         "omega": 0.0})
        ctrl.do_step(0.1 * k, 0.1)
        out = ctrl.get_outputs()
        sent.append([out["u_r"], out["u_l"]])
    for k, u in enumerate(rec.observed):
        expected = sent[k - 3] if k >= 3 else [0.0, 0.0]
        np.testing.assert_array_equal(u, expected)


def _delay_loop(ctrl, delay_samples: int, stop_time: float, plant=PLANT, x0=(19.0, 24.0,
                math.pi / 2)):
    """The numpy plant with a delay line of whole controller samples before it."""
    traj = ctrl.trajectory
    state = np.zeros(5)
    state[:3] = x0
    line = [np.zeros(2)] * delay_samples
    ctrl.initialize(0.0, 0.1)
    errs = []
    for k in range(int(round(stop_time / 0.1))):
        t = 0.1 * k
        r = traj.at_float(t)
        errs.append(math.hypot(state[0] - r["x"], state[1] - r["y"]))
        ctrl.set_inputs(dict(zip(("x", "y", "theta", "v", "omega"), state.tolist(),
                                 strict=True)))
        ctrl.do_step(t, 0.1)
        out = ctrl.get_outputs()
        line.append(np.array([out["u_r"], out["u_l"]]))
        u = line.pop(0)
        state = integrate(plant, state, u, 0.1, h_max=0.01)
    return np.array(errs)


@pytest.mark.parametrize("cls", [LQRBaseline, LQIBaseline])
def test_linear_baselines_compensate_a_known_delay(cls):
    plant = RobotParameters()
    known = cls(trajectory=CIRCLE, model={}, delay=0.3)
    blind = cls(trajectory=CIRCLE, model={})
    e_known = _delay_loop(known, 3, 20.0, plant=plant)
    e_blind = _delay_loop(blind, 3, 20.0, plant=plant)
    assert e_known[-1] < 1e-4, e_known[-1]
    assert np.max(e_known[100:]) < 0.2 * np.max(e_blind[100:])


def test_prediction_over_the_delay_is_the_nominal_model():
    p = RobotParameters()
    s0 = np.array([1.0, 2.0, 0.3, 1.0, 0.1])
    pending = [np.array([5.0, 4.0]), np.array([6.0, 3.0])]
    s = s0
    for u in pending:
        s = integrate(p, s, u, 0.1, h_max=0.01)
    np.testing.assert_allclose(predict_over_delay(p, s0, pending, 0.1), s, rtol=1e-12)


# -- noise-robust adaptation --------------------------------------------------------------
def _one_step_data(p: RobotParameters, n: int, sigma: float, rng, v=1.5, w=0.2):
    """``n`` samples at the steady state (v, w) of ``p``, measured with noise."""
    u = steady_state_voltages(p, v, w)
    clean = np.array([v, w])
    return u, [clean + rng.normal(0.0, sigma, 2) for _ in range(n)]


def _adapt(pred: FuzzyPredictor, u, samples):
    preds = []
    for s in samples:
        pred.observe(np.r_[0.0, 0.0, 0.0, s], u)
        preds.append(pred.one_step(1.5, 0.2, *u))
    return np.array(preds)


def test_kalman_law_is_one_shot_without_noise():
    """A noise-free sensor: the Kalman law fits a repeated operating point to round-off
    within a few samples, as the paper's gradient law does."""
    p = PLANT
    pred = FuzzyPredictor(RobotParameters.from_dict(MODEL), adaptation="kalman",
                          noise=[0.0, 0.0])
    u, data = _one_step_data(p, 30, 0.0, np.random.default_rng(0))
    out = _adapt(pred, u, data)
    assert np.max(np.abs(out[-1] - [1.5, 0.2])) < 1e-9
    assert not pred.events


def test_kalman_law_averages_the_noise_the_gradient_law_chases():
    rng = np.random.default_rng(1)
    u, data = _one_step_data(PLANT, 400, 0.01, rng)
    model = RobotParameters.from_dict(MODEL)
    kalman = _adapt(FuzzyPredictor(model, adaptation="kalman", noise=[0.01, 0.01]), u, data)
    gradient = _adapt(FuzzyPredictor(model), u, data)
    # Spread of what the model predicts at the operating point, after 10 s.
    k_std, g_std = kalman[100:].std(axis=0), gradient[100:].std(axis=0)
    assert np.all(k_std < 0.3 * g_std), (k_std, g_std)
    # ... and still unbiased: the mean is the plant's steady state.
    np.testing.assert_allclose(kalman[100:].mean(axis=0), [1.5, 0.2], atol=2e-3)


@pytest.mark.parametrize("opts, words", [
    ({"adaptation": "rls"}, ["adaptation must be one of ['gradient', 'kalman']"]),
    ({"adaptation": "kalman", "noise": [-1.0, 0.0]}, ["noise[0]", ">= 0"]),
    ({"adaptation": "kalman", "drift": -1.0}, ["drift must be >= 0"]),
    ({"adaptation": "kalman", "prior": 0.0}, ["prior must be > 0"]),
])
def test_kalman_options_are_checked(opts, words):
    with pytest.raises(ValueError) as info:
        FuzzyPredictor(RobotParameters(), init="rules", **opts)
    for w in words:
        assert w in str(info.value)


# -- offset-free NMPC and LQI -------------------------------------------------------------
def test_disturbance_observer_finds_a_constant_disturbance():
    """Nominal model = plant, a constant 40 N / 8 N m on the plant: the deadbeat observer
    (Newton steps through the linearised sensitivity) has it within a few samples."""
    p = RobotParameters()
    obs = DisturbanceObserverPredictor(p, gain=1.0)
    truth = OraclePredictor(p, tau_d=(40.0, 8.0))
    s = np.array([0.0, 0.0, 0.0, 1.0, 0.1])
    u = np.array([6.0, 5.0])
    for _ in range(4):
        obs.observe(s, u)
        s = truth.rollout(s, u[None])[0]
    np.testing.assert_allclose(obs.tau, (40.0, 8.0), rtol=1e-5)
    assert np.max(np.abs(obs.last_error)) < 1e-7
    held = obs.steady_voltages(1.5, 0.2)
    np.testing.assert_allclose(held, steady_state_voltages(p, 1.5, 0.2, (40.0, 8.0)), rtol=1e-9)
    obs.reset()
    assert obs.tau == (0.0, 0.0)


def test_offset_free_nmpc_is_the_nmpc_with_the_observer(wmr_fmu):
    ctrl = OffsetFreeNMPC(trajectory=CIRCLE, model=MODEL, observer={"gain": 0.5})
    assert isinstance(ctrl.predictor, DisturbanceObserverPredictor)
    assert ctrl.predictor.gain == 0.5 and ctrl.Np == 5
    res = run_closed_loop(ctrl, plant=PLANT, stop_time=15.0, h_max=0.01, fmu=wmr_fmu)
    assert res.mse_position < 1e-9, res.mse_position


def test_lqi_removes_the_offset_the_lqr_leaves(wmr_fmu):
    model = {"m_c": 30.0, "K1": 6.5}
    lqr = run_closed_loop(LQRBaseline(model=model), plant=RobotParameters(), stop_time=25.0,
                          h_max=0.01, fmu=wmr_fmu)
    lqi = run_closed_loop(LQIBaseline(model=model), plant=RobotParameters(), stop_time=25.0,
                          h_max=0.01, fmu=wmr_fmu)
    assert lqr.mse_position > 1e-4
    assert lqi.mse_position < 1e-3 * lqr.mse_position, (lqi.mse_position, lqr.mse_position)
    assert lqi.position_error[-1] < 1e-6


def test_lqi_gain_and_anti_windup():
    ctrl = LQIBaseline(Qi=[5.0, 5.0])
    assert ctrl.K.shape == (2, 7)
    # The augmented closed loop is stable.
    A, B = ctrl.sys_d.A, ctrl.sys_d.B
    C = np.zeros((2, 5))
    C[0, 0] = C[1, 1] = ctrl.T
    Aa = np.block([[A, np.zeros((5, 2))], [C, np.eye(2)]])
    Ba = np.vstack([B, np.zeros((2, 2))])
    assert np.max(np.abs(np.linalg.eigvals(Aa - Ba @ ctrl.K))) < 1.0
    # Far from the reference the voltages saturate and the integrators hold.
    ctrl.initialize(0.0, 0.1)
    for k in range(10):
        ctrl.set_inputs({"x": 40.0, "y": 0.0, "theta": 0.0, "v": 0.0, "omega": 0.0})
        ctrl.do_step(0.1 * k, 0.1)
    np.testing.assert_array_equal(ctrl.integral, [0.0, 0.0])
    with pytest.raises(ValueError, match="Qi must be two numbers > 0"):
        LQIBaseline(Qi=[0.0, 1.0])


# -- run-time parameter changes (scenario events) ------------------------------------------
def test_nmpc_set_parameters_checks_and_applies():
    ctrl = NMPCController(predictor="fuzzy", fuzzy={"init": "rules"})
    ctrl.set_parameters({"Q": [1.0, 2.0, 3.0], "alpha": 0.5, "Qv": [1.0, 1.0]})
    np.testing.assert_array_equal(ctrl.Q, [1.0, 2.0, 3.0])
    assert ctrl.predictor.alpha == 0.5 and ctrl._nerr == 5 and ctrl.config.alpha == 0.5
    with pytest.raises(ValueError, match="alpha"):
        ctrl.set_parameters({"alpha": 3.0})
    with pytest.raises(ValueError, match="R\\[1\\]"):
        ctrl.set_parameters({"Q": [9.0, 9.0, 9.0], "R": [0.1, -1.0]})
    np.testing.assert_array_equal(ctrl.Q, [1.0, 2.0, 3.0])  # refused: nothing changed
    with pytest.raises(ValueError, match="cannot set \\['Np'\\] during a run"):
        ctrl.set_parameters({"Np": 10})
    ctrl.set_parameters({"trajectory": {"kind": "line"}})
    assert ctrl.trajectory.kind == "line"
    with pytest.raises(ValueError, match="no learning rate"):
        NMPCController(predictor="oracle").set_parameters({"alpha": 0.5})


def test_lqr_and_reference_set_parameters():
    ctrl = LQRBaseline()
    K = ctrl.K.copy()
    ctrl.set_parameters({"Q": [100.0, 100.0, 10.0, 1.0, 1.0]})
    assert not np.allclose(ctrl.K, K)
    with pytest.raises(ValueError, match="R must be two numbers > 0"):
        ctrl.set_parameters({"R": [0.0, 1.0]})
    with pytest.raises(ValueError, match="cannot set \\['T'\\]"):
        ctrl.set_parameters({"T": 0.2})
    lqi = LQIBaseline()
    lqi.set_parameters({"Qi": [50.0, 50.0]})
    np.testing.assert_array_equal(lqi.Qi, [50.0, 50.0])
    ref = ReferenceComponent(trajectory=CIRCLE)
    ref.set_parameters({"trajectory": {"kind": "line", "speed": 2.0}})
    ref.do_step(1.0, 0.02)
    assert ref.get_outputs()["x"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="trajectory"):
        ref.set_parameters({"trajectory": {"kind": "spiral"}})
    with pytest.raises(ValueError, match="cannot set"):
        ref.set_parameters({"speed": 1.0})
    dist = StepDisturbance()
    dist.set_parameters({"tau_d_v": 60.0})
    assert dist.value(6.0) == (60.0, 8.0)
    with pytest.raises(ValueError, match="tau_d_w must be a finite number"):
        dist.set_parameters({"tau_d_w": "big"})
    assert dist.value(6.0) == (60.0, 8.0)


def test_a_scenario_event_changes_the_learning_rate():
    data = copy.deepcopy(load_scenario(SCENARIOS / "paper_case1.toml").data)
    data["simulation"]["stop_time"] = 1.0
    data["events"] = [{"time": 0.5, "set": {"controller.alpha": 0.5,
                                            "controller.Q": [40.0, 40.0, 2.0]}}]
    sim = Simulation(parse_scenario(data, str(SCENARIOS / "paper_case1.toml")))
    res = sim.run(progress=False)
    assert res.ok
    ctrl = sim.system.components["controller"]
    assert ctrl.predictor.alpha == 0.5 and list(ctrl.Q) == [40.0, 40.0, 2.0]
    assert any(e["kind"] == "scenario_event" for e in res.metrics["events"])


# -- what the model knows off the trajectory ---------------------------------------------------
def test_coverage_grid_masks_the_unreachable_and_shows_the_learnt_point():
    model = RobotParameters.from_dict(MODEL)
    pred = FuzzyPredictor(model)
    g0 = coverage_grid(pred, PLANT, v=[1.5, 4.9, 0.0], w=[0.2, 0.0])
    assert g0["err_v"].shape == (2, 3)
    assert np.isnan(g0["err_v"][1, 1])            # 4.9 m/s needs more than 12 V
    u, data = _one_step_data(PLANT, 40, 0.0, np.random.default_rng(0))
    _adapt(pred, u, data)
    g1 = coverage_grid(pred, PLANT, v=[1.5, 4.9, 0.0], w=[0.2, 0.0])
    assert abs(g1["err_v"][0, 0]) < 1e-9 < abs(g0["err_v"][0, 0])


# -- the must-show runs (60 s) -------------------------------------------------------------------
ROBUST_STARTS = {
    "theta0=-pi": ["components.plant.parameters.theta0=-3.141592653589793"],
    "theta0=-pi/2": ["components.plant.parameters.theta0=-1.5707963267948966"],
    "theta0=pi": ["components.plant.parameters.theta0=3.141592653589793"],
    "far (40, 0, 0)": ["components.plant.parameters.x0=40.0",
                       "components.plant.parameters.y0=0.0",
                       "components.plant.parameters.theta0=0.0"],
}


@pytest.mark.slow
@pytest.mark.parametrize("start", sorted(ROBUST_STARTS))
def test_robust_case1_converges_from_any_start(start):
    res = run_file("robust_case1", *ROBUST_STARTS[start])
    m = res.metrics
    assert res.ok
    assert m["window_start_converged"] == 20.0 and m["settle_time"] == 10.0
    assert m["mse_position_converged"] <= 1e-6, m["mse_position_converged"]
    assert m["reverse_fraction"] == 0.0, m["reverse_fraction"]   # none after 10 s
    assert m["max_abs_u"] <= 12.0


@pytest.mark.slow
def test_delay_case1_is_stable_and_tracks():
    res = run_file("delay_case1")
    m = res.metrics
    assert res.ok
    assert m["mse_position"] <= 1e-4, m["mse_position"]
    assert m["saturation_fraction"] == 0.0
    err = np.hypot(res["plant.x"] - res["reference.x"], res["plant.y"] - res["reference.y"])
    assert err[-1] < 1e-3  # not growing


@pytest.mark.slow
def test_noisy_case1_adaptive_is_near_the_oracle_and_beats_the_baselines():
    path = SCENARIOS / "noisy_case1.toml"
    data = load_scenario(path).data
    mse = {ctrl: run_data(scenario_variant(data, ctrl), str(path)).metrics["mse_position"]
           for ctrl in ("adaptive", "oracle", "lqi", "offset_free")}
    assert mse["adaptive"] <= 2.0 * mse["oracle"], mse
    assert mse["adaptive"] < mse["lqi"], mse
    assert mse["adaptive"] < mse["offset_free"], mse


@pytest.mark.slow
@pytest.mark.parametrize("case", ["paper_case1", "paper_case2"])
def test_kalman_law_told_a_noise_free_sensor_keeps_the_paper_cases(case):
    res = run_file(case, 'components.controller.parameters.fuzzy={adaptation = "kalman", '
                         'noise = [0.0, 0.0]}')
    assert res.metrics["mse_position"] <= 1e-12, res.metrics["mse_position"]


@pytest.mark.slow
def test_high_speed_circle_near_the_voltage_bound():
    """4.5 m/s on a radius of 10 m (the plant reaches 4.9 m/s at 12 V): the robust settings
    track it; the paper's 0.5 s horizon loses it (MSE about 66 m^2, see the report)."""
    path = SCENARIOS / "robust_case1.toml"
    data = copy.deepcopy(load_scenario(path).data)
    data["shared"]["trajectory"] = dict(HIGH_SPEED)
    res = run_data(data, str(path))
    m = res.metrics
    assert m["mse_position_converged"] <= 1e-6, m["mse_position_converged"]
    assert m["saturation_fraction"] < 0.05
    assert m["max_abs_u"] <= 12.0


@pytest.mark.slow
def test_figure_eight_adaptive_tracks_far_better_than_frozen():
    path = SCENARIOS / "figure_eight.toml"
    data = load_scenario(path).data
    adaptive = run_data(scenario_variant(data, "adaptive"), str(path)).metrics
    frozen = run_data(scenario_variant(data, "non_adaptive"), str(path)).metrics
    assert adaptive["mse_position"] < 1e-4
    assert adaptive["mse_position"] < frozen["mse_position"] / 100
