"""Model-exchange FMUs in the master, against FMPy's own model-exchange simulation with
CVODE at the same tolerances (run in a child process) and against analytic solutions.

Bounds: both masters integrate with CVODE at rtol = 1e-8 but stop at different points
(ours at every communication point, FMPy's at output points), so they agree to the
integrators' tolerance, not to round-off: 1e-6 relative to each signal's range.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_runner import run_cli
from fmpy_reference import simulate
from scenario_builder import write_scenario
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main

RTOL = 1e-8


def scenario(tmp_path, text: str, name: str = "s") -> str:
    """The scenario ``text``; its co-simulation FMUs run in this process, as the
    model-exchange ones do by default."""
    return str(write_scenario(tmp_path, text, name=name, isolation="none"))


def close(ours, ref, what):
    scale = max(1.0, float(np.max(np.abs(ref)) - np.min(ref)))
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-6 * scale, err_msg=what)


@pytest.mark.parametrize("name", ["BouncingBall2", "BouncingBall3"])
def test_bouncing_ball_events_at_the_same_times(tmp_path, test_fmu, name):
    """State events: the impacts happen where FMPy finds them and where the analytic
    impact times say (first at sqrt(2 h0 / g), then a geometric series)."""
    f = test_fmu(name)
    text = f'''[simulation]
stop_time = 2.0
base_step = 0.01
[components.b]
fmu = "{f}"
step = 0.01
rtol = {RTOL}
'''
    r = run_cli(scenario(tmp_path, text), tmp_path / "out")
    sig = r.signals
    assert r.code == 0
    ref = simulate(f, stop_time=2.0, output_interval=0.01, relative_tolerance=RTOL,
                   fmi_type="ModelExchange", record_events=False)
    close(sig["b.h"], ref["h"], "h")
    close(sig["b.v"], ref["v"], "v")
    g, e, h0 = 9.81, 0.7, 1.0
    t1 = np.sqrt(2 * h0 / g)
    impacts = [t1, t1 + 2 * e * g * t1 / g]
    for ti in impacts:  # velocity changes sign within one step of each impact
        k = int(np.floor(ti / 0.01))
        assert sig["b.v"][k] < 0 < sig["b.v"][k + 1], ti


def test_stiff_system_against_its_closed_form(tmp_path, test_fmu):
    f = test_fmu("Stiff2")
    k = 1e4
    text = f'''[simulation]
stop_time = 2.0
base_step = 0.01
[components.s]
fmu = "{f}"
step = 0.01
rtol = {RTOL}
atol = 1e-12
parameters = {{ k = {k} }}
'''
    r = run_cli(scenario(tmp_path, text), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    x2 = np.exp(-k * t)
    x1 = (k * np.exp(-t) - np.exp(-k * t)) / (k - 1)
    np.testing.assert_allclose(sig["s.x1"], x1, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(sig["s.x2"], x2, rtol=0, atol=1e-9)
    ref = simulate(f, stop_time=2.0, output_interval=0.01, relative_tolerance=RTOL,
                   fmi_type="ModelExchange", start_values={"k": k},
                   record_events=False)
    close(sig["s.x1"], ref["x1"], "x1")


def test_time_events_give_a_triangle_wave(tmp_path, test_fmu):
    f = test_fmu("TimeEvents2")
    text = f'''[simulation]
stop_time = 2.0
base_step = 0.05
[components.e]
fmu = "{f}"
step = 0.05
rtol = {RTOL}
'''
    r = run_cli(scenario(tmp_path, text), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    period = 0.25
    phase = np.mod(t, 2 * period)
    tri = np.where(phase <= period, phase, 2 * period - phase)
    np.testing.assert_allclose(sig["e.x"], tri, rtol=0, atol=1e-9)
    ref = simulate(f, stop_time=2.0, output_interval=0.05, relative_tolerance=RTOL,
                   fmi_type="ModelExchange", record_events=False)
    close(sig["e.x"], ref["x"], "x")


def test_two_connected_me_fmus_integrated_together(tmp_path, test_fmu):
    """Two model-exchange Integrator2 wired into x1' = x2, x2' = -x1 (FMPy alone runs
    one FMU): integrated by one solver with the outputs feeding the inputs continuously,
    they give the exact solution x1 = sin t, x2 = cos t to the tolerance."""
    f = test_fmu("Integrator2")
    text = f'''connections = [["a.y", "b.u"], ["b.y", "a.u"]]
[simulation]
stop_time = 6.0
base_step = 0.1
[components.a]
fmu = "{f}"
interface = "model-exchange"
step = 0.1
rtol = 1e-10
atol = 1e-12
parameters = {{ gain = 1.0, x0 = 0.0 }}
[components.b]
fmu = "{f}"
interface = "model-exchange"
step = 0.1
rtol = 1e-10
atol = 1e-12
parameters = {{ gain = -1.0, x0 = 1.0 }}
'''
    r = run_cli(scenario(tmp_path, text), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    np.testing.assert_allclose(sig["a.y"], np.sin(t), rtol=0, atol=1e-7)
    np.testing.assert_allclose(sig["b.y"], np.cos(t), rtol=0, atol=1e-7)
    # The same FMUs as co-simulation (inputs held over each step) are explicit or
    # symplectic Euler, visibly off: the continuous coupling is what gives the above.
    cs = text.replace('interface = "model-exchange"', 'interface = "co-simulation"')
    r = run_cli(scenario(tmp_path, cs, "cs"), tmp_path / "out2")
    t2, sig2 = r.time, r.signals
    assert r.code == 0 and np.max(np.abs(sig2["a.y"] - np.sin(t2))) > 1e-3


def test_me_fmu_with_cs_fmu_and_python_component(tmp_path, test_fmu):
    """A model-exchange Integrator2 driven by a co-simulation Feedthrough2, itself
    driven by a Python source: the ME input is held over each step, so y = x0 + u t."""
    fi, ff = test_fmu("Integrator2"), test_fmu("Feedthrough2")
    text = f'''connections = [["src.u", "ft.u"], ["ft.y_direct", "me.u"]]
[simulation]
stop_time = 1.0
base_step = 0.1
[components.src]
type = "components.sources:Schedule"
step = 0.1
parameters = {{ times = [0.0], u = [1.5] }}
[components.ft]
fmu = "{ff}"
step = 0.1
parameters = {{ k = 2.0 }}
[components.me]
fmu = "{fi}"
interface = "model-exchange"
step = 0.1
rtol = 1e-10
parameters = {{ gain = 1.0, x0 = 0.5 }}
'''
    r = run_cli(scenario(tmp_path, text), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    np.testing.assert_allclose(sig["me.y"], 0.5 + 3.0 * t, rtol=0, atol=1e-8)


@pytest.mark.parametrize("fixture", ["wmr_fmu", "wmr3_fmu"])
def test_wmr_as_model_exchange_equals_its_cs_interface(tmp_path, request, fixture):
    fmu = request.getfixturevalue(fixture)
    text = f'''connections = [["d.u_r", "p.u_r"], ["d.u_l", "p.u_l"]]
[simulation]
stop_time = 5.0
base_step = 0.02
[components.d]
type = "components.sources:Schedule"
step = 0.02
parameters = {{ times = [0.0, 2.0], u_r = [6.0, -3.0], u_l = [4.0, 5.0] }}
[components.p]
fmu = "{fmu}"
step = 0.02
interface = "INTERFACE"
rtol = 1e-9
parameters = {{ F_v_lin = 5.0, F_c_lin = 4.0, eps_sgn = 0.01, h_max = 1e-4 }}
'''
    outs = {}
    for itf in ("co-simulation", "model-exchange"):
        sim = Simulation.from_file(scenario(tmp_path, text.replace("INTERFACE", itf), itf))
        outs[itf] = sim.run(progress=False)
        assert outs[itf].ok, outs[itf].error
    # FMI 3.0 co-simulation cannot give a new direct-feedthrough output before its next
    # step (Step Mode), so its motor current at the voltage step lags one row there.
    direct = ("i_r",) if fixture == "wmr_fmu" else ()
    for var in ("x", "y", "theta", "v", "omega", *direct):
        close(outs["model-exchange"][f"p.{var}"], outs["co-simulation"][f"p.{var}"], var)


def test_me_refuses_isolation_and_retries(tmp_path, test_fmu, capsys):
    f = test_fmu("BouncingBall2")
    base = f'[simulation]\nstop_time = 0.1\nbase_step = 0.01\n[components.b]\nfmu = "{f}"\n' \
           'step = 0.01\n'
    assert main(["run", scenario(tmp_path, base + 'isolation = "process"\n'),
                 "--out", str(tmp_path / "o")]) == 2
    assert "isolation" in capsys.readouterr().err
    assert main(["run", scenario(tmp_path, base + "retries = 2\n", "r"),
                 "--out", str(tmp_path / "o")]) == 2
    assert "retries" in capsys.readouterr().err


def test_stop_request_in_model_exchange(tmp_path, test_fmu):
    """The bouncing ball's metrics.json records the run; a clean end (no stop request)."""
    f = test_fmu("BouncingBall2")
    out = tmp_path / "out"
    r = run_cli(scenario(tmp_path, f'[simulation]\nstop_time = 3.0\nbase_step = 0.01\n'
                         f'[components.b]\nfmu = "{f}"\nstep = 0.01\n'), out)
    m = json.loads((out / "metrics.json").read_text())
    assert r.code == 0 and m["completed"] and m["stop_request"] is None


OSC = '''connections = [["a.y", "b.u"], ["b.y", "a.u"]]
[simulation]
stop_time = 6.0
base_step = 0.2
algorithm = "jacobi"
{control}
[components.a]
fmu = "{f}"
interface = "co-simulation"
isolation = "none"
step = 0.2
parameters = {{ gain = 1.0, x0 = 0.0 }}
[components.b]
fmu = "{f}"
interface = "co-simulation"
isolation = "none"
step = 0.2
parameters = {{ gain = -1.0, x0 = 1.0 }}
'''


def test_step_control_redoes_steps_whose_coupling_error_is_too_large(tmp_path, test_fmu):
    """Two co-simulation integrators coupled into an oscillator: with held inputs over
    0.2 s the exchange error grows (explicit Euler); step control redoes such steps from
    the saved FMU states in halves, the rows stay on the 0.2 s grid."""
    f = test_fmu("Integrator2")
    res = {}
    for key, control in (("fixed", ""), ("controlled", "step_control = { rtol = 1e-3, "
                                                       "atol = 1e-6, max_depth = 6 }"),
                         ("loose", "step_control = { rtol = 100.0, atol = 1.0 }")):
        p = scenario(tmp_path, OSC.format(f=f, control=control), key)
        res[key] = Simulation.from_file(p).run(progress=False)
        assert res[key].ok
    err = {k: float(np.max(np.abs(r["a.y"] - np.sin(r.time)))) for k, r in res.items()}
    assert res["controlled"].metrics["rejected_steps"] > 0
    assert err["controlled"] < err["fixed"] / 5, err
    np.testing.assert_allclose(np.diff(res["controlled"].time), 0.2, atol=1e-12)
    # A tolerance that nothing exceeds changes nothing.
    assert res["loose"].metrics["rejected_steps"] == 0
    np.testing.assert_array_equal(res["loose"]["a.y"], res["fixed"]["a.y"])


@pytest.mark.slow
def test_paper_case1_with_the_plant_as_model_exchange():
    """Case 1 with the plant integrated by the master's CVODE instead of the FMU's RK4.
    The adaptive model learns the plant's one-step map to round-off, so the tracking
    error is the plant integrator's error seen as noise: at the default rtol (1e-6) the
    MSE is ~1e-8 m^2; at rtol = 1e-13 it is the CS run's, within 2x."""
    from wmr_cosim.scenario.schema import find_scenario

    case1 = find_scenario("paper_case1")
    cs = Simulation.from_file(case1).run(progress=False)
    me = Simulation.from_file(case1, overrides=[
        'components.plant.interface="model-exchange"', "components.plant.rtol=1e-13",
    ]).run(progress=False)
    assert cs.ok and me.ok
    ratio = me.metrics["mse_position"] / cs.metrics["mse_position"]
    assert 0.5 <= ratio <= 2.0, (me.metrics["mse_position"], cs.metrics["mse_position"])
