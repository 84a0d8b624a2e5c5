"""The paper's experiments: scenarios, controller ordering, targets, report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from wmr_cosim import Simulation, load_scenario
from wmr_cosim.scenario.schema import parse_scenario

from wmr_experiments.report import CONTROLLERS, LABELS, make_report, scenario_variant

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
CASE1 = SCENARIOS / "paper_case1.toml"
CASE2 = SCENARIOS / "paper_case2.toml"


def run_variant(path: Path, controller: str, stop_time: float | None = None,
                plant_line: dict | None = None):
    data = load_scenario(path).data
    data = scenario_variant(data, controller)
    if stop_time is not None:
        data["simulation"]["stop_time"] = stop_time
    if plant_line is not None:
        # Only the initial pose, which every plant has; then swap the one line.
        plant = data["components"]["plant"]
        plant["parameters"] = {k: plant["parameters"][k] for k in ("x0", "y0", "theta0")}
        del plant["fmu"]
        plant.update(plant_line)
    sim = Simulation(parse_scenario(data, str(path)))
    return sim.run(progress=False)


def test_scenarios_carry_the_fixed_settings():
    for path in (CASE1, CASE2):
        sc = load_scenario(path)
        assert sc.stop_time == 60.0 and sc.base_step == 0.02 and sc.settle_time == 10.0
        assert sc.components["plant"].target == "wmr" and sc.components["plant"].step == 0.02
        ctrl = sc.components["controller"]
        assert ctrl.step == 0.1
        p = ctrl.parameters
        assert (p["Np"], p["Nc"], p["Q"], p["R"], p["alpha"]) == (5, 1, [50.0, 30.0, 1.0],
                                                                  [0.005, 0.005], 0.92)
        assert (p["u_min"], p["u_max"], p["predictor"]) == (-12.0, 12.0, "fuzzy")
        assert sc.shared["model"] == {"m_c": 25.2, "I_c": 10.94, "K1": 8.64, "K2": 2.074}
        assert sc.shared["trajectory"] == {"kind": "circle", "center": [10.0, 25.0],
                                           "radius": 7.5, "omega": 0.2}
        assert "trajectory" not in p and "model" not in p  # stated once, in [shared]
        plant = sc.components["plant"].parameters
        assert (plant["x0"], plant["y0"], plant["theta0"]) == (19.0, 24.0, np.pi / 2)
        assert (plant["F_v_lin"], plant["F_c_lin"], plant["F_v_ang"], plant["F_c_ang"],
                plant["eps_sgn"]) == (5.0, 4.0, 2.0, 1.5, 0.01)
        assert plant["m_c"] == 36.0 and plant["K1"] == 7.2
    d = load_scenario(CASE2).components["disturbance"].parameters
    assert d == {"t_on": 5.0, "tau_d_v": 40.0, "tau_d_w": 8.0}
    assert "disturbance" not in load_scenario(CASE1).components


@pytest.mark.parametrize("path", [CASE1, CASE2], ids=["case1", "case2"])
def test_adaptive_beats_non_adaptive_shortened(path):
    """20 s runs (metrics from 10 s on): the ordering holds and voltages stay bounded."""
    adaptive = run_variant(path, "adaptive", stop_time=20.0)
    fixed = run_variant(path, "non_adaptive", stop_time=20.0)
    assert adaptive.ok and fixed.ok
    a, f = adaptive.metrics["mse_position"], fixed.metrics["mse_position"]
    assert a < f / 100, (a, f)
    for res in (adaptive, fixed):
        assert res.metrics["max_abs_u"] <= 12.0
        assert np.all(np.abs(res["controller.u_r"]) <= 12.0)


@pytest.mark.parametrize("controller", ["adaptive", "oracle"])
def test_reference_input_from_the_predictor_removes_the_steady_offset(controller):
    """u_ref from the approximate model leaves a steady offset on the circle (its R term
    pulls towards the wrong voltages); taken from the predictor's own static map, the
    offset vanishes. Shortened case 1, metrics from 10 s."""
    own = run_variant(CASE1, controller, stop_time=20.0)
    data = scenario_variant(load_scenario(CASE1).data, controller)
    data["simulation"]["stop_time"] = 20.0
    data["components"]["controller"]["parameters"]["reference_input"] = "model"
    other = Simulation(parse_scenario(data, str(CASE1))).run(progress=False)
    assert own.metrics["mse_position"] < 1e-12
    assert other.metrics["mse_position"] > 1e3 * own.metrics["mse_position"]


def test_disturbance_reaches_the_plant():
    res = run_variant(CASE2, "adaptive", stop_time=6.0)
    t = res.time
    assert np.all(res["disturbance.tau_d_v"][t < 5.0] == 0.0)
    assert np.all(res["disturbance.tau_d_v"][t >= 5.0] == 40.0)
    assert np.all(res["disturbance.tau_d_w"][t >= 5.0] == 8.0)


@pytest.mark.parametrize("plant_line", [
    {"fmu": "wmr"},
    {"fmu": "unicycle"},
    {"type": "components.plants:PythonRobotPlant"},
], ids=["c-fmu-wmr", "pythonfmu-unicycle", "python-plant"])
def test_swap_plant_in_the_closed_loop(plant_line, monkeypatch, tmp_path):
    """The paper scenario runs unchanged with another plant (one line changed)."""
    monkeypatch.chdir(tmp_path)
    res = run_variant(CASE1, "adaptive", stop_time=12.0, plant_line=plant_line)
    assert res.ok
    # Every plant is driven onto the circle: the last position error is small.
    err = np.hypot(res["plant.x"] - res["reference.x"], res["plant.y"] - res["reference.y"])
    assert err[-1] < 0.05, err[-1]


def test_report_writes_table_and_figures(tmp_path):
    results = make_report(tmp_path, jobs=2, stop_time=12.0, experiments=())
    assert set(results) == {"paper_case1", "paper_case2"}
    for name in ("table4.md", "table4.csv", "report.json", "fig4_trajectories.png",
                 "fig5_velocities.png", "fig6_voltages.png", "fig7_disturbance.png",
                 "fig7c_error.png", "coverage.png"):
        assert (tmp_path / name).stat().st_size > 100, name
    table = (tmp_path / "table4.md").read_text()
    assert "0.0453" in table and "0.0019" in table  # the paper's values beside ours
    for header in ("MSE heading", "max position error", "saturated", "from onset"):
        assert header in table, header
    for label in LABELS.values():
        assert table.count(f"| {label} |") == 2, label  # six controllers, both cases
    for case in ("paper_case1", "paper_case2"):
        m = results[case]
        assert set(m) == set(CONTROLLERS)
        assert m["adaptive"]["mse_position"] < m["non_adaptive"]["mse_position"]
        for ctrl in CONTROLLERS:
            assert m[ctrl]["completed"], ctrl
            assert m[ctrl]["saturation_fraction"] is not None  # u_limit = 12 V
            assert m[ctrl]["mse_heading"] is not None
        saved = json.loads((tmp_path / case / "adaptive" / "metrics.json").read_text())
        assert saved["mse_position"] == m["adaptive"]["mse_position"]
    # Case 2's variants ask for the window from the disturbance's onset.
    onset = results["paper_case2"]["adaptive"]
    assert onset["window_start_onset"] == 5.0 and onset["mse_position_onset"] is not None
    assert "mse_position_onset" not in results["paper_case1"]["adaptive"]


def test_report_runs_the_experiments_beyond_the_paper(tmp_path):
    """A shortened run of one experiment writes its table and figure (the full ones are
    the slow tests of tests/test_robustness.py)."""
    results = make_report(tmp_path, jobs=2, stop_time=11.0, cases=(), experiments=("delay",))
    rows = results["extended"]["delay"]
    assert set(rows) == set(CONTROLLERS) | {"adaptive_uncompensated", "baseline_uncompensated"}
    assert all(m["completed"] for m in rows.values())
    text = (tmp_path / "robustness.md").read_text()
    assert "delay not compensated" in text and "reversing" in text
    assert (tmp_path / "delay.png").stat().st_size > 100
    with pytest.raises(ValueError, match="unknown experiment"):
        make_report(tmp_path, cases=(), experiments=("moon",))


def test_variant_only_changes_the_controller():
    data = load_scenario(CASE2).data
    for ctrl in CONTROLLERS:
        v = scenario_variant(data, ctrl)
        assert v["components"]["plant"] == data["components"]["plant"]
        assert v["components"]["disturbance"] == data["components"]["disturbance"]
        assert v["simulation"] == data["simulation"]
        assert v["shared"] == data["shared"]
        assert v["metrics"] == {**data["metrics"], "windows": {"onset": 5.0}}
    types = {ctrl: scenario_variant(data, ctrl)["components"]["controller"]["type"]
             for ctrl in CONTROLLERS}
    assert types["lqi"] == "components.lqi:LQIBaseline"
    assert types["offset_free"] == "components.offset_free:OffsetFreeNMPC"
    free = scenario_variant(data, "offset_free")["components"]["controller"]["parameters"]
    assert "predictor" not in free and "alpha" not in free and free["Np"] == 5
    oracle = scenario_variant(data, "oracle")["components"]["controller"]["parameters"]
    assert oracle["oracle_model"]["m_c"] == 36.0 and oracle["oracle"]["tau_d"] == [40.0, 8.0]
    with pytest.raises(ValueError, match="unknown controller"):
        scenario_variant(data, "pid")


@pytest.mark.slow
@pytest.mark.parametrize("path, pos_max", [(CASE1, 1e-5), (CASE2, 1e-4)], ids=["case1", "case2"])
def test_full_paper_runs_meet_the_targets(path, pos_max):
    """The full 60 s runs, as the scenario files have them."""
    adaptive = run_variant(path, "adaptive")
    fixed = run_variant(path, "non_adaptive")
    assert adaptive.ok and fixed.ok
    m = adaptive.metrics
    assert m["mse_position"] <= pos_max, m["mse_position"]
    if path == CASE1:
        assert m["mse_velocity"] <= 1e-3, m["mse_velocity"]
    assert fixed.metrics["mse_position"] >= 100 * m["mse_position"]
    for res in (adaptive, fixed):
        assert res.metrics["max_abs_u"] <= 12.0


@pytest.mark.parametrize("jobs", [1, 2], ids=["this-process", "dask-cluster"])
def test_report_keeps_the_other_runs_when_one_fails(tmp_path, monkeypatch, jobs):
    """One run whose plant fails at its first step (a voltage source the FMU refuses,
    set in the data the parent builds): the report writes the other runs' table, says
    which run failed and why, and the command exits 1 (jobs=2: on the Dask engine)."""
    from wmr_cosim.cli.main import main

    import wmr_experiments.report as report

    original = report.scenario_variant

    def broken(data, controller):
        v = original(data, controller)
        if controller == "baseline":
            v["components"]["plant"]["parameters"]["K1"] = -1.0  # refused by the FMU
        return v

    monkeypatch.setattr(report, "scenario_variant", broken)
    with pytest.raises(report.ReportRunsFailed, match=r"paper_case1/baseline: .*K1") as info:
        make_report(tmp_path, jobs=jobs, stop_time=0.5, cases=("paper_case1",),
                    controllers=("adaptive", "baseline"), experiments=())
    assert set(info.value.failed) == {"paper_case1/baseline"}
    table = (tmp_path / "table4.md").read_text()
    assert f"| {LABELS['adaptive']} |" in table
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["paper_case1"]["adaptive"]["completed"]
    # The coverage grids came back from the run (the engine's collect hook).
    assert (tmp_path / "coverage.png").stat().st_size > 100
    assert main(["report", "--out", str(tmp_path / "cli"), "--jobs", "0"]) == 2
