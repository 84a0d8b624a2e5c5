"""Misuse of the WMR FMU: every wrong call returns fmi2Error with a logged message that
names the call or the variable, and never crashes the process.

Each case runs in its own child process, so a segfault fails that case instead of the
whole suite. The children are started together (module fixture) to keep the file fast.
"""

from __future__ import annotations

import json
import math
import re
import textwrap

import pytest
from child_cases import run_cases

# The child: builds an FMU2Slave with a logger that records every message, runs the
# named case, and prints {"status": <FMI status or null>, "messages": [...]} as JSON.
CHILD = textwrap.dedent(r'''
    import json, math, sys, tempfile, zipfile
    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                           fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
    from fmpy import calloc, free

    fmu_path, case = sys.argv[1], sys.argv[2]
    messages = []

    def logger(env, name, status, category, message):
        text = (message or b"").decode("utf-8", "replace").replace("%%", "%")
        messages.append([int(status), (category or b"").decode(), text])

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tempfile.mkdtemp(prefix="wmr-child-")
    import atexit, shutil
    atexit.register(shutil.rmtree, unzip, True)
    zipfile.ZipFile(fmu_path).extractall(unzip)
    guid = "{00000000-0000-0000-0000-000000000000}" if case == "wrong_guid" else md.guid
    fmu = FMU2Slave(guid=guid, unzipDirectory=unzip, modelIdentifier="WMR",
                    instanceName="misuse")

    def init(params=None):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for k, v in (params or {}).items():
            fmu.setReal([vr[k]], [v])
        fmu.exitInitializationMode()

    def param_case(name, value):
        return lambda: init({name: value})

    CASES = {
        "dostep_before_init": lambda: fmu.doStep(0.0, 0.02),
        "dostep_in_init_mode": lambda: (fmu.setupExperiment(startTime=0.0),
                                        fmu.enterInitializationMode(), fmu.doStep(0.0, 0.02)),
        "exit_init_without_enter": lambda: fmu.exitInitializationMode(),
        "wrong_communication_point": lambda: (init(), fmu.doStep(0.0, 0.02),
                                              fmu.doStep(0.5, 0.02)),
        "step_from_zero_twice": lambda: (init(), fmu.doStep(0.0, 0.02), fmu.doStep(0.0, 0.02)),
        "h_zero": lambda: (init(), fmu.doStep(0.0, 0.0)),
        "h_negative": lambda: (init(), fmu.doStep(0.0, -0.02)),
        "h_nan": lambda: (init(), fmu.doStep(0.0, math.nan)),
        "nan_input": lambda: (init(), fmu.setReal([vr["u_r"]], [math.nan])),
        "inf_input": lambda: (init(), fmu.setReal([vr["tau_d_w"]], [-math.inf])),
        "inf_parameter": param_case("K1", math.inf),
        "nan_parameter_before_init": lambda: fmu.setReal([vr["I_m"]], [math.nan]),
        "r_le_0": param_case("r", 0.0),
        "m_c_le_0": param_case("m_c", -36.0),
        "m_w_le_0": param_case("m_w", 0.0),
        "I_c_le_0": param_case("I_c", 0.0),
        "R_a_le_0": param_case("R_a", 0.0),
        "h_max_le_0": param_case("h_max", -0.001),
        "eps_sgn_le_0": param_case("eps_sgn", 0.0),
        "L_a_negative": param_case("L_a", -0.01),
        "parameter_after_init": lambda: (init(), fmu.setReal([vr["x0"]], [0.2])),
        "tunable_parameter_out_of_bounds": lambda: (init(), fmu.setReal([vr["m_c"]], [-1.0])),
        "set_output": lambda: (init(), fmu.setReal([vr["x"]], [1.0])),
        "unknown_value_reference": lambda: (init(), fmu.getReal([9999])),
        "get_before_init": lambda: fmu.getReal([vr["x"]]),
        "dostep_after_terminate": lambda: (init(), fmu.doStep(0.0, 0.02), fmu.terminate(),
                                           fmu.doStep(0.02, 0.02)),
        "set_input_after_terminate": lambda: (init(), fmu.terminate(),
                                              fmu.setReal([vr["u_r"]], [1.0])),
        "setup_in_init_mode": lambda: (fmu.setupExperiment(startTime=0.0),
                                       fmu.enterInitializationMode(),
                                       fmu.setupExperiment(startTime=0.0)),
        "set_state_null": lambda: (init(), fmu.fmi2SetFMUstate(fmu.component, None)),
        "too_many_substeps": lambda: init({"h_max": 1e-12}) or fmu.doStep(0.0, 1e6),
        "diverging_state": lambda: (init({"v0": 1e300, "omega0": 1e300}),
                                    fmu.doStep(0.0, 0.02)),
    }

    status = None
    if case == "null_component":
        # Direct C calls with a NULL instance: must return fmi2Error, not crash.
        fmu.instantiate(callbacks=cb)
        codes = [fmu._functions[f](None) for f in
                 ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
                  "fmi2Terminate", "fmi2Reset")]
        codes.append(fmu._functions["fmi2DoStep"](None, 0.0, 0.02, 0))
        fmu._functions["fmi2FreeInstance"](None)
        status = 3 if all(c == 3 for c in codes) else max(codes)
        messages.append([3, "", "null component handled"])
    else:
        try:
            fmu.instantiate(callbacks=cb)
            CASES[case]()
        except FMICallException as exc:
            status = exc.status
        except Exception as exc:  # fmpy raises a plain Exception when instantiate fails
            status = -1
            messages.append([-1, "python", str(exc)])
        if case != "wrong_guid":
            fmu.freeInstance()
    print(json.dumps({"status": status, "messages": messages}))
''')

# case -> regular expression the logged error message must match.
EXPECTED = {
    "dostep_before_init": r"fmi2DoStep: illegal call sequence.*instantiated",
    "dostep_in_init_mode": r"fmi2DoStep: illegal call sequence.*initializationMode",
    "exit_init_without_enter": r"fmi2ExitInitializationMode: illegal call sequence",
    "wrong_communication_point": r"fmi2DoStep: currentCommunicationPoint = 0\.5 differs",
    "step_from_zero_twice": r"fmi2DoStep: currentCommunicationPoint = 0 differs",
    "h_zero": r"fmi2DoStep: communicationStepSize = 0 must be",
    "h_negative": r"fmi2DoStep: communicationStepSize = -0\.02 must be",
    "h_nan": r"fmi2DoStep: communicationStepSize = nan",
    "nan_input": r"fmi2SetReal: input u_r = nan is not finite",
    "inf_input": r"fmi2SetReal: input tau_d_w = -inf is not finite",
    "inf_parameter": r"fmi2SetReal: parameter K1 = inf is not finite",
    "nan_parameter_before_init": r"fmi2SetReal: parameter I_m = nan is not finite",
    "r_le_0": r"fmi2ExitInitializationMode: parameter r = 0 must be > 0",
    "m_c_le_0": r"fmi2ExitInitializationMode: parameter m_c = -36 must be > 0",
    "m_w_le_0": r"parameter m_w = 0 must be > 0",
    "I_c_le_0": r"parameter I_c = 0 must be > 0",
    "R_a_le_0": r"parameter R_a = 0 must be > 0",
    "h_max_le_0": r"parameter h_max = -0\.001 must be > 0",
    "eps_sgn_le_0": r"parameter eps_sgn = 0 must be > 0",
    "L_a_negative": r"parameter L_a = -0\.01 must be >= 0",
    "parameter_after_init": r"fmi2SetReal: parameter x0 has variability \"fixed\"",
    "tunable_parameter_out_of_bounds": r"fmi2SetReal: parameter m_c = -1 must be > 0",
    "set_output": r"fmi2SetReal: x is an output",
    "unknown_value_reference": r"fmi2GetReal: unknown value reference 9999",
    "get_before_init": r"fmi2GetReal: illegal call sequence.*instantiated",
    "dostep_after_terminate": r"fmi2DoStep: illegal call sequence.*terminated",
    "set_input_after_terminate": r"fmi2SetReal: illegal call sequence.*terminated",
    "setup_in_init_mode": r"fmi2SetupExperiment: illegal call sequence.*initializationMode",
    "set_state_null": r"fmi2SetFMUstate: FMUstate is NULL",
    "too_many_substeps": r"fmi2DoStep: .*needs more than \d+ RK4 substeps",
    "diverging_state": r"fmi2DoStep: the state became non-finite",
    "wrong_guid": r"fmi2Instantiate: fmuGUID .* does not match",
    "null_component": r"null component handled",
}


@pytest.fixture(scope="module")
def results(wmr_fmu) -> dict:
    """Every case in its own child process (a crash fails one case), all started at once."""
    return run_cases(CHILD, wmr_fmu, EXPECTED)


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_misuse_returns_error_with_message(results, case):
    code, stdout, stderr = results[case]
    assert code == 0, f"child crashed or failed (exit {code}):\n{stderr[-2000:]}"
    report = json.loads(stdout.strip().splitlines()[-1])
    if case == "wrong_guid":
        assert report["status"] == -1  # fmi2Instantiate returned NULL
    else:
        assert report["status"] == 3, f"expected fmi2Error (3), got {report['status']}"
    errors = [m for m in report["messages"] if m[0] in (3, -1)]
    assert any(re.search(EXPECTED[case], m[2]) for m in errors), report["messages"]
    if case not in ("null_component", "wrong_guid"):
        assert all(m[1] == "logStatusError" for m in errors if m[0] == 3)


def test_nan_formatting_is_portable():
    # The expected messages above rely on C's %g printing "nan"/"inf" in lower case.
    assert f"{math.nan:g}" == "nan" and f"{-math.inf:g}" == "-inf"
