"""QP back ends: qpsolvers, the persistent in-place Clarabel, and the NMPC's linearised QP."""

import numpy as np
import pytest
import scipy.optimize as so
from wmr_components.nmpc import NMPCController
from wmr_components.qp import PERSISTENT, PersistentClarabel, QPSolver, available_solvers, solve_qp


def _random_qp(rng, n, scale=5.0):
    A = rng.normal(size=(n, n))
    P = A @ A.T + 0.1 * np.eye(n)
    q = rng.normal(size=n) * scale
    return P, q, -np.ones(n), np.ones(n)


def _scipy_box(P, q, lb, ub, x0=None):
    res = so.minimize(lambda z: 0.5 * z @ P @ z + q @ z, np.zeros(len(q)) if x0 is None else x0,
                      jac=lambda z: P @ z + q, bounds=list(zip(lb, ub, strict=True)),
                      method="L-BFGS-B",
                      options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 10000})
    return res.x


def test_qpsolvers_clarabel_matches_scipy():
    rng = np.random.default_rng(1)
    for n in (2, 4, 6):
        P, q, lb, ub = _random_qp(rng, n)
        res = solve_qp(P, q, lb, ub, solver="clarabel")
        assert res.success and res.status == "Solved"
        assert np.all(res.x >= lb - 1e-9) and np.all(res.x <= ub + 1e-9)
        np.testing.assert_allclose(res.x, _scipy_box(P, q, lb, ub), atol=1e-6)


def test_persistent_matches_qpsolvers_over_updates():
    rng = np.random.default_rng(2)
    n = 4
    solver = QPSolver(n, PERSISTENT)
    # A first problem with structural zeros in P: the pattern must still admit dense P later.
    P0 = np.diag([1.0, 2.0, 3.0, 4.0])
    r0 = solver.solve(P0, 0.5 * np.ones(n), -np.ones(n), np.ones(n))
    np.testing.assert_allclose(r0.x, -0.5 / np.diag(P0), atol=1e-7)
    for _ in range(20):
        P, q, lb, ub = _random_qp(rng, n)
        lb = lb * rng.uniform(0.2, 3.0)
        ub = ub * rng.uniform(0.2, 3.0)
        a = solver.solve(P, q, lb, ub)
        b = solve_qp(P, q, lb, ub, solver="clarabel")
        assert a.success and b.success
        np.testing.assert_allclose(a.x, b.x, atol=1e-7)
    # In place: still the same Clarabel object.
    assert solver._persistent._solver is not None


def test_persistent_with_general_inequalities():
    rng = np.random.default_rng(3)
    n = 3
    G = rng.normal(size=(2, n))
    h = np.array([0.1, -0.2])
    pc = PersistentClarabel(n, m=2)
    for k in range(5):
        P, q, lb, ub = _random_qp(rng, n)
        Gk = G * (1.0 + 0.1 * k)
        a = pc.solve(P, q, lb, ub, Gk, h)
        b = solve_qp(P, q, lb, ub, Gk, h)
        assert a.success and b.success
        np.testing.assert_allclose(a.x, b.x, atol=1e-7)
        assert np.all(Gk @ a.x <= h + 1e-7)
    with pytest.raises(ValueError, match="pattern"):
        Gbad = G.copy()
        Gbad[0, 0] = 0.0
        pc2 = PersistentClarabel(n, m=2)
        pc2.solve(np.eye(n), np.ones(n), -np.ones(n), np.ones(n), Gbad, h)
        pc2.solve(np.eye(n), np.ones(n), -np.ones(n), np.ones(n), G, h)


@pytest.mark.parametrize("name", ["osqp", "daqp"])
def test_other_qpsolvers_backends(name):
    if name not in available_solvers():
        pytest.skip(f"{name} not installed")
    rng = np.random.default_rng(4)
    P, q, lb, ub = _random_qp(rng, 4)
    opts = {"eps_abs": 1e-10, "eps_rel": 1e-10} if name == "osqp" else {}
    res = QPSolver(4, name, options=opts).solve(P, q, lb, ub)
    assert res.success
    np.testing.assert_allclose(res.x, solve_qp(P, q, lb, ub).x, atol=1e-5)


def test_failures_are_reported_not_raised():
    rng = np.random.default_rng(5)
    P, q, lb, ub = _random_qp(rng, 4)
    for solver in ("clarabel", PERSISTENT):
        res = QPSolver(4, solver, options={"max_iter": 1}).solve(P, q, lb, ub)
        assert not res.success
        assert res.status == "MaxIterations"
    infeasible = solve_qp(np.eye(2), np.zeros(2), lb=[1.0, 0.0], ub=[0.0, 1.0])
    assert not infeasible.success


def test_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="unknown or unavailable QP solver 'gurobi-free'"):
        QPSolver(2, "gurobi-free")
    with pytest.raises(ValueError, match="unknown Clarabel setting"):
        QPSolver(2, PERSISTENT, options={"max_iterz": 3})


def test_nmpc_linearised_qp_matches_scipy():
    """One Gauss-Newton QP of the NMPC, solved by Clarabel via qpsolvers and by scipy on
    the linearised cost written out independently of P and q."""
    ctrl = NMPCController(predictor="oracle", Np=5, Nc=2)
    state = np.array([19.0, 24.0, np.pi / 2, 0.3, -0.1])
    z0 = np.array([3.0, 3.0, 4.0, 2.0])
    lin = ctrl.linearise(state, 0.0, z0)
    G, e0, qw, rw, uref = lin["G"], lin["e0"], lin["qw"], lin["rw"], lin["uref"]

    def cost(z):
        e = e0 + G @ (z - z0)
        return qw @ (e * e) + rw @ ((z - uref) ** 2)

    def grad(z):
        e = e0 + G @ (z - z0)
        return 2 * G.T @ (qw * e) + 2 * rw * (z - uref)

    ref = so.minimize(cost, z0, jac=grad, bounds=list(zip(lin["lb"], lin["ub"], strict=True)),
                      method="L-BFGS-B", options={"ftol": 1e-16, "gtol": 1e-13,
                                                  "maxiter": 100000}).x
    res = solve_qp(lin["P"], lin["q"], lin["lb"], lin["ub"], solver="clarabel")
    assert res.success
    np.testing.assert_allclose(res.x, ref, atol=1e-6)
    # The starting cost matches the nonlinear one at z0 (linearisation is about z0).
    assert cost(z0) == pytest.approx(lin["cost"])
    # Some bound is active, so the comparison covers the constrained case.
    assert np.any(np.isclose(res.x, lin["ub"], atol=1e-6) | np.isclose(res.x, lin["lb"], atol=1e-6))
    pres = QPSolver(4, PERSISTENT).solve(lin["P"], lin["q"], lin["lb"], lin["ub"])
    np.testing.assert_allclose(pres.x, res.x, atol=1e-7)


def test_checked_fast_path_agrees_then_serves(monkeypatch):
    """With "clarabel" the persistent instance is checked against qpsolvers first."""
    from wmr_components.qp import QPSolver

    rng = np.random.default_rng(3)
    s = QPSolver(4, "clarabel", verify_first=3, verify_every=10)
    calls = {"qpsolvers": 0}
    import wmr_components.qp as qpmod

    real = qpmod.solve_qp

    def counting(*a, **k):
        calls["qpsolvers"] += 1
        return real(*a, **k)

    monkeypatch.setattr(qpmod, "solve_qp", counting)
    for _ in range(20):
        A = rng.normal(size=(4, 4))
        P = A @ A.T + 0.1 * np.eye(4)
        res = s.solve(P, rng.normal(size=4), -np.ones(4), np.ones(4))
        assert res.success and np.all(np.abs(res.x) <= 1 + 1e-9)
    assert s.n_checks == 5 and calls["qpsolvers"] == 5  # solves 1-3, 10 and 20
    assert s.max_disagreement < 1e-6 and not s.events


def test_checked_fast_path_switches_off_on_disagreement():
    from wmr_components.qp import QPSolver

    s = QPSolver(2, "clarabel", verify_first=2)
    P, q = np.diag([2.0, 4.0]), np.array([-1.0, 1.0])
    real = s._persistent.solve

    def wrong(*a, **k):
        r = real(*a, **k)
        r.x = r.x + 1e-3
        return r

    s._persistent.solve = wrong
    res = s.solve(P, q, -np.ones(2), np.ones(2))
    np.testing.assert_allclose(res.x, [0.5, -0.25], atol=1e-7)  # the qpsolvers answer
    assert s._persistent is None and s.events[0]["kind"] == "qp_fast_path_off"
    res = s.solve(P, q, -np.ones(2), np.ones(2))
    np.testing.assert_allclose(res.x, [0.5, -0.25], atol=1e-7)


def test_persistent_bounds_resent_only_when_they_change():
    """The persistent solver skips sending b when the bounds equal the last call's: the
    same bounds again, new values, values changed in place in the same arrays, other
    arrays and back must all give qpsolvers' solutions."""
    rng = np.random.default_rng(5)
    n = 3
    pc = PersistentClarabel(n)
    lb, ub = -np.ones(n), np.ones(n)
    for k in range(24):
        P, q, _, _ = _random_qp(rng, n)
        if k % 6 == 2:
            lb, ub = lb * 0.5, ub * 2.0            # new arrays, new values
        elif k % 6 == 4:
            lb[1] = -0.1                          # the same array, changed in place
            ub[0] = 0.2
        bounds = (-50.0 * np.ones(n), 50.0 * np.ones(n)) if k % 6 == 5 else (lb, ub)
        a = pc.solve(P, q, *bounds)
        b = solve_qp(P, q, *bounds, solver="clarabel")
        assert a.success and b.success
        np.testing.assert_allclose(a.x, b.x, atol=1e-7)
    assert pc._solver is not None
