"""SSP 1.0 archives: export-ssp writes valid ones that libcosim runs; the engine's reader
runs SSPs written in other tools' styles and refuses bad ones with exit 2 naming the file
inside the archive and the element."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from archive_text import machine_paths, members_naming
from cli_runner import run_command
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main
from wmr_cosim.errors import ScenarioError
from wmr_cosim.scenario.schema import load_scenario
from wmr_cosim.scenario.ssp import parse_ssp, read_ssp, schema

REPO = Path(__file__).resolve().parents[1]

HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssd:SystemStructureDescription version="1.0" name="{name}" '
        'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
        'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping">\n')
SSV = ('<?xml version="1.0" encoding="UTF-8"?>\n'
       '<ssv:ParameterSet version="1.0" name="{name}" '
       'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">'
       '<ssv:Parameters>{params}</ssv:Parameters></ssv:ParameterSet>\n')


def _real(name, value):
    return f'<ssv:Parameter name="{name}"><ssv:Real value="{value!r}"/></ssv:Parameter>'


def _archive(path: Path, files: dict[str, bytes | str | Path]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in files.items():
            if isinstance(data, Path):
                zf.write(data, name)
            else:
                zf.writestr(name, data)
    return path


def _plant_ssd(body: str, name: str = "sys", connectors: str | None = None,
               extra: str = "") -> str:
    conns = connectors if connectors is not None else (
        '<ssd:Connector name="x" kind="output"><ssc:Real unit="m"/></ssd:Connector>')
    return (HEAD.format(name=name) +
            f'<ssd:System name="{name}"><ssd:Elements>'
            f'<ssd:Component name="plant" source="resources/WMR.fmu">'
            f'<ssd:Connectors>{conns}</ssd:Connectors>{extra}</ssd:Component>'
            f'{body}</ssd:Elements></ssd:System>'
            '<ssd:DefaultExperiment startTime="0" stopTime="0.2"/>'
            '</ssd:SystemStructureDescription>\n')


def _run_cli(capsys, path: Path) -> tuple[int, str]:
    code = main(["run", str(path), "--no-plots", "--out", str(path.parent / "out")])
    return code, capsys.readouterr().err.strip()


# -- bad SSPs ------------------------------------------------------------------------
def test_not_a_zip_exits_2(tmp_path, capsys):
    p = tmp_path / "junk.ssp"
    p.write_text("this is no archive")
    code, err = _run_cli(capsys, p)
    assert code == 2
    assert len(err.splitlines()) == 1
    assert "junk.ssp" in err and "not a zip" in err


def test_no_system_structure_exits_2(tmp_path, capsys, wmr_fmu):
    p = _archive(tmp_path / "empty.ssp", {"resources/WMR.fmu": wmr_fmu})
    code, err = _run_cli(capsys, p)
    assert code == 2 and len(err.splitlines()) == 1
    assert "empty.ssp:SystemStructure.ssd" in err and "missing" in err


def test_schema_violation_names_file_and_element(tmp_path, capsys, wmr_fmu):
    # A connector without its required kind attribute.
    ssd = _plant_ssd("", connectors='<ssd:Connector name="x"><ssc:Real/></ssd:Connector>')
    p = _archive(tmp_path / "bad.ssp", {"SystemStructure.ssd": ssd,
                                        "resources/WMR.fmu": wmr_fmu})
    code, err = _run_cli(capsys, p)
    assert code == 2 and len(err.splitlines()) == 1
    assert "bad.ssp:SystemStructure.ssd" in err
    assert "Component[@name='plant']/Connectors/Connector[@name='x']" in err
    assert "kind" in err and "SSP 1.0 schema" in err


def test_unknown_component_reference_exits_2(tmp_path, capsys, wmr_fmu):
    ssd = _plant_ssd("").replace(
        "</ssd:Elements>", "</ssd:Elements><ssd:Connections><ssd:Connection "
        'startElement="nobody" startConnector="x" endElement="plant" endConnector="u_r"/>'
        "</ssd:Connections>")
    ssd = ssd.replace('<ssc:Real unit="m"/></ssd:Connector>',
                      '<ssc:Real unit="m"/></ssd:Connector><ssd:Connector name="u_r" '
                      'kind="input"><ssc:Real/></ssd:Connector>')
    p = _archive(tmp_path / "ref.ssp", {"SystemStructure.ssd": ssd,
                                        "resources/WMR.fmu": wmr_fmu})
    code, err = _run_cli(capsys, p)
    assert code == 2 and len(err.splitlines()) == 1
    assert "ref.ssp:SystemStructure.ssd" in err
    assert "System[@name='sys']/Connections/Connection" in err
    assert "'nobody'" in err and "names no element" in err


def test_missing_ssv_exits_2(tmp_path, capsys, wmr_fmu):
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/plant.ssv"/>'
               '</ssd:ParameterBindings>')
    p = _archive(tmp_path / "nossv.ssp", {"SystemStructure.ssd": _plant_ssd("", extra=binding),
                                          "resources/WMR.fmu": wmr_fmu})
    code, err = _run_cli(capsys, p)
    assert code == 2 and len(err.splitlines()) == 1
    assert "nossv.ssp:SystemStructure.ssd" in err
    assert "Component[@name='plant']/ParameterBindings/ParameterBinding" in err
    assert "resources/plant.ssv" in err and "not in the archive" in err


def test_invalid_ssv_names_the_ssv(tmp_path, capsys, wmr_fmu):
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/plant.ssv"/>'
               '</ssd:ParameterBindings>')
    bad = SSV.format(name="p", params='<ssv:Parameter name="m_c"><ssv:Real/></ssv:Parameter>')
    p = _archive(tmp_path / "badssv.ssp", {"SystemStructure.ssd": _plant_ssd("", extra=binding),
                                           "resources/plant.ssv": bad,
                                           "resources/WMR.fmu": wmr_fmu})
    code, err = _run_cli(capsys, p)
    assert code == 2 and len(err.splitlines()) == 1
    assert "badssv.ssp:resources/plant.ssv" in err and "value" in err


def test_connector_that_is_no_variable_exits_2(tmp_path, wmr_fmu):
    ssd = _plant_ssd("", connectors='<ssd:Connector name="speed" kind="output"><ssc:Real/>'
                     '</ssd:Connector>')
    p = _archive(tmp_path / "var.ssp", {"SystemStructure.ssd": ssd,
                                        "resources/WMR.fmu": wmr_fmu})
    with pytest.raises(ScenarioError) as err:
        read_ssp(p)
    assert err.value.source.endswith("var.ssp:SystemStructure.ssd")
    assert err.value.key.endswith("Connector[@name='speed']")


# -- an SSP written in another tool's style ------------------------------------------
def _foreign_ssp(tmp_path: Path, wmr_fmu: Path) -> Path:
    """Two robots: a Leader driven by constant voltages (inline start values), and a
    Robot inside a sub-system Vehicle whose connectors are named differently, fed the
    leader's speed through two LinearTransformations (outside and inside the
    sub-system) and its yaw rate directly; parameters from an external SSV with a
    ParameterMapping, overridden by a higher-level binding; geometry and another
    vendor's annotations on the way."""
    ssd = textwrap.dedent("""\
        <?xml version="1.0" encoding="UTF-8"?>
        <ssd:SystemStructureDescription version="1.0" name="Fleet demo"
            xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
            xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
            xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
            xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
            xmlns:vnd="http://example.com/vendor" generationTool="SomeOtherTool 4.2">
          <ssd:System name="Fleet" description="leader and follower">
            <ssd:ParameterBindings>
              <ssd:ParameterBinding>
                <ssd:ParameterValues>
                  <ssv:ParameterSet version="1.0" name="top">
                    <ssv:Parameters>
                      <ssv:Parameter name="Vehicle.Robot.theta0">
                        <ssv:Real value="0.7"/></ssv:Parameter>
                    </ssv:Parameters>
                  </ssv:ParameterSet>
                </ssd:ParameterValues>
              </ssd:ParameterBinding>
            </ssd:ParameterBindings>
            <ssd:Elements>
              <ssd:Component name="Leader" source="models/WMR.fmu"
                             implementation="CoSimulation">
                <ssd:Connectors>
                  <ssd:Connector name="v" kind="output"><ssc:Real unit="m/s"/>
                    <ssd:ConnectorGeometry x="1" y="0.3"/></ssd:Connector>
                  <ssd:Connector name="omega" kind="output"><ssc:Real/></ssd:Connector>
                </ssd:Connectors>
                <ssd:ElementGeometry x1="0" y1="0" x2="10" y2="10"/>
                <ssd:ParameterBindings>
                  <ssd:ParameterBinding>
                    <ssd:ParameterValues>
                      <ssv:ParameterSet version="1.0" name="drive">
                        <ssv:Parameters>
                          <ssv:Parameter name="u_r"><ssv:Real value="6.0"/></ssv:Parameter>
                          <ssv:Parameter name="u_l"><ssv:Real value="5.0"/></ssv:Parameter>
                          <ssv:Parameter name="no_such_variable">
                            <ssv:Real value="1"/></ssv:Parameter>
                        </ssv:Parameters>
                      </ssv:ParameterSet>
                    </ssd:ParameterValues>
                  </ssd:ParameterBinding>
                </ssd:ParameterBindings>
                <ssd:Annotations>
                  <ssc:Annotation type="com.example.vendor"><vnd:Colour value="red"/>
                  </ssc:Annotation>
                </ssd:Annotations>
              </ssd:Component>
              <ssd:System name="Vehicle">
                <ssd:Connectors>
                  <ssd:Connector name="cmd_right" kind="input"><ssc:Real/></ssd:Connector>
                  <ssd:Connector name="cmd_left" kind="input"><ssc:Real/></ssd:Connector>
                  <ssd:Connector name="pos_x" kind="output"><ssc:Real/></ssd:Connector>
                </ssd:Connectors>
                <ssd:ParameterBindings>
                  <ssd:ParameterBinding source="params/robot.ssv" prefix="Robot.">
                    <ssd:ParameterMapping source="params/robot.ssm"/>
                  </ssd:ParameterBinding>
                </ssd:ParameterBindings>
                <ssd:Elements>
                  <ssd:Component name="Robot" source="models/WMR.fmu">
                    <ssd:Connectors>
                      <ssd:Connector name="u_r" kind="input"/>
                      <ssd:Connector name="u_l" kind="input"><ssc:Real/></ssd:Connector>
                      <ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>
                      <ssd:Connector name="y" kind="output"/>
                      <ssd:Connector name="theta" kind="output"/>
                    </ssd:Connectors>
                  </ssd:Component>
                </ssd:Elements>
                <ssd:Connections>
                  <ssd:Connection startConnector="cmd_right" endElement="Robot"
                                  endConnector="u_r">
                    <ssc:LinearTransformation factor="2.0"/>
                  </ssd:Connection>
                  <ssd:Connection startConnector="cmd_left" endElement="Robot"
                                  endConnector="u_l"/>
                  <ssd:Connection startElement="Robot" startConnector="x"
                                  endConnector="pos_x"/>
                </ssd:Connections>
                <ssd:SystemGeometry x1="0" y1="0" x2="20" y2="20"/>
              </ssd:System>
            </ssd:Elements>
            <ssd:Connections>
              <ssd:Connection startElement="Leader" startConnector="v" endElement="Vehicle"
                              endConnector="cmd_right">
                <ssc:LinearTransformation factor="2.0" offset="0.5"/>
                <ssd:ConnectionGeometry pointsX="1 2" pointsY="1 2"/>
              </ssd:Connection>
              <ssd:Connection startElement="Leader" startConnector="omega" endElement="Vehicle"
                              endConnector="cmd_left"/>
            </ssd:Connections>
            <ssd:GraphicalElements><ssd:Note x1="0" y1="0" x2="1" y2="1" text="demo"/>
            </ssd:GraphicalElements>
          </ssd:System>
          <ssd:Units><ssc:Unit name="m/s"><ssc:BaseUnit m="1" s="-1"/></ssc:Unit></ssd:Units>
          <ssd:DefaultExperiment startTime="0.0" stopTime="1.0"/>
        </ssd:SystemStructureDescription>
        """)
    ssv = SSV.format(name="robot", params=_real("start_x", 3.0) + _real("theta0", 0.1)
                     + _real("m_c", 40.0))
    ssm = textwrap.dedent("""\
        <?xml version="1.0" encoding="UTF-8"?>
        <ssm:ParameterMapping version="1.0"
            xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
            xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">
          <ssm:MappingEntry source="Robot.start_x" target="Robot.x0"/>
        </ssm:ParameterMapping>
        """)
    return _archive(tmp_path / "fleet.ssp", {"SystemStructure.ssd": ssd,
                                             "models/WMR.fmu": wmr_fmu,
                                             "params/robot.ssv": ssv, "params/robot.ssm": ssm})


def test_foreign_ssp_reads_as_a_scenario(tmp_path, wmr_fmu):
    p = _foreign_ssp(tmp_path, wmr_fmu)
    with pytest.warns(UserWarning, match="no_such_variable"):
        sys_ = parse_ssp(p, tmp_path / "x")
    assert [c.name for c in sys_.components] == ["Leader", "Vehicle_Robot"]
    assert sys_.nested and sys_.system_bindings
    robot = sys_.component("Vehicle.Robot")
    # Mapping renamed start_x; the higher-level binding beat the SSV's theta0 = 0.1.
    assert robot.parameters == {"x0": 3.0, "theta0": 0.7, "m_c": 40.0}
    assert sys_.component("Leader").parameters == {"u_r": 6.0, "u_l": 5.0}
    conns = {(c.source, c.target): (c.factor, c.offset) for c in sys_.connections}
    # Leader.v -(2 v + 0.5)-> Vehicle.cmd_right -(2 u)-> Robot.u_r: 4 v + 1.
    assert conns[(("Leader", "v"), ("Vehicle.Robot", "u_r"))] == (4.0, 1.0)
    assert conns[(("Leader", "omega"), ("Vehicle.Robot", "u_l"))] == (1.0, 0.0)
    with pytest.warns(UserWarning):
        data = read_ssp(p, tmp_path / "y")
    assert data["name"] == "Fleet_demo"
    assert data["simulation"] == {"start_time": 0.0, "stop_time": 1.0,
                                  "order": ["Leader", "ssp_gain_1", "Vehicle_Robot"]}
    assert ["Leader.v", "ssp_gain_1.u"] in data["connections"]
    assert ["ssp_gain_1.y", "Vehicle_Robot.u_r"] in data["connections"]
    assert ["Leader.omega", "Vehicle_Robot.u_l"] in data["connections"]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_foreign_ssp_runs_in_our_master(tmp_path, wmr_fmu, algorithm):
    p = _foreign_ssp(tmp_path, wmr_fmu)
    with pytest.warns(UserWarning):
        sc = load_scenario(p, [f"simulation.algorithm={algorithm}"])
    res = Simulation(sc, plots=False).run(progress=False)
    assert res.ok, res.error
    v = res["Leader.v"]
    y = res["ssp_gain_1.y"]
    np.testing.assert_allclose(y, 4.0 * v + 1.0, rtol=1e-15, atol=1e-15)
    assert res["Vehicle_Robot.x"][0] == 3.0
    assert res["Vehicle_Robot.theta"][0] == 0.7
    moved = np.hypot(res["Vehicle_Robot.x"][-1] - 3.0, res["Vehicle_Robot.y"][-1])
    assert v[-1] > 0.5 and moved > 0.05
    if algorithm == "gauss-seidel":
        # The gain runs right after its source: the transformed value arrives at once,
        # so the robot's input at t is 4 v(t) + 1 (its current follows it directly).
        assert sc.order.index("ssp_gain_1") == sc.order.index("Leader") + 1


def test_a_transformation_is_a_component_of_the_engine(tmp_path, wmr_fmu, monkeypatch):
    """Reading and running an SSP with LinearTransformations needs no optional package:
    each is the engine's own component (it was a PythonFMU gain FMU built at read time,
    refused without PythonFMU)."""
    from wmr_cosim.scenario.ssp import transform

    for name in ("pythonfmu", "pythonfmu.builder"):
        monkeypatch.setitem(sys.modules, name, None)
    p = _foreign_ssp(tmp_path, wmr_fmu)
    with pytest.warns(UserWarning):
        sc = load_scenario(p, ["simulation.stop_time=0.2"])
    gain = sc.components["ssp_gain_1"]
    assert gain.kind == "python" and gain.target == transform.TYPE
    assert gain.parameters == {"factor": 4.0, "offset": 1.0}
    assert gain.step == sc.base_step
    res = Simulation(sc, plots=False).run(progress=False)
    assert res.ok, res.error
    np.testing.assert_array_equal(res["ssp_gain_1.y"], 4.0 * res["Leader.v"] + 1.0)


def test_foreign_ssp_through_the_command_line(tmp_path, wmr_fmu, capsys):
    p = _foreign_ssp(tmp_path, wmr_fmu)
    with pytest.warns(UserWarning):
        code = main(["run", str(p), "--no-plots", "--out", str(tmp_path / "out"),
                     "--set", "simulation.stop_time=0.4"])
    assert code == 0, capsys.readouterr().err
    header = (tmp_path / "out" / "signals.csv").read_text().splitlines()[0]
    assert "Vehicle_Robot.x" in header and "Leader.v" in header


# -- the archive and its XML --------------------------------------------------------
def test_ssp_members_have_the_limits_of_an_fmu(tmp_path, capsys, wmr_fmu, monkeypatch):
    """One set of limits for FMU and SSP archives: a member that would leave the
    extraction folder, a symbolic link, too many members, too many bytes (the SSP had a
    limit of its own, 4 GB, that the environment did not change)."""
    ssd = _plant_ssd("")
    p = _archive(tmp_path / "big.ssp", {"SystemStructure.ssd": ssd,
                                        "resources/WMR.fmu": wmr_fmu})
    monkeypatch.setenv("WMR_COSIM_MAX_FMU_MB", str(wmr_fmu.stat().st_size / 2**20 / 2))
    code, err = _run_cli(capsys, p)
    assert code == 2 and len(err.splitlines()) == 1
    assert "big.ssp" in err and "more than the limit" in err and "WMR_COSIM_MAX_FMU_MB" in err
    monkeypatch.delenv("WMR_COSIM_MAX_FMU_MB")
    monkeypatch.setenv("WMR_COSIM_MAX_FMU_MEMBERS", "1")
    code, err = _run_cli(capsys, p)
    assert code == 2 and "2 members, more than the limit of 1" in err
    monkeypatch.delenv("WMR_COSIM_MAX_FMU_MEMBERS")
    slip = _archive(tmp_path / "slip.ssp", {"SystemStructure.ssd": ssd,
                                            "resources/WMR.fmu": wmr_fmu,
                                            "../outside.txt": "x"})
    code, err = _run_cli(capsys, slip)
    assert code == 2 and "'../outside.txt' contains '..'" in err
    link = zipfile.ZipInfo("resources/link.fmu")
    link.external_attr = 0o120777 << 16  # a symbolic link, as zip -y stores one
    _archive(tmp_path / "link.ssp", {"SystemStructure.ssd": ssd, "resources/WMR.fmu": wmr_fmu})
    with zipfile.ZipFile(tmp_path / "link.ssp", "a") as zf:
        zf.writestr(link, "/etc/passwd")
    code, err = _run_cli(capsys, tmp_path / "link.ssp")
    assert code == 2 and "'resources/link.fmu' is a symbolic link" in err


def _inline_binding(value: str) -> str:
    return ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
            '<ssv:ParameterSet version="1.0" name="p"><ssv:Parameters>'
            f'<ssv:Parameter name="m_c"><ssv:Real value="{value}"/></ssv:Parameter>'
            '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
            '</ssd:ParameterBinding></ssd:ParameterBindings>')


@pytest.mark.parametrize("case", ["declared", "undefined"])
def test_entities_are_bad_input(tmp_path, capsys, wmr_fmu, case):
    """XML that is not well-formed (an undefined entity) and a document type declaring
    an entity are exit 2 naming the file. The declared entity, used inside an inline
    parameter set, gave XMLSyntaxError and exit 1: checking the set parsed it again
    without the declaration."""
    ssd = _plant_ssd("", extra=_inline_binding("&mass;"))
    if case == "declared":
        dtd = '<!DOCTYPE ssd:SystemStructureDescription [<!ENTITY mass "41.5">]>\n'
        ssd = ssd.replace("?>\n", "?>\n" + dtd, 1)
    p = _archive(tmp_path / f"{case}.ssp", {"SystemStructure.ssd": ssd,
                                             "resources/WMR.fmu": wmr_fmu})
    code, err = _run_cli(capsys, p)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert f"{case}.ssp:SystemStructure.ssd" in err
    assert ("Entity 'mass' not defined" if case == "undefined" else "<!DOCTYPE") in err


def test_a_supervised_run_leaves_no_extraction_folder(tmp_path, wmr_fmu):
    """The SSP's FMUs are extracted into the process's folder of extractions, which the
    worker removes before it ends (it ends with os._exit, so a folder removed at exit
    stayed: one /tmp/wmr-ssp-* per run)."""
    p = _archive(tmp_path / "plain.ssp", {"SystemStructure.ssd": _plant_ssd(""),
                                          "resources/WMR.fmu": wmr_fmu})
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    env.pop("WMR_COSIM_SUPERVISE", None)
    proc = run_command("run", str(p), "--no-plots", "--out", str(tmp_path / "out"), env=env)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "signals.csv").is_file()
    assert sorted(q.name for q in tmp.iterdir()) == []


# -- export-ssp ----------------------------------------------------------------------
SCHEDULE_SCENARIO = """\
name = "schedule_drive"
connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]

[simulation]
stop_time = 2.0
base_step = 0.02
algorithm = "jacobi"

[components.driver]
type = "components.sources:Schedule"
step = 0.1
parameters = {{ times = [0.0, 0.5, 1.2], u_r = [3.0, -4.0, 12.0], u_l = [3.0, 5.0, 0.0] }}

[components.plant]
fmu = "{fmu}"
step = 0.02
parameters = {{ m_c = 40.0, x0 = 1.0, theta0 = 0.3 }}
"""


@pytest.fixture(scope="module")
def schedule_ssp(tmp_path_factory, wmr_fmu):
    pytest.importorskip("pythonfmu")  # the schedule becomes an FMU
    from wmr_experiments.ssp import export_ssp

    d = tmp_path_factory.mktemp("export_ssp")
    scen = d / "schedule.toml"
    scen.write_text(SCHEDULE_SCENARIO.format(fmu=wmr_fmu.as_posix()))
    return scen, export_ssp(scen, d / "schedule.ssp")


def test_export_ssp_without_pythonfmu_names_itself(tmp_path, capsys, monkeypatch, wmr_fmu):
    """Its Python components become FMUs: without PythonFMU, exit 2 naming export-ssp
    (not the export-fmu it calls) and the extra, and no archive written."""
    import sys

    from wmr_cosim.cli.main import main

    monkeypatch.setitem(sys.modules, "pythonfmu.builder", None)
    scen = tmp_path / "schedule.toml"
    scen.write_text(SCHEDULE_SCENARIO.format(fmu=wmr_fmu.as_posix()))
    out = tmp_path / "s.ssp"
    assert main(["export-ssp", str(scen), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "export-ssp of a scenario with Python components needs PythonFMU" in err
    assert 'pip install "wmr-cosim[interop]"' in err and not out.exists()


def test_exported_ssp_names_no_path_of_this_machine(schedule_ssp, wmr_fmu):
    """Neither the SSD (its annotation named the plant FMU by its path here) nor the
    FMUs inside name a folder of the machine that wrote it."""
    scen, ssp = schedule_ssp
    assert members_naming(ssp, machine_paths(scen.parent, wmr_fmu.parent)) == []


def test_export_ssp_writes_through_no_link_and_over_no_input(schedule_ssp, capsys):
    """As export-fmu: no planted link at OUT.tmp is followed; -o onto the scenario or
    a folder is exit 2 with nothing left."""
    scen, _ssp = schedule_ssp
    d = scen.parent
    victim = d / "victim.txt"
    victim.write_text("keep me\n")
    (d / "again.ssp.tmp").symlink_to(victim)
    assert main(["export-ssp", str(scen), "-o", str(d / "again.ssp")]) == 0
    capsys.readouterr()
    assert victim.read_text() == "keep me\n" and zipfile.is_zipfile(d / "again.ssp")
    before = scen.read_bytes()
    assert main(["export-ssp", str(scen), "-o", str(scen)]) == 2
    assert "is an input of this export" in capsys.readouterr().err
    assert scen.read_bytes() == before
    (d / "a_folder").mkdir()
    assert main(["export-ssp", str(scen), "-o", str(d / "a_folder")]) == 2
    assert "is a folder" in capsys.readouterr().err and list((d / "a_folder").iterdir()) == []


def test_exported_ssp_validates_against_the_ssp_schemas(schedule_ssp):
    from lxml import etree

    _scen, ssp = schedule_ssp
    with zipfile.ZipFile(ssp) as zf:
        names = set(zf.namelist())
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
        assert schema("ssd").validate(root), schema("ssd").error_log
        for n in names:
            if n.endswith(".ssv"):
                assert schema("ssv").validate(etree.fromstring(zf.read(n))), n
    assert {"SystemStructure.ssd", "resources/driver.fmu", "resources/WMR.fmu",
            "resources/driver.ssv", "resources/plant.ssv"} <= names
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
          "wmr": "urn:wmr-cosim:ssp:1"}
    hint = root.find(".//ssd:Component[@name='driver']//osp:StepSizeHint", ns)
    ours = root.find(".//ssd:Component[@name='driver']//wmr:Component", ns)
    assert float(hint.get("value")) == 0.1 and float(ours.get("step")) == 0.1
    assert root.find(".//ssd:DefaultExperiment//osp:FixedStepAlgorithm", ns).get(
        "baseStepSize") == "0.02"
    # FMPy's reader validates too, and finds the parameter binding.
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp))
    plant = next(e for e in ssd.system.elements if e.name == "plant")
    values = {p.name: p.value for p in plant.parameterBindings[0].parameterValues[0].parameters}
    assert float(values["m_c"]) == 40.0 and float(values["theta0"]) == 0.3


def test_exported_ssp_runs_in_our_master_like_the_scenario_with_fmus(schedule_ssp):
    _scen, ssp = schedule_ssp
    res = Simulation(load_scenario(ssp), plots=False).run(progress=False)
    assert res.ok, res.error
    assert res["plant.x"][0] == 1.0 and res["plant.theta"][0] == 0.3
    # A source without inputs computes ahead: the exported schedule gives the in-process
    # one's values at every communication point.
    sc = load_scenario(_scen)
    ref = Simulation(sc, plots=False).run(progress=False)
    np.testing.assert_array_equal(res["driver.u_r"], ref["driver.u_r"])
    np.testing.assert_allclose(res["plant.x"], ref["plant.x"], rtol=0, atol=1e-12)


LIBCOSIM = textwrap.dedent(r'''
    import json, sys
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(sys.argv[1])
    idx = {i.name.decode(): i.index for i in ex.slave_infos()}
    obs = CosimObserver.create_time_series(buffer_size=200)
    ex.add_observer(obs)
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx["plant"])}
    for n in ("x", "y"):
        obs.start_time_series(idx["plant"], vr[n], CosimVariableType.REAL)
    assert ex.simulate_until(int(2e9))
    out = {n: obs.time_series_real_samples(idx["plant"], vr[n], from_step=1,
                                           sample_count=100)[2] for n in ("x", "y")}
    print(json.dumps(out))
''')


def test_exported_ssp_runs_in_libcosim(schedule_ssp):
    pytest.importorskip("libcosimpy")
    _scen, ssp = schedule_ssp
    proc = subprocess.run([sys.executable, "-c", LIBCOSIM, str(ssp)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    cosim = json.loads(proc.stdout.strip().splitlines()[-1])
    ours = Simulation(load_scenario(ssp, ["simulation.algorithm=jacobi"]),
                      plots=False).run(progress=False)
    for n in ("x", "y"):
        np.testing.assert_allclose(cosim[n], ours[f"plant.{n}"][1:101], rtol=0, atol=1e-9)
    assert abs(ours["plant.x"][-1] - 1.0) > 0.1


def _annotation(inner: str):
    from lxml import etree
    from wmr_cosim.scenario.ssp.schema import NS, WMR_ANNOTATION, WMR_NS

    return etree.fromstring(f'<ssc:Annotation xmlns:ssc="{NS["ssc"]}" '
                            f'xmlns:wmr="{WMR_NS}" type="{WMR_ANNOTATION}">'
                            f"{inner}</ssc:Annotation>")


def test_analysis_tables_travel_through_the_annotation_as_they_are():
    """A scenario's [metrics] (any analysis table) is written as JSON and read back whole,
    its component references renamed to the scenario's names; an older <wmr:Metrics>
    element is read as the table of its attributes."""
    from wmr_cosim.scenario.ssp.reader import _tables
    from wmr_cosim.scenario.ssp.to_scenario import _renamed

    table = {"plant": "robot plant", "u_limit": 12.0, "windows": {"onset": 5.0}}
    tables = _tables(_annotation(f'<wmr:Table name="metrics">{json.dumps(table)}</wmr:Table>'),
                     "s.ssd")
    assert tables == {"metrics": table}
    assert _renamed(tables["metrics"], {"robot plant": "robot_plant"})["plant"] == "robot_plant"
    old = _tables(_annotation('<wmr:Metrics plant="p" controller="c"/>'), "s.ssd")
    assert old == {"metrics": {"plant": "p", "controller": "c"}}


@pytest.mark.parametrize("inner, words", [
    ('<wmr:Table name="metrics">{not json</wmr:Table>', "is not JSON"),
    ('<wmr:Table name="metrics">[1, 2]</wmr:Table>', "expected a JSON object"),
    ('<wmr:Table name="a b">{}</wmr:Table>', "expected a table name"),
])
def test_a_bad_analysis_table_is_bad_input(inner, words):
    from wmr_cosim.scenario.ssp.reader import _tables

    with pytest.raises(ScenarioError, match=words):
        _tables(_annotation(inner), "s.ssd")
