"""The fuzzy model's fast paths agree with the formulas they inline.

``FuzzyPredictor.predict`` (the fused kernel ``fuzzy_kernels.predict_horizon``) writes the
pose step of ``kinematics.pose_step`` out in float arithmetic, its one-step model runs
both systems through ``fuzzy_kernels.PairKernel``, and ``GaussianFuzzySystem.adapt``
computes the gradients of ``error_gradients`` by hand; these tests pin each copy to its
original.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from wmr_components.fuzzy.predictor import FuzzyPredictor
from wmr_components.fuzzy.rules import paper_layout
from wmr_components.fuzzy.system import GaussianFuzzySystem
from wmr_components.kinematics import pose_step
from wmr_components.robot_model import RobotParameters

MODEL = RobotParameters(m_c=25.2, I_c=10.94, K1=8.64, K2=2.074)
T = 0.1


@pytest.fixture(scope="module")
def predictor():
    return FuzzyPredictor(MODEL, T=T)


@pytest.mark.parametrize("state, u", [
    ([19.0, 24.0, 1.57, 0.0, 0.0], [[12.0, 12.0], [12.0, 9.0], [6.0, 5.0], [5.0, 5.0],
                                    [4.0, 3.0]]),
    ([17.5, 25.0, 1.57, 1.5, 0.2], [[3.9, 3.3]] * 5),
    ([0.0, 0.0, -2.0, -1.0, 0.8], [[-6.0, 2.0], [-12.0, 12.0], [0.0, 0.0]]),
    ([1.0, 2.0, 0.3, 0.7, 0.0], [[4.0, 4.0]] * 4),   # omega = 0: the sinc series branch
])
def test_predicted_poses_are_pose_step_chained(predictor, state, u):
    traj, _ = predictor.predict(np.array(state), np.array(u))
    no_jac = predictor.rollout(np.array(state), np.array(u))
    np.testing.assert_array_equal(traj, no_jac)
    pose = np.array(state[:3])
    v0, w0 = state[3], state[4]
    for j in range(len(u)):
        v1, w1 = traj[j, 3], traj[j, 4]
        # The velocities are the model's one step from the previous ones.
        assert (v1, w1) == pytest.approx(predictor.one_step(v0, w0, *u[j]), rel=1e-12,
                                         abs=1e-12)
        pose = pose_step(pose, v0, w0, v1, w1, T, derivatives=False)
        np.testing.assert_allclose(traj[j, :3], pose, rtol=0, atol=1e-12)
        pose = traj[j, :3]   # compare step by step, not accumulated round-off
        v0, w0 = v1, w1


def test_one_step_equals_the_single_system_path(predictor):
    rng = np.random.default_rng(5)
    s1, s2 = predictor.systems
    vs, ws, us = predictor.v_scale, predictor.w_scale, predictor.u_scale
    for v, w, ur, ul in rng.uniform([-3, -4, -12, -12], [3, 4, 12, 12], size=(20, 4)):
        ref = (vs * s1.evaluate((v / vs, w / ws, (ur + ul) / us)),
               ws * s2.evaluate((w / ws, v / vs, (ur - ul) / us)))
        assert predictor.one_step(v, w, ur, ul) == pytest.approx(ref, rel=1e-12, abs=1e-12)


def _system(seed):
    rng = np.random.default_rng(seed)
    xbar, sigma = paper_layout((0.8, 1.0, 1.3))
    xbar = xbar + rng.normal(scale=0.05, size=xbar.shape)
    return GaussianFuzzySystem(rng.normal(size=len(xbar)), xbar, sigma), rng


@pytest.mark.parametrize("premise_rate", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_adapt_step_is_normalised_error_gradient(premise_rate, seed):
    """adapt moves every parameter by -alpha / max(1, G) times its error gradient.

    No bounds and no step limit here, so nothing else shapes the step.
    """
    s, rng = _system(seed)
    alpha = 0.92
    eps = np.finfo(float).eps
    for _ in range(5):
        x = rng.uniform(-1.0, 1.0, size=3)
        y = float(rng.uniform(-1.0, 1.0))
        f, _, g_y, g_x, g_s = s.error_gradients(x, y)
        r = f - y
        # G = |d f / d params|^2 with the premise part weighted by premise_rate.
        G = (np.sum(g_y ** 2) + premise_rate * (np.sum(g_x ** 2) + np.sum(g_s ** 2))) / r ** 2
        k = alpha / max(1.0, G)
        before = (s.ybar.copy(), s.xbar.copy(), s.sigma.copy())
        # The same forward pass computes both errors, so they are the same float.
        assert s.adapt(x, y, alpha, premise_rate=premise_rate) == r
        # "after - before" carries the rounding of the parameter itself, eps * |param|.
        np.testing.assert_allclose(s.ybar - before[0], -k * g_y, rtol=1e-9,
                                   atol=2 * eps * np.max(np.abs(before[0])))
        np.testing.assert_allclose(s.xbar - before[1], -k * premise_rate * g_x, rtol=1e-9,
                                   atol=2 * eps * np.max(np.abs(before[1])))
        # Widths stay positive (floor 1e-6) even without bounds.
        sigma = np.maximum(before[2] - k * premise_rate * g_s, 1e-6)
        np.testing.assert_allclose(s.sigma - before[2], sigma - before[2], rtol=1e-9,
                                   atol=2 * eps * np.max(np.abs(before[2])))


def test_batch_paths_share_the_basis():
    s, rng = _system(3)
    X = rng.uniform(-1.2, 1.2, size=(16, 3))
    phi = s.basis(X)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, rtol=1e-14)
    f, dfdx = s.evaluate_batch(X, derivatives=True)
    np.testing.assert_allclose(f, phi @ s.ybar, rtol=1e-14, atol=1e-15)
    for i, x in enumerate(X):
        f1, g1 = s.gradient(x)
        assert f[i] == pytest.approx(f1, rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(dfdx[i], g1, rtol=1e-10, atol=1e-13)


def test_reset_returns_to_the_constructed_predictor(predictor):
    P = copy.deepcopy(predictor)
    state, u = np.array([17.5, 25.0, 1.57, 1.4, 0.2]), np.array([6.0, 5.0])
    fresh_pred = P.predict(state, np.tile(u, (3, 1)))
    for k in range(10):
        state[3] = 1.4 + 0.01 * k
        P.observe(state, u)
    P.observe(np.array([0, 0, 0, np.nan, 0]), u)
    assert P.events and P._kernel.key is not None
    P.reset()
    assert not P.events and P._kernel.key is None and P._prev is None
    again = P.predict(np.array([17.5, 25.0, 1.57, 1.4, 0.2]), np.tile(u, (3, 1)))
    np.testing.assert_array_equal(again[0], fresh_pred[0])
    np.testing.assert_array_equal(again[1], fresh_pred[1])
