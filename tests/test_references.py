"""Reference trajectories, feed-forward voltages and the sampled source components."""

import math
import struct

import numpy as np
import pytest
from wmr_components.disturbances import StepDisturbance
from wmr_components.references import (
    Circle,
    FigureEight,
    Line,
    ReferenceComponent,
    Trajectory,
    feedforward_float,
    feedforward_voltages,
    make_trajectory,
)
from wmr_components.robot_model import RobotParameters, derivatives, integrate


def test_paper_circle_values():
    c = make_trajectory({"kind": "circle"})
    t = np.array([0.0, 5.0, 100.0])
    r = c.at(t)
    np.testing.assert_allclose(r["x"], 10 + 7.5 * np.cos(0.2 * t))
    np.testing.assert_allclose(r["y"], 25 + 7.5 * np.sin(0.2 * t))
    np.testing.assert_allclose(r["v"], 1.5)
    np.testing.assert_allclose(r["omega"], 0.2)
    # Continuous heading: 0.2 t + pi/2 without wrapping (20 + pi/2 at t = 100 s).
    np.testing.assert_allclose(r["theta"], 0.2 * t + math.pi / 2)
    assert r["x"].shape == t.shape
    scalar = c.at(5.0)
    assert np.ndim(scalar["x"]) == 0 and np.ndim(scalar["v"]) == 0


def test_circle_holds_at_paper_voltages():
    p = RobotParameters()
    u = Circle().voltages(0.0, p)
    np.testing.assert_allclose(u, [3.92, 3.29], atol=5e-3)
    np.testing.assert_allclose(u, [3.9195, 3.2895], atol=1e-4)
    # They are an equilibrium of the velocity dynamics.
    d = derivatives(p, [0.0, 0.0, 0.0, 1.5, 0.2], u)
    np.testing.assert_allclose(d[3:], 0.0, atol=1e-12)


def test_clockwise_circle_heading():
    c = Circle(center=(0, 0), radius=2.0, omega=-0.5)
    t = np.linspace(0, 3, 301)
    r = c.at(t)
    dx, dy = np.gradient(r["x"], t), np.gradient(r["y"], t)
    np.testing.assert_allclose((np.cos(r["theta"]) * r["v"])[1:-1], dx[1:-1], atol=1e-3)
    np.testing.assert_allclose((np.sin(r["theta"]) * r["v"])[1:-1], dy[1:-1], atol=1e-3)
    np.testing.assert_allclose(r["omega"], -0.5)


@pytest.mark.parametrize("traj", [FigureEight(center=(1, 2), amplitude=4.0, omega=0.15),
                                  Circle(), Line(start=(1, -1), heading=0.7, speed=0.8)])
def test_trajectory_is_kinematically_consistent(traj):
    t = np.linspace(0.0, 60.0, 60001)
    r = traj.at(t)
    dt = t[1] - t[0]
    g = lambda a: np.gradient(a, dt)  # noqa: E731
    sl = slice(2, -2)
    np.testing.assert_allclose(g(r["x"])[sl], (r["v"] * np.cos(r["theta"]))[sl], atol=1e-5)
    np.testing.assert_allclose(g(r["y"])[sl], (r["v"] * np.sin(r["theta"]))[sl], atol=1e-5)
    np.testing.assert_allclose(g(r["theta"])[sl], r["omega"][sl], atol=1e-5)
    np.testing.assert_allclose(g(r["v"])[sl], r["dv"][sl], atol=1e-5)
    np.testing.assert_allclose(g(r["omega"])[sl], r["domega"][sl], atol=1e-5)
    # Continuous heading: no jumps between neighbouring samples.
    assert np.max(np.abs(np.diff(r["theta"]))) < 1e-2
    assert np.all(r["v"] > 0)


def test_figure_eight_shape():
    f = FigureEight(center=(0, 0), amplitude=5.0, omega=0.1)
    period = 2 * math.pi / 0.1
    t = np.linspace(0, period, 2001)
    r = f.at(t)
    assert np.isclose(r["x"].max(), 5.0, atol=1e-3) and np.isclose(r["x"].min(), -5.0, atol=1e-3)
    assert np.isclose(r["y"].max(), 2.5, atol=1e-3)
    assert r["theta"].max() <= math.pi / 4 + 1e-9 and r["theta"].min() >= -5 * math.pi / 4 - 1e-9
    # Back to the start after one period, heading included.
    np.testing.assert_allclose([r["x"][-1], r["y"][-1], r["theta"][-1]],
                               [r["x"][0], r["y"][0], r["theta"][0]], atol=1e-9)


def test_dynamic_feedforward_drives_model_along_figure_eight():
    p = RobotParameters(F_v_lin=1.0, F_v_ang=0.5)
    f = FigureEight(amplitude=5.0, omega=0.2)
    r0 = f.at(0.0)
    s = np.array([r0["x"], r0["y"], r0["theta"], r0["v"], r0["omega"]], dtype=float)
    h = 0.005
    for k in range(int(20 / h)):
        # Voltages at the interval midpoint approximate the continuous feed-forward.
        u = f.voltages((k + 0.5) * h, p)
        s = integrate(p, s, u, h, h)
    r = f.at(20.0)
    assert abs(s[3] - r["v"]) < 1e-3 and abs(s[4] - r["omega"]) < 1e-3
    assert math.hypot(s[0] - r["x"], s[1] - r["y"]) < 1e-2
    # Without the acceleration terms the same loop drifts.
    u_static = feedforward_voltages({"v": r0["v"], "omega": r0["omega"]}, p)
    u_dyn = f.voltages(0.0, p)
    assert np.max(np.abs(u_dyn - u_static)) > 1e-2


def test_line():
    line = make_trajectory({"kind": "line", "start": [1, 2], "heading": math.pi / 2, "speed": 2})
    r = line.at(3.0)
    np.testing.assert_allclose([r["x"], r["y"], r["theta"], r["v"], r["omega"]],
                               [1, 8, math.pi / 2, 2, 0], atol=1e-12)


SPECS = [
    {"kind": "circle"},
    {"kind": "circle", "center": [1.0, -2.0], "radius": 3.0, "omega": -0.4, "phase": 0.7},
    {"kind": "figure-eight", "amplitude": 4},
    {"kind": "line", "start": [1, -1], "heading": 0.6, "speed": 1.3},
    {"kind": "Straight"},
]


@pytest.mark.parametrize("spec", SPECS)
def test_spec_round_trip(spec):
    t = make_trajectory(spec)
    again = make_trajectory(t.spec())
    assert again == t and again is not t
    # spec() is the full, canonical table: every key of the kind, floats, no alias.
    assert again.spec() == t.spec() and t.spec()["kind"] == t.kind
    assert all(isinstance(v, float) for k, v in t.spec().items()
               if k not in ("kind", "center", "start"))
    # A fresh dict: changing it leaves the trajectory alone.
    t.spec()["kind"] = "changed"
    assert t.spec()["kind"] == t.kind


def test_equality_is_kind_and_parameters():
    assert Circle() == make_trajectory({"kind": "circle", "center": [10, 25]})
    assert Circle() != Circle(radius=7.0)
    assert Circle() != Circle(phase=2 * math.pi)     # the same points, other parameters
    assert Line() != FigureEight()
    assert Circle() != {"kind": "circle"}            # a spec is not a trajectory
    class Own(Trajectory):           # no spec(): only equal to itself
        pass

    mine = Own()
    assert mine == mine and mine != Own() and mine != Circle() and "Own" in repr(mine)
    # Deliberately unhashable (mutable attributes); the spec's items can serve as a key.
    with pytest.raises(TypeError):
        hash(Circle())
    assert Trajectory.__hash__ is None


@pytest.mark.parametrize("spec, words", [
    ({"kind": "spiral"}, ["unknown kind", "circle"]),
    ({"radius": 2}, ["kind"]),
    ({"kind": "circle", "radius": -1}, ["radius", "> 0"]),
    ({"kind": "circle", "center": [1]}, ["center", "two"]),
    ({"kind": "circle", "omega": 0}, ["omega"]),
    ({"kind": "circle", "speed": 1}, ["unknown key", "speed"]),
    ({"kind": "figure_eight", "omega": -0.1}, ["omega"]),
    ({"kind": "line", "speed": "fast"}, ["speed", "number"]),
    ("circle", ["table"]),
])
def test_bad_specs_are_refused(spec, words):
    with pytest.raises(ValueError) as info:
        make_trajectory(spec)
    for w in words:
        assert w in str(info.value)


def test_reference_component():
    comp = ReferenceComponent(trajectory={"kind": "circle", "center": [10, 25]}, model={})
    assert comp.sampled and comp.inputs == ()
    comp.initialize(0.0, 0.1)
    out = comp.get_outputs()
    assert set(out) == set(comp.outputs)
    assert out["x"] == pytest.approx(17.5) and out["y"] == pytest.approx(25.0)
    assert out["u_r"] == pytest.approx(3.9195, abs=1e-4)
    comp.do_step(5.0, 0.1)
    out = comp.get_outputs()
    assert out["theta"] == pytest.approx(1.0 + math.pi / 2)
    assert out["x"] == pytest.approx(10 + 7.5 * math.cos(1.0))
    with pytest.raises(ValueError, match="robot parameter"):
        ReferenceComponent(trajectory={"kind": "circle"}, model={"mass": 3})


def test_step_disturbance():
    d = StepDisturbance(t_on=5.0, tau_d_v=40.0, tau_d_w=8.0)
    assert d.sampled and d.outputs == ("tau_d_v", "tau_d_w")
    d.initialize(0.0, 0.02)
    assert d.get_outputs() == {"tau_d_v": 0.0, "tau_d_w": 0.0}
    d.do_step(4.98, 0.02)
    assert d.get_outputs()["tau_d_v"] == 0.0
    d.do_step(0.02 * 250, 0.02)
    assert d.get_outputs() == {"tau_d_v": 40.0, "tau_d_w": 8.0}
    with pytest.raises(ValueError, match="t_on"):
        StepDisturbance(t_on="soon")


def _bits(*values: float) -> bytes:
    return struct.pack(f"{len(values)}d", *values)


class _Rates(Trajectory):
    """A trajectory whose rates are given from outside (signed zeros included)."""

    def __init__(self) -> None:
        self.rates = (1.5, 0.2, 0.0, 0.0)

    def at_float(self, t):
        v, w, dv, dw = self.rates
        return {"x": t, "y": 0.0, "theta": 0.0, "v": v, "omega": w, "dv": dv, "domega": dw}


def _direct(comp: ReferenceComponent, t: float) -> tuple:
    """The outputs as the component computed them before the feed-forward was kept."""
    r = comp.trajectory.at_float(float(t))
    return (r["x"], r["y"], r["theta"], r["v"], r["omega"], *feedforward_float(r, comp.model))


@pytest.mark.parametrize("spec", [{"kind": "circle", "center": [10, 25], "omega": -0.3},
                                  {"kind": "figure_eight", "amplitude": 4.0, "omega": 0.15},
                                  {"kind": "line", "heading": 0.7, "speed": 0.8}])
def test_reference_outputs_are_the_direct_computation_bit_for_bit(spec):
    """Keeping the feed-forward between steps changes no bit, also when the rates move
    (figure eight) and when an event changes the model or the trajectory mid-run."""
    comp = ReferenceComponent(trajectory=spec, model={"m_c": 25.2, "K1": 8.64})
    comp.initialize(0.0, 0.02)
    for k in range(300):
        t = 0.02 * k
        if k == 100:
            comp.set_parameters({"model": {"m_c": 30.0}})
        if k == 200:
            comp.set_parameters({"trajectory": {"kind": "circle", "radius": 3.0}})
        comp.do_step(t, 0.02)
        values = comp.get_output_values()
        assert _bits(*values) == _bits(*_direct(comp, t)), t
        assert comp.get_outputs() == dict(zip(comp.outputs, values))


def test_reference_feedforward_tells_signed_zeros_apart(monkeypatch):
    """-0.0 == 0.0, but the feed-forward of one is not taken for the other's: the kept
    voltages are reused only for rates equal to the last bit and the same model."""
    import wmr_components.references as references

    calls = []

    def counted(ref, model=None, tau_v=0.0, tau_w=0.0):
        calls.append((ref["v"], ref["omega"], ref["dv"], ref["domega"]))
        return feedforward_float(ref, model, tau_v, tau_w)

    monkeypatch.setattr(references, "feedforward_float", counted)
    comp = ReferenceComponent(trajectory=_Rates(), model={})
    sequence = [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (-0.0, 0.0, 0.0, 0.0),
                (-0.0, 0.0, 0.0, 0.0), (-0.0, -0.0, 0.0, 0.0), (0.0, -0.0, -0.0, 0.0),
                (0.0, -0.0, -0.0, -0.0), (1.5, 0.2, 0.0, 0.0), (1.5, 0.2, 0.0, 0.0)]
    computed = []
    for k, rates in enumerate(sequence):
        comp.trajectory.rates = rates
        before = len(calls)
        comp.do_step(0.02 * k, 0.02)
        computed.append(len(calls) > before)
        assert _bits(*comp.get_output_values()) == _bits(*_direct(comp, 0.02 * k)), rates
    assert computed == [True, False, True, False, True, True, True, True, False]
    comp.set_parameters({"model": {"m_c": 30.0}})  # a new model: computed again
    comp.do_step(1.0, 0.02)
    assert len(calls) == 7 and _bits(*comp.get_output_values()) == _bits(*_direct(comp, 1.0))

def test_circle_at_float_is_the_formula_bit_for_bit():
    """``w t`` computed once for the angle and the heading gives the bits of the formula
    written out (``w t + phase``, ``w t + heading0``)."""
    for c in (Circle(), Circle(center=(-3.0, 1e3), radius=0.37, omega=-1.7, phase=2.9)):
        for t in np.linspace(0.0, 1e4, 1001).tolist() + [1e-300, 12345.678901]:
            a = c.omega * t + c.phase
            want = (c.cx + c.radius * math.cos(a), c.cy + c.radius * math.sin(a),
                    c.omega * t + c._heading0, c.radius * abs(c.omega), c.omega, 0.0, 0.0)
            r = c.at_float(t)
            assert _bits(*[r[k] for k in ("x", "y", "theta", "v", "omega", "dv",
                                          "domega")]) == _bits(*want), t
