"""Every kind of bad scenario is refused before the run with one clear line and exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_runner import run_command
from scenario_builder import open_loop
from toml_writer import dumps
from wmr_cosim.cli.main import main

BASE = dumps(open_loop(name="base"))  # a voltage schedule driving the Python plant


def refuse(tmp_path: Path, capsys, text: str | None, *extra: str) -> str:
    path = tmp_path / "bad.toml"
    if text is not None:
        path.write_text(text)
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--no-plots", *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    assert str(path) in err or "--set" in err
    assert "Traceback" not in err
    assert not (out / "signals.csv").exists()  # refused before anything ran
    return err


CASES = {
    "unknown top key": (BASE.replace('name = "base"', 'name = "base"\ncolour = "red"'),
                        "colour"),
    "unknown simulation key": (BASE.replace("base_step = 0.02", "base_step = 0.02\nstpo = 1"),
                               "simulation.stpo"),
    "unknown component key": (BASE.replace("step = 0.02\nparameters",
                                           "step = 0.02\nstep_size = 1\nparameters"),
                              "components.plant.step_size"),
    "missing stop_time": (BASE.replace("stop_time = 1.0\n", ""), "simulation.stop_time"),
    "missing base_step": (BASE.replace("base_step = 0.02\n", ""), "simulation.base_step"),
    "zero base step": (BASE.replace("base_step = 0.02", "base_step = 0"), "simulation.base_step"),
    "negative stop time": (BASE.replace("stop_time = 1.0", "stop_time = -1.0"),
                           "simulation.stop_time"),
    "nan time": (BASE.replace("stop_time = 1.0", "stop_time = nan"), "simulation.stop_time"),
    "string time": (BASE.replace("stop_time = 1.0", 'stop_time = "1"'), "simulation.stop_time"),
    "stop not on the grid": (BASE.replace("stop_time = 1.0", "stop_time = 1.01"),
                             "simulation.stop_time"),
    "step not a multiple": (BASE.replace("step = 0.1", "step = 0.03"),
                            "components.driver.step"),
    "negative step": (BASE.replace("step = 0.1", "step = -0.1"), "components.driver.step"),
    "missing step": (BASE.replace("step = 0.1\n", ""), "components.driver.step"),
    "both fmu and type": (BASE.replace('type = "components.plants', 'fmu = "wmr"\ntype = '
                                       '"wmr_components.plants'), "components.plant"),
    "bad type path": (BASE.replace("components.plants:PythonRobotPlant", "wmr_components.plants"),
                      "components.plant.type"),
    "module not found": (BASE.replace("components.plants:", "components.nothere:"),
                         "components.plant.type"),
    "class not found": (BASE.replace("PythonRobotPlant", "NoSuchPlant"), "components.plant.type"),
    "bad component parameter": (BASE.replace("h_max = 0.01", "h_max = -1"),
                                "components.plant.parameters"),
    "unknown component parameter": (BASE.replace("h_max = 0.01", "mass = 3"),
                                    "components.plant.parameters"),
    "unknown component in connection": (BASE.replace('"plant.u_l"]]', '"plnt.u_l"]]'),
                                        "connections[1]"),
    "unknown output": (BASE.replace('"driver.u_l"', '"driver.u_x"'), "connections[1]"),
    "unknown input": (BASE.replace('"plant.u_l"]]', '"plant.volts"]]'), "connections[1]"),
    "wrong causality": (BASE.replace('[["driver.u_r", "plant.u_r"]',
                                     '[["plant.u_r", "driver.u_r"]'), "connections[0]"),
    "input connected twice": (BASE.replace('"plant.u_l"]]', '"plant.u_r"]]'), "connections[1]"),
    "malformed connection": (BASE.replace('["driver.u_l", "plant.u_l"]', '["driver.u_l"]'),
                             "connections[1]"),
    "no components": (BASE.split("[components.driver]")[0].replace(
        'connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]', ""),
        "components"),
    "unknown algorithm": (BASE.replace("base_step = 0.02", 'base_step = 0.02\nalgorithm = "rk"'),
                          "simulation.algorithm"),
    "bad order": (BASE.replace("base_step = 0.02", 'base_step = 0.02\norder = ["plant"]'),
                  "simulation.order"),
    "broken toml": (BASE.replace("[simulation]", "[simulation"), "TOML"),
    "empty file": ("", "empty"),
    "connections after a table": (BASE.replace(
        'connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]', "")
        + '\nconnections = [["driver.u_r", "plant.u_r"]]\n', "top-level key"),
    "bad metrics role": (BASE + '\n[metrics]\nplant = "robot"\n', "metrics.plant"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_is_refused(tmp_path, capsys, case):
    text, needle = CASES[case]
    err = refuse(tmp_path, capsys, text)
    assert needle in err


def test_unconnected_controller_input(tmp_path, capsys):
    text = BASE.replace("[components.plant]", """[components.probe]
type = "probe_components:Probe"
step = 0.1

[components.plant]""")
    err = refuse(tmp_path, capsys, text)
    assert "'probe'" in err and "not connected" in err and "x" in err


def test_missing_file(tmp_path, capsys):
    err = refuse(tmp_path, capsys, None)
    assert "no such scenario file" in err


@pytest.mark.parametrize("override, needle", [
    ("simulation.stop_time", "KEY=VALUE"),
    ("simulation.stop_time=abc", "simulation.stop_time"),
    ("simulation.stop_time.x=1", "not a table"),
    ("simulation..x=1", "dotted key"),
    ("components.plant.parameters.h_max=-2", "components.plant.parameters"),
    ("simulation.bogus=1", "simulation.bogus"),
])
def test_bad_set_override(tmp_path, capsys, override, needle):
    path = tmp_path / "bad.toml"
    path.write_text(BASE)
    err = refuse(tmp_path, capsys, None, "--set", override)
    assert needle in err


def test_set_override_applies(tmp_path):
    from wmr_cosim import load_scenario

    path = tmp_path / "ok.toml"
    path.write_text(BASE)
    sc = load_scenario(path, ["simulation.stop_time=2", "components.plant.parameters.m_c=40",
                              "name=other"])
    assert sc.stop_time == 2.0 and sc.n_ticks == 100 and sc.name == "other"
    assert sc.components["plant"].parameters["m_c"] == 40


def test_console_command_exit_status(tmp_path):
    """The installed console command itself returns 2 and prints one line."""
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("step = 0.1", "step = 0.03"))
    proc = run_command("run", str(path), cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "components.driver.step" in proc.stderr


SHARED = """
name = "shared"
connections = [["plant.x", "controller.x"], ["plant.y", "controller.y"],
               ["plant.theta", "controller.theta"], ["plant.v", "controller.v"],
               ["plant.omega", "controller.omega"],
               ["controller.u_r", "plant.u_r"], ["controller.u_l", "plant.u_l"]]
[simulation]
stop_time = 0.2
base_step = 0.02
[shared]
trajectory = { kind = "circle", radius = 7.5 }
[components.reference]
type = "components.references:ReferenceComponent"
step = 0.02
[components.controller]
type = "components.baseline:LQRBaseline"
step = 0.1
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
"""


def test_the_reference_is_stated_once(tmp_path, capsys):
    """[shared] gives the trajectory to every component that takes one; giving one
    component its own is refused, and so are two components holding different ones."""
    from wmr_cosim import Simulation

    p = tmp_path / "s.toml"
    p.write_text(SHARED)
    sim = Simulation.from_file(p)
    ref = sim.system.components["reference"].trajectory
    assert ref == sim.system.components["controller"].trajectory and ref.radius == 7.5
    sim.close()
    err = refuse(tmp_path, capsys, SHARED,
                 "--set", "components.reference.parameters.trajectory.radius=5")
    assert "components.reference.parameters.trajectory" in err and "[shared]" in err
    two = (SHARED.replace('[shared]\ntrajectory = { kind = "circle", radius = 7.5 }\n', "")
           .replace('type = "components.baseline:LQRBaseline"\nstep = 0.1',
                    'type = "components.baseline:LQRBaseline"\nstep = 0.1\n'
                    'parameters.trajectory = { kind = "circle", radius = 5.0 }'))
    err = refuse(tmp_path, capsys, two)
    assert "hold different trajectory values" in err and "[shared]" in err


# -- limits: a scenario may lower them; only the environment raises them ---------------
@pytest.mark.parametrize("text, extra, needle, variable", [
    (BASE + "\n[limits]\nfmu_extract_mb = 100000000\n", (),
     "limits.fmu_extract_mb: 1e+08 MB is above the ceiling of 1024 MB", "WMR_COSIM_MAX_FMU_MB"),
    (BASE, ("--set", "limits.max_csv_mb=1e300"),
     "limits.max_csv_mb: 1e+300 MB is above the ceiling of 10240 MB", "WMR_COSIM_MAX_CSV_MB"),
    (BASE + "\n[limits]\nmax_memory_mb = 5000\n", (),
     "limits.max_memory_mb: 5000 MB is above the ceiling of 4096 MB",
     "WMR_COSIM_MAX_MEMORY_MB"),
], ids=["fmu_extract_mb", "max_csv_mb by --set", "max_memory_mb"])
def test_a_scenario_cannot_raise_its_own_limits(tmp_path, capsys, text, extra, needle,
                                                variable):
    err = refuse(tmp_path, capsys, text, *extra)
    assert needle in err and f"the environment variable {variable}" in err, err


def test_the_environment_raises_a_ceiling_and_a_scenario_lowers_it(tmp_path, monkeypatch):
    from wmr_cosim import load_scenario
    from wmr_cosim.scenario.limits import effective_mb

    path = tmp_path / "ok.toml"
    path.write_text(BASE + "\n[limits]\nmax_csv_mb = 15000\nfmu_extract_mb = 8\n")
    monkeypatch.setenv("WMR_COSIM_MAX_CSV_MB", "20000")
    sc = load_scenario(path)
    assert effective_mb("max_csv_mb", sc.limits) == 15000
    assert sc.extract_limit_bytes == 8 * 2**20
    assert effective_mb("max_memory_mb", sc.limits) == 4096  # not given: the ceiling
    monkeypatch.setenv("WMR_COSIM_MAX_CSV_MB", "12000")
    assert effective_mb("max_csv_mb", {}) == 12000


def test_a_bad_ceiling_in_the_environment_names_the_variable(tmp_path, capsys, monkeypatch):
    path = tmp_path / "ok.toml"
    path.write_text(BASE)
    monkeypatch.setenv("WMR_COSIM_MAX_CSV_MB", "lots")
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "WMR_COSIM_MAX_CSV_MB" in err and "'lots'" in err, err


def test_an_isolated_fmu_is_held_to_one_limit_in_parent_and_child(tmp_path, capsys,
                                                                  monkeypatch, test_fmu):
    """The ceiling is the environment's, which the isolated FMU's host process inherits:
    a scenario asking for more than it is refused before anything is extracted, where the
    parent used to extract what the child then refused."""
    fmu = test_fmu("Loop2")
    monkeypatch.setenv("WMR_COSIM_MAX_FMU_MB", "0.001")  # below this FMU's size
    text = (f'[simulation]\nstop_time = 0.2\nbase_step = 0.1\n[limits]\nfmu_extract_mb = 100\n'
            f'[components.l]\nfmu = "{fmu}"\nstep = 0.1\nisolation = "process"\n')
    err = refuse(tmp_path, capsys, text)
    assert "limits.fmu_extract_mb: 100 MB is above the ceiling of 0.001 MB" in err
    assert "set by WMR_COSIM_MAX_FMU_MB" in err
