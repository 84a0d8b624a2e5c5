"""Tests of the adaptive two-system fuzzy model and its multi-step predictor."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from wmr_components.fuzzy.predictor import FuzzyPredictor, _sample_model
from wmr_components.robot_model import RobotParameters, integrate, steady_state_voltages

NOMINAL = RobotParameters(m_c=25.2, I_c=10.94, K1=8.64, K2=2.074)
# The paper's plant: m_c, I_c 30 % above, K1 20 % below, K2 20 % above nominal; friction.
PLANT = RobotParameters(F_v_lin=5.0, F_c_lin=4.0, F_v_ang=2.0, F_c_ang=1.5, eps_sgn=0.01)
T = 0.1


_BASE = {}


def fresh(adapt=True, alpha=0.92):
    """A new predictor initialised from the nominal model (the fit is done once)."""
    if "P" not in _BASE:
        _BASE["P"] = FuzzyPredictor(NOMINAL, T=T)
    P = copy.deepcopy(_BASE["P"])
    P.adapt, P.alpha = adapt, alpha
    return P


@pytest.fixture(scope="module")
def nominal_predictor():
    return fresh()


def plant_run(n, hold, seed, bounds_only=False):
    """States (n+1, 5) and voltages (n, 2) of the true plant under held random voltages."""
    rng = np.random.default_rng(seed)
    st = np.zeros(5)
    S, U = [st], []
    while len(U) < n:
        u = rng.choice([-12.0, 12.0], 2) if bounds_only else rng.uniform(-12, 12, 2)
        for _ in range(rng.integers(*hold)):
            st = integrate(PLANT, st, u, T, h_max=0.01)
            S.append(st)
            U.append(u)
    return np.array(S[: n + 1]), np.array(U[:n])


def one_step_errors(P, S, U):
    P.observe(S[0], U[0])
    errs = []
    for k in range(len(U)):
        P.observe(S[k + 1], U[k])
        errs.append(P.last_error.copy())
    return np.array(errs)


def all_finite(P):
    return all(np.isfinite(s.ybar).all() and np.isfinite(s.xbar).all()
               and np.isfinite(s.sigma).all() and (s.sigma > 0).all() for s in P.systems)


def test_data_init_fits_held_out_samples_of_the_model(nominal_predictor):
    P = nominal_predictor
    vw, u, nxt = _sample_model(NOMINAL, T, P.v_scale, P.w_scale, 12.0, 2000,
                               np.random.default_rng(123))
    v1, w1 = P.one_step_batch(vw[:, 0], vw[:, 1], u[:, 0], u[:, 1])
    rms_v = np.sqrt(np.mean((v1 - nxt[:, 0]) ** 2))
    rms_w = np.sqrt(np.mean((w1 - nxt[:, 1]) ** 2))
    assert rms_v <= 0.02 * 2 * P.v_scale
    assert rms_w <= 0.02 * 2 * P.w_scale
    # The same through the single-sample path.
    for k in range(5):
        a, b = P.one_step(vw[k, 0], vw[k, 1], u[k, 0], u[k, 1])
        assert (a, b) == pytest.approx((v1[k], w1[k]), rel=1e-12, abs=1e-12)


def test_rules_init_runs():
    P = FuzzyPredictor(NOMINAL, init="rules")
    traj, jac = P.predict(np.array([0, 0, 0, 1.0, 0.1]), np.full((5, 2), 3.0))
    assert traj.shape == (5, 5) and jac.shape == (5, 5, 5, 2)
    assert np.isfinite(traj).all() and np.isfinite(jac).all()
    S, U = plant_run(50, (3, 10), seed=2)
    assert np.isfinite(one_step_errors(P, S, U)).all() and all_finite(P)


def test_adaptation_reduces_one_step_error_fivefold():
    S, U = plant_run(300, (5, 20), seed=1)
    fixed = one_step_errors(fresh(adapt=False), S, U)
    adapted = one_step_errors(fresh(alpha=0.92), S, U)
    window = slice(200, 300)
    ratio = np.sqrt(np.mean(fixed[window] ** 2, 0)) / np.sqrt(np.mean(adapted[window] ** 2, 0))
    assert np.all(ratio >= 5.0), ratio


@pytest.mark.parametrize("alpha", [0.92, 1.9])
def test_adaptation_stays_finite_at_voltage_bounds(alpha):
    S, U = plant_run(400, (1, 8), seed=3, bounds_only=True)
    P = fresh(alpha=alpha)
    errs = one_step_errors(P, S, U)
    assert np.isfinite(errs).all() and all_finite(P)
    assert np.abs(errs[-100:]).max() < 2.0
    for s, s0 in zip(P.systems, P._initial, strict=True):
        assert np.all(s.sigma >= 0.5 * s0.sigma - 1e-12)


def test_non_adaptive_keeps_parameters_and_first_observe_only_stores():
    P = fresh(adapt=False)
    y0 = [s.ybar.copy() for s in P.systems]
    S, U = plant_run(20, (3, 5), seed=4)
    one_step_errors(P, S, U)
    for s, y in zip(P.systems, y0, strict=True):
        np.testing.assert_array_equal(s.ybar, y)
    Q = fresh()
    Q.observe(S[0], U[0])
    assert np.isnan(Q.last_error).all()
    for s, y in zip(Q.systems, y0, strict=True):
        np.testing.assert_array_equal(s.ybar, y)
    Q.observe(np.array([0, 0, 0, np.nan, 0]), U[0])
    assert Q.events and all_finite(Q)


def test_horizon_jacobian_equals_finite_differences(nominal_predictor):
    P = nominal_predictor
    rng = np.random.default_rng(5)
    state = np.array([0.4, -0.3, 0.8, 1.2, 0.5])
    u = rng.uniform(-8, 8, (5, 2))
    traj, jac = P.predict(state, u)
    traj2, none = P.predict(state, u, jacobian=False)
    assert none is None
    np.testing.assert_allclose(traj2, traj, rtol=1e-13, atol=1e-13)
    h = 1e-6
    fd = np.zeros_like(jac)
    for i in range(5):
        for c in range(2):
            up, um = u.copy(), u.copy()
            up[i, c] += h
            um[i, c] -= h
            fd[:, :, i, c] = (P.predict(state, up)[0] - P.predict(state, um)[0]) / (2 * h)
    assert np.max(np.abs(jac - fd)) <= 1e-6 * np.max(np.abs(fd))
    for j in range(5):
        assert np.all(jac[j, :, j + 1:, :] == 0.0)


def test_steady_state_convergence_and_exact_prediction():
    """At an operating point of the true plant the adapted one-step error goes to zero."""
    P = fresh()
    v, w = 1.5, 0.2
    u = steady_state_voltages(PLANT, v, w)
    state = np.array([0.0, 0.0, 0.0, v, w])
    P.observe(state, u)
    errs = []
    for _ in range(40):
        P.observe(state, u)
        errs.append(np.abs(P.last_error).max())
    assert errs[0] > 1e-2                       # the nominal model is really wrong here
    assert errs[-1] < 1e-9
    traj, _ = P.predict(np.array([2.0, 1.0, 0.3, v, w]), np.tile(u, (5, 1)))
    exact = np.array([2.0, 1.0, 0.3, v, w])
    for j in range(5):
        exact = integrate(PLANT, exact, u, T, h_max=0.001)
        np.testing.assert_allclose(traj[j], exact, atol=1e-8)


def test_step_disturbance_is_absorbed_within_tens_of_samples():
    P = fresh()
    v, w = 1.5, 0.2
    u0 = steady_state_voltages(PLANT, v, w)
    tau = (40.0, 8.0)
    u1 = steady_state_voltages(PLANT, v, w, tau_d=tau)
    state = np.array([0.0, 0.0, 0.0, v, w])
    P.observe(state, u0)
    for _ in range(30):
        P.observe(state, u0)
    errs = []
    for k in range(60):
        u = u0 if k < 3 else u1
        state = integrate(PLANT, state, u, T, h_max=0.01, tau_d=tau)
        P.observe(state, u)
        errs.append(np.abs(P.last_error).max())
    assert max(errs[:5]) > 1e-2                 # the disturbance is felt
    assert max(errs[30:]) < 1e-4
    assert errs[-1] < 1e-7


def test_steady_voltages_is_the_fixed_point_of_both_systems():
    model = RobotParameters(m_c=25.2, I_c=10.94, K1=8.64, K2=2.074)
    pred = FuzzyPredictor(model)
    for v, w in [(1.5, 0.2), (0.5, -0.4), (-1.0, 0.8), (0.0, 0.0)]:
        u = pred.steady_voltages(v, w)
        assert u is not None
        v1, w1 = pred.one_step(v, w, *u)
        assert abs(v1 - v) < 1e-9 and abs(w1 - w) < 1e-9
    # Far outside what +/-12 V can hold there is no fixed point in range.
    assert pred.steady_voltages(40.0, 0.0) is None
