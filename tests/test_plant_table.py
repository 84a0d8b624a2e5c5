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
from wmr_components.plants import WMR_DEFAULTS, PythonRobotPlant
from wmr_components.robot_model import RobotParameters
from wmr_fmus.plant_table import TABLE_PATH, table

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
    if "time" in by_name:
        assert by_name["time"].valueReference == T.time_vr
    outputs = {v.variable.name: v for v in md.outputs}
    for row in T.outputs:
        deps = sorted(d.name for d in (outputs[row.name].dependencies or []))
        assert deps == sorted(row.depends), row.name


@pytest.mark.parametrize("fmu_fixture", ["wmr_fmu", "wmr3_fmu"])
def test_model_exchange_structure_states_the_table(fmu_fixture, request):
    """Model exchange: the derivatives (in the order of the state vector), the states they
    belong to, their dependencies and the initial unknowns are the table's."""
    from fmpy import read_model_description

    md = read_model_description(str(request.getfixturevalue(fmu_fixture)))
    assert md.modelExchange is not None
    assert md.numberOfContinuousStates == len(T.derivatives)
    assert [u.variable.name for u in md.derivatives] == [d.name for d in T.derivatives]
    for u, row in zip(md.derivatives, T.derivatives, strict=True):
        assert u.variable.derivative.name == row.state, row.name
        assert u.variable.causality == "local" and u.variable.initial == "calculated"
        assert sorted(d.name for d in u.dependencies) == sorted(row.depends), row.name
    for row in T.states:
        v = next(v for v in md.modelVariables if v.name == row.name)
        assert (v.causality, v.variability, v.initial) == ("local", "continuous", "calculated")
    expected = [v.name for v in (*T.outputs, *T.states, *T.derivatives)]
    assert sorted(u.variable.name for u in md.initialUnknowns) == sorted(expected)
    assert all(u.dependencies is None for u in md.initialUnknowns)


def test_c_state_vector_is_the_tables(wmr_fmu):
    """The C code maps the table's states and derivatives to the state vector in the
    table's order: each state's variable reads its element of the vector, each
    derivative's variable the element of the derivatives."""
    import ctypes

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Model

    n = len(T.derivatives)
    with tempfile.TemporaryDirectory() as unzip:
        zipfile.ZipFile(wmr_fmu).extractall(unzip)
        md = read_model_description(str(wmr_fmu))
        f = FMU2Model(guid=md.guid, unzipDirectory=unzip, modelIdentifier="WMR",
                      instanceName="states")
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal([T.parameter("L_a").vr], [0.01])
        f.exitInitializationMode()
        f.newDiscreteStates()
        f.enterContinuousTimeMode()
        x = [0.5 + k for k in range(n)]
        f.setContinuousStates((ctypes.c_double * n)(*x), n)
        dx = (ctypes.c_double * n)()
        f.getDerivatives(dx, n)
        states = f.getReal([v.vr for v in T.continuous_states])
        derivatives = f.getReal([d.vr for d in T.derivatives])
        f.terminate()
        f.freeInstance()
    assert states == x
    assert derivatives == list(dx) and len(set(derivatives)) == n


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
    from wmr_fmus.unicycle.unicycle import PARAMETERS

    d = T.defaults()
    for name in ("r", "b", "K1", "K2", "R_a", "x0", "y0", "theta0", "v0", "h_max"):
        assert PARAMETERS[name][0] == d[name], name
    p = RobotParameters()
    assert PARAMETERS["tau_v"][0] == pytest.approx(p.mass * p.r**2 / (2 * p.K2), rel=1e-15)
    assert PARAMETERS["tau_w"][0] == pytest.approx(
        p.inertia * p.r**2 / (2 * p.b**2 * p.K2), rel=1e-15)


@pytest.mark.parametrize("old, new, match", [
    ('name = "b", vr = 1,', 'name = "b", vr = 7,', "value references must be"),
    # The value reference after the last output is FMI 3's time: not for a state.
    ('name = "i_r_state", vr = 36,', 'name = "i_r_state", vr = 35,',
     "value references must be"),
    ('state = "theta",', 'state = "nope",', "must name each continuous state once"),
    ('state = "i_l_state",', 'state = "i_r_state",', "must name each continuous state once"),
    ('depends = ["omega"], unit = "rad/s", description = "dtheta',
     'depends = ["w_r"], unit = "rad/s", description = "dtheta',
     "not all inputs or continuous states"),
    ('depends = ["v", "omega"], unit = "rad/s", description = "right wheel',
     'depends = ["m_c"], unit = "rad/s", description = "right wheel',
     "not all inputs or continuous states"),
], ids=["parameter vr", "time vr", "unknown state", "state twice", "derivative depends",
        "output depends"])
def test_table_refuses_a_broken_table(tmp_path, old, new, match):
    text = TABLE_PATH.read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    broken = tmp_path / "variables.toml"
    broken.write_text(text.replace(old, new), encoding="utf-8")
    with pytest.raises(ValueError, match=match):
        table.__wrapped__(broken)


def test_table_state_vector():
    assert [v.name for v in T.continuous_states] == ["x", "y", "theta", "v", "omega",
                                                    "i_r_state", "i_l_state"]
    assert T.time_vr == T.outputs[-1].vr + 1 == T.states[0].vr - 1
    assert [d.vr for d in T.derivatives] == list(range(T.states[-1].vr + 1,
                                                      T.states[-1].vr + 1 + len(T.derivatives)))
    assert all(T.derivative_of(v.name).state == v.name for v in T.continuous_states)
