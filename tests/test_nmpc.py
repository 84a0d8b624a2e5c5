"""NMPC controller, its configuration, the oracle predictor and the predictor factory."""

import inspect
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wmr_components.fuzzy.predictor import FuzzyPredictor
from wmr_components.nmpc import NMPCConfig, NMPCController
from wmr_components.predictors import OraclePredictor, make_predictor
from wmr_components.qp import QPResult
from wmr_components.robot_model import RobotParameters, integrate

try:
    from closed_loop import Q0, run_closed_loop
except ImportError:  # tests collected as a package
    from tests.closed_loop import Q0, run_closed_loop

U_MAX = 12.0


# -- oracle predictor ------------------------------------------------------------------
@pytest.mark.parametrize("params", [RobotParameters(),
                                    RobotParameters(F_v_lin=2, F_c_lin=1.0, F_v_ang=0.5,
                                                    F_c_ang=0.3, eps_sgn=0.1, m_c=40)])
def test_oracle_matches_model_and_its_jacobian(params):
    tau = (3.0, 1.0)
    oracle = OraclePredictor(params, T=0.1, h_max=0.01, tau_d=tau, jac_h_max=0.01)
    rng = np.random.default_rng(0)
    s0 = np.array([1.0, 2.0, 0.5, 1.2, 0.3])
    U = rng.uniform(-5, 10, (6, 2))
    traj, jac = oracle.predict(s0, U)
    assert traj.shape == (6, 5) and jac.shape == (6, 5, 6, 2)
    s, expected = s0, []
    for u in U:
        s = integrate(params, s, u, 0.1, 0.01, tau_d=tau)
        expected.append(s)
    # One RK4 scheme coded twice (scalar and numpy): they differ by round-off only.
    np.testing.assert_allclose(traj, expected, rtol=0, atol=1e-12)
    # The same code path with and without the Jacobian: the same floats.
    np.testing.assert_array_equal(oracle.rollout(s0, U), traj)
    eps = 1e-6
    fd = np.zeros_like(jac)
    for i in range(6):
        for c in range(2):
            up, um = U.copy(), U.copy()
            up[i, c] += eps
            um[i, c] -= eps
            fd[:, :, i, c] = (oracle.rollout(s0, up) - oracle.rollout(s0, um)) / (2 * eps)
    np.testing.assert_allclose(jac, fd, atol=1e-8)
    # Causality: future voltages do not move past states.
    assert np.all(jac[np.triu_indices(6, 1)[0], :, np.triu_indices(6, 1)[1], :] == 0)
    # The default coarse sensitivity step stays close to the exact derivative.
    coarse = OraclePredictor(params, T=0.1, h_max=0.01, tau_d=tau).predict(s0, U)[1]
    assert np.max(np.abs(coarse - jac)) < 2e-3 * np.max(np.abs(jac))


def test_make_predictor():
    p = RobotParameters()
    oracle = make_predictor("oracle", p, 0.1, oracle={"h_max": 0.02})
    assert isinstance(oracle, OraclePredictor) and oracle.h == pytest.approx(0.02)
    true = RobotParameters(m_c=40.0)
    assert make_predictor("oracle", p, 0.1, oracle_model={"m_c": 40.0}).model == true
    with pytest.raises(ValueError, match=r"predictor must be one of \['fuzzy', 'fuzzy-fixed', "
                                         r"'oracle', 'offset-free'\], got 'neural'"):
        make_predictor("neural", p, 0.1)
    with pytest.raises(ValueError, match=r"predictor 'oracle': unknown option\(s\) \['alpha'\]"):
        make_predictor("oracle", p, 0.1, oracle={"alpha": 0.5})
    obj = OraclePredictor(p)
    assert make_predictor(obj, p, 0.1) is obj


@pytest.mark.parametrize("kind, adapt", [("fuzzy", True), ("fuzzy-fixed", False)])
def test_make_predictor_maps_the_fuzzy_kinds(kind, adapt):
    pred = make_predictor(kind, RobotParameters(), 0.1, alpha=1.5,
                          fuzzy={"init": "rules", "adapt": adapt})
    assert isinstance(pred, FuzzyPredictor) and pred.adapt is adapt and pred.alpha == 1.5
    # An empty table of the other kind carries nothing to drop.
    assert make_predictor(kind, RobotParameters(), fuzzy={"init": "rules"}, oracle={}).adapt \
        is adapt
    # The table's own alpha wins over the controller-level one.
    assert make_predictor(kind, RobotParameters(), alpha=1.5,
                          fuzzy={"init": "rules", "alpha": 0.3}).alpha == 0.3


@pytest.mark.parametrize("kind, kwargs, words", [
    # adapt contradicts the kind: it would be dropped.
    ("fuzzy-fixed", {"fuzzy": {"adapt": True}}, ["fuzzy: 'adapt' conflicts", "fuzzy-fixed"]),
    ("fuzzy", {"fuzzy": {"adapt": False}}, ["fuzzy: 'adapt' conflicts", "'fuzzy'"]),
    ("fuzzy", {"fuzzy": {"adapt": 1}}, ["fuzzy: 'adapt' must be true or false"]),
    # Options of the other kind would be ignored.
    ("fuzzy", {"oracle": {"h_max": 0.01}}, ["oracle: not used by predictor 'fuzzy'"]),
    ("fuzzy-fixed", {"oracle_model": {"m_c": 40.0}}, ["oracle_model: not used"]),
    ("oracle", {"fuzzy": {"init": "rules"}}, ["fuzzy: not used by predictor 'oracle'"]),
    (OraclePredictor(), {"fuzzy": {"seed": 1}}, ["fuzzy", "predictor is an object"]),
    # Unknown options, and keys that are not options (the constructor's own arguments).
    ("fuzzy", {"fuzzy": {"speed": 1}}, ["predictor 'fuzzy': unknown option(s) ['speed']"]),
    ("fuzzy", {"fuzzy": {"T": 0.2}}, ["unknown option(s) ['T']"]),
    ("oracle", {"oracle": {"h": 1}}, ["predictor 'oracle': unknown option(s) ['h']"]),
    ("fuzzy", {"fuzzy": "rules"}, ["fuzzy must be a table of options"]),
    ("oracle", {"oracle": 3}, ["oracle must be a table of options"]),
    ("oracle", {"oracle_model": {"mass": 3}}, ["oracle_model: unknown robot parameter"]),
    (3, {}, ["predictor must be one of", "or an object"]),
])
def test_make_predictor_refuses_what_it_would_drop(kind, kwargs, words):
    with pytest.raises(ValueError) as info:
        make_predictor(kind, RobotParameters(), 0.1, **kwargs)
    for w in words:
        assert w in str(info.value)


def test_nmpc_refuses_a_conflicting_adapt():
    """The brief's example: a frozen model asked to adapt is refused, not run frozen."""
    with pytest.raises(ValueError, match="fuzzy: 'adapt' conflicts with predictor "
                                         "'fuzzy-fixed'"):
        NMPCController(predictor="fuzzy-fixed", fuzzy={"adapt": True, "init": "rules"})


# -- configuration -----------------------------------------------------------------------
def test_config_defaults_are_the_controllers():
    """NMPCConfig.DEFAULTS and the scenario-facing signature cannot drift apart."""
    sig = inspect.signature(NMPCController.__init__).parameters
    assert {k: v.default for k, v in sig.items() if k != "self"} == dict(NMPCConfig.DEFAULTS)


def test_config_from_parameters_and_from_config():
    cfg = NMPCConfig.from_parameters(predictor="oracle", Np=4, Nc=2, Q=1.0, u_min=-6)
    assert (cfg.Np, cfg.Nc, cfg.T, cfg.predictor) == (4, 2, 0.1, "oracle")
    np.testing.assert_array_equal(cfg.Q, [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(cfg.u_min, [-6.0, -6.0])
    assert cfg.trajectory.kind == "circle" and cfg.model == RobotParameters()
    ctrl = NMPCController.from_config(cfg)
    assert ctrl.config is cfg and ctrl._M.shape == (8, 4)
    assert isinstance(ctrl.predictor, OraclePredictor)
    with pytest.raises(ValueError, match=r"NMPCController: unknown parameter\(s\) \['np'\]"):
        NMPCConfig.from_parameters(np=5)


# -- closed loop on the nominal plant ------------------------------------------------------
@pytest.fixture(scope="module")
def paper_run(wmr_fmu):
    ctrl = NMPCController(predictor="oracle", trajectory={"kind": "circle"})
    return ctrl, run_closed_loop(ctrl, plant=RobotParameters(), x0=Q0, stop_time=30.0, fmu=wmr_fmu)


def test_oracle_nmpc_tracks_paper_circle(paper_run):
    ctrl, res = paper_run
    assert res.mse_position <= 1e-6
    assert res.mse_velocity <= 1e-6
    # It starts 1.8 m off and at rest: the error must really come down.
    assert res.position_error[0] > 1.5
    assert np.all(res.position_error[res.t >= 10] < 1e-3)
    assert res.events == []
    assert len(ctrl.step_times) == len(res.t) - 1


def test_voltages_stay_within_bounds(paper_run):
    _, res = paper_run
    u = res.u[:-1]
    assert np.all(np.abs(u) <= U_MAX + 1e-9)
    # The start needs full voltage, so the bound is active and still respected.
    assert np.max(np.abs(u)) > U_MAX - 1e-3
    # Settled on the circle: the feed-forward of the paper (3.92, 3.29) V.
    np.testing.assert_allclose(u[-1], [3.9195, 3.2895], atol=1e-4)


def test_longer_horizons_with_persistent_solver(wmr_fmu):
    ctrl = NMPCController(predictor="oracle", Np=10, Nc=3, solver="clarabel-persistent")
    assert ctrl._M.shape == (20, 6)
    res = run_closed_loop(ctrl, stop_time=20.0, fmu=wmr_fmu)
    assert res.mse_position <= 1e-6
    assert np.all(np.abs(res.u[:-1]) <= U_MAX + 1e-9)


def test_persistent_solver_gives_the_same_voltages(wmr_fmu):
    a = NMPCController(predictor="oracle", solver="clarabel")
    b = NMPCController(predictor="oracle", solver="clarabel-persistent")
    ra = run_closed_loop(a, stop_time=3.0, fmu=wmr_fmu)
    rb = run_closed_loop(b, stop_time=3.0, fmu=wmr_fmu)
    np.testing.assert_allclose(ra.u[:-1], rb.u[:-1], atol=1e-5)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=st.floats(-30, 30), y=st.floats(-30, 30), th=st.floats(-10, 10), v=st.floats(-3, 3),
       w=st.floats(-2, 2), t=st.floats(0, 100), nc=st.integers(1, 3))
def test_voltages_bounded_from_any_state(x, y, th, v, w, t, nc):
    ctrl = NMPCController(predictor="oracle", Np=5, Nc=nc, u_min=[-12, -10], u_max=[12, 11],
                          solver="clarabel-persistent")
    ctrl.initialize(t, 0.1)
    ctrl.set_inputs({"x": x, "y": y, "theta": th, "v": v, "omega": w})
    ctrl.do_step(t, 0.1)
    out = ctrl.get_outputs()
    assert -12 - 1e-9 <= out["u_r"] <= 12 + 1e-9
    assert -10 - 1e-9 <= out["u_l"] <= 11 + 1e-9


def test_heading_error_is_wrapped():
    ctrl = NMPCController(predictor="oracle")
    s = np.array([19.0, 24.0, math.pi / 2, 0.0, 0.0])
    z = np.array([4.0, 3.0])
    a = ctrl.linearise(s, 0.0, z)
    s2 = s.copy()
    s2[2] += 4 * math.pi
    b = ctrl.linearise(s2, 0.0, z)
    assert a["cost"] == pytest.approx(b["cost"])
    np.testing.assert_allclose(a["P"], b["P"], rtol=1e-9)


def test_gauss_newton_lowers_the_cost():
    # Far from the reference (large residuals) full Gauss-Newton steps oscillate here; the
    # damped iteration must still reach a local minimum. Exact sensitivities, so that the
    # fixed point is the true one.
    ctrl = NMPCController(predictor="oracle", Nc=2, max_iterations=30, tolerance=1e-7,
                          oracle={"jac_h_max": 0.01})
    s = np.array([19.0, 24.0, math.pi / 2, 0.5, 0.0])
    z0 = np.array([4.0, 3.0, 4.0, 3.0])
    z, iters = ctrl.solve(s, 0.0, z0)
    c0 = ctrl.linearise(s, 0.0, z0)["cost"]
    c1 = ctrl.linearise(s, 0.0, z)["cost"]
    assert c1 < c0
    # At the result, no feasible nearby plan does better (local optimality check).
    rng = np.random.default_rng(0)
    for _ in range(20):
        zt = np.clip(z + rng.normal(scale=0.05, size=4), -12, 12)
        assert ctrl.linearise(s, 0.0, zt)["cost"] >= c1 - 1e-9


@pytest.mark.parametrize("kwargs", [{"Nc": 1}, {"Nc": 3, "Qv": (0.5, 0.2), "terminal_weight": 4.0}])
def test_qp_data_equal_the_formulas(kwargs):
    """The QP data built in place with the factor 2 folded into the weights equal
    ``P = 2 (G'QG + R)`` and ``q = 2 (G'Q (e0 - G z) - R uref)`` written out, and a
    later linearisation leaves an earlier one's arrays alone."""
    ctrl = NMPCController(predictor="oracle", Np=5, **kwargs)
    state = np.array([19.0, 24.0, np.pi / 2, 0.3, -0.1])
    z = np.tile([3.0, 2.5], ctrl.Nc)
    lin = ctrl.linearise(state, 0.0, z)
    _, jac = ctrl.predictor.predict(state, ctrl._useq(z))
    n, Np = ctrl._nerr, ctrl.Np
    G = jac[:, :n].reshape(n * Np, 2 * Np) @ ctrl._M
    QG = ctrl._qw[:, None] * G
    np.testing.assert_allclose(lin["G"], G, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(lin["P"], 2.0 * (G.T @ QG + np.diag(ctrl._rw)), rtol=1e-13)
    np.testing.assert_allclose(
        lin["q"], 2.0 * (QG.T @ (lin["e0"] - G @ z) - ctrl._rw * lin["uref"]), rtol=1e-12)
    kept = {k: lin[k].copy() for k in ("P", "q", "G")}
    ctrl.linearise(state, 0.0, z + 1.0)
    for k, v in kept.items():
        np.testing.assert_array_equal(lin[k], v)


@pytest.mark.parametrize("trajectory", [None, {"kind": "figure_eight", "amplitude": 4.0}])
def test_reference_tables_equal_the_direct_evaluation(trajectory):
    """The reused reference rows and model voltages equal the reference evaluated afresh
    at every instant, for a circle (constant velocities) and a figure eight (not), over
    consecutive samples and after the trajectory changes."""
    from wmr_components.references import feedforward_float
    from wmr_components.robot_model import steady_state_voltages_float

    ctrl = NMPCController(predictor="fuzzy", trajectory=trajectory,
                          fuzzy={"n_samples": 300})

    def direct(t):
        at = ctrl.trajectory.at_float
        pose = np.array([[at(t + dt)[k] for k in ("x", "y", "theta")] for dt in ctrl._t_pred])
        r = at(t)
        u = np.array(feedforward_float(r, ctrl.model))
        held = ctrl.predictor.steady_voltages(r["v"], r["omega"])
        if held is not None and all(map(math.isfinite, held)):
            u += np.array(held) - steady_state_voltages_float(ctrl.model, r["v"], r["omega"])
        return pose, u

    for k in range(12):
        if k == 6:
            ctrl.set_parameters({"trajectory": {"kind": "circle", "radius": 3.0}})
        t = 0.1 * k
        pose, u = direct(t)
        np.testing.assert_array_equal(ctrl._ref_pose_now(t), pose)
        np.testing.assert_array_equal(ctrl._uref_now(t), u)


@pytest.mark.parametrize("where", ["pose", "velocity_jacobian"])
def test_non_finite_prediction_falls_back(where):
    """A NaN in the predicted pose, or only in the Jacobian rows of the velocities (which
    the pose cost does not read), is caught before any QP."""
    ctrl = NMPCController(predictor="oracle")
    real = ctrl.predictor.predict

    def broken(state, u_seq):
        traj, jac = real(state, u_seq)
        if where == "pose":
            traj = traj.copy()
            traj[2, 0] = np.nan
        else:
            jac = jac.copy()
            jac[1, 3, 0, 0] = np.nan
        return traj, jac

    ctrl.predictor.predict = broken
    z0 = np.array([3.0, 2.0])
    z, iters = ctrl.solve(np.array([19.0, 24.0, np.pi / 2, 0.0, 0.0]), 0.0, z0)
    assert iters == 0 and ctrl.events[-1]["kind"] == "prediction_fallback"
    np.testing.assert_array_equal(z, z0)


# -- failures ----------------------------------------------------------------------
def test_forced_solver_failure_falls_back(monkeypatch):
    ctrl = NMPCController(predictor="oracle", Nc=2)
    ctrl.initialize(0.0, 0.1)
    ctrl.set_inputs(dict(zip(ctrl.inputs, [19.0, 24.0, math.pi / 2, 0.0, 0.0], strict=True)))
    ctrl.do_step(0.0, 0.1)
    plan = ctrl._plan.copy()
    monkeypatch.setattr(ctrl.qp, "solve",
                        lambda *a, **k: QPResult(None, False, "forced failure", "test"))
    ctrl.set_inputs(dict(zip(ctrl.inputs, [19.0, 24.1, math.pi / 2, 0.5, 0.0], strict=True)))
    ctrl.do_step(0.1, 0.1)
    out = ctrl.get_outputs()
    # The shifted plan: with Nc = 2 the second move of the previous plan.
    np.testing.assert_allclose([out["u_r"], out["u_l"]], plan[2:], atol=1e-12)
    assert len(ctrl.events) == 1
    ev = ctrl.events[0]
    assert ev["kind"] == "solver_fallback" and ev["component"] == "controller"
    assert ev["time"] == pytest.approx(0.1) and "forced failure" in ev["message"]
    assert len(ctrl.step_times) == 2


def test_non_optimal_status_falls_back_and_run_continues(wmr_fmu):
    # One interior-point iteration never reaches "Solved": a real non-optimal status.
    ctrl = NMPCController(predictor="oracle", solver_options={"max_iter": 1})
    res = run_closed_loop(ctrl, stop_time=1.0, settle_time=0.0, fmu=wmr_fmu)
    assert len(res.events) == 10
    assert all(e["kind"] == "solver_fallback" and "MaxIterations" in e["message"]
               for e in res.events)
    assert np.all(np.abs(res.u[:-1]) <= U_MAX + 1e-9)


def test_fallback_clips_an_infeasible_warm_start(monkeypatch):
    ctrl = NMPCController(predictor="oracle", u_min=-5, u_max=5)
    ctrl.initialize(0.0, 0.1)
    ctrl._plan = np.array([9.0, -9.0])
    ctrl._started = False
    monkeypatch.setattr(ctrl.qp, "solve",
                        lambda *a, **k: QPResult(None, False, "NumericalError", "test"))
    ctrl.set_inputs(dict(zip(ctrl.inputs, [19.0, 24.0, math.pi / 2, 0.0, 0.0], strict=True)))
    ctrl.do_step(0.0, 0.1)
    assert ctrl.get_outputs() == {"u_r": 5.0, "u_l": -5.0}


@pytest.mark.parametrize("kwargs, words", [
    ({"Np": 0}, ["Np", ">= 1"]),
    ({"Np": 3, "Nc": 4}, ["Nc", "[1, 3]"]),
    ({"Nc": 1.5}, ["Nc", "integer"]),
    ({"Q": [1, 2]}, ["Q", "3 numbers"]),
    ({"R": [0.1, -1]}, ["R[1]", ">= 0"]),
    ({"u_min": 12, "u_max": -12}, ["u_min", "below u_max"]),
    ({"T": 0}, ["T", "> 0"]),
    ({"predictor": "neural"}, ["predictor", "oracle"]),
    ({"solver": "nope"}, ["solver", "nope"]),
    ({"max_iterations": 0}, ["max_iterations"]),
    ({"tolerance": -1}, ["tolerance"]),
    ({"model": {"mass": 3}}, ["model", "mass"]),
    ({"trajectory": {"kind": "spiral"}}, ["trajectory", "spiral"]),
    ({"predictor": "oracle", "oracle": {"h": 1}}, ["oracle", "h"]),
    ({"predictor": "fuzzy", "fuzzy": {"init": "rules"}, "alpha": 2.5}, ["alpha", "[0, 2)"]),
    ({"line_search": 1}, ["line_search must be true or false, got 1"]),
    ({"feedforward": "yes"}, ["feedforward must be true or false, got 'yes'"]),
    ({"reference_input": "plant"}, ['reference_input must be "predictor" or "model"']),
    ({"solver_options": 3}, ["solver_options must be a table, got 3"]),
    ({"fast_path": 1}, ["solver: fast_path must be true or false"]),
    ({"predictor": "fuzzy", "fuzzy": 3}, ["fuzzy must be a table of options, got 3"]),
    ({"oracle_model": 3}, ["oracle_model must be a table of robot parameters"]),
    ({"predictor": 3}, ["predictor must be one of", "or an object"]),
])
def test_bad_parameters_are_refused(kwargs, words):
    kwargs = {"predictor": "oracle", **kwargs}
    with pytest.raises(ValueError) as info:
        NMPCController(**kwargs)
    for w in words:
        assert w in str(info.value)


def test_step_must_match_sample_time():
    ctrl = NMPCController(predictor="oracle")
    with pytest.raises(ValueError, match="T = 0.1"):
        ctrl.initialize(0.0, 0.02)
    with pytest.raises(KeyError, match="no input 'z'"):
        ctrl.set_inputs({"z": 1.0})


def test_component_attributes():
    ctrl = NMPCController(predictor="oracle")
    assert ctrl.sampled is True
    assert ctrl.inputs == ("x", "y", "theta", "v", "omega")
    assert ctrl.outputs == ("u_r", "u_l")


def test_fuzzy_predictor_plugs_in(wmr_fmu):
    ctrl = NMPCController(predictor="fuzzy", solver="clarabel-persistent")
    res = run_closed_loop(ctrl, stop_time=3.0, settle_time=0.0, fmu=wmr_fmu)
    assert np.all(np.isfinite(res.u[:-1]))
    assert np.all(np.abs(res.u[:-1]) <= U_MAX + 1e-9)
    assert res.position_error[-1] < res.position_error[0]


@pytest.mark.slow
@pytest.mark.parametrize("predictor", ["fuzzy", "fuzzy-fixed"])
def test_fuzzy_nmpc_paper_case1(predictor, wmr_fmu):
    ctrl = NMPCController(predictor=predictor, model={"m_c": 30.0, "I_c": 12.0})
    res = run_closed_loop(ctrl, plant=RobotParameters(), stop_time=60.0, fmu=wmr_fmu)
    assert res.mse_position < 0.05


def test_predictor_notes_become_timed_events():
    """A skipped adaptation sample (non-finite measurement) reaches the controller's events."""
    from wmr_components.nmpc import NMPCController

    ctrl = NMPCController(trajectory={"kind": "circle"}, predictor="fuzzy")
    ctrl.initialize(0.0, 0.1)
    ctrl.set_inputs({"x": 17.5, "y": 25.0, "theta": 1.57, "v": 0.0, "omega": 0.0})
    ctrl.do_step(0.0, 0.1)
    ctrl.set_inputs({"v": float("nan")})
    ctrl.do_step(0.1, 0.1)
    notes = [e for e in ctrl.events if e["kind"] == "predictor"]
    assert notes and notes[0]["time"] == 0.1 and "skipped" in notes[0]["message"]
    assert not ctrl.predictor.events
