"""The kit of small C test FMUs in ``tests/testfmus``: each one builds, passes FMPy's
validation (an empty list of problems) and, run by FMPy, agrees with its analytic behaviour.

The FMUs that kill or hang their process (Faults2, Faults3) run in a child process.
"""

from __future__ import annotations

import ctypes
import itertools
import math
import os
import re
import subprocess
import sys
import threading
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.simulation import instantiate_fmu
from fmpy.validation import validate_fmu
from testfmus.kit import NAMES, KitBuildError, build, fmi_version, sources

# ---------------------------------------------------------------------------------------------
# helpers


class Log:
    """Collects the messages of one FMU instance (see :func:`_instance`)."""

    def __init__(self) -> None:
        self.records: list[tuple[int, str, str]] = []  # (status, category, message)

    def fmi3(self, env, status, category, message) -> None:
        self.records.append((status, category.decode(), message.decode()))

    def text(self, min_status: int = 0) -> str:
        return "\n".join(m for s, _, m in self.records if s >= min_status)


# FMI 2 messages: FMPy's logger proxy (fmpy.logging.addLoggerProxy) is process-global - the last
# call wins for every FMI 2 instance, and a collected callback crashes the process later. The
# kit's FMUs pass an already formatted message (with '%' escaped), so no proxy is needed: one
# dispatcher that lives as long as the process routes messages by componentEnvironment.
_SINKS: dict[int, Log] = {}
_ENV_IDS = itertools.count(1)


def _dispatch2(env, instance_name, status, category, message) -> None:
    log = _SINKS.get(env or 0)
    if log is not None:
        log.records.append((status, category.decode(), message.decode()))


_DISPATCH2 = fmi2CallbackLoggerTYPE(_dispatch2)
_ALLOC2 = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
_FREE2 = fmi2CallbackFreeMemoryTYPE(fmpy.free)


def _callbacks2(log: Log) -> fmi2CallbackFunctions:
    env = next(_ENV_IDS)
    _SINKS[env] = log
    cb = fmi2CallbackFunctions()
    cb.logger = _DISPATCH2
    cb.allocateMemory = _ALLOC2
    cb.freeMemory = _FREE2
    cb.componentEnvironment = env
    return cb


def _instance(path: Path, tmp_path: Path, fmi_type: str = "CoSimulation", log: Log | None = None,
              **kwargs):
    """An instantiated FMPy FMU object (FMU2Slave, FMU3Model, ...) of the FMU ``path`` and its
    ``{name: value reference}``; ``log`` collects its messages."""
    unzip = tmp_path / f"unzip-{path.stem}"
    if not unzip.exists():
        extract(str(path), unzipdir=str(unzip))
    md = read_model_description(str(unzip))
    if md.fmiVersion == "2.0":
        cs = fmi_type == "CoSimulation"
        kind = md.coSimulation if cs else md.modelExchange
        fmu = (FMU2Slave if cs else FMU2Model)(guid=md.guid, unzipDirectory=str(unzip),
                                                modelIdentifier=kind.modelIdentifier)
        fmu.instantiate(callbacks=None if log is None else _callbacks2(log))
    else:
        fmu = instantiate_fmu(str(unzip), md, fmi_type, logger=None if log is None else log.fmi3,
                              **kwargs)
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def _expect_error(call, *args, status: int = 3):
    with pytest.raises(FMICallException) as info:
        call(*args)
    assert info.value.status == status


def _event_times(result) -> list[float]:
    """The times that FMPy recorded twice (before and after an event)."""
    t = result["time"]
    return sorted({float(t[i]) for i in range(1, len(t)) if t[i] == t[i - 1]})


# ---------------------------------------------------------------------------------------------
# the kit itself


def test_names_are_the_published_ones():
    assert NAMES == (
        "Types2", "Feedthrough2", "Loop2", "Stop2", "Faults2", "NullInstance2", "Once2",
        "FixedStep2", "Experiment2", "Names2", "BouncingBall2", "Stiff2", "TimeEvents2",
        "Integrator2", "Overlap2", "Types3", "Arrays3", "Stop3", "Faults3", "Scheduled3",
        "BouncingBall3", "Clocked3",
    )
    with pytest.raises(KitBuildError, match="unknown test FMU"):
        build("NoSuchFMU", Path("/nonexistent"))


@pytest.mark.parametrize("name", NAMES)
def test_builds_and_validates(test_fmu, name):
    path = test_fmu(name)
    assert path.name == f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    folder = fmpy.platform if fmi_version(name) == 2 else fmpy.platform_tuple
    with zipfile.ZipFile(path) as zf:
        assert set(zf.namelist()) == {"modelDescription.xml", f"binaries/{folder}/{name}.so"}
        root = ET.fromstring(zf.read("modelDescription.xml"))
    variables = root.find("ModelVariables")
    assert variables is not None and len(variables) > 0
    for v in variables:
        assert v.get("description"), f"{name}: variable {v.get('name')} has no description"


def test_rebuilds_only_when_a_source_is_newer(test_fmu):
    path = test_fmu("Loop2")
    out_dir = path.parent  # the session's folder, whose shared objects are already compiled
    stamp = path.stat().st_mtime_ns
    assert build("Loop2", out_dir).stat().st_mtime_ns == stamp  # up to date: not rebuilt
    old = min(p.stat().st_mtime for p in sources("Loop2")) - 10
    os.utime(path, (old, old))  # now older than its sources
    assert build("Loop2", out_dir).stat().st_mtime > old + 5
    assert not list(out_dir.glob("*.part"))  # the temporary file was renamed
    assert validate_fmu(str(path)) == []


# ---------------------------------------------------------------------------------------------
# FMI 2.0 Co-Simulation


def test_types2_feedthrough_and_counter(test_fmu):
    signals = np.array(
        [(0.0, 1.5, 3, True, 2), (0.5, 1.5, 3, True, 2), (0.5, -2.0, -7, False, 3),
         (1.0, -2.0, -7, False, 3)],
        dtype=[("time", float), ("u_real", float), ("u_int", np.int32), ("u_bool", np.bool_),
               ("u_enum", np.int32)],
    )
    r = simulate_fmu(str(test_fmu("Types2")), input=signals, output_interval=0.1,
                     start_values={"gain": 3.0, "int_offset": 100},
                     output=["y_real", "y_int", "y_bool", "y_enum", "counter", "toggle", "t_out"])
    for row in r:
        t = row["time"]
        # FMPy sets the inputs at the start of a step and records at its end: the row at t > 0
        # shows the direct feedthrough of the inputs at t - 0.1 (the input jumps at t = 0.5)
        first = t <= 0.5 + 1e-9
        u_real, u_int, u_bool, u_enum = (1.5, 3, True, 2) if first else (-2, -7, False, 3)
        assert row["y_real"] == pytest.approx(3.0 * u_real + 0.5)
        assert row["y_int"] == u_int + 100
        assert row["y_bool"] == (not u_bool)
        assert row["y_enum"] == u_enum
        n = round(t / 0.1)
        assert row["counter"] == n
        assert row["toggle"] == (n % 2 == 1)
        assert row["t_out"] == pytest.approx(t, abs=1e-12)


def test_types2_strings_and_refusals(test_fmu, tmp_path):
    log = Log()
    fmu, vr = _instance(test_fmu("Types2"), tmp_path, log=log)
    fmu.setupExperiment(startTime=0.0)
    fmu.setString([vr["prefix"]], ["<<"])
    fmu.enterInitializationMode()
    fmu.setString([vr["u_str"]], ["hello"])
    fmu.exitInitializationMode()
    assert fmu.getString([vr["y_str"], vr["label"]]) == [b"<<hello", b"step 0"]
    assert fmu.getBoolean([vr["flag"]]) == [True]
    fmu.doStep(0.0, 0.1)
    fmu.doStep(0.1, 0.1)
    assert fmu.getString([vr["label"]]) == [b"step 2"]
    assert fmu.getInteger([vr["counter"]]) == [2]
    fmu.setString([vr["u_str"]], ["x" * 255])  # the longest string it keeps
    assert fmu.getString([vr["y_str"]]) == [b"<<" + b"x" * 253]  # cut at 255 bytes
    _expect_error(fmu.setString, [vr["u_str"]], ["x" * 256])
    assert "at most 255" in log.text(3)
    fmu.freeInstance()

    # an enumeration value that is not an item, and setting an output, are refused
    for what, values, message in [("u_enum", [7], "not an item"),
                                  ("y_int", [1], "cannot be set")]:
        log = Log()
        fmu, vr = _instance(test_fmu("Types2"), tmp_path, log=log)
        fmu.setupExperiment(startTime=0.0)
        _expect_error(fmu.setInteger, [vr[what]], values)
        assert message in log.text(3)
        fmu.freeInstance()


def test_feedthrough2_exact_exponential(test_fmu):
    u, k, tau, x0 = 1.5, 2.0, 0.5, 1.0
    signals = np.array([(0.0, u), (2.0, u)], dtype=[("time", float), ("u", float)])
    r = simulate_fmu(str(test_fmu("Feedthrough2")), input=signals, output_interval=0.01,
                     output=["y_direct", "x"])
    t = r["time"]
    assert len(t) == 201
    np.testing.assert_allclose(r["x"], u * tau + (x0 - u * tau) * np.exp(-t / tau),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["y_direct"], k * u, rtol=0, atol=1e-15)


def test_feedthrough2_fmu_state_round_trip(test_fmu, tmp_path):
    fmu, vr = _instance(test_fmu("Feedthrough2"), tmp_path)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([vr["u"]], [1.0])
    fmu.doStep(0.0, 0.1)
    state = fmu.getFMUstate()
    blob = fmu.serializeFMUstate(state)
    fmu.doStep(0.1, 0.1)
    x_at_02 = fmu.getReal([vr["x"]])[0]
    fmu.setFMUstate(state)  # back to t = 0.1: the step can be repeated
    fmu.doStep(0.1, 0.1)
    assert fmu.getReal([vr["x"]])[0] == x_at_02
    restored = fmu.deSerializeFMUstate(blob)
    fmu.setFMUstate(restored)
    fmu.doStep(0.1, 0.1)
    assert fmu.getReal([vr["x"]])[0] == x_at_02
    fmu.freeFMUstate(state)
    fmu.freeFMUstate(restored)
    fmu.terminate()
    fmu.freeInstance()


def test_loop2_single_instance_and_fixed_point(test_fmu, tmp_path):
    signals = np.array([(0.0, 2.0), (1.0, 2.0)], dtype=[("time", float), ("u", float)])
    r = simulate_fmu(str(test_fmu("Loop2")), input=signals, start_values={"a": -3.0, "b": 0.25},
                     output=["y"])
    np.testing.assert_array_equal(r["y"], -3.0 * 2.0 + 0.25)

    # two instances in a loop, iterated to the fixed point at t = 0 (Initialization Mode)
    a1, b1, a2, b2 = 0.5, 1.0, -0.4, 2.0
    fmus = []
    for a, b in [(a1, b1), (a2, b2)]:
        fmu, vr = _instance(test_fmu("Loop2"), tmp_path)
        fmu.setupExperiment(startTime=0.0)
        fmu.setReal([vr["a"], vr["b"]], [a, b])
        fmu.enterInitializationMode()
        fmus.append(fmu)
    y1 = y2 = 0.0
    for _ in range(60):
        fmus[0].setReal([vr["u"]], [y2])
        y1 = fmus[0].getReal([vr["y"]])[0]
        fmus[1].setReal([vr["u"]], [y1])
        y2 = fmus[1].getReal([vr["y"]])[0]
    assert y1 == pytest.approx((a1 * b2 + b1) / (1 - a1 * a2), abs=1e-12)
    assert y2 == pytest.approx(a2 * y1 + b2, abs=1e-12)
    for fmu in fmus:
        fmu.freeInstance()


def test_stop2_discards_and_reports_terminated(test_fmu, tmp_path):
    # FMPy: on fmi2Discard it asks fmi2Terminated; when true it records a last row at
    # fmi2LastSuccessfulTime and stops
    r = simulate_fmu(str(test_fmu("Stop2")), output_interval=0.15, output=["y", "counter"])
    assert r["time"][-1] == pytest.approx(0.5)
    assert r["y"][-1] == pytest.approx(0.5)
    assert r["counter"][-1] == 4  # 0.15, 0.3, 0.45 and the cut step to 0.5

    log = Log()
    fmu, vr = _instance(test_fmu("Stop2"), tmp_path, log=log)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 0.25)
    fmu.doStep(0.25, 0.25)  # ends exactly at t_stop: not past it
    _expect_error(fmu.doStep, 0.5, 0.25, status=2)  # fmi2Discard
    assert "t_stop = 0.5 reached" in log.text(2)
    assert bool(fmu.getBooleanStatus(fmpy.fmi2.fmi2Terminated)) is True
    assert fmu.getRealStatus(fmpy.fmi2.fmi2LastSuccessfulTime) == 0.5
    assert fmu.getReal([vr["y"]]) == [0.5]
    _expect_error(fmu.doStep, 0.5, 0.25)  # no more steps after a discard (state Step Failed)
    fmu.freeInstance()


def test_stop3_terminate_simulation(test_fmu, tmp_path):
    path = str(test_fmu("Stop3"))
    # Without early return FMPy records the last row at the requested communication point
    # (0.6) although the FMU stopped at 0.5: it uses lastSuccessfulTime only with earlyReturn.
    r = simulate_fmu(path, output_interval=0.15, output=["y", "counter"])
    assert r["time"][-1] == pytest.approx(0.6)
    assert r["y"][-1] == pytest.approx(0.5)
    assert r["counter"][-1] == 4
    r = simulate_fmu(path, output_interval=0.15, output=["y"], early_return_allowed=True)
    assert r["time"][-1] == pytest.approx(0.5)
    assert r["y"][-1] == pytest.approx(0.5)

    fmu, vr = _instance(test_fmu("Stop3"), tmp_path, early_return_allowed=True)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    assert fmu.doStep(0.0, 0.4) == (False, False, False, 0.4)
    event, terminate, early, reached = fmu.doStep(0.4, 0.4)
    assert (event, terminate, early, reached) == (False, True, True, 0.5)
    fmu.terminate()
    fmu.freeInstance()


_CHILD = """
import sys
import threading
from fmpy import simulate_fmu
path, mode = sys.argv[1], int(sys.argv[2])
def log(*args):
    print("LOG", args[-1].decode(), flush=True)
try:
    simulate_fmu(path, start_values={"mode": mode, "fault_time": 0.3}, stop_time=1.0,
                 output_interval=0.1, logger=log, debug_logging=True)
except Exception as exc:
    print("FMU-ERROR", exc, flush=True)
    sys.exit(5)
print("COMPLETED", flush=True)
"""


def _child(path: Path, mode: int, marker: Path | None = None) -> subprocess.Popen:
    env = dict(os.environ)
    env.pop("WMR_TEST_CONSTRUCTOR_MARKER", None)
    if marker is not None:
        env["WMR_TEST_CONSTRUCTOR_MARKER"] = str(marker)
    return subprocess.Popen([sys.executable, "-c", _CHILD, str(path), str(mode)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


#: mode -> (allowed exit statuses, whether the child gets to print COMPLETED)
_FAULTS = {
    0: ({0}, True),
    1: ({-11, 139}, False),  # SIGSEGV (-11 from Popen, 139 through a shell)
    2: ({-6, 134}, False),  # SIGABRT
    3: ({0}, False),  # exit(0) from inside doStep: COMPLETED is never printed
    5: ({5}, False),  # fmi2Error / fmi3Error: FMPy raises, the child exits with 5
    6: ({3}, False),
}
_HANG = 4


@pytest.fixture(scope="module")
def fault_children(test_fmu, tmp_path_factory):
    """Every Faults2 / Faults3 child process, all started at once so that they run side by
    side: ``{(name, mode): (process, marker file)}``."""
    markers = tmp_path_factory.mktemp("markers")
    children = {}
    for name in ("Faults2", "Faults3"):
        for mode in (*_FAULTS, _HANG):
            marker = markers / f"{name}-{mode}.txt"
            children[name, mode] = (_child(test_fmu(name), mode, marker), marker)
    yield children
    for child, _ in children.values():
        if child.poll() is None:
            child.kill()
        child.communicate()


@pytest.mark.parametrize("name", ["Faults2", "Faults3"])
@pytest.mark.parametrize("mode", sorted(_FAULTS))
def test_faults_in_a_child_process(fault_children, name, mode):
    child, marker = fault_children[name, mode]
    out, _ = child.communicate(timeout=60)
    codes, completed = _FAULTS[mode]
    assert child.returncode in codes, out
    assert ("COMPLETED" in out) == completed, out
    if mode == 5:
        assert "fault mode 5: doStep at t = 0.3 fails on purpose" in out
    # the library constructor ran in that child, before anything else
    assert marker.read_text() == f"{name} loaded in pid {child.pid}\n"


@pytest.mark.parametrize("name", ["Faults2", "Faults3"])
def test_faults_hang_is_killed_by_a_timeout(fault_children, name):
    child, _ = fault_children[name, _HANG]
    watchdog = threading.Timer(60, child.kill)  # never block the suite if the child misbehaves
    watchdog.start()
    try:
        assert child.stdout is not None
        for line in child.stdout:  # wait until the FMU says it starts to hang
            if "fault mode 4 at t = 0.3" in line:
                break
        else:
            pytest.fail(f"{name} ended before hanging (exit status {child.wait()})")
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=0.5)
    finally:
        watchdog.cancel()
        child.kill()
        child.wait()
    assert child.returncode == -9


def test_null_instance2_refuses_and_survives_null(test_fmu, tmp_path):
    log = Log()
    with pytest.raises(Exception, match="Failed to instantiate"):
        _instance(test_fmu("NullInstance2"), tmp_path, log=log)
    assert log.records[0][0] == 3
    assert log.records[0][2].startswith("NullInstance2 refuses to instantiate: ")

    unzip = tmp_path / "unzip-NullInstance2"
    md = read_model_description(str(unzip))
    fmu = fmpy.fmi2.FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                              modelIdentifier="NullInstance2")
    c = None  # what fmi2Instantiate returned
    vr = (fmpy.fmi2.fmi2ValueReference * 1)(1)
    value = (fmpy.fmi2.fmi2Real * 1)()
    calls = [
        (fmu.fmi2SetupExperiment, (c, 0, 0.0, 0.0, 0, 1.0)),
        (fmu.fmi2EnterInitializationMode, (c,)),
        (fmu.fmi2ExitInitializationMode, (c,)),
        (fmu.fmi2GetReal, (c, vr, 1, value)),
        (fmu.fmi2SetReal, (c, vr, 1, value)),
        (fmu.fmi2DoStep, (c, 0.0, 0.1, 1)),
        (fmu.fmi2Terminate, (c,)),
        (fmu.fmi2Reset, (c,)),
        (fmu.fmi2SetDebugLogging, (c, 1, 0, None)),
    ]
    for function, args in calls:
        _expect_error(function, *args)
    # the Model Exchange functions (FMPy's FMU2Slave does not wrap them) and a few more
    buf = (ctypes.c_double * 4)()
    raw = [
        ("fmi2EnterEventMode", (c,)),
        ("fmi2NewDiscreteStates", (c, buf)),
        ("fmi2SetTime", (c, ctypes.c_double(1.0))),
        ("fmi2GetDerivatives", (c, buf, 1)),
        ("fmi2GetContinuousStates", (c, buf, 1)),
        ("fmi2GetFMUstate", (c, ctypes.byref(ctypes.c_void_p()))),
        ("fmi2GetBooleanStatus", (c, 3, ctypes.byref(ctypes.c_int()))),
        ("fmi2CancelStep", (c,)),
    ]
    for name, args in raw:
        function = getattr(fmu.dll, name)
        function.restype = ctypes.c_int
        assert function(*args) == 3, name
    fmu.fmi2FreeInstance(c)  # ignored, no crash
    fmu.freeLibrary()


def test_once2_refuses_a_second_live_instance(test_fmu, tmp_path):
    first, vr = _instance(test_fmu("Once2"), tmp_path)
    log = Log()
    with pytest.raises(Exception, match="Failed to instantiate"):
        _instance(test_fmu("Once2"), tmp_path, log=log)
    assert "another instance is alive in this process" in log.text(3)
    first.setupExperiment(startTime=0.0)
    first.enterInitializationMode()
    first.exitInitializationMode()
    first.doStep(0.0, 0.5)
    assert first.getReal([vr["y"]]) == [0.5]
    first.terminate()
    first.freeInstance()
    again, _ = _instance(test_fmu("Once2"), tmp_path)  # the first one is gone: allowed
    again.freeInstance()


def test_fixed_step2_refuses_other_step_sizes(test_fmu, tmp_path):
    path = str(test_fmu("FixedStep2"))
    r = simulate_fmu(path, output=["y"])  # DefaultExperiment stepSize 0.1
    assert len(r) == 11
    np.testing.assert_allclose(r["y"], r["time"], atol=1e-12)
    with pytest.raises(FMICallException):
        simulate_fmu(path, output_interval=0.05)

    log = Log()
    fmu, _ = _instance(test_fmu("FixedStep2"), tmp_path, log=log)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 0.1)
    _expect_error(fmu.doStep, 0.1, 0.2)
    assert "accepts only communicationStepSize = 0.1" in log.text(3)
    _expect_error(fmu.doStep, 0.1, 0.1)  # after fmi2Error the instance is in state Error
    assert "not allowed in state Error" in log.text(3)
    fmu.freeInstance()


def test_experiment2_sees_start_and_stop(test_fmu):
    path = str(test_fmu("Experiment2"))
    r = simulate_fmu(path, output=["start_seen", "stop_seen", "y"])  # the DefaultExperiment
    assert r["time"][0] == 1.0 and r["time"][-1] == 3.0 and len(r) == 9  # stepSize 0.25
    assert set(r["start_seen"]) == {1.0} and set(r["stop_seen"]) == {3.0}
    np.testing.assert_allclose(r["y"], r["time"], atol=1e-12)
    r = simulate_fmu(path, start_time=0.5, stop_time=2.0, set_stop_time=False,
                     output=["start_seen", "stop_seen"])
    assert set(r["start_seen"]) == {0.5} and set(r["stop_seen"]) == {-1.0}


# The structured naming convention of FMI 2.0 (section 2.2.9), written out: a q-name may hold
# a double quote only as the escape \" (FMPy's own grammar check is looser than this).
_QCHAR = r"[A-Za-z0-9_!#$%&()*+,\-./:;<>=?@\[\]^{}|~ ]"
_BNAME = rf"(?:[A-Za-z_][A-Za-z0-9_]*|'(?:{_QCHAR}|\\['\"?\\abfnrtv])+')"
_IDENT = rf"{_BNAME}(?:\[\d+(?:,\d+)*\])?(?:\.{_BNAME}(?:\[\d+(?:,\d+)*\])?)*"
_STRUCTURED = re.compile(rf"(?:{_IDENT}|der\({_IDENT}(?:,\d+)?\))\Z")


def test_names2_structured_names(test_fmu):
    path = str(test_fmu("Names2"))
    md = read_model_description(path)
    names = [v.name for v in md.modelVariables]
    assert names == ["time", "pos[1,1]", "pos[1,2]", "pos[2,1]", "pos[2,2]", "'x,y'",
                     "'say \\\"hi\\\"'", "u", "'u copy'"]
    assert all(_STRUCTURED.match(n) for n in names)
    assert not _STRUCTURED.match("'say \"hi\"'")  # the bare quotes would not be legal
    signals = np.array([(0.0, 4.0), (1.0, 4.0)], dtype=[("time", float), ("u", float)])
    r = simulate_fmu(path, input=signals, output=names[1:])
    t = r["time"]
    for i in (1, 2):
        for j in (1, 2):
            np.testing.assert_allclose(r[f"pos[{i},{j}]"], 10 * i + j + t, atol=1e-12)
    np.testing.assert_array_equal(r["'x,y'"], 42.0)
    np.testing.assert_allclose(r["'say \\\"hi\\\"'"], 2 * t, atol=1e-12)
    np.testing.assert_array_equal(r["'u copy'"], 4.0)


# ---------------------------------------------------------------------------------------------
# Model Exchange


def _bounce_times(g=9.81, e=0.7, h0=1.0, v_min=0.1) -> list[float]:
    """Impact times of the ball until it rests (the rebound speed falls below v_min)."""
    t1 = math.sqrt(2 * h0 / g)
    v1 = g * t1
    times, speed = [t1], v1
    while e * speed >= v_min:
        times.append(times[-1] + 2 * e * speed / g)
        speed *= e
    return times


@pytest.mark.parametrize("name", ["BouncingBall2", "BouncingBall3"])
def test_bouncing_ball_impact_times(test_fmu, name):
    r = simulate_fmu(str(test_fmu(name)), fmi_type="ModelExchange", relative_tolerance=1e-9,
                     output=["h", "v"])
    expected = _bounce_times()
    assert len(expected) == 11
    events = _event_times(r)
    assert len(events) == len(expected)
    np.testing.assert_allclose(events, expected, rtol=0, atol=1e-6)
    assert r["time"][-1] == 3.0
    assert r["h"][-1] == 0.0 and r["v"][-1] == 0.0  # at rest, no Zeno
    assert np.all(r["h"] >= -1e-9)


def test_stiff2_closed_form(test_fmu):
    r = simulate_fmu(str(test_fmu("Stiff2")), fmi_type="ModelExchange", relative_tolerance=1e-8,
                     output=["x1", "x2"])
    t, k = r["time"], 1e4
    np.testing.assert_allclose(r["x1"], (k * np.exp(-t) - np.exp(-k * t)) / (k - 1), rtol=1e-6)
    np.testing.assert_allclose(r["x2"], np.exp(-k * t), rtol=0, atol=1e-6)


def test_time_events2_triangle_wave(test_fmu):
    r = simulate_fmu(str(test_fmu("TimeEvents2")), fmi_type="ModelExchange",
                     start_values={"period": 0.2}, output=["x", "rate"])
    events = _event_times(r)
    np.testing.assert_allclose(events, [0.2, 0.4, 0.6, 0.8, 1.0], rtol=0, atol=1e-12)
    for k, te in enumerate(events, start=1):
        at = r[r["time"] == te]
        np.testing.assert_allclose(at["x"], 0.2 if k % 2 else 0.0, rtol=0, atol=1e-12)
        assert list(at["rate"]) == [(-1.0) ** (k - 1), (-1.0) ** k]  # before, after the event
    t = r["time"]
    phase = np.mod(t, 0.4)
    np.testing.assert_allclose(r["x"], np.where(phase <= 0.2, phase, 0.4 - phase), atol=1e-9)


@pytest.mark.parametrize("fmi_type", ["ModelExchange", "CoSimulation"])
def test_integrator2_constant_input(test_fmu, fmi_type):
    gain, x0, u = -2.0, 1.0, 0.75
    signals = np.array([(0.0, u), (1.0, u)], dtype=[("time", float), ("u", float)])
    r = simulate_fmu(str(test_fmu("Integrator2")), fmi_type=fmi_type, input=signals,
                     start_values={"gain": gain, "x0": x0}, output=["y"])
    np.testing.assert_allclose(r["y"], x0 + gain * u * r["time"], rtol=0, atol=1e-9)


def test_overlap2_alone_never_overlaps(test_fmu):
    """One thread (FMPy's loop): y = u t and overlap stays 1; the master's thread tests
    (tests/test_parallel.py) see it reach 2 when steps do run together."""
    r = simulate_fmu(str(test_fmu("Overlap2")), fmi_type="CoSimulation", stop_time=0.2,
                     output_interval=0.01, start_values={"u": 1.5, "hold_us": 10.0},
                     output=["y", "overlap"])
    np.testing.assert_allclose(r["y"], 1.5 * r["time"], rtol=0, atol=1e-12)
    assert set(r["overlap"][1:]) == {1.0}


def test_integrator2_pair_in_a_loop(test_fmu, tmp_path):
    """Two instances wired y1 -> u2, y2 -> u1 (gains 1 and -1, x0 = 0 and 1): x1' = x2,
    x2' = -x1. The closed forms of the Jacobi and Gauss-Seidel masters are in the README."""
    h, n = 0.1, 50
    for scheme in ("jacobi", "gauss-seidel"):
        pair = []
        for gain, x0 in [(1.0, 0.0), (-1.0, 1.0)]:
            fmu, vr = _instance(test_fmu("Integrator2"), tmp_path)
            fmu.setupExperiment(startTime=0.0)
            fmu.setReal([vr["gain"], vr["x0"]], [gain, x0])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            pair.append(fmu)
        (a, b), u, y = pair, vr["u"], vr["y"]
        for k in range(n):
            t = k * h
            if scheme == "jacobi":
                y1, y2 = a.getReal([y])[0], b.getReal([y])[0]
                a.setReal([u], [y2])
                b.setReal([u], [y1])
                a.doStep(t, h)
                b.doStep(t, h)
            else:
                a.setReal([u], b.getReal([y]))
                a.doStep(t, h)
                b.setReal([u], a.getReal([y]))
                b.doStep(t, h)
        x1, x2 = a.getReal([y])[0], b.getReal([y])[0]
        if scheme == "jacobi":
            r, phi = (1 + h * h) ** (n / 2), n * math.atan(h)
            expected = (r * math.sin(phi), r * math.cos(phi))
        else:
            theta, amp = math.acos(1 - h * h / 2), 1 / math.sqrt(1 - h * h / 4)
            expected = (amp * math.sin(n * theta), amp * math.cos((n + 0.5) * theta))
        assert (x1, x2) == pytest.approx(expected, abs=1e-12), scheme
        for fmu in pair:
            fmu.freeInstance()


# ---------------------------------------------------------------------------------------------
# FMI 3.0


def test_types3_every_type_round_trips(test_fmu, tmp_path):
    log = Log()
    fmu, vr = _instance(test_fmu("Types3"), tmp_path, log=log)
    cases = [  # (suffix, getter/setter type, values that span the type)
        ("f32", "Float32", [np.float32(3.25), np.float32(-1.5e38)]),
        ("f64", "Float64", [math.pi, -1.7976931348623157e308]),
        ("i8", "Int8", [-128, 127]),
        ("u8", "UInt8", [0, 255]),
        ("i16", "Int16", [-32768, 32767]),
        ("u16", "UInt16", [0, 65535]),
        ("i32", "Int32", [-2**31, 2**31 - 1]),
        ("u32", "UInt32", [0, 2**32 - 1]),
        ("i64", "Int64", [-2**63, 2**63 - 1]),
        ("u64", "UInt64", [0, 2**64 - 1]),
        ("enum", "Int64", [3, 1]),
    ]
    fmu.setBinary([vr["blob"]], [b"\x00\x01\x02"])  # a fixed parameter: before initialization
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    assert fmu.getBinary([vr["blob"]]) == [b"\x00\x01\x02"]
    assert fmu.getUInt32([vr["blob_size"]]) == [3]
    for step in range(2):
        for suffix, kind, values in cases:
            getattr(fmu, f"set{kind}")([vr[f"u_{suffix}"]], [values[step]])
        fmu.setBoolean([vr["u_bool"]], [step == 0])
        fmu.setString([vr["u_str"]], [f"string {step} é"])
        fmu.doStep(0.1 * step, 0.1)  # FMI 3: no fmi3Get after fmi3Set without a step between
        for suffix, kind, values in cases:
            assert getattr(fmu, f"get{kind}")([vr[f"y_{suffix}"]]) == [values[step]], suffix
        assert fmu.getBoolean([vr["y_bool"]]) == [step != 0]
        assert fmu.getString([vr["y_str"]]) == [f"string {step} é"]
        assert fmu.getUInt32([vr["counter"]]) == [step + 1]
    fmu.setFloat64([vr["u_f64"]], [1.0])
    _expect_error(fmu.getFloat64, [vr["y_f64"]])  # get right after set in Step Mode
    assert "not allowed (FMI 3.0, State: Step Mode)" in log.text(3)
    _expect_error(fmu.doStep, 0.2, 0.1)  # after fmi3Error the instance is Terminated
    assert "not allowed in state Terminated" in log.text(3)
    fmu.freeInstance()

    log = Log()
    fmu, vr = _instance(test_fmu("Types3"), tmp_path, log=log)
    fmu.enterInitializationMode(startTime=0.0)
    _expect_error(fmu.setInt64, [vr["u_enum"]], [4])
    assert "not an item of the enumeration Color" in log.text(3)
    fmu.freeInstance()


def test_arrays3_elements_and_structural_parameter(test_fmu, tmp_path):
    log = Log()
    fmu, vr = _instance(test_fmu("Arrays3"), tmp_path, log=log)
    _expect_error(fmu.setUInt64, [vr["n"]], [5])  # only in Configuration Mode
    assert "can only be set in Configuration Mode" in log.text(3)
    fmu.freeInstance()

    fmu, vr = _instance(test_fmu("Arrays3"), tmp_path)
    assert fmu.getFloat64([vr["u"]], nValues=3) == [1.0, 2.0, 3.0]  # start values
    fmu.fmi3EnterConfigurationMode(fmu.component)
    fmu.setUInt64([vr["n"]], [5])
    fmu.fmi3ExitConfigurationMode(fmu.component)
    fmu.setFloat64([vr["gains"]], [0.5, -1.0, 4.0])
    fmu.enterInitializationMode(startTime=0.0)
    fmu.setFloat64([vr["u"]], [1.0, -2.0, 3.5, 0.0, 10.0])
    fmu.exitInitializationMode()
    assert fmu.getFloat64([vr["y"]], nValues=5) == [2.0, -4.0, 7.0, 0.0, 20.0]
    _expect_error(fmu.getFloat64, [vr["y"]], 3)  # nValues must match the 5 elements
    fmu.freeInstance()

    fmu, vr = _instance(test_fmu("Arrays3"), tmp_path)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    for i in range(3):
        fmu.doStep(0.25 * i, 0.25)
    t = 0.75
    assert fmu.getFloat64([vr["M"]], nValues=6) == pytest.approx(
        [11 + t, 12 + t, 13 + t, 21 + t, 22 + t, 23 + t], abs=1e-15)  # row-major 2x3
    assert fmu.getInt32([vr["idx"]], nValues=3) == [3, 6, 9]
    assert fmu.getFloat64([vr["g_out"]], nValues=3) == pytest.approx([t, 2 * t, 3 * t])
    got = fmu.getFloat64([vr["y"], vr["M"], vr["time"]], nValues=3 + 6 + 1)
    assert got[:3] == [2.0, 4.0, 6.0] and got[-1] == t  # several arrays in one call
    fmu.terminate()
    fmu.freeInstance()

    # FMPy's recorder reshapes the arrays
    r = simulate_fmu(str(test_fmu("Arrays3")), output=["y", "M", "idx"], output_interval=0.5)
    assert r["M"].shape == (3, 2, 3)
    np.testing.assert_allclose(r["M"][-1], [[12, 13, 14], [22, 23, 24]])
    np.testing.assert_array_equal(r["idx"][-1], [2, 4, 6])
    np.testing.assert_array_equal(r["y"][-1], [2, 4, 6])


def test_arrays3_fmu_state_round_trip(test_fmu, tmp_path):
    fmu, vr = _instance(test_fmu("Arrays3"), tmp_path)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 0.1)
    state = fmu.getFMUState()
    blob = fmu.serializeFMUState(state)
    fmu.doStep(0.1, 0.1)
    assert fmu.getUInt32([vr["counter"]]) == [2]
    copy = fmu.deserializeFMUState(blob)
    fmu.setFMUState(copy)  # back to t = 0.1, one step done
    assert fmu.getUInt32([vr["counter"]]) == [1]
    assert fmu.getFloat64([vr["time"]]) == [0.1]
    fmu.doStep(0.1, 0.1)  # the step can be repeated
    assert fmu.getInt32([vr["idx"]], nValues=3) == [2, 4, 6]
    fmu.freeFMUState(state)
    fmu.freeFMUState(copy)
    fmu.terminate()
    fmu.freeInstance()


def test_arrays3_refuses_n_out_of_range(test_fmu, tmp_path):
    log = Log()
    fmu, vr = _instance(test_fmu("Arrays3"), tmp_path, log=log)
    fmu.fmi3EnterConfigurationMode(fmu.component)
    _expect_error(fmu.setUInt64, [vr["n"]], [9])
    assert "must be in 1..8" in log.text(3)
    fmu.freeInstance()


def test_scheduled3_instantiates_as_scheduled_execution(test_fmu, tmp_path):
    md = read_model_description(str(test_fmu("Scheduled3")))
    assert md.scheduledExecution is not None
    assert md.coSimulation is None and md.modelExchange is None
    with pytest.raises(Exception, match="not supported"):
        simulate_fmu(str(test_fmu("Scheduled3")))  # FMPy simulates only ME and CS
    fmu, vr = _instance(test_fmu("Scheduled3"), tmp_path, fmi_type="ScheduledExecution")
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    for t in (0.0, 0.1, 0.35):
        fmu.activateModelPartition(vr["tick"], t)
    assert fmu.getInt32([vr["count"]]) == [3]
    assert fmu.getFloat64([vr["y"]]) == [0.35]
    fmu.terminate()
    fmu.freeInstance()


def test_clocked3_needs_event_mode_and_counts_ticks(test_fmu, tmp_path):
    log = Log()
    with pytest.raises(Exception, match="Failed to instantiate"):
        _instance(test_fmu("Clocked3"), tmp_path, log=log)
    assert "needs eventModeUsed = true" in log.text(3)

    fmu, vr = _instance(test_fmu("Clocked3"), tmp_path, event_mode_used=True)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()  # to Event Mode, since eventModeUsed
    fmu.setClock([vr["tick"]], [True])
    assert fmu.updateDiscreteStates()[0] is False
    assert fmu.getClock([vr["tick"]]) == [False]  # deactivated after the update
    fmu.enterStepMode()
    fmu.doStep(0.0, 0.1)
    fmu.enterEventMode()
    fmu.setClock([vr["tick"]], [True])
    fmu.updateDiscreteStates()
    fmu.enterStepMode()
    assert fmu.getFloat64([vr["ticks"]]) == [2.0]
    fmu.terminate()
    fmu.freeInstance()


# ---------------------------------------------------------------------------------------------
# the state machine and its messages


def test_state_machine_refusals_are_logged(test_fmu, tmp_path):
    log = Log()
    fmu, vr = _instance(test_fmu("Loop2"), tmp_path, log=log)
    _expect_error(fmu.doStep, 0.0, 0.1)
    assert "fmi2DoStep is not allowed in state Instantiated (allowed in: Step Complete)" \
        in log.text(3)
    fmu.reset()  # allowed in state Error: back to Instantiated
    fmu.setupExperiment(startTime=0.0, stopTime=1.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    _expect_error(fmu.doStep, 0.5, 0.1)  # not the FMU's time
    assert "is not the FMU's time" in log.text(3)
    fmu.reset()
    fmu.setupExperiment(startTime=0.0, stopTime=1.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    _expect_error(fmu.doStep, 0.0, 1.5)  # past the stop time
    assert "goes past the stop time" in log.text(3)
    fmu.freeInstance()

    log = Log()
    me, _ = _instance(test_fmu("BouncingBall2"), tmp_path, fmi_type="ModelExchange", log=log)
    me.setupExperiment(startTime=0.0)
    me.enterInitializationMode()
    _expect_error(me.enterContinuousTimeMode)
    assert "not allowed in state Initialization Mode (allowed in: Event Mode)" in log.text(3)
    me.freeInstance()

