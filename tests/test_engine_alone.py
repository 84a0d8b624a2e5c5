"""The engine runs other people's FMUs without the robot: a system of foreign FMUs loads
no module of the robot's packages and none of the heavy libraries they use, and gets the
engine's own metrics and plots."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
from scenario_builder import write_scenario

#: Top-level modules a run of foreign FMUs with plots off must not load.
NOT_LOADED = ("wmr_fmus", "wmr_components", "wmr_experiments", "wmr_benchmarks", "matplotlib",
              "scipy", "control", "clarabel", "qpsolvers", "dask")

PROBE = textwrap.dedent("""\
    import json, sys
    from wmr_cosim.cli.main import main
    code = main(sys.argv[1:])
    print(json.dumps({"code": code, "modules": sorted({m.split(".")[0] for m in sys.modules})}))
""")


def _system(tmp_path, fmu) -> str:
    """Two foreign FMUs in a chain, in this process."""
    return str(write_scenario(tmp_path, {
        "connections": [["a.x", "b.u"]],
        "simulation": {"stop_time": 0.5, "base_step": 0.01},
        "components": {"a": {"fmu": str(fmu)}, "b": {"fmu": str(fmu)}}},
        name="two", isolation="none"))


def _run(*argv: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_run_of_foreign_fmus_loads_nothing_of_the_robot(tmp_path, test_fmu):
    scenario = _system(tmp_path, test_fmu("Feedthrough2"))
    out = _run("run", scenario, "--no-plots", "--out", str(tmp_path / "out"))
    assert out["code"] == 0
    loaded = sorted(set(out["modules"]) & set(NOT_LOADED))
    assert not loaded, f"a run of foreign FMUs loaded {loaded}"
    assert "wmr_cosim" in out["modules"] and "fmpy" in out["modules"]  # not vacuous


def test_a_run_of_foreign_fmus_gets_generic_metrics_and_plots(tmp_path, test_fmu):
    scenario = _system(tmp_path, test_fmu("Feedthrough2"))
    out = _run("run", scenario, "--out", str(tmp_path / "out"))
    assert out["code"] == 0
    assert not set(out["modules"]) & {"wmr_fmus", "wmr_components", "wmr_experiments"}
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["completed"] is True and metrics["ticks"] == 50
    assert metrics["simulated_time_s"] == pytest.approx(0.5)
    assert metrics["real_time_factor"] > 0 and metrics["wall_time_s"] > 0
    assert "mse_position" not in metrics  # no [metrics] table: no tracking analysis
    files = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert files == ["metrics.json", "signals.csv", "signals.png"]


def test_the_robot_scenario_gets_its_analysis(tmp_path):
    """A [metrics] table switches the robot's analysis on: its metrics, the command
    line's summary lines and its plots besides the generic one."""
    from wmr_cosim.cli.main import main

    out = tmp_path / "out"
    code = main(["run", "paper_case1", "--set", "simulation.stop_time=12", "--out", str(out)])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mse_position"] is not None and metrics["controller_step_ms_median"] > 0
    assert metrics["step_ms"]["controller"]["median"] == metrics["controller_step_ms_median"]
    assert {"trajectory.png", "velocities.png", "voltages.png", "signals.png"} <= {
        p.name for p in out.iterdir()}


def test_a_bad_analysis_table_is_refused_naming_its_key(tmp_path, capsys):
    from wmr_cosim.cli.main import main

    code = main(["run", "paper_case1", "--set", 'metrics.plant="nobody"',
                 "--out", str(tmp_path / "out")])
    assert code == 2
    assert "metrics.plant: names no component" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
