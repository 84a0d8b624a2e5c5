"""Tests of the PythonFMU plant ``Unicycle.fmu`` built by ``wmr_fmus.unicycle.build``."""

from __future__ import annotations

import math
import shutil
import sys

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu
from wmr_fmus.unicycle import build

try:
    import pythonfmu  # noqa: F401
except ImportError:
    HAVE_PYTHONFMU = False
else:
    HAVE_PYTHONFMU = True
NO_PYTHONFMU = "pythonfmu is not installed (pip install pythonfmu), so Unicycle.fmu cannot be built"
needs_pythonfmu = pytest.mark.skipif(not HAVE_PYTHONFMU, reason=NO_PYTHONFMU)

R, B, K1, K2, R_A = 0.15, 0.75, 7.2, 2.592, 1.0
TAU_V = 38.0 * R**2 / (2 * K2)
TAU_W = 19.995 * R**2 / (2 * B**2 * K2)
STATE = ("x", "y", "theta", "v", "omega")


def v_ss(u_r, u_l, tau_d_v=0.0):
    return K1 * R * (u_r + u_l) / (2 * K2) - R**2 * tau_d_v / (2 * K2)


def omega_ss(u_r, u_l, tau_d_w=0.0):
    return K1 * R * (u_r - u_l) / (2 * B * K2) - R**2 * tau_d_w / (2 * B**2 * K2)


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    if not HAVE_PYTHONFMU:
        pytest.skip(NO_PYTHONFMU)
    return build(tmp_path_factory.mktemp("fmus"))


def simulate(fmu, stop=3.0, **start_values):
    return fmpy.simulate_fmu(
        str(fmu), stop_time=stop, output_interval=0.02, start_values=start_values,
        output=list(STATE) + ["i_r", "i_l", "w_r", "w_l"],
    )


def test_build_result(fmu):
    assert fmu.name == "Unicycle.fmu" and fmu.is_file()
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == "Unicycle"
    by_causality = {}
    for variable in md.modelVariables:
        by_causality.setdefault(variable.causality, set()).add(variable.name)
    assert by_causality["input"] == {"u_r", "u_l", "tau_d_v", "tau_d_w"}
    assert by_causality["output"] == set(STATE) | {"i_r", "i_l", "w_r", "w_l"}
    assert by_causality["parameter"] == {
        "r", "b", "K1", "K2", "R_a", "tau_v", "tau_w", "x0", "y0", "theta0", "v0", "omega0",
        "h_max",
    }
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert starts["tau_v"] == pytest.approx(TAU_V) and starts["tau_w"] == pytest.approx(TAU_W)
    assert starts["h_max"] == 0.001


def test_validates_with_fmpy(fmu):
    assert validate_fmu(str(fmu)) == []


def test_steady_state_and_lag(fmu):
    u_r, u_l = 3.92, 3.29
    res = simulate(fmu, stop=3.0, u_r=u_r, u_l=u_l)
    t = res["time"]
    vs, ws = v_ss(u_r, u_l), omega_ss(u_r, u_l)
    # First-order lags from rest: v = v_ss (1 - exp(-t/tau_v)), and theta is the integral
    # of omega; RK4 with 1 ms substeps is exact to far below these tolerances.
    np.testing.assert_allclose(res["v"], vs * (1 - np.exp(-t / TAU_V)), atol=1e-9)
    np.testing.assert_allclose(res["omega"], ws * (1 - np.exp(-t / TAU_W)), atol=1e-9)
    theta = ws * (t - TAU_W * (1 - np.exp(-t / TAU_W)))
    np.testing.assert_allclose(res["theta"], theta, atol=1e-9)
    k = int(np.argmin(np.abs(t - 0.16)))  # about one time constant
    assert res["v"][k] / vs == pytest.approx(1 - math.exp(-t[k] / TAU_V), abs=1e-9)
    assert res["v"][-1] == pytest.approx(vs, rel=1e-6)
    assert res["omega"][-1] == pytest.approx(ws, rel=1e-6)
    assert res["w_r"][-1] == pytest.approx((vs + B * ws) / R, rel=1e-6)
    assert res["w_l"][-1] == pytest.approx((vs - B * ws) / R, rel=1e-6)
    assert res["i_r"][-1] == pytest.approx(0.0, abs=1e-5)  # no load: back-EMF balances u
    # Kinematics eq. (9): x, y are the integrals of v cos(theta), v sin(theta) along the
    # analytic v(t), theta(t), here by a fine trapezoidal quadrature.
    tf = np.linspace(0.0, t[-1], 300_001)
    vf = vs * (1 - np.exp(-tf / TAU_V))
    thf = ws * (tf - TAU_W * (1 - np.exp(-tf / TAU_W)))
    dt = tf[1] - tf[0]
    for name, f in (("x", vf * np.cos(thf)), ("y", vf * np.sin(thf))):
        ref = np.concatenate([[0.0], np.cumsum(0.5 * dt * (f[1:] + f[:-1]))])
        np.testing.assert_allclose(res[name], np.interp(t, tf, ref), atol=1e-7)
    assert res["y"][-1] > 0.0


def test_parameters_time_constants_and_disturbance(fmu):
    res = simulate(fmu, stop=2.0, u_r=3.0, u_l=2.0, tau_v=0.3, tau_w=0.05, K1=6.0,
                   tau_d_v=10.0, tau_d_w=2.0, x0=1.0, y0=-2.0, theta0=0.5)
    t = res["time"]
    assert (res["x"][0], res["y"][0], res["theta"][0]) == (1.0, -2.0, 0.5)
    vs = (6.0 * R * 5.0 - R**2 * 10.0) / (2 * K2)
    ws = (6.0 * R * 1.0 - R**2 * 2.0 / B) / (2 * B * K2)
    assert vs < 6.0 * R * 5.0 / (2 * K2) and ws < 6.0 * R / (2 * B * K2)
    np.testing.assert_allclose(res["v"], vs * (1 - np.exp(-t / 0.3)), atol=1e-9)
    np.testing.assert_allclose(res["omega"], ws * (1 - np.exp(-t / 0.05)), atol=1e-9)


def test_low_level_variable_steps_and_state(fmu, tmp_path):
    md = read_model_description(str(fmu))
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.coSimulation.canGetAndSetFMUstate
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipdir = extract(str(fmu), unzipdir=str(tmp_path / "unzipped"))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier="Unicycle",
                      instanceName="plant")
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr["v0"]], [0.5])
        slave.exitInitializationMode()
        slave.setReal([vr["u_r"], vr["u_l"]], [3.0, 3.0])
        t = 0.0
        for h in (0.02, 0.0137, 0.1, 0.0005):
            slave.doStep(t, h)  # FMPy raises if the status is not OK
            t += h
        vs = v_ss(3.0, 3.0)
        v = slave.getReal([vr["v"]])[0]
        assert v == pytest.approx(vs + (0.5 - vs) * math.exp(-t / TAU_V), abs=1e-10)
        saved = slave.getFMUstate()
        slave.doStep(t, 0.5)
        ahead = slave.getReal([vr[n] for n in STATE])
        slave.setFMUstate(saved)
        assert slave.getReal([vr["v"]])[0] == v
        slave.doStep(t, 0.5)
        assert slave.getReal([vr[n] for n in STATE]) == ahead
        slave.freeFMUstate(saved)
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)


def test_bad_parameter_fails_initialization(fmu):
    with pytest.raises(Exception, match="ExitInitializationMode"):
        simulate(fmu, stop=0.1, r=-1.0)


@needs_pythonfmu
def test_build_leaves_import_state_alone(tmp_path):
    before = list(sys.path)
    out = build(tmp_path / "again")
    assert out == tmp_path / "again" / "Unicycle.fmu"
    assert sys.path == before  # a loaded FMU may add its own resources folder, not build()


def test_build_without_pythonfmu_says_how_to_install(tmp_path, monkeypatch):
    for name in [m for m in sys.modules if m == "pythonfmu" or m.startswith("pythonfmu.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "pythonfmu", None)  # makes "import pythonfmu" fail
    with pytest.raises(RuntimeError, match="pip install pythonfmu"):
        build(tmp_path / "out")
    assert not (tmp_path / "out" / "Unicycle.fmu").exists()
