"""The fused kernels of the fuzzy predictor: named table layout and the pair kernel.

``fuzzy_kernels`` names every row and column of the tables that evaluate both fuzzy
systems in two matrix products; these tests tie the names to what
``quadratic_tables`` writes and the pair's outputs and gradients to
``GaussianFuzzySystem``, the readable version.
"""

from __future__ import annotations

import numpy as np
import pytest
from wmr_components.fuzzy import kernels as fk
from wmr_components.fuzzy.rules import paper_layout
from wmr_components.fuzzy.system import GaussianFuzzySystem


def _system(seed: int) -> GaussianFuzzySystem:
    rng = np.random.default_rng(seed)
    xbar, sigma = paper_layout((0.8, 1.1, 1.3))
    xbar = xbar + rng.normal(scale=0.05, size=xbar.shape)
    sigma = sigma * rng.uniform(0.8, 1.2, size=sigma.shape)
    return GaussianFuzzySystem(rng.normal(size=len(xbar)), xbar, sigma)


def test_layout_names_match_the_tables():
    s = _system(0)
    K, H = fk.quadratic_tables(s)
    assert K.shape == (fk.N_FEATURES, s.M) and H.shape == (s.M, fk.N_SUMS)
    A, C = 1.0 / s.sigma ** 2, s.xbar / s.sigma ** 2
    # Tolerance: A and C come from the cached 1/sigma here and from a division above.
    close = dict(rtol=1e-13, atol=0)
    np.testing.assert_allclose(K[fk.FEAT_SQUARES], -0.5 * A.T, **close)
    np.testing.assert_allclose(K[fk.FEAT_LINEAR], C.T, **close)
    np.testing.assert_allclose(K[fk.FEAT_ONE], -0.5 * np.sum(s.xbar * C, axis=1), **close)
    np.testing.assert_array_equal(H[:, fk.SUM_ZY], s.ybar)
    np.testing.assert_array_equal(H[:, fk.SUM_Z], 1.0)
    np.testing.assert_allclose(H[:, fk.SUM_ZYA], s.ybar[:, None] * A, **close)
    np.testing.assert_allclose(H[:, fk.SUM_ZA], A, **close)
    np.testing.assert_allclose(H[:, fk.SUM_ZYC], s.ybar[:, None] * C, **close)
    np.testing.assert_allclose(H[:, fk.SUM_ZC], C, **close)


def test_features_give_the_log_firing_strengths():
    s = _system(1)
    K, _ = fk.quadratic_tables(s)
    x = np.array([0.3, -0.7, 0.2])
    phi = np.concatenate([x * x, x, [1.0]])
    logz = -0.5 * np.sum(((x - s.xbar) / s.sigma) ** 2, axis=1)
    # Tolerance: the expanded quadratic cancels terms of size |xbar / sigma|^2 ~ 20.
    np.testing.assert_allclose(phi @ K, logz, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pair_kernel_equals_the_single_system_path(seed):
    s1, s2 = _system(seed), _system(seed + 10)
    kernel = fk.PairKernel()
    rng = np.random.default_rng(seed)
    for vn, wn, us, ud in rng.uniform(-1.1, 1.1, size=(10, 4)):
        f1, f2, g1, g2 = kernel.evaluate(s1, s2, vn, wn, us, ud)
        r1, d1 = s1.gradient((vn, wn, us))
        r2, d2 = s2.gradient((wn, vn, ud))
        # Tolerance: a different summation order of the same sums.
        assert (f1, f2) == pytest.approx((r1, r2), rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(g1, d1, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(g2, d2, rtol=1e-10, atol=1e-12)
        assert kernel.evaluate(s1, s2, vn, wn, us, ud, gradients=False) == (f1, f2, None, None)


def test_pair_kernel_rebuilds_when_a_system_changes():
    s1, s2 = _system(3), _system(4)
    kernel = fk.PairKernel()
    before = kernel.evaluate(s1, s2, 0.2, 0.1, 0.3, -0.2)[0]
    assert kernel.key == (s1, s1.generation, s2, s2.generation)
    s1.adapt((0.2, 0.1, 0.3), before + 0.5, alpha=0.9)
    after = kernel.evaluate(s1, s2, 0.2, 0.1, 0.3, -0.2)[0]
    assert after == pytest.approx(s1.evaluate((0.2, 0.1, 0.3)), rel=1e-12)
    assert after != before
    kernel.clear()
    assert kernel.key is None


def test_pair_kernel_reports_underflow():
    s1, s2 = _system(5), _system(6)
    # So far from every rule that every firing strength underflows: the caller must
    # take the log-shifted path.
    assert fk.PairKernel().evaluate(s1, s2, 60.0, 0.0, 0.0, 0.0) is None
    assert np.isfinite(s1.gradient((60.0, 0.0, 0.0))[0])
