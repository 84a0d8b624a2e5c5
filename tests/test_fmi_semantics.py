"""Hosting other people's FMUs correctly: the FMI semantics of the master, each against
FMPy's own simulation (in a child process) or an analytic result, with the test FMUs of
tests/testfmus.

Every comparison is on every row, t = 0 included, to 1e-12 (the FMUs compute in closed
form, so both masters see the same floats; the tolerance only absorbs the last bits of
time arithmetic).
"""

from __future__ import annotations

import json
import math
import zipfile

import libcosim_reference as libcosim
import numpy as np
import pytest
from cli_runner import run_cli
from fmpy_reference import simulate
from scenario_builder import write_scenario
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main

TOL = 1e-12
SIM = "stop_time = 1.0\nbase_step = 0.1"


def scenario(tmp_path, body: str, name: str = "s", sim: str = SIM,
             isolation: str | None = "none") -> str:
    """The scenario ``body`` with a ``[simulation]`` table of ``sim``; its FMUs run in this
    process unless ``isolation`` says otherwise (``None``: the engine's default, process
    isolation for an FMU file)."""
    return str(write_scenario(tmp_path, body, name=name, sim=sim, isolation=isolation))


# -- 1. the t = 0 row shows the connected inputs --------------------------------------
def test_t0_row_has_the_connected_inputs(tmp_path, wmr_fmu):
    """WMR's motor current with L_a = 0 is direct feedthrough of the voltage: driven at
    6 V from the start, it reads 6 A at t = 0 (at rest the back-EMF is 0), as in FMPy."""
    body = f'''connections = [["drive.u_r", "plant.u_r"], ["drive.u_l", "plant.u_l"]]
[components.drive]
type = "components.sources:Schedule"
step = 0.1
parameters = {{ times = [0.0], u_r = [6.0], u_l = [-3.0] }}
[components.plant]
fmu = "{wmr_fmu}"
step = 0.1
'''
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    sig = r.signals
    assert r.code == 0
    assert sig["plant.i_r"][0] == 6.0 and sig["plant.i_l"][0] == -3.0
    ref = simulate(wmr_fmu, stop_time=1.0, output_interval=0.1,
                   start_values={"u_r": 6.0, "u_l": -3.0}, fmi_type="CoSimulation")
    for var in ("x", "v", "omega", "i_r", "i_l", "w_r"):
        np.testing.assert_allclose(sig[f"plant.{var}"], ref[var], rtol=0, atol=TOL, err_msg=var)


def test_feedthrough_between_fmus_at_initialisation(tmp_path, test_fmu):
    """Feedthrough2 fed by another FMU's output: the consumer's direct output at t = 0
    already uses its source's initial value (initialisation exchange)."""
    f = test_fmu("Feedthrough2")
    body = f'''connections = [["a.x", "b.u"]]
[components.a]
fmu = "{f}"
step = 0.1
parameters = {{ x0 = 2.5, u = 1.0 }}
[components.b]
fmu = "{f}"
step = 0.1
parameters = {{ k = 3.0 }}
'''
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    sig = r.signals
    assert r.code == 0
    assert sig["b.y_direct"][0] == 3.0 * 2.5
    np.testing.assert_allclose(sig["b.y_direct"], 3.0 * sig["a.x"], rtol=0, atol=TOL)


# -- 2. stop requests ----------------------------------------------------------------
@pytest.mark.parametrize("name", ["Stop2", "Stop3"])
def test_stop_request_ends_the_run_normally(tmp_path, test_fmu, name):
    f = test_fmu(name)
    body = f'[components.s]\nfmu = "{f}"\nstep = 0.1\nparameters = {{ t_stop = 0.5 }}\n'
    out = tmp_path / "out"
    r = run_cli(scenario(tmp_path, body, sim="stop_time = 2.0\nbase_step = 0.1"),
                             out)
    t, sig = r.time, r.signals
    assert r.code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is True and m["error"] is None
    assert m["stop_request"]["component"] == "s"
    stops = [e for e in m["events"] if e["kind"] == "stop_requested"]
    assert len(stops) == 1 and stops[0]["component"] == "s"
    assert not any(e["kind"] == "fmu_step_retried" for e in m["events"])
    ref = simulate(f, stop_time=2.0, output_interval=0.1, fmi_type="CoSimulation")
    np.testing.assert_allclose(t, ref["time"], rtol=0, atol=TOL)
    np.testing.assert_allclose(sig["s.y"], ref["y"], rtol=0, atol=TOL)
    np.testing.assert_array_equal(sig["s.counter"], ref["counter"])
    assert sig["s.y"][-1] == pytest.approx(0.5)


def test_stop_request_is_not_retried(tmp_path, test_fmu):
    f = test_fmu("Stop2")
    body = (f'[components.s]\nfmu = "{f}"\nstep = 0.1\nretries = 3\n'
            'parameters = { t_stop = 0.35 }\n')
    out = tmp_path / "out"
    r = run_cli(scenario(tmp_path, body), out)
    t, sig = r.time, r.signals
    assert r.code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert [e["kind"] for e in m["events"]].count("fmu_step_retried") == 0
    assert t[-1] == pytest.approx(0.35) and sig["s.y"][-1] == pytest.approx(0.35)


# -- 3. every type -------------------------------------------------------------------
def test_every_fmi2_type_recorded_and_equal_to_fmpy(tmp_path, test_fmu):
    f = test_fmu("Types2")
    params = {"u_real": 1.25, "u_int": -7, "u_bool": True, "u_enum": 3, "gain": 4.0}
    body = f'''[components.t]
fmu = "{f}"
step = 0.1
parameters = {{ u_real = 1.25, u_int = -7, u_bool = true, u_enum = 3, u_str = "ab", gain = 4.0 }}
record = ["y_real", "y_int", "y_bool", "y_str", "y_enum", "counter", "toggle", "label"]
'''
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    ref = simulate(f, stop_time=1.0, output_interval=0.1, start_values=params,
                   fmi_type="CoSimulation")
    for var in ("y_real", "y_int", "y_bool", "y_enum", "counter", "toggle"):
        np.testing.assert_allclose(sig[f"t.{var}"].astype(float), np.asarray(ref[var], float),
                                   rtol=0, atol=TOL, err_msg=var)
    assert list(sig["t.y_str"]) == ["pre:ab"] * len(t)
    assert list(sig["t.label"]) == [f"step {k}" for k in range(len(t))]


def test_integer_and_boolean_connections_and_python_kinds(tmp_path, test_fmu):
    """Integer, boolean and string outputs feed inputs of the same kinds across FMUs;
    an integer output may feed a real input."""
    f = test_fmu("Types2")
    body = f'''connections = [["a.y_int", "b.u_int"], ["a.y_bool", "b.u_bool"],
               ["a.y_str", "b.u_str"], ["a.counter", "b.u_real"]]
[components.a]
fmu = "{f}"
step = 0.1
parameters = {{ u_int = 5, u_bool = false, u_str = "x" }}
[components.b]
fmu = "{f}"
step = 0.1
parameters = {{ prefix = "b:" }}
'''
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    assert (sig["b.y_int"] == sig["a.y_int"] + 10).all()          # int_offset 10
    assert (sig["b.y_bool"] == 1 - sig["a.y_bool"]).all()
    assert list(sig["b.y_str"]) == ["b:pre:x"] * len(t)
    np.testing.assert_allclose(sig["b.y_real"], 2.0 * sig["a.counter"] + 0.5, rtol=0, atol=TOL)


@pytest.mark.parametrize("ends, words", [
    (("a.y_bool", "b.u_real"), ["a.y_bool (Boolean)", "b.u_real (Real)", "boolean"]),
    (("a.y_real", "b.u_int"), ["a.y_real (Real)", "b.u_int (Integer)"]),
    (("a.y_str", "b.u_bool"), ["a.y_str (String)", "b.u_bool (Boolean)"]),
])
def test_incompatible_connections_are_refused(tmp_path, test_fmu, capsys, ends, words):
    f = test_fmu("Types2")
    body = (f'connections = [["{ends[0]}", "{ends[1]}"]]\n[components.a]\nfmu = "{f}"\n'
            f'step = 0.1\n[components.b]\nfmu = "{f}"\nstep = 0.1\n')
    assert main(["run", scenario(tmp_path, body), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "connections[0]" in err
    for w in words:
        assert w in err, err


def test_every_fmi3_type_round_trips(tmp_path, test_fmu):
    """Types3's outputs of every FMI 3 type, connected to a second instance's inputs,
    arrive unchanged (ranges of the narrow integer types included)."""
    f = test_fmu("Types3")
    pairs = ["f32", "f64", "i8", "u8", "i16", "u16", "i32", "u32", "i64", "u64", "bool",
             "str", "enum"]
    starts = {"u_f32": 1.5, "u_f64": -2.25, "u_i8": -128, "u_u8": 255, "u_i16": -32768,
              "u_u16": 65535, "u_i32": -2**31, "u_u32": 2**32 - 1, "u_i64": -2**63,
              "u_u64": 2**64 - 1, "u_bool": True, "u_str": "héllo", "u_enum": 2}
    params = ", ".join(f"{k} = {json.dumps(v)}" for k, v in starts.items())
    conns = ", ".join(f'["a.y_{p}", "b.u_{p}"]' for p in pairs)
    body = (f"connections = [{conns}]\n[components.a]\nfmu = \"{f}\"\nstep = 0.1\n"
            f"parameters = {{ {params} }}\n[components.b]\nfmu = \"{f}\"\nstep = 0.1\n")
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    assert r.code == 0
    sim = Simulation.from_file(scenario(tmp_path, body, name="api"))
    res = sim.run(progress=False)
    for p in pairs:
        a, b = list(res[f"a.y_{p}"]), list(res[f"b.y_{p}"])
        assert b == ([not v for v in a] if p == "bool" else a), p  # y_bool = not u_bool
    for p, v in starts.items():
        expected = (not v) if p == "u_bool" else v
        assert res[f"a.y_{p[2:]}"][0] == expected, p
    assert int(res["a.y_u64"][0]) == 2**64 - 1 and int(res["b.y_i64"][-1]) == -2**63


# -- 4. FMI 3 arrays -----------------------------------------------------------------
def test_arrays_recorded_by_element_connected_whole_and_by_element(tmp_path, test_fmu):
    f = test_fmu("Arrays3")
    body = f'''connections = [["a.y", "b.u"], ["a.M[2,3]", "c.u[1]"]]
[components.a]
fmu = "{f}"
step = 0.1
parameters = {{ u = [1.0, 2.0, 3.0], gains = [1.0, -2.0, 0.5] }}
[components.b]
fmu = "{f}"
step = 0.1
[components.c]
fmu = "{f}"
step = 0.1
parameters = {{ n = 4 }}
'''
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    header = (tmp_path / "out" / "signals.csv").read_text().splitlines()[0]
    assert '"a.M[1,1]"' in header and "a.y[3]" in header and "c.y[4]" in header
    for i in (1, 2):
        for j in (1, 2, 3):
            np.testing.assert_allclose(sig[f"a.M[{i},{j}]"], 10 * i + j + t, rtol=0, atol=TOL)
    for k, g in enumerate([1.0, -2.0, 0.5], start=1):
        np.testing.assert_allclose(sig[f"a.g_out[{k}]"], g * t, rtol=0, atol=TOL)
        np.testing.assert_allclose(sig[f"b.y[{k}]"], 2 * sig[f"a.y[{k}]"], rtol=0, atol=TOL)
    # FMI 3.0 Step Mode gives no new outputs for new inputs before the next doStep: c's
    # direct output follows a's value one step later, after the exchange at t = 0.
    np.testing.assert_allclose(sig["c.y[1]"][0], 2 * sig["a.M[2,3]"][0], rtol=0, atol=TOL)
    np.testing.assert_allclose(sig["c.y[1]"][1:], 2 * sig["a.M[2,3]"][:-1], rtol=0, atol=TOL)
    # Structural n = 4 (configuration mode): four elements; those no connection writes keep
    # the FMU's own start values (element i starts at i), read from the FMU.
    for k in (2, 3, 4):
        assert (sig[f"c.y[{k}]"] == 2.0 * k).all(), k


def test_array_shape_mismatch_and_bad_array_parameter(tmp_path, test_fmu, capsys):
    f = test_fmu("Arrays3")
    body = (f'connections = [["a.M", "b.u"]]\n[components.a]\nfmu = "{f}"\nstep = 0.1\n'
            f'[components.b]\nfmu = "{f}"\nstep = 0.1\n')
    assert main(["run", scenario(tmp_path, body), "--out", str(tmp_path / "o")]) == 2
    assert "different shapes" in capsys.readouterr().err
    body = f'[components.a]\nfmu = "{f}"\nstep = 0.1\nparameters = {{ gains = [1.0, 2.0] }}\n'
    assert main(["run", scenario(tmp_path, body, "p"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "components.a.parameters.gains" in err and "list of 3 values" in err


# -- 5. instantiation failures --------------------------------------------------------
@pytest.mark.parametrize("isolation", ["none", "process"])
def test_null_instance_is_bad_input_with_the_fmus_log(tmp_path, test_fmu, capsys, isolation):
    """The FMU's own log reaches the message, from this process or the FMU's own."""
    f = test_fmu("NullInstance2")
    body = f'[components.n]\nfmu = "{f}"\nstep = 0.1\n'
    path = scenario(tmp_path, body, isolation=isolation)
    assert main(["run", path, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "NullInstance2.fmu" in err and "refuses to instantiate" in err


# -- 6. the FMU's own metadata -------------------------------------------------------
def test_default_experiment_and_stop_time_reach_the_fmu(tmp_path, test_fmu):
    f = test_fmu("Experiment2")
    body = f'[components.e]\nfmu = "{f}"\n'
    r = run_cli(scenario(tmp_path, body, sim=""), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    assert t[0] == 1.0 and t[-1] == 3.0 and np.allclose(np.diff(t), 0.25)
    assert (sig["e.start_seen"] == 1.0).all() and (sig["e.stop_seen"] == 3.0).all()


def test_fixed_step_fmu_refuses_sub_step_retries(tmp_path, test_fmu, capsys):
    f = test_fmu("FixedStep2")
    body = f'[components.f]\nfmu = "{f}"\nstep = 0.1\nretries = 2\n'
    assert main(["run", scenario(tmp_path, body), "--out", str(tmp_path / "o")]) == 2
    assert "canHandleVariableCommunicationStepSize" in capsys.readouterr().err


def test_once_per_process_fmu_in_one_process_refuses_a_second_instance(tmp_path, test_fmu,
                                                                         capsys):
    f = test_fmu("Once2")
    body = (f'[components.a]\nfmu = "{f}"\nstep = 0.1\nisolation = "none"\n'
            f'[components.b]\nfmu = "{f}"\nstep = 0.1\nisolation = "none"\n')
    assert main(["run", scenario(tmp_path, body), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "canBeInstantiatedOnlyOncePerProcess" in err and "'a'" in err


def test_once_per_process_fmus_each_in_their_own_process_run(tmp_path, test_fmu):
    """Process isolation (the default for FMU files) gives each instance its process."""
    f = test_fmu("Once2")
    body = (f'[components.a]\nfmu = "{f}"\nstep = 0.1\n[components.b]\nfmu = "{f}"\n'
            f'step = 0.1\n')
    r = run_cli(scenario(tmp_path, body, isolation=None), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    np.testing.assert_allclose(sig["a.y"], t, rtol=0, atol=TOL)
    np.testing.assert_allclose(sig["b.y"], t, rtol=0, atol=TOL)


def _rewrite_md(src, dst, edit):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


@pytest.mark.parametrize("ident", ["../../../usr/lib/libc", "Loop2&#10;"],
                         ids=["path", "trailing-newline"])
def test_model_identifier_with_a_path_is_refused(tmp_path, test_fmu, capsys, ident):
    f = _rewrite_md(test_fmu("Loop2"), tmp_path / "evil.fmu",
                    lambda x: x.replace('modelIdentifier="Loop2"',
                                        f'modelIdentifier="{ident}"'))
    body = f'[components.e]\nfmu = "{f}"\nstep = 0.1\n'
    assert main(["run", scenario(tmp_path, body), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not a C identifier" in err and "modelIdentifier" in err


def test_needs_execution_tool_is_reported(tmp_path, test_fmu):
    f = _rewrite_md(test_fmu("Loop2"), tmp_path / "tool.fmu",
                    lambda x: x.replace("<CoSimulation", '<CoSimulation needsExecutionTool="true"'))
    body = f'[components.e]\nfmu = "{f}"\nstep = 0.1\n'
    out = tmp_path / "out"
    r = run_cli(scenario(tmp_path, body), out)
    assert r.code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert any(e["kind"] == "needs_execution_tool" for e in m["events"])


@pytest.mark.parametrize("name, words", [
    ("Scheduled3", ["Scheduled Execution", "does not run"]),
    ("Clocked3", ["clock", "not supported"]),
])
def test_unsupported_interfaces_are_named(tmp_path, test_fmu, capsys, name, words):
    body = f'[components.x]\nfmu = "{test_fmu(name)}"\nstep = 0.1\n'
    assert main(["run", scenario(tmp_path, body), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err
    assert "model exchange only" not in err


# -- 9. structured names -------------------------------------------------------------
def test_structured_names_survive_the_csv(tmp_path, test_fmu):
    f = test_fmu("Names2")
    body = f'[components.n]\nfmu = "{f}"\nstep = 0.1\n'
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    sig = r.signals
    assert r.code == 0
    assert {"n.pos[1,1]", "n.pos[2,2]", "n.'x,y'", "n.'u copy'"} <= set(sig)
    assert any('"hi' in name for name in sig)
    sim = Simulation.from_file(scenario(tmp_path, body, name="api"))
    res = sim.run(progress=False)
    for name in sig:
        np.testing.assert_array_equal(sig[name], res[name])


def test_duplicate_output_names_of_a_component_are_refused(tmp_path, test_fmu, capsys):
    f = test_fmu("Loop2")
    body = f'[components.l]\nfmu = "{f}"\nstep = 0.1\nmap = {{ y = "u" }}\n'
    assert main(["run", scenario(tmp_path, body), "--out", str(tmp_path / "o")]) == 2
    assert "both named" in capsys.readouterr().err


# -- 10. algebraic loops -------------------------------------------------------------
LOOP = '''connections = [["a.y", "b.u"], ["b.y", "a.u"]]
[components.a]
fmu = "{f}"
step = 0.1
parameters = {{ a = 0.5, b = 1.0 }}
[components.b]
fmu = "{f}"
step = 0.1
parameters = {{ a = -0.8, b = 2.0 }}
'''


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_loop_converges_to_the_analytic_fixed_point(tmp_path, test_fmu, algorithm):
    f = test_fmu("Loop2")
    sim = f"stop_time = 0.5\nbase_step = 0.1\nalgorithm = \"{algorithm}\"\nloop_tolerance = 1e-13"
    out = tmp_path / "out"
    r = run_cli(scenario(tmp_path, LOOP.format(f=f), sim=sim), out)
    sig = r.signals
    assert r.code == 0
    a1, b1, a2, b2 = 0.5, 1.0, -0.8, 2.0
    y1 = (a1 * b2 + b1) / (1 - a1 * a2)
    y2 = a2 * y1 + b2
    np.testing.assert_allclose(sig["a.y"], y1, rtol=1e-12)
    np.testing.assert_allclose(sig["b.y"], y2, rtol=1e-12)
    m = json.loads((out / "metrics.json").read_text())
    assert m["algebraic_loops"] and set(m["algebraic_loops"][0]["signals"]) == {"a.y", "b.y"}
    assert not any(e["kind"] == "loop_not_converged" for e in m["events"])


def test_loop_with_delay_keeps_the_one_step_delay(tmp_path, test_fmu):
    f = test_fmu("Loop2")
    sim = "stop_time = 0.5\nbase_step = 0.1\nloops = \"delay\""
    r = run_cli(scenario(tmp_path, LOOP.format(f=f), sim=sim), tmp_path / "out")
    sig = r.signals
    assert r.code == 0
    y1 = (0.5 * 2.0 + 1.0) / (1 + 0.4)
    assert abs(sig["a.y"][1] - y1) > 1e-3  # not solved: one exchange per instant


def test_loop_that_does_not_converge_is_an_event(tmp_path, test_fmu):
    """A diverging loop is no failure: the run completes, every instant's exchange that
    ran out of iterations is an event naming the loop, and the last iterate is kept."""
    f = test_fmu("Loop2")
    body = LOOP.format(f=f).replace("a = -0.8", "a = -3.0")  # |a1 a2| > 1: diverges
    sim = "stop_time = 0.2\nbase_step = 0.1\nloop_max_iterations = 20"
    r = run_cli(scenario(tmp_path, body, sim=sim), tmp_path / "out")
    assert r.code == 0 and r.metrics["completed"] is True and r.metrics["error"] is None
    events = [e for e in r.metrics["events"] if e["kind"] == "loop_not_converged"]
    assert {e["time"] for e in events} == {0.0, 0.1, 0.2}
    for e in events:
        assert "a.y -> b.y -> a.y" in e["message"] and "20 iterations" in e["message"], e
    # Recorded: the last iterate, consistent (b.y = a2 a.y + b2), far from the fixed point
    # y1 = (a1 b2 + b1) / (1 - a1 a2) = 0.8 that no iteration reaches.
    sig = r.signals
    assert np.isfinite(sig["a.y"]).all() and (np.abs(sig["a.y"] - 0.8) > 1e3).all()
    np.testing.assert_allclose(sig["b.y"], -3.0 * sig["a.y"] + 2.0, rtol=1e-12)


def test_loop_error_mode_refuses_the_system(tmp_path, test_fmu, capsys):
    f = test_fmu("Loop2")
    sim = "stop_time = 0.5\nbase_step = 0.1\nloops = \"error\""
    assert main(["run", scenario(tmp_path, LOOP.format(f=f), sim=sim),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "algebraic loop" in err and "a.y" in err and "b.y" in err


def test_relaxation_reaches_the_same_fixed_point(tmp_path, test_fmu):
    f = test_fmu("Loop2")
    sim = "stop_time = 0.3\nbase_step = 0.1\nloop_relaxation = 0.5\nloop_tolerance = 1e-13"
    r = run_cli(scenario(tmp_path, LOOP.format(f=f), sim=sim), tmp_path / "out")
    sig = r.signals
    assert r.code == 0
    np.testing.assert_allclose(sig["a.y"], (0.5 * 2.0 + 1.0) / 1.4, rtol=1e-11)


# -- libcosim agrees on FMI 2 --------------------------------------------------------
def test_feedthrough_fmu_agrees_with_libcosim(tmp_path, test_fmu):
    """After each step (libcosim reports values after a step; compare those rows)."""
    f = test_fmu("Feedthrough2")
    outputs = ["x", "y_direct"]
    done = libcosim.simulate(f, 0.1, outputs, [(10, {})], start={"u": 1.5})
    rows = [dict(zip(outputs, row, strict=True)) for row in done["rows"]]
    body = f'[components.s]\nfmu = "{f}"\nstep = 0.1\nparameters = {{ u = 1.5 }}\n'
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    sig = r.signals
    assert r.code == 0
    for k, row in enumerate(rows, start=1):
        assert math.isclose(sig["s.x"][k], row["x"], rel_tol=0, abs_tol=TOL)
        assert math.isclose(sig["s.y_direct"][k], row["y_direct"], rel_tol=0, abs_tol=TOL)


def test_python_components_exchange_ints_bools_and_strings(tmp_path, test_fmu):
    """A Python component's declared kinds travel to an FMU and back unchanged."""
    f = test_fmu("Types2")
    body = f'''connections = [["p.n", "t.u_int"], ["p.even", "t.u_bool"], ["p.label", "t.u_str"],
               ["t.y_int", "p.n_in"], ["t.y_bool", "p.flag_in"], ["t.y_str", "p.text_in"]]
[components.p]
type = "probe_components:Typed"
step = 0.1
[components.t]
fmu = "{f}"
step = 0.1
'''
    r = run_cli(scenario(tmp_path, body), tmp_path / "out")
    t, sig = r.time, r.signals
    assert r.code == 0
    k = np.arange(1, len(t) + 1)
    assert (sig["p.n"] == k).all() and (sig["t.y_int"] == k + 10).all()
    assert (sig["t.y_bool"] == (k % 2 != 0)).all()
    assert list(sig["t.y_str"]) == [f"pre:k={i}" for i in k]
    # The probe reads the FMU's outputs of the previous instant (it samples first).
    assert (sig["p.n_echo"][1:] == k[:-1] + 10).all()
    assert list(sig["p.text_echo"][1:]) == [f"pre:k={i}" for i in k[:-1]]


# -- 8. validate checks what run will do, with the FMU's code in a child process ------
def test_validate_runs_native_code_only_in_a_child(tmp_path, test_fmu, monkeypatch, capsys):
    import os

    marker = tmp_path / "loaded.txt"
    monkeypatch.setenv("WMR_TEST_CONSTRUCTOR_MARKER", str(marker))
    assert main(["validate", str(test_fmu("Faults2"))]) == 0
    assert "OK" in capsys.readouterr().out
    pids = marker.read_text().split()
    assert pids and str(os.getpid()) not in pids  # loaded, but never in this process


@pytest.mark.parametrize("mode, words", [(1, "SIGSEGV"), (2, "SIGABRT"), (3, "status 0"),
                                         (5, "returned Error")])
def test_validate_reports_a_crashing_fmu(tmp_path, test_fmu, capsys, mode, words):
    f = test_fmu("Faults2")
    assert main(["validate", str(f), "--set", f"mode={mode}", "--set", "fault_time=0.0"]) == 2
    err = capsys.readouterr().err
    assert words in err, err


def test_validate_refuses_what_run_refuses(tmp_path, test_fmu, capsys):
    assert main(["validate", str(test_fmu("Clocked3"))]) == 2
    assert "clock" in capsys.readouterr().err
