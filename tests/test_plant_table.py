"""One table of the plant's variables: every place that states a default, a bound, a unit
or a value reference agrees with ``fmus/wmr/variables.toml``.

The model descriptions and ``config.h`` are generated from the table, so these tests
check the generator and the C code that consumes it (defaults read back from a live
instance, bounds enforced with the table's words), and the Python model that reads it.
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

import pytest

from components.plants import WMR_DEFAULTS, PythonRobotPlant
from components.robot_model import RobotParameters
from fmus.plant_table import TABLE_PATH, table

T = table()


def _bad_value(bound: str) -> float:
    """A value that violates the bound rule."""
    return 0.0 if bound == "> 0" else -1.0


@pytest.mark.parametrize("fmu_fixture", ["wmr_fmu", "wmr3_fmu"])
def test_model_descriptions_state_the_table(fmu_fixture, request):
    from fmpy import read_model_description

    md = read_model_description(str(request.getfixturevalue(fmu_fixture)))
    by_name = {v.name: v for v in md.modelVariables}
    for row in T.variables:
        v = by_name[row.name]
        assert v.valueReference == row.vr, row.name
        assert v.causality == row.causality, row.name
        expected_variability = ("tunable" if row.tunable else "fixed") \
            if row.causality == "parameter" else "continuous"
        assert v.variability == expected_variability, row.name
        assert (v.unit or "") == row.unit, row.name
        if row.start is not None:
            assert float(v.start) == row.start, row.name
        if row.bound is not None:
            assert float(v.min) == 0.0, row.name
    extra = set(by_name) - {r.name for r in T.variables} - {"time"}
    assert not extra, f"variables not in the table: {extra}"
    outputs = {v.variable.name: v for v in md.outputs}
    for row in T.outputs:
        deps = sorted(d.name for d in (outputs[row.name].dependencies or []))
        assert deps == sorted(row.depends), row.name


def _instance(fmu: Path, unzip: str):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="WMR",
                  instanceName="table")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    return f


def test_c_defaults_are_the_table(wmr_fmu):
    with tempfile.TemporaryDirectory() as unzip:
        zipfile.ZipFile(wmr_fmu).extractall(unzip)
        f = _instance(wmr_fmu, unzip)
        values = f.getReal([p.vr for p in T.parameters])
        f.exitInitializationMode()
        f.terminate()
        f.freeInstance()
    assert dict(zip(T.names(), values)) == T.defaults()


@pytest.mark.parametrize("name", [p.name for p in T.parameters if p.bound is not None])
def test_c_and_python_enforce_the_same_bound(name, wmr_fmu):
    from fmpy.fmi1 import FMICallException

    bad = _bad_value(T.parameter(name).bound)
    expected = T.check(name, bad)
    assert expected is not None and name in expected
    messages = []
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    with tempfile.TemporaryDirectory() as unzip:
        zipfile.ZipFile(wmr_fmu).extractall(unzip)
        md = read_model_description(str(wmr_fmu))
        f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="WMR",
                      instanceName="bounds")
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, cat, msg: messages.append(msg.decode()))
        f.instantiate(callbacks=cb)
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal([T.parameter(name).vr], [bad])
        with pytest.raises(FMICallException):
            f.exitInitializationMode()
        f.freeInstance()
    assert any(expected in m for m in messages), messages
    with pytest.raises(ValueError, match=expected.replace("+", r"\+")):
        PythonRobotPlant(**{name: bad})
    if name in T.names("physical"):
        with pytest.raises(ValueError, match=f"'{name}' must be {T.parameter(name).bound}"):
            RobotParameters(**{name: bad})


def test_python_model_reads_the_table():
    assert WMR_DEFAULTS == T.defaults()
    assert RobotParameters().as_dict() == T.defaults("physical")
    assert PythonRobotPlant.inputs == tuple(v.name for v in T.inputs)
    assert PythonRobotPlant.outputs == tuple(v.name for v in T.outputs)


def test_unicycle_defaults_follow_the_table():
    """The PythonFMU unicycle is a separate script (it may not import the project), so it
    states its defaults itself; they must be the WMR's, or derived from them."""
    from fmus.unicycle.unicycle import PARAMETERS

    d = T.defaults()
    for name in ("r", "b", "K1", "K2", "R_a", "x0", "y0", "theta0", "v0", "h_max"):
        assert PARAMETERS[name][0] == d[name], name
    p = RobotParameters()
    assert PARAMETERS["tau_v"][0] == pytest.approx(p.mass * p.r**2 / (2 * p.K2), rel=1e-15)
    assert PARAMETERS["tau_w"][0] == pytest.approx(
        p.inertia * p.r**2 / (2 * p.b**2 * p.K2), rel=1e-15)


def test_table_refuses_a_broken_table(tmp_path):
    text = TABLE_PATH.read_text(encoding="utf-8")
    broken = tmp_path / "variables.toml"
    broken.write_text(text.replace('name = "b", vr = 1,', 'name = "b", vr = 7,'),
                      encoding="utf-8")
    with pytest.raises(ValueError, match="value references must be"):
        table.__wrapped__(broken)
