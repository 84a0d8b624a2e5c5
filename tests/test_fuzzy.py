"""Tests of the Gaussian fuzzy system, the rule tables and the pose kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wmr_components.fuzzy import rules as fuzzy_rules
from wmr_components.fuzzy.system import GaussianFuzzySystem
from wmr_components.kinematics import pose_step, sinc, wrap_angle, wrap_angle_float


def random_system(rng, M=7, n=3):
    return GaussianFuzzySystem(rng.normal(size=M), rng.uniform(-1, 1, (M, n)),
                               rng.uniform(0.3, 1.2, (M, n)))


def loop_f(s, x):
    """Eq. (19) written literally with python loops."""
    a = b = 0.0
    for m in range(s.M):
        z = 1.0
        for i in range(s.n):
            z *= math.exp(-((x[i] - s.xbar[m, i]) ** 2) / (2 * s.sigma[m, i] ** 2))
        a += s.ybar[m] * z
        b += z
    return a / b


@pytest.mark.parametrize("M,n", [(1, 1), (5, 2), (45, 3), (12, 4)])
def test_output_equals_loop_implementation(M, n):
    rng = np.random.default_rng(M * 10 + n)
    s = random_system(rng, M, n)
    X = rng.uniform(-1.5, 1.5, (20, n))
    ref = np.array([loop_f(s, x) for x in X])
    np.testing.assert_allclose([s.evaluate(x) for x in X], ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.evaluate_batch(X), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([s.gradient(x)[0] for x in X], ref, rtol=1e-12, atol=1e-12)


def test_far_input_is_finite_and_picks_nearest_rule():
    s = GaussianFuzzySystem([1.0, -2.0], [[0.0], [1.0]], [[0.1], [0.1]])
    f, g = s.gradient([1000.0])
    assert f == pytest.approx(-2.0) and np.all(np.isfinite(g))
    assert s.evaluate_batch(np.array([[-1000.0]]))[0] == pytest.approx(1.0)


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gradients_equal_finite_differences(seed):
    rng = np.random.default_rng(seed)
    s = random_system(rng, M=9, n=3)
    x = rng.uniform(-0.8, 0.8, 3)
    y = 0.3
    f, dfdx, gy, gx, gs = s.error_gradients(x, y)
    h = 1e-6

    def e_of(sys_, xx):
        return 0.5 * (sys_.evaluate(xx) - y) ** 2

    fd_x = np.array([(s.evaluate(x + h * d) - s.evaluate(x - h * d)) / (2 * h) for d in np.eye(3)])
    assert _rel(dfdx, fd_x) <= 1e-6
    np.testing.assert_allclose(s.evaluate_batch(x[None], derivatives=True)[1][0], dfdx,
                               rtol=1e-12, atol=1e-14)

    def fd_param(name):
        out = np.zeros_like(getattr(s, name))
        for idx in np.ndindex(out.shape):
            vals = []
            for sign in (1, -1):
                t = s.copy()
                getattr(t, name)[idx] += sign * h
                t.refresh()
                vals.append(e_of(t, x))
            out[idx] = (vals[0] - vals[1]) / (2 * h)
        return out

    assert _rel(gy, fd_param("ybar")) <= 1e-6
    assert _rel(gx, fd_param("xbar")) <= 1e-6
    assert _rel(gs, fd_param("sigma")) <= 1e-6


def test_adapt_reduces_error_and_never_overshoots():
    rng = np.random.default_rng(4)
    for _ in range(50):
        s = random_system(rng, M=45, n=3)
        s.sigma *= 0.3                         # narrow widths: large premise gradients
        s.refresh()
        x = rng.uniform(-1.5, 1.5, 3)
        y = rng.normal() * 2
        e0 = s.evaluate(x) - y
        s.adapt(x, y, alpha=0.92, premise_rate=1.0, max_premise_step=0.02)
        e1 = s.evaluate(x) - y
        assert abs(e1) < abs(e0)
        assert np.all(s.sigma > 0) and np.all(np.isfinite(s.xbar))


def test_adapt_skips_non_finite_target():
    s = random_system(np.random.default_rng(0))
    before = s.ybar.copy()
    assert math.isnan(s.adapt(np.zeros(3), float("nan"), 0.92))
    np.testing.assert_array_equal(s.ybar, before)


def test_rule_tables():
    idx = fuzzy_rules.rule_indices()
    assert idx.shape == (45, 3) and len({tuple(r) for r in idx}) == 45
    for tab in (fuzzy_rules.TABLE_1, fuzzy_rules.TABLE_2):
        c = fuzzy_rules.consequent_indices(tab)
        assert c.shape == (45,) and c.min() >= 0 and c.max() <= 6
    # Spot checks against the printed tables: rule l = 15 volt + 5 own + other.
    c1 = fuzzy_rules.consequent_indices(fuzzy_rules.TABLE_1)
    c2 = fuzzy_rules.consequent_indices(fuzzy_rules.TABLE_2)
    names = fuzzy_rules.OUTPUT_SETS
    assert names[c1[0]] == "NB" and names[c1[4]] == "PM" and names[c1[15 * 2 + 5 * 0 + 4]] == "PB"
    assert names[c2[15 * 1 + 5 * 1 + 4]] == "PM" and names[c2[15 * 0 + 5 * 1 + 3]] == "NM"
    xbar, sigma = fuzzy_rules.paper_layout()
    assert xbar.shape == sigma.shape == (45, 3)


def test_sinc_smooth_through_zero():
    for a in (0.0, 1e-9, 9.99e-4, 1.001e-3, 0.5, -2.0):
        s, ds = sinc(a)
        ref = math.sin(a) / a if a else 1.0
        assert s == pytest.approx(ref, rel=1e-14, abs=1e-15)
        h = 1e-5
        fd = (sinc(a + h)[0] - sinc(a - h)[0]) / (2 * h)
        assert ds == pytest.approx(fd, abs=1e-9)


@pytest.mark.parametrize("vel", [(1.5, 0.2, 1.7, 0.1), (0.3, 0.0, -0.2, 0.0), (2.0, 3.0, 1.0, -6.0),
                                 (1.0, 1e-5, 1.0, -1e-5)])
def test_pose_step_derivatives(vel):
    pose = np.array([0.3, -1.2, 0.7])
    T = 0.1
    new, dp, dv = pose_step(pose, *vel, T)
    h = 1e-6
    for i in range(3):
        d = np.eye(3)[i] * h
        fd = (pose_step(pose + d, *vel, T, derivatives=False)
              - pose_step(pose - d, *vel, T, derivatives=False)) / (2 * h)
        np.testing.assert_allclose(dp[:, i], fd, atol=1e-9)
    for i in range(4):
        vp = np.array(vel, float)
        vm = vp.copy()
        vp[i] += h
        vm[i] -= h
        fd = (pose_step(pose, *vp, T, derivatives=False)
              - pose_step(pose, *vm, T, derivatives=False)) / (2 * h)
        np.testing.assert_allclose(dv[:, i], fd, atol=1e-9)


def test_pose_step_exact_on_circle():
    v, w, T = 1.5, 0.2, 0.1
    R = v / w
    eps = np.finfo(float).eps
    pose = np.array([R, 0.0, math.pi / 2])          # on the circle of radius R about 0
    for k in range(1, 200):
        pose = pose_step(pose, v, w, v, w, T, derivatives=False)
        ang = w * T * k
        # The arc is exact: only round-off accumulates, a few eps * R per step at most.
        np.testing.assert_allclose(pose[:2], [R * math.cos(ang), R * math.sin(ang)],
                                   rtol=0, atol=4 * (k + 1) * eps * R)


def test_wrap_angle():
    angles = [math.pi, -math.pi, 3 * math.pi, 0.1, -0.1 - 4 * math.pi]
    np.testing.assert_allclose(wrap_angle(angles), [math.pi, math.pi, math.pi, 0.1, -0.1])
    # The interval is half-open: -pi maps to +pi, and a scalar gives a 0-d array.
    assert float(wrap_angle(-math.pi)) == math.pi and np.ndim(wrap_angle(0.5)) == 0


def test_wrap_angle_float_gives_wrap_angles_bits():
    rng = np.random.default_rng(3)
    angles = [math.pi, -math.pi, 0.0, -0.0, 3 * math.pi, 1e-300, -1e-17, 7e5,
              *rng.uniform(-50.0, 50.0, 200).tolist()]
    got = [wrap_angle_float(a) for a in angles]
    assert np.array_equal(np.array(got).view(np.int64), wrap_angle(angles).view(np.int64))
