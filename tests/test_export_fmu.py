"""export-fmu: Python components as co-simulation FMUs (PythonFMU, PythonFMU3) that keep
their own sample grid, validate with FMPy and carry the project code they run."""

from __future__ import annotations

import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from archive_text import machine_paths, members_naming
from toml_writer import value as toml_value
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main
from wmr_cosim.errors import ScenarioError
from wmr_cosim.hosting.userfiles import file_mode
from wmr_cosim.scenario.schema import load_scenario

from wmr_experiments.export_fmu import (
    EXPORT_DIR,
    SampledRuntime,
    export_fmu,
    load_bundled_class,
    validate_fmu_file,
)

pytest.importorskip("pythonfmu")

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "paper_case1.toml"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# A probe controller (tests/support) reading x and writing u_r = 0.5 x, driven by a
# schedule of x values that changes at every 0.02 s.
PROBE = """\
name = "probe_loop"
connections = [["source.x", "probe.x"]]

[simulation]
stop_time = 1.0
base_step = 0.02

[components.source]
type = "components.sources:Schedule"
step = 0.02
parameters = {{ times = {times}, x = {xs} }}

[components.probe]
type = "probe_components:Probe"
step = 0.1
parameters = {{ gain = 0.5 }}
"""

PROBE_FMU = """\
name = "probe_fmu_loop"
connections = [["source.x", "probe.x"]]

[simulation]
stop_time = 1.0
base_step = 0.02

[components.source]
type = "components.sources:Schedule"
step = 0.02
parameters = {{ times = {times}, x = {xs} }}

[components.probe]
fmu = "{fmu}"
step = {step}
"""


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    d = tmp_path_factory.mktemp("probe")
    times = [round(0.02 * i, 10) for i in range(50)]
    xs = [float(np.sin(3.0 * t) + 0.1 * i) for i, t in enumerate(times)]
    scen = _write(d / "probe.toml", PROBE.format(times=times, xs=xs))
    fmu = export_fmu(scen, "probe", d / "probe.fmu")
    return d, times, xs, scen, fmu


def test_probe_fmu_validates_and_describes_itself(probe):
    _d, _t, _x, _scen, fmu = probe
    assert validate_fmu_file(fmu) == []
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == "probe"
    assert md.defaultExperiment.stepSize == "0.1"
    byname = {v.name: v for v in md.modelVariables}
    assert byname["x"].causality == "input" and byname["u_r"].causality == "output"
    assert byname["gain"].causality == "parameter" and byname["gain"].start == "0.5"
    assert {u.name for u in md.unitDefinitions} >= {"m", "V"}
    assert byname["x"].unit == "m" and byname["u_r"].unit == "V"
    assert all(u.dependencies == [] for u in md.outputs)
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
        export = json.loads(zf.read(f"resources/{EXPORT_DIR}/export.json"))
    assert f"resources/{EXPORT_DIR}/lib/probe_components.py" in names
    assert f"resources/{EXPORT_DIR}/runtime.py" in names
    assert "documentation/index.html" in names
    assert export["packages"] == ["probe_components"]
    assert export["sample_step"] == 0.1 and export["parameters"] == {"gain": 0.5}


@pytest.mark.parametrize("step", [0.02, 0.1])
def test_fmu_samples_on_its_own_grid_whatever_the_communication_step(probe, step):
    d, times, xs, _scen, fmu = probe
    scen = _write(d / f"probe_fmu_{step}.toml",
                  PROBE_FMU.format(times=times, xs=xs, fmu=fmu.as_posix(), step=step))
    res = Simulation(load_scenario(scen), plots=False).run(progress=False)
    assert res.ok, res.error
    u = res["probe.u_r"]
    h = round(step / 0.02)
    # Outputs are 0 until the first sample's result appears, after the first step.
    assert np.all(u[:h] == 0.0)
    for k in range(10):
        # The sample at t_k = 0.1 k reads x(t_k); its voltage is seen from the end of
        # the communication step that holds t_k until the next sample's is.
        tick = 5 * k
        held = u[tick + h: tick + h + 5]
        np.testing.assert_array_equal(held, np.full(len(held), 0.5 * xs[tick]))


def test_fmu_voltages_at_sample_instants_do_not_depend_on_the_step(probe):
    d, times, xs, scen, fmu = probe
    ref = Simulation(load_scenario(scen), plots=False).run(progress=False)
    runs = {}
    for step in (0.02, 0.1):
        s = _write(d / f"p_{step}.toml", PROBE_FMU.format(times=times, xs=xs,
                                                          fmu=fmu.as_posix(), step=step))
        runs[step] = Simulation(load_scenario(s), plots=False).run(progress=False)
    for k in range(9):
        tick = 5 * k
        a = runs[0.02]["probe.u_r"][tick + 1]
        b = runs[0.1]["probe.u_r"][tick + 5]
        assert a == b == ref["probe.u_r"][tick]   # the in-process probe, sampled at t_k


def test_source_fmu_computes_ahead_and_equals_the_in_process_component(tmp_path):
    fmu = export_fmu(CASE1, "reference", tmp_path / "reference.fmu")
    assert validate_fmu_file(fmu) == []
    _check_reference(tmp_path, fmu)


def test_fmi3_export_with_pythonfmu3(tmp_path):
    pytest.importorskip("pythonfmu3")
    fmu = export_fmu(CASE1, "reference", tmp_path / "reference3.fmu", fmi_version=3)
    assert validate_fmu_file(fmu) == []
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    assert md.fmiVersion == "3.0" and md.coSimulation.canHandleVariableCommunicationStepSize
    _check_reference(tmp_path, fmu)


REFERENCE_FMU = """\
name = "reference_fmu"
[simulation]
stop_time = 2.0
base_step = 0.02

[components.reference]
fmu = "{fmu}"
step = {step}
parameters = {params}

[components.inproc]
type = "components.references:ReferenceComponent"
step = 0.02
parameters.trajectory = {{ kind = "circle", center = [10.0, 25.0], radius = {radius}, omega = 0.2 }}
parameters.model = {{ m_c = 25.2, I_c = 10.94, K1 = 8.64, K2 = 2.074 }}
"""


def _check_reference(tmp_path: Path, fmu: Path) -> None:
    for step, params, radius in ((0.02, "{}", 7.5), (0.1, '{ "trajectory.radius" = 5.0 }',
                                                    5.0)):
        s = _write(tmp_path / f"ref_{fmu.stem}_{step}.toml", REFERENCE_FMU.format(
            fmu=fmu.as_posix(), step=step, params=params, radius=radius))
        res = Simulation(load_scenario(s), plots=False).run(progress=False)
        assert res.ok, res.error
        for var in ("x", "y", "theta", "u_r", "u_l"):
            ours, theirs = res[f"reference.{var}"], res[f"inproc.{var}"]
            if step == 0.02:   # at every communication point, the value of that instant
                np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)
            else:              # held between its (ahead-computed) samples of 0.02 s grid
                np.testing.assert_allclose(ours[::5], theirs[::5], rtol=0, atol=1e-12)
        # The exposed parameter changed the trajectory: x(0) = 10 + radius.
        assert res["reference.x"][0] == pytest.approx(10.0 + radius)


def test_the_fmu_runs_its_bundled_copy_of_the_code(tmp_path):
    fmu = export_fmu(CASE1, "reference", tmp_path / "reference.fmu")
    folder = tmp_path / "unzipped"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    host = sys.modules["wmr_components.references"]
    rt = SampledRuntime(folder / "resources")
    rt.setup(0.0)
    rt.exit_initialization()
    try:
        cls = type(rt.component)
        # (inspect.getfile would ask sys.modules, which holds the host's module again.)
        assert Path(cls.__init__.__code__.co_filename).is_relative_to(folder)
        assert sys.modules["wmr_components.references"] is host     # put back
        assert cls is not host.ReferenceComponent
        assert rt.values["x"] == pytest.approx(17.5)
        rt.do_step(0.0, 0.02)
        assert rt.values["x"] == pytest.approx(host.Circle().at_float(0.02)["x"])
    finally:
        rt.terminate()
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
    lib = f"resources/{EXPORT_DIR}/lib"
    assert {f"{lib}/wmr_components/references.py", f"{lib}/wmr_components/robot_model.py",
            f"{lib}/wmr_fmus/plant_table.py", f"{lib}/wmr_fmus/wmr/variables.toml"} <= names


def test_missing_third_party_package_is_named(tmp_path):
    with pytest.raises(RuntimeError, match="no_such_package_xyz"):
        load_bundled_class(tmp_path, "wmr_components.references", "ReferenceComponent",
                           ["components"], {"no_such_package_xyz": "1.0", "numpy": ""})


def test_export_fmu_command_line(tmp_path, capsys):
    out = tmp_path / "ref.fmu"
    assert main(["export-fmu", str(CASE1), "--component", "reference", "-o", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert main(["export-fmu", str(CASE1), "--component", "nobody", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--component" in err and "nobody" in err and len(err.strip().splitlines()) == 1
    assert main(["export-fmu", str(CASE1), "--component", "plant", "-o", str(out)]) == 2
    assert "is an FMU already" in capsys.readouterr().err


def test_the_fmu_names_no_path_of_this_machine(probe):
    """export.json named the scenario's absolute path (inside site-packages for a shipped
    scenario); nothing in the FMU names the folders of the machine that built it."""
    d, _t, _x, _scen, fmu = probe
    assert members_naming(fmu, machine_paths(d)) == []


def test_export_writes_through_no_link_and_over_no_input(probe, capsys):
    """The temporary file is made exclusively in the target's folder: a symbolic link
    planted at the old predictable OUT.tmp is not followed. -o onto the export's own
    scenario, or onto a folder, is exit 2 and leaves nothing behind (the scenario was
    destroyed with exit 0; a folder gave exit 1 and a .tmp)."""
    d, _t, _x, scen, _fmu = probe
    victim = d / "victim.txt"
    victim.write_text("keep me\n")
    out = d / "linked.fmu"
    (d / "linked.fmu.tmp").symlink_to(victim)
    assert main(["export-fmu", str(scen), "--component", "probe", "-o", str(out)]) == 0
    capsys.readouterr()
    assert victim.read_text() == "keep me\n" and validate_fmu_file(out) == []
    assert out.stat().st_mode & 0o777 == file_mode()  # a plain new file's, not mkstemp's
    before = scen.read_bytes()
    assert main(["export-fmu", str(scen), "--component", "probe", "-o", str(scen)]) == 2
    err = capsys.readouterr().err
    assert "is an input of this export" in err and len(err.strip().splitlines()) == 1
    assert scen.read_bytes() == before
    folder = d / "a_folder"
    folder.mkdir()
    assert main(["export-fmu", str(scen), "--component", "probe", "-o", str(folder)]) == 2
    assert "is a folder" in capsys.readouterr().err and list(folder.iterdir()) == []
    assert not [p.name for p in d.iterdir() if p.name.endswith(".tmp")
                and p.name != "linked.fmu.tmp"]


def test_unknown_component_raises(tmp_path):
    with pytest.raises(ScenarioError, match="no component"):
        export_fmu(CASE1, "nobody", tmp_path / "x.fmu")


# -- the NMPC (slow: building its fuzzy model takes seconds each time) ------------------
OPEN_LOOP = """\
name = "nmpc_open_loop"
connections = [["trace.x", "controller.x"], ["trace.y", "controller.y"],
               ["trace.theta", "controller.theta"], ["trace.v", "controller.v"],
               ["trace.omega", "controller.omega"]]

[simulation]
stop_time = {stop}
base_step = 0.02

[components.trace]
type = "components.sources:Schedule"
step = 0.02
parameters = {trace}

[components.controller]
{controller}
"""


@pytest.mark.slow
def test_nmpc_fmu_validates_and_gives_the_same_voltages_at_0p02_and_0p1(tmp_path):
    """The paper's NMPC as an FMU, fed a recorded plant trace (open loop): stepped at
    0.02 s and at 0.1 s it computes the same voltages at its sample instants, and they
    are the in-process controller's."""
    fmu = export_fmu(CASE1, "controller", tmp_path / "controller.fmu")
    assert validate_fmu_file(fmu) == []
    stop = 3.0
    rec = Simulation(load_scenario(CASE1, [f"simulation.stop_time={stop}"]),
                     plots=False).run(progress=False)
    trace = {"times": [round(float(t), 10) for t in rec.time]}
    for var in ("x", "y", "theta", "v", "omega"):
        trace[var] = [float(v) for v in rec[f"plant.{var}"]]
    with zipfile.ZipFile(fmu) as zf:
        params = json.loads(zf.read(f"resources/{EXPORT_DIR}/export.json"))["parameters"]
    controllers = {
        "inproc": 'type = "components.nmpc:NMPCController"\nstep = 0.1\nparameters = '
                  + toml_value(params),
        0.02: f'fmu = "{fmu.as_posix()}"\nstep = 0.02',
        0.1: f'fmu = "{fmu.as_posix()}"\nstep = 0.1',
    }
    u = {}
    for key, text in controllers.items():
        s = _write(tmp_path / f"open_{key}.toml", OPEN_LOOP.format(
            stop=stop, trace=toml_value(trace), controller=text))
        res = Simulation(load_scenario(s), plots=False).run(progress=False)
        assert res.ok, res.error
        u[key] = np.stack([res["controller.u_r"], res["controller.u_l"]], axis=1)
    samples = range(int(stop / 0.1))
    at_002 = np.array([u[0.02][5 * k + 1] for k in samples])
    at_01 = np.array([u[0.1][5 * k + 5] for k in samples])
    inproc = np.array([u["inproc"][5 * k] for k in samples])
    np.testing.assert_array_equal(at_002, at_01)
    np.testing.assert_allclose(at_002, inproc, rtol=0, atol=1e-9)
    assert np.abs(inproc).max() > 1.0   # the controller really acted


@pytest.mark.parametrize("version, module", [(2, "pythonfmu.builder"), (3, "pythonfmu3.builder")])
def test_without_pythonfmu_export_is_refused_before_anything_is_built(tmp_path, capsys,
                                                                       monkeypatch, version,
                                                                       module):
    """The interop extra missing: exit 2 (nothing ran) naming the package and the extra,
    and no file written."""
    monkeypatch.setitem(sys.modules, module, None)  # makes the import fail
    out = tmp_path / "sub" / "c.fmu"
    code = main(["export-fmu", "paper_case1", "--component", "controller", "-o", str(out),
                 "--fmi-version", str(version)])
    err = capsys.readouterr().err
    assert code == 2
    assert "PythonFMU" in err and 'pip install "wmr-cosim[interop]"' in err
    assert "export-fmu" in err
    assert not out.parent.exists()


def test_the_exported_nmpc_runs_the_fuzzy_c_kernels(tmp_path):
    """The fuzzy predictor's C source travels in the bundle (with the compiler lookup),
    so the exported controller predicts in C where the importing machine has a compiler,
    as it does in-process."""
    fmu = export_fmu(CASE1, "controller", tmp_path / "controller.fmu")
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path / "unzipped")
    lib = f"resources/{EXPORT_DIR}/lib"
    assert {f"{lib}/wmr_components/fuzzy/native.c", f"{lib}/wmr_components/fuzzy/native.py",
            f"{lib}/wmr_cosim/hosting/toolchain.py"} <= names
    rt = SampledRuntime(tmp_path / "unzipped" / "resources")
    rt.setup(0.0)
    rt.exit_initialization()
    try:
        predictor = rt.component.predictor
        assert predictor.kernels == "native"
        assert Path(type(predictor).__init__.__code__.co_filename).is_relative_to(
            tmp_path / "unzipped")
    finally:
        rt.terminate()
