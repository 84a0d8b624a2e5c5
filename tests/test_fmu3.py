"""The FMI 3.0 build of the plant, ``WMR3``: a valid FMI 3 co-simulation FMU that gives the
same numbers as the FMI 2.0 ``WMR`` through FMPy and through the orchestrator.

This is what backs the orchestrator's claim "any FMI 2.0 or FMI 3.0 co-simulation FMU
through FMPy" with a real FMI 3 FMU (``wmr_cosim.hosting.fmu_component.FMUComponent``'s FMI 3 path).
"""

from __future__ import annotations

import json
import math
import os
import re
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from child_cases import run_cases
from scenario_builder import write_scenario
from test_orchestrator_fmu import OUTPUTS, PARAMS, SCHEDULE, open_loop

REPO = Path(__file__).resolve().parents[1]
H = 0.02


# ------------------------------------------------------------------ the file itself


def test_archive_layout_uses_fmi3_platform_tuple(wmr3_fmu):
    from fmpy import platform_tuple

    with zipfile.ZipFile(wmr3_fmu) as zf:
        names = set(zf.namelist())
    assert platform_tuple == "x86_64-linux"
    assert {"modelDescription.xml", f"binaries/{platform_tuple}/WMR3.so", "sources/fmu3.c",
            "sources/model.c", "sources/model.h", "sources/buildDescription.xml"} <= names
    assert not any(n.startswith("binaries/linux64/") for n in names)


def test_equations_are_shared_not_copied():
    """WMR3 compiles fmus/wmr/model.c; there is no second copy of the equations."""
    assert sorted(p.name for p in (REPO / "fmus" / "wmr3").glob("*.[ch]")) == ["fmu3.c"]
    from wmr_fmus.build import wmr3_sources

    assert REPO / "fmus" / "wmr" / "model.c" in wmr3_sources()


def test_fmpy_validation_reports_no_problems(wmr3_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(wmr3_fmu)) == []


def test_model_description_matches_wmr(wmr3_fmu, wmr_fmu):
    from fmpy import read_model_description

    md3 = read_model_description(str(wmr3_fmu))
    md2 = read_model_description(str(wmr_fmu))
    assert md3.fmiVersion == "3.0"
    # Both interfaces, one library (model exchange: tests/test_fmu_me.py).
    assert md3.modelExchange.modelIdentifier == "WMR3"
    cs = md3.coSimulation
    assert cs.modelIdentifier == "WMR3"
    assert cs.canHandleVariableCommunicationStepSize
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    v3 = {v.name: v for v in md3.modelVariables}
    v2 = {v.name: v for v in md2.modelVariables}
    # FMI 3 requires one independent variable; apart from it the variables are WMR's.
    assert v3.pop("time").causality == "independent"
    assert list(v3) == list(v2)
    for name, a in v2.items():
        b = v3[name]
        assert b.type == "Float64" and a.type == "Real"
        assert (b.causality, b.variability, b.valueReference, b.unit) == \
            (a.causality, a.variability, a.valueReference, a.unit), name
        assert (b.start is None) == (a.start is None), name
        if a.start is not None:
            assert float(b.start) == float(a.start), name
    def structure(md):
        return [(u.variable.name, sorted(d.name for d in (u.dependencies or [])))
                for u in md.outputs]

    assert structure(md3) == structure(md2)
    assert [(u.variable.name, u.variable.derivative.name) for u in md3.derivatives] == \
        [(u.variable.name, u.variable.derivative.name) for u in md2.derivatives]
    assert [u.variable.name for u in md3.initialUnknowns] == \
        [u.variable.name for u in md2.initialUnknowns]
    assert [u.variable.name for u in md3.initialUnknowns][:len(OUTPUTS)] == OUTPUTS


def test_simulate_fmu_runs_and_reaches_operating_point(wmr3_fmu, wmr_fmu):
    """FMPy's high-level simulate_fmu: u_r = 3.92 V, u_l = 3.29 V -> v = 1.5, omega = 0.2."""
    from fmpy import simulate_fmu

    start = {"u_r": 3.92, "u_l": 3.29}
    r3 = simulate_fmu(str(wmr3_fmu), stop_time=10.0, output_interval=H, start_values=start)
    r2 = simulate_fmu(str(wmr_fmu), stop_time=10.0, output_interval=H, start_values=start)
    assert r3["time"][-1] == pytest.approx(10.0)
    assert r3["v"][-1] == pytest.approx(1.5, abs=1e-2)
    assert r3["omega"][-1] == pytest.approx(0.2, abs=1e-2)
    for name in OUTPUTS:
        np.testing.assert_allclose(r3[name], r2[name], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ same numbers as WMR


@pytest.mark.parametrize("la", [0.0, 0.005])
def test_low_level_fmi3_equals_fmi2(wmr3_driver, wmr_driver, la):
    """The same voltage steps (and some variable step sizes) give identical outputs."""
    params = {**PARAMS, "L_a": la}
    d3, d2 = wmr3_driver(params), wmr_driver(params)
    assert d3.get() == d2.get()  # initial outputs
    rng = np.random.default_rng(3)
    rows3, rows2 = [], []
    for n, u_r, u_l in SCHEDULE:
        tau = rng.uniform(-2, 2, size=2)
        inputs = dict(u_r=u_r, u_l=u_l, tau_d_v=tau[0], tau_d_w=tau[1])
        d3.set(inputs)
        d2.set(inputs)
        for k in range(n):
            h = H if k % 7 else 0.013  # variable communication steps too
            d3.step(h)
            d2.step(h)
            y3, y2 = d3.get(), d2.get()
            rows3.append([y3[o] for o in OUTPUTS])
            rows2.append([y2[o] for o in OUTPUTS])
    a3, a2 = np.array(rows3), np.array(rows2)
    assert np.max(np.abs(a3 - a2)) <= 1e-12
    assert np.max(np.abs(a2[:, 3])) > 1.0  # the robot moved
    assert d3.get(["time"])["time"] == pytest.approx(d2.t, abs=1e-12)


def test_nonzero_start_time(wmr3_driver):
    d = wmr3_driver({"h_max": 0.002}, start_time=5.0)
    assert d.get(["time"])["time"] == 5.0
    d.set({"u_r": 4.0, "u_l": 4.0})
    d.step(H)
    assert d.get(["time"])["time"] == pytest.approx(5.0 + H)
    assert d.get()["v"] > 0


def test_get_set_fmu_state_round_trip(wmr3_driver):
    d = wmr3_driver({"h_max": 0.002, "L_a": 0.01})
    d.set({"u_r": 6.0, "u_l": 2.0})
    for _ in range(10):
        d.step(H)
    state = d.fmu.getFMUState()
    t_saved = d.t
    for _ in range(10):
        d.step(H)
    after = d.get()
    # Roll back, change nothing, redo: identical.
    d.fmu.setFMUState(state)
    d.t = t_saved
    assert d.get(["time"])["time"] == t_saved
    for _ in range(10):
        d.step(H)
    assert d.get() == after
    # Serialize, continue elsewhere (another instance): identical again.
    blob = d.fmu.serializeFMUState(state)
    d.fmu.freeFMUState(state)
    other = wmr3_driver({"h_max": 0.002, "L_a": 0.01}, name="other")
    restored = other.fmu.deserializeFMUState(blob)
    other.fmu.setFMUState(restored)
    other.fmu.freeFMUState(restored)
    other.t = t_saved
    for _ in range(10):
        other.step(H)
    assert other.get() == after
    # Inputs are part of the state: after rollback the saved inputs apply.
    assert other.get(["u_r", "u_l"]) == {"u_r": 6.0, "u_l": 2.0}


def test_instances_are_independent(wmr3_driver):
    a = wmr3_driver({"h_max": 0.002}, name="a")
    b = wmr3_driver({"h_max": 0.002, "m_c": 50.0}, name="b")
    for d in (a, b):
        d.set({"u_r": 5.0, "u_l": 5.0})
        for _ in range(20):
            d.step(H)
    assert a.get()["v"] > b.get()["v"] > 0


# ------------------------------------------------------------------ misuse


# The child: an FMU3Slave with a logger that records every message; runs one case and
# prints {"status": <FMI status, -1 for a NULL instance, or null>, "messages": [...]}.
CHILD = textwrap.dedent(r'''
    import atexit, ctypes, json, math, shutil, sys, tempfile, zipfile
    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback, fmi3IntermediateUpdateCallback

    fmu_path, case = sys.argv[1], sys.argv[2]
    messages = []

    def logger(env, status, category, message):
        messages.append([int(status), (category or b"").decode(),
                         (message or b"").decode("utf-8", "replace")])

    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tempfile.mkdtemp(prefix="wmr3-child-")
    atexit.register(shutil.rmtree, unzip, True)
    zipfile.ZipFile(fmu_path).extractall(unzip)
    fmu = FMU3Slave(guid="{00000000-0000-0000-0000-000000000000}" if case == "wrong_token"
                    else md.guid, unzipDirectory=unzip, modelIdentifier="WMR3",
                    instanceName="misuse")

    def init(params=None):
        fmu.enterInitializationMode(startTime=0.0)
        for k, v in (params or {}).items():
            fmu.setFloat64([vr[k]], [v])
        fmu.exitInitializationMode()

    def param_case(name, value):
        return lambda: init({name: value})

    def raw(name, *args):
        status = fmu._functions[name](fmu.component, *args)
        if status > 1:
            raise FMICallException(function=name, status=status)

    CASES = {
        "dostep_before_init": lambda: fmu.doStep(0.0, 0.02),
        "dostep_in_init_mode": lambda: (fmu.enterInitializationMode(startTime=0.0),
                                        fmu.doStep(0.0, 0.02)),
        "exit_init_without_enter": lambda: fmu.exitInitializationMode(),
        "wrong_communication_point": lambda: (init(), fmu.doStep(0.0, 0.02),
                                              fmu.doStep(0.5, 0.02)),
        "h_zero": lambda: (init(), fmu.doStep(0.0, 0.0)),
        "h_negative": lambda: (init(), fmu.doStep(0.0, -0.02)),
        "h_nan": lambda: (init(), fmu.doStep(0.0, math.nan)),
        "nan_input": lambda: (init(), fmu.setFloat64([vr["u_r"]], [math.nan])),
        "inf_input": lambda: (init(), fmu.setFloat64([vr["tau_d_w"]], [-math.inf])),
        "nan_parameter": lambda: fmu.setFloat64([vr["I_m"]], [math.nan]),
        "nan_start_time": lambda: fmu.enterInitializationMode(startTime=math.nan),
        "r_le_0": param_case("r", 0.0),
        "m_c_le_0": param_case("m_c", -36.0),
        "h_max_le_0": param_case("h_max", -0.001),
        "L_a_negative": param_case("L_a", -0.01),
        "parameter_after_init": lambda: (init(), fmu.setFloat64([vr["x0"]], [0.2])),
        "tunable_parameter_out_of_bounds": lambda: (init(), fmu.setFloat64([vr["m_c"]], [-1.0])),
        "set_output": lambda: (init(), fmu.setFloat64([vr["x"]], [1.0])),
        "set_time": lambda: (init(), fmu.setFloat64([vr["time"]], [1.0])),
        "unknown_value_reference": lambda: (init(), fmu.getFloat64([9999])),
        "nvalues_mismatch": lambda: (init(), fmu.getFloat64([vr["x"]], nValues=2)),
        "int32_value_reference": lambda: (init(), fmu.getInt32([vr["x"]])),
        "get_before_init": lambda: fmu.getFloat64([vr["x"]]),
        "dostep_after_terminate": lambda: (init(), fmu.doStep(0.0, 0.02), fmu.terminate(),
                                           fmu.doStep(0.02, 0.02)),
        "set_state_null": lambda: (init(), raw("fmi3SetFMUState", None)),
        "too_many_substeps": lambda: (init({"h_max": 1e-12}), fmu.doStep(0.0, 1e6)),
        "diverging_state": lambda: (init({"v0": 1e300, "omega0": 1e300}),
                                    fmu.doStep(0.0, 0.02)),
        "enter_event_mode": lambda: (init(), fmu.enterEventMode()),
        "enter_step_mode": lambda: (init(), fmu.enterStepMode()),
        "update_discrete_states": lambda: (init(), fmu.updateDiscreteStates()),
        "directional_derivative": lambda: (init(), fmu.getDirectionalDerivative(
            [vr["x"]], [vr["u_r"]], [1.0])),
        "output_derivatives": lambda: (init(), fmu.getOutputDerivatives([vr["x"]], [1])),
        "set_time_me": lambda: (init(), raw("fmi3SetTime", 1.0)),
    }

    status = None
    try:
        if case == "event_mode_used":
            fmu.instantiate(logMessage=logger, eventModeUsed=True)
        elif case == "model_exchange_wrong_token":
            cb = fmi3LogMessageCallback(logger)
            f = fmu._functions["fmi3InstantiateModelExchange"]
            ptr = f(b"me", b"{00000000-0000-0000-0000-000000000000}", b"", False, False,
                    None, cb)
            if not ptr:
                raise Exception("fmi3InstantiateModelExchange returned NULL")
        else:
            fmu.instantiate(logMessage=logger)
            if case == "error_then_reset":
                try:
                    init({"r": -1.0})
                except FMICallException:
                    pass
                fmu.reset()  # leaves the error state; the instance is usable again
                init()
                fmu.doStep(0.0, 0.02)
                messages.append([3, "", "usable after reset"])
                status = 3
            else:
                CASES[case]()
    except FMICallException as exc:
        status = exc.status
    except Exception as exc:  # fmpy raises a plain Exception when instantiate gives NULL
        status = -1
        messages.append([-1, "python", str(exc)])
    if fmu.component:
        fmu.freeInstance()
    print(json.dumps({"status": status, "messages": messages}))
''')

# case -> regular expression the logged error message must match.
EXPECTED = {
    "dostep_before_init": r"fmi3DoStep: illegal call sequence.*Instantiated",
    "dostep_in_init_mode": r"fmi3DoStep: illegal call sequence.*InitializationMode",
    "exit_init_without_enter": r"fmi3ExitInitializationMode: illegal call sequence",
    "wrong_communication_point": r"fmi3DoStep: currentCommunicationPoint = 0\.5 differs",
    "h_zero": r"fmi3DoStep: communicationStepSize = 0 must be",
    "h_negative": r"fmi3DoStep: communicationStepSize = -0\.02 must be",
    "h_nan": r"fmi3DoStep: communicationStepSize = nan",
    "nan_input": r"fmi3SetFloat64: input u_r = nan is not finite",
    "inf_input": r"fmi3SetFloat64: input tau_d_w = -inf is not finite",
    "nan_parameter": r"fmi3SetFloat64: parameter I_m = nan is not finite",
    "nan_start_time": r"fmi3EnterInitializationMode: startTime = nan is not finite",
    "r_le_0": r"fmi3ExitInitializationMode: parameter r = 0 must be > 0",
    "m_c_le_0": r"fmi3ExitInitializationMode: parameter m_c = -36 must be > 0",
    "h_max_le_0": r"parameter h_max = -0\.001 must be > 0",
    "L_a_negative": r"parameter L_a = -0\.01 must be >= 0",
    "parameter_after_init": r"fmi3SetFloat64: parameter x0 has variability \"fixed\"",
    "tunable_parameter_out_of_bounds": r"fmi3SetFloat64: parameter m_c = -1 must be > 0",
    "set_output": r"fmi3SetFloat64: x is an output",
    "set_time": r"fmi3SetFloat64: time is the independent variable",
    "unknown_value_reference": r"fmi3GetFloat64: unknown value reference 9999",
    "nvalues_mismatch": r"fmi3GetFloat64: nValues = 2 differs from nValueReferences = 1",
    "int32_value_reference": r"fmi3GetInt32: unknown value reference 26",
    "get_before_init": r"fmi3GetFloat64: illegal call sequence.*Instantiated",
    "dostep_after_terminate": r"fmi3DoStep: illegal call sequence.*Terminated",
    "set_state_null": r"fmi3SetFMUState: FMUState is NULL",
    "too_many_substeps": r"fmi3DoStep: .*needs more than \d+ RK4 substeps",
    "diverging_state": r"fmi3DoStep: the state became non-finite",
    "enter_event_mode": r"fmi3EnterEventMode: not supported",
    "enter_step_mode": r"fmi3EnterStepMode: not supported",
    "update_discrete_states": r"fmi3UpdateDiscreteStates: not supported",
    "directional_derivative": r"fmi3GetDirectionalDerivative: not supported",
    "output_derivatives": r"fmi3GetOutputDerivatives: not supported",
    "set_time_me": r"fmi3SetTime: not supported .*model-exchange",
    "wrong_token": r"fmi3InstantiateCoSimulation: instantiationToken .* does not match",
    "event_mode_used": r"fmi3InstantiateCoSimulation: eventModeUsed = true",
    "model_exchange_wrong_token":
        r"fmi3InstantiateModelExchange: instantiationToken .* does not match",
    "error_then_reset": r"usable after reset",
}
NULL_INSTANCE = {"wrong_token", "event_mode_used", "model_exchange_wrong_token"}


@pytest.fixture(scope="module")
def misuse_results(wmr3_fmu) -> dict:
    """Every case in its own child process (a crash fails one case), all started at once."""
    return run_cases(CHILD, wmr3_fmu, EXPECTED)


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_misuse_returns_error_with_message(misuse_results, case):
    code, stdout, stderr = misuse_results[case]
    assert code == 0, f"child crashed or failed (exit {code}):\n{stderr[-2000:]}"
    report = json.loads(stdout.strip().splitlines()[-1])
    if case in NULL_INSTANCE:
        assert report["status"] == -1, report  # the instantiate function returned NULL
    else:
        assert report["status"] == 3, f"expected fmi3Error (3), got {report['status']}"
    errors = [m for m in report["messages"] if m[0] in (3, -1)]
    assert any(re.search(EXPECTED[case], m[2]) for m in errors), report["messages"]
    assert all(m[1] == "logStatusError" for m in errors if m[0] == 3 and m[1])


# ------------------------------------------------------------------ build and validate


def test_ensure_fmu_wmr3_rebuilds_only_when_stale(wmr3_fmu, tmp_path):
    from wmr_fmus.build import BUILDERS, ensure_fmu

    assert "wmr3" in BUILDERS
    first = ensure_fmu("wmr3", tmp_path)
    assert first.name == "WMR3.fmu"
    mtime = first.stat().st_mtime_ns
    assert ensure_fmu("wmr3", tmp_path).stat().st_mtime_ns == mtime
    os.utime(first, ns=(0, 0))  # older than every source (model.c included): rebuilt
    assert ensure_fmu("WMR3", tmp_path).stat().st_mtime_ns > 0


def test_build_all_includes_wmr3(tmp_path, monkeypatch):
    from wmr_fmus import build

    # Only the C plants: the Python unicycle builder is tested elsewhere.
    monkeypatch.setattr(build, "BUILDERS", {k: v for k, v in build.BUILDERS.items()
                                            if k in ("wmr", "wmr3")})
    built = build.build_all(tmp_path)
    assert sorted(p.name for p in built) == ["WMR.fmu", "WMR3.fmu"]


def test_validate_fmu_file_accepts_wmr3(wmr3_fmu, capsys):
    from wmr_cosim.cli.validate import main_validate, validate_fmu_file
    from wmr_cosim.hosting.fmi.platform import binary_folder

    assert binary_folder("3.0") == "x86_64-linux" and binary_folder("2.0") == "linux64"
    assert validate_fmu_file(wmr3_fmu) == []
    assert main_validate(wmr3_fmu) == 0
    assert "OK" in capsys.readouterr().out


def test_validate_fmu_file_refuses_fmi3_binary_in_fmi2_folder(wmr3_fmu, tmp_path):
    """An FMI 3 FMU with its binary under linux64/ cannot be loaded by FMPy: say why."""
    from wmr_cosim.cli.validate import validate_fmu_file

    z = tmp_path / "misplaced.fmu"
    with zipfile.ZipFile(wmr3_fmu) as src, zipfile.ZipFile(z, "w") as dst:
        for item in src.infolist():
            dst.writestr(item.filename.replace("binaries/x86_64-linux/", "binaries/linux64/"),
                         src.read(item))
    problems = validate_fmu_file(z)
    assert len(problems) == 1, problems
    assert "binaries/x86_64-linux/WMR3.so" in problems[0]
    assert "platform tuple" in problems[0] and "linux64" in problems[0]


# ------------------------------------------------------------------ through the orchestrator


def _run(tmp_path: Path, text: str, name: str):
    """Run a scenario, its FMUs in this process; a refusal or failure of the FMI 3 plant
    fails with the reason."""
    from wmr_cosim import Simulation
    from wmr_cosim.errors import ScenarioError

    p = write_scenario(tmp_path, text, name=Path(name).stem, isolation="none")
    try:
        sim = Simulation.from_file(p)
    except ScenarioError as exc:
        pytest.fail(f"the orchestrator refused the scenario {name}: {exc}")
    res = sim.run(progress=False)
    assert res.ok, f"the run of {name} failed: {res.error}"
    return res


def test_orchestrator_open_loop_wmr3_equals_wmr(tmp_path, wmr_fmu, wmr3_fmu):
    """Swapping the FMI 2 plant for the FMI 3 plant by its fmu line changes nothing."""
    ref = _run(tmp_path, open_loop(f'fmu = "{wmr_fmu}"'), "wmr.toml")
    res = _run(tmp_path, open_loop(f'fmu = "{wmr3_fmu}"'), "wmr3.toml")
    for o in OUTPUTS:
        a, b = np.asarray(res[f"plant.{o}"]), np.asarray(ref[f"plant.{o}"])
        assert a.shape == b.shape and a.shape[0] > 100
        assert np.max(np.abs(a - b)) <= 1e-12, o
    assert np.max(np.abs(np.asarray(ref["plant.v"]))) > 1.0


def test_orchestrator_wmr3_with_nonzero_start_time(tmp_path, wmr_fmu, wmr3_fmu):
    """simulation.start_time reaches the FMI 3 plant (fmi3EnterInitializationMode)."""
    def text(fmu):
        return open_loop(f'fmu = "{fmu}"').replace("[simulation]\n",
                                                   "[simulation]\nstart_time = 1.0\n")

    ref = _run(tmp_path, text(wmr_fmu), "wmr_t1.toml")
    res = _run(tmp_path, text(wmr3_fmu), "wmr3_t1.toml")
    for o in OUTPUTS:
        assert np.max(np.abs(np.asarray(res[f"plant.{o}"])
                             - np.asarray(ref[f"plant.{o}"]))) <= 1e-12, o


def test_fmu_component_state_round_trip_fmi3(wmr3_fmu):
    """FMUComponent's FMI 3 path: parameters, inputs, steps, outputs, FMU state, errors."""
    from wmr_cosim.errors import ComponentError, ScenarioError
    from wmr_cosim.hosting.fmu_component import FMUComponent

    try:
        c = FMUComponent(Path(wmr3_fmu), "plant", {"h_max": 0.002, "m_c": 40.0})
    except ScenarioError as exc:
        pytest.fail(f"FMUComponent refused the FMI 3 FMU: {exc}")
    assert c.fmi_version == 3
    assert c.inputs == ("u_r", "u_l", "tau_d_v", "tau_d_w")
    assert c.outputs == tuple(OUTPUTS)
    c.initialize(0.0, H)
    try:
        c.set_inputs({"u_r": 5.0, "u_l": 4.0})
        c.do_step(0.0, H)
        state = c.get_state()
        assert state is not None
        c.do_step(H, H)
        first = c.get_outputs()
        c.set_state(state, H)
        c.do_step(H, H)
        assert c.get_outputs() == first and first["v"] > 0
        c.free_state(state)
        with pytest.raises(ComponentError, match="input u_r = nan is not finite"):
            c.set_inputs({"u_r": math.nan})
    finally:
        c.terminate()
