"""The fuzzy predictor's C kernels (components/fuzzy/native.c) against the numpy reference.

Every C path is compared with the numpy code it replaces, on the same systems: the
multi-step prediction and its Jacobian, the fixed point of the reference input, one
step of the gradient law (many in a row, bounds hit), and the closed loop of case 1.
The machine the tests run on has a C compiler (the FMUs need one), so the C kernels
must be in use by default; a test says so, so that a broken build cannot hide behind
the numpy fallback.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from wmr_components.fuzzy import native as fuzzy_native
from wmr_components.fuzzy.kernels import predict_horizon
from wmr_components.fuzzy.predictor import FuzzyPredictor, _fixed_point_input
from wmr_components.fuzzy.system import GaussianFuzzySystem
from wmr_components.robot_model import RobotParameters

# Case 1's approximate controller model (scenarios/paper_case1.toml, [shared] model).
MODEL = RobotParameters(m_c=25.2, I_c=10.94, K1=8.64, K2=2.074)


@pytest.fixture(scope="module")
def base() -> FuzzyPredictor:
    return FuzzyPredictor(MODEL, T=0.1, n_samples=600)


def pair(base: FuzzyPredictor) -> tuple[FuzzyPredictor, FuzzyPredictor]:
    """Two predictors with equal systems: one on the C kernels, one on numpy."""
    nat = copy.deepcopy(base)
    ref = copy.deepcopy(base)
    ref._native = None
    assert nat.kernels == "native" and ref.kernels == "numpy"
    return nat, ref


def test_the_c_kernels_are_in_use_by_default(base):
    assert fuzzy_native.load() is not None, fuzzy_native.unavailable_reason()
    assert base.kernels == "native"
    assert FuzzyPredictor(MODEL, n_samples=200, kernels="numpy").kernels == "numpy"
    assert fuzzy_native.max_rules() >= 45


@pytest.mark.parametrize("N", [1, 5, 15])
def test_prediction_and_jacobian_equal_numpy(base, N):
    nat, ref = pair(base)
    rng = np.random.default_rng(N)
    for _ in range(20):
        state = np.array([*rng.uniform(-20, 20, 2), rng.uniform(-4, 4),
                          rng.uniform(-3, 3), rng.uniform(-3, 3)])
        u = rng.uniform(-12, 12, size=(N, 2))
        t1, j1 = nat.predict(state, u)
        t0, j0 = predict_horizon(ref._velocities, state, u, ref.T)
        np.testing.assert_allclose(t1, t0, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(j1, j0, rtol=1e-10, atol=1e-12)
        t2, none = nat.predict(state, u, jacobian=False)
        assert none is None
        np.testing.assert_array_equal(t2, t1)


def test_far_from_every_rule_stays_finite_and_equal(base):
    """Where every firing strength underflows, numpy takes its log-shifted path and C
    always shifts: both give the nearest rules' answer."""
    nat, ref = pair(base)
    state = np.array([0.0, 0.0, 0.0, 400.0, -300.0])
    u = np.array([[12.0, -12.0], [12.0, 12.0]])
    t1, j1 = nat.predict(state, u)
    t0, j0 = predict_horizon(ref._velocities, state, u, ref.T)
    assert np.all(np.isfinite(t1)) and np.all(np.isfinite(j1))
    np.testing.assert_allclose(t1, t0, rtol=1e-9)
    np.testing.assert_allclose(j1, j0, rtol=1e-8, atol=1e-12)


def test_jacobian_matches_finite_differences(base):
    nat, _ = pair(base)
    state = np.array([3.0, -2.0, 0.4, 1.2, 0.3])
    u = np.array([[4.0, 2.0], [6.0, 1.0], [-2.0, 5.0]])
    _, jac = nat.predict(state, u)
    h = 1e-6
    for i in range(3):
        for k in range(2):
            up, um = u.copy(), u.copy()
            up[i, k] += h
            um[i, k] -= h
            fd = (nat.predict(state, up, False)[0] - nat.predict(state, um, False)[0]) / (2 * h)
            np.testing.assert_allclose(jac[:, :, i, k], fd, rtol=1e-5, atol=1e-8)


def test_fixed_points_equal_numpy(base):
    nat, ref = pair(base)
    rng = np.random.default_rng(7)
    found = missing = 0
    for _ in range(200):
        v, w = rng.uniform(-8, 8), rng.uniform(-12, 12)
        a = nat.steady_voltages(v, w)
        b = ref.steady_voltages(v, w)
        assert (a is None) == (b is None)
        if a is None:
            missing += 1
            continue
        found += 1
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    # Both kinds of answer were met: in range, and speeds beyond what 12 V reaches.
    assert found > 50 and missing > 5
    s1, s2 = nat.systems
    nat._native.bind(s1, s2)
    for vn, wn in ((0.2, 0.0), (0.0, 0.1), (-0.5, 0.5), (3.0, 0.2)):
        u_c = nat._native.steady_inputs(vn, wn)
        u_p = (_fixed_point_input(s1, (vn, wn), vn), _fixed_point_input(s2, (wn, vn), wn))
        for c, p in zip(u_c, u_p, strict=True):
            assert (c is None) == (p is None)
            if c is not None:
                assert c == pytest.approx(p, abs=1e-10)


@pytest.mark.parametrize("premise_rate", [1.0, 0.0])
def test_adaptation_equals_numpy_over_many_samples(base, premise_rate):
    """Both laws over one sequence of measurements, far enough from the model that the
    bounds of consequents, centres and widths are hit. Each step starts from the same
    parameters (the numpy side takes the C side's before it), so a step is compared
    with a step, not two drifting histories: far outside the rules the premise
    gradients are large and round-off would grow from sample to sample."""
    nat, ref = pair(base)
    for p in (nat, ref):
        p.options = {**p.options, "premise_rate": premise_rate}
    rng = np.random.default_rng(3)
    state = np.zeros(5)
    hit_ybar = hit_sigma = False
    for k in range(300):
        # Within the operating range first, then far beyond what the model can reach.
        reach = 1.0 if k < 150 else 5.0
        state[3:] = rng.uniform(-6, 6) * reach, rng.uniform(-8, 8) * reach
        u = rng.uniform(-12, 12, 2)
        for a, b in zip(nat.systems, ref.systems, strict=True):
            b.ybar = a.ybar
            b.xbar[...] = a.xbar
            b.sigma[...] = a.sigma
            b.refresh()
        nat.observe(state, u)
        ref.observe(state, u)
        np.testing.assert_allclose(nat.last_error, ref.last_error, rtol=1e-10, atol=1e-12)
        for a, b in zip(nat.systems, ref.systems, strict=True):
            np.testing.assert_allclose(a.ybar, b.ybar, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(a.xbar, b.xbar, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-10, atol=1e-12)
            hit_ybar |= bool(np.isclose(np.abs(a.ybar), nat.options["ybar_limit"]).any())
            lo, hi = a.sigma_bounds
            hit_sigma |= bool(np.isclose(a.sigma, lo).any() or np.isclose(a.sigma, hi).any())
    for a in nat.systems:
        np.testing.assert_allclose(a.inv_sigma, 1.0 / a.sigma, rtol=1e-15)
        assert np.all(a.ybar <= a.ybar_bounds[1]) and np.all(a.ybar >= a.ybar_bounds[0])
    assert hit_ybar and (hit_sigma or not premise_rate), \
        "the sequence did not reach the bounds; make it harsher"


def test_a_non_finite_sample_changes_nothing(base):
    """A NaN target leaves its system as it was; the other system's step is taken."""
    nat, _ = pair(base)
    nat._native.bind(*nat.systems)
    s1, s2 = nat.systems
    before = (s1.ybar.copy(), s1.xbar.copy(), s1.sigma.copy(), s1.generation)
    generation2 = s2.generation
    r1, r2 = nat._native.adapt_pair((0.1, 0.0, 0.2), float("nan"), (0.0, 0.1, 0.0), 0.3, 0.92)
    assert np.isnan(r1) and np.isfinite(r2)
    np.testing.assert_array_equal(s1.ybar, before[0])
    np.testing.assert_array_equal(s1.xbar, before[1])
    np.testing.assert_array_equal(s1.sigma, before[2])
    assert s1.generation == before[3] and s2.generation == generation2 + 1
    np.testing.assert_array_equal(s2.inv_sigma, 1.0 / s2.sigma)


def test_evaluate_equals_the_reference_system(base):
    nat, _ = pair(base)
    nat._native.bind(*nat.systems)
    rng = np.random.default_rng(11)
    for k, s in enumerate(nat.systems):
        for x in rng.uniform(-1.2, 1.2, size=(20, 3)):
            f, g = nat._native.evaluate(k, x, gradient=True)
            f0, g0 = s.gradient(x)
            assert f == pytest.approx(f0, rel=1e-12, abs=1e-14)
            np.testing.assert_allclose(g, g0, rtol=1e-10, atol=1e-13)
            assert nat._native.evaluate(k, x) == pytest.approx(f0, rel=1e-12, abs=1e-14)


def test_replaced_arrays_and_systems_are_seen(base):
    """The C side reads the arrays the systems hold now: after an array is replaced, after
    reset() (new systems), and in a deep copy (its own systems)."""
    nat, ref = pair(base)
    state = np.array([0.0, 0.0, 0.0, 1.0, 0.2])
    u = np.array([[5.0, 4.0], [5.0, 4.0]])
    nat.predict(state, u)
    for p in (nat, ref):
        s1 = p.systems[0]
        s1.xbar = s1.xbar + 0.05          # a new array, not an in-place change
        s1.refresh()
    np.testing.assert_allclose(nat.predict(state, u)[0], ref.predict(state, u)[0],
                               rtol=1e-12)
    twin = copy.deepcopy(nat)
    twin.systems[1].ybar = twin.systems[1].ybar + 0.1
    assert not np.allclose(twin.predict(state, u)[0], nat.predict(state, u)[0])
    np.testing.assert_allclose(nat.predict(state, u)[0], ref.predict(state, u)[0],
                               rtol=1e-12)
    nat.reset()
    ref.reset()
    np.testing.assert_allclose(nat.predict(state, u)[0], ref.predict(state, u)[0],
                               rtol=1e-12)


def test_pickled_predictor_keeps_its_kernels(base, monkeypatch):
    data = pickle.dumps(base)
    twin = pickle.loads(data)
    assert twin.kernels == "native"
    with monkeypatch.context() as m:     # unpickled where the C cannot be built: numpy
        m.setattr(fuzzy_native, "load", lambda: None)
        assert pickle.loads(data).kernels == "numpy"
    state = np.array([1.0, 2.0, 0.1, 1.5, 0.2])
    u = np.array([[3.0, 2.0]] * 4)
    np.testing.assert_array_equal(twin.predict(state, u)[0], base.predict(state, u)[0])


def test_systems_the_c_code_does_not_serve_stay_on_numpy(base):
    lib = fuzzy_native.load()
    p = fuzzy_native.NativePair(lib, 1.0, 1.0, 1.0)
    two_inputs = GaussianFuzzySystem(np.zeros(4), np.zeros((4, 2)), np.ones((4, 2)))
    assert not p.bind(two_inputs, two_inputs)
    many = fuzzy_native.max_rules() + 1
    big = GaussianFuzzySystem(np.zeros(many), np.zeros((many, 3)), np.ones((many, 3)))
    assert not p.bind(big, big)
    s1, s2 = copy.deepcopy(base.systems)
    s1.xbar_bounds = (np.full(s1.xbar.shape, -1.0), np.full(s1.xbar.shape, 1.0))
    assert not p.bind(s1, s2)
    with pytest.raises(RuntimeError, match="bind"):
        p.predict(np.zeros(5), np.zeros((1, 2)), 0.1)
    nat = copy.deepcopy(base)
    nat.systems[0].xbar_bounds = s1.xbar_bounds
    assert nat._served() is None
    assert np.all(np.isfinite(nat.predict(np.zeros(5), np.ones((2, 2)))[0]))


def test_kernels_option_is_checked(monkeypatch):
    with pytest.raises(ValueError, match="kernels must be"):
        FuzzyPredictor(MODEL, n_samples=200, kernels="fortran")
    monkeypatch.setattr(fuzzy_native, "load", lambda: None)
    monkeypatch.setitem(fuzzy_native._STATE, "reason", "NoCompiler: no C compiler found")
    with pytest.raises(ValueError, match="no C compiler"):
        FuzzyPredictor(MODEL, n_samples=200, kernels="native")
    assert FuzzyPredictor(MODEL, n_samples=200).kernels == "numpy"


def test_case1_closed_loop_equal_on_both_kernels():
    """Case 1 over 20 s: the C kernels and numpy give the same run to well below a
    micrometre, and both track the circle."""
    from wmr_benchmarks.common import scenario_path
    from wmr_cosim import Simulation, load_scenario

    runs = {}
    for kernels in ("native", "numpy"):
        sc = load_scenario(scenario_path("paper_case1"),
                           ["simulation.stop_time=20.0",
                            f'components.controller.parameters.fuzzy.kernels="{kernels}"'])
        sim = Simulation(sc, plots=False)
        res = sim.run(progress=False)
        assert res.ok, res.error
        ctrl = sim.system.components["controller"]
        assert ctrl.predictor.kernels == kernels
        runs[kernels] = (res["plant.x"], res["plant.y"], res.metrics["mse_position"])
    (xa, ya, ma), (xb, yb, mb) = runs["native"], runs["numpy"]
    assert np.max(np.abs(xa - xb)) < 1e-6 and np.max(np.abs(ya - yb)) < 1e-6
    assert ma < 1e-12 and mb < 1e-12
