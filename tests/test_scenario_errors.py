"""Every kind of bad scenario is refused before the run with one clear line and exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.cli import main

BASE = """
name = "base"
connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]

[simulation]
stop_time = 1.0
base_step = 0.02

[components.driver]
type = "components.sources:Schedule"
step = 0.1
parameters = { times = [0.0], u_r = [1.0], u_l = [1.0] }

[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
parameters = { h_max = 0.01 }
"""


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
                                       '"components.plants'), "components.plant"),
    "bad type path": (BASE.replace("components.plants:PythonRobotPlant", "components.plants"),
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
    from orchestrator import load_scenario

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
    proc = subprocess.run([sys.executable, "-m", "orchestrator", "run", str(path)],
                          capture_output=True, text=True, cwd=tmp_path)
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
    from orchestrator import Simulation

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
