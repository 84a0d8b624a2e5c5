"""The master algorithm, the Python API, recording and results, with in-process plants."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from wmr_cosim import Simulation, load_scenario, run_scenario
from wmr_cosim.output.observers import read_signals_csv

OPEN_LOOP = """
name = "open"
connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]

[simulation]
stop_time = {stop}
base_step = 0.02

[components.driver]
type = "components.sources:Schedule"
step = {driver_step}
parameters = {{ times = [0.0, 0.5, 1.3], u_r = [3.0, -4.0, 12.0], u_l = [3.0, 5.0, 0.0] }}

[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
parameters = {{ h_max = 0.005 }}
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_time_grid_is_exact_and_voltages_change_only_on_controller_grid(tmp_path):
    path = write(tmp_path, OPEN_LOOP.format(stop=60.0, driver_step=0.1))
    sim = Simulation.from_file(path, overrides=["components.plant.parameters.h_max=0.02"])
    res = sim.run(progress=False)
    assert res.ok
    t = res.time
    assert len(t) == 3001
    assert t[-1] == 60.0
    assert np.all(np.abs(np.diff(t) - 0.02) < 1e-12)
    u = res["driver.u_r"]
    changes = t[1:][np.diff(u) != 0]
    k = changes / 0.1
    assert np.allclose(k, np.round(k), atol=1e-9)


def test_rate_ratio_1_to_7_and_zero_order_hold(tmp_path):
    text = """
connections = [["plant.x", "probe.x"], ["probe.u_r", "counter.u"]]
[simulation]
stop_time = 1.4
base_step = 0.01
[components.probe]
type = "probe_components:Probe"
step = 0.07
[components.counter]
type = "probe_components:Counter"
step = 0.01
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.07
parameters = { x0 = 2.0, h_max = 0.01 }
"""
    sim = Simulation.from_file(write(tmp_path, text))
    res = sim.run(progress=False)
    assert res.ok and res.time[-1] == 1.4 and len(res.time) == 141
    probe = sim.system.components["probe"]
    times = [round(t, 9) for t, _ in probe.seen]
    assert times == [round(0.07 * k, 9) for k in range(21)]
    # The plant (step 0.07) publishes only at its own step ends: its outputs are held
    # in between, and the counter (0.01) ran 140 steps.
    x = res["plant.x"]
    for k in range(20):
        block = x[7 * k: 7 * k + 7]
        assert np.all(block == block[0])
    assert res["counter.n"][-1] == 140


def test_controller_sees_plant_at_its_sampling_time(tmp_path):
    """Gauss-Seidel: the probe at t reads plant.x(t), and the plant uses u(t) at once."""
    text = """
connections = [["plant.x", "probe.x"], ["probe.u_r", "plant.u_r"], ["probe.u_l", "plant.u_l"]]
[simulation]
stop_time = 1.0
base_step = 0.02
[components.probe]
type = "probe_components:Probe"
step = 0.1
parameters = { gain = 2.0 }
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
parameters = { x0 = 1.0, h_max = 0.005 }
"""
    sim = Simulation.from_file(write(tmp_path, text))
    res = sim.run(progress=False)
    probe = sim.system.components["probe"]
    for t, seen in probe.seen:
        i = int(round(t / 0.02))
        assert res.time[i] == pytest.approx(t)
        assert seen["x"] == res["plant.x"][i]          # the plant state at exactly t
        assert res["probe.u_r"][i] == 2.0 * seen["x"]   # recorded in the same row
    # u computed at t = 0 from x(0) = 1 (u_r = 2, u_l = -2) turns the plant at once.
    assert res["plant.omega"][0] == 0 and res["plant.omega"][1] > 0


def test_jacobi_reads_values_from_tick_start(tmp_path):
    text = """
connections = [["driver.u_r", "probe.x"]]
[simulation]
stop_time = 0.4
base_step = 0.1
algorithm = "{alg}"
[components.driver]
type = "components.sources:Schedule"
step = 0.1
parameters = {{ times = [0.0, 0.2], u_r = [1.0, 5.0], u_l = [0.0, 0.0] }}
[components.probe]
type = "probe_components:Probe"
step = 0.1
"""
    seen = {}
    for alg in ("gauss-seidel", "jacobi"):
        sim = Simulation.from_file(write(tmp_path, text.format(alg=alg)))
        sim.run(progress=False)
        seen[alg] = [s["x"] for _, s in sim.system.components["probe"].seen]
    assert seen["gauss-seidel"] == [1.0, 1.0, 5.0, 5.0, 5.0]
    assert seen["jacobi"] == [1.0, 1.0, 1.0, 5.0, 5.0]


def test_python_api_step_and_read(tmp_path):
    sim = Simulation.from_file(write(tmp_path, OPEN_LOOP.format(stop=2.0, driver_step=0.1)))
    sim.initialize()
    assert sim.time == 0.0
    assert sim.step() == pytest.approx(0.02)
    assert sim.run_until(1.0) == 1.0
    x_mid = sim.get("plant.x")
    assert x_mid > 0
    with pytest.raises(KeyError, match="no signal"):
        sim.get("plant.nope")
    res = sim.run(progress=False)
    assert res.time[-1] == 2.0
    assert res["plant.x"][50] == x_mid
    assert set(sim.signals) >= {"plant.x", "driver.u_r"}


def test_results_files_and_csv_round_trip(tmp_path):
    # [metrics] switches the robot's tracking analysis on (wmr_experiments.tracking)
    path = write(tmp_path, OPEN_LOOP.format(stop=1.0, driver_step=0.1)
                 + '[metrics]\ncontroller = "driver"\n')
    out = tmp_path / "out"
    res = run_scenario(path, out, progress=False)
    assert res.ok
    t, sig = read_signals_csv(out / "signals.csv")
    header = (out / "signals.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "plant.x" in header and "driver.u_r" in header
    assert np.array_equal(sig["plant.x"], res["plant.x"])  # bit-exact through the CSV
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("mse_position", "mse_velocity", "settle_time", "max_abs_u", "wall_time_s",
                "controller_step_ms_median", "controller_step_ms_p99", "events"):
        assert key in metrics
    assert (out / "trajectory.png").stat().st_size > 1000


def test_failure_mid_run_keeps_results(tmp_path):
    text = """
connections = [["plant.x", "probe.x"], ["probe.u_r", "plant.u_r"], ["probe.u_l", "plant.u_l"]]
[simulation]
stop_time = 5.0
base_step = 0.02
[components.probe]
type = "probe_components:Probe"
step = 0.1
parameters = { gain = 1.0, fail_at = 2.0 }
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
parameters = { x0 = 1.0, h_max = 0.01 }
"""
    out = tmp_path / "out"
    res = run_scenario(write(tmp_path, text), out, progress=False)
    assert not res.ok
    assert "probe" in res.error and "2" in res.error
    t, sig = read_signals_csv(out / "signals.csv")
    assert t[-1] == pytest.approx(1.98)  # every row before the failing tick
    assert len(t) == 100
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False
    ev = [e for e in m["events"] if e["kind"] == "error"]
    assert ev and ev[0]["component"] == "probe" and ev[0]["time"] == pytest.approx(2.0)


def test_components_are_terminated_after_failure(tmp_path):
    text = OPEN_LOOP.format(stop=1.0, driver_step=0.1).replace(
        "[components.plant]", """[components.probe]
type = "probe_components:Probe"
step = 0.1
parameters = { fail_at = 0.5 }

[components.plant]""").replace(
        'connections = [', 'connections = [["plant.x", "probe.x"], ')
    sim = Simulation.from_file(write(tmp_path, text))
    res = sim.run(progress=False)
    assert not res.ok
    assert sim.system.components["probe"].terminated


def test_scenario_order_and_metrics_roles(tmp_path):
    text = OPEN_LOOP.format(stop=1.0, driver_step=0.1).replace(
        "base_step = 0.02", 'base_step = 0.02\norder = ["plant", "driver"]')
    sc = load_scenario(write(tmp_path, text))
    assert sc.order == ["plant", "driver"]
    assert sc.n_ticks == 50


def test_events_carry_the_scenario_component_name(tmp_path):
    text = OPEN_LOOP.format(stop=0.2, driver_step=0.1).replace(
        "[components.plant]", """[components.watch]
type = "probe_components:Probe"
step = 0.1

[components.plant]""").replace('connections = [', 'connections = [["plant.x", "watch.x"], ')
    sim = Simulation.from_file(write(tmp_path, text))
    probe = sim.system.components["watch"]
    probe.events.append({"time": 0.05, "component": "controller", "kind": "note",
                         "message": "hello"})
    probe.events.append("a bare string")
    res = sim.run(progress=False)
    evs = res.metrics["events"]
    assert [e["component"] for e in evs] == ["watch", "watch"]
    assert evs[1]["time"] == 0.05 and evs[0]["message"] == "a bare string"


def test_progress_line_only_after_a_second(tmp_path, capsys, monkeypatch):
    from wmr_cosim import simulation

    sc = load_scenario(write(tmp_path, OPEN_LOOP.format(stop=10.0, driver_step=0.1)))
    clock = {"now": 100.0}
    monkeypatch.setattr(simulation._time, "perf_counter", lambda: clock["now"])
    p = simulation._Progress(sc)
    clock["now"] = 100.5
    p(2.0)
    assert capsys.readouterr().err == ""  # a run under a second shows nothing
    clock["now"] = 101.5
    p(5.0)
    p.done()
    err = capsys.readouterr().err
    assert "50.0%" in err and "t =     5.00 s" in err and err.endswith("\n")


def test_no_progress_when_stderr_is_not_a_terminal(tmp_path, capfd):
    sim = Simulation.from_file(write(tmp_path, OPEN_LOOP.format(stop=1.0, driver_step=0.1)))
    sim.run()  # default: progress only on a terminal; pytest's stderr is not one
    assert capfd.readouterr().err == ""


def test_failed_step_in_the_api_is_kept_and_stops_stepping(tmp_path):
    from wmr_cosim import ComponentError

    text = """
connections = [["plant.x", "probe.x"], ["probe.u_r", "plant.u_r"]]
[simulation]
stop_time = 2.0
base_step = 0.02
[components.probe]
type = "probe_components:Probe"
step = 0.1
parameters = { fail_at = 0.5 }
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
parameters = { h_max = 0.01 }
"""
    sim = Simulation.from_file(write(tmp_path, text))
    with pytest.raises(ComponentError, match="probe"):
        sim.run_until(1.0)
    with pytest.raises(RuntimeError, match="stopped at t = 0.5"):
        sim.step()
    res = sim.results()
    assert not res.ok and "probe" in res.error
    assert [e["kind"] for e in res.metrics["events"]] == ["error"]
    with pytest.raises(RuntimeError, match="closed"):
        sim.step()


def test_record_limits_the_columns(tmp_path):
    text = OPEN_LOOP.format(stop=0.5, driver_step=0.1).replace(
        "parameters = { h_max = 0.005 }", 'parameters = { h_max = 0.005 }\nrecord = ["x", "v"]')
    out = tmp_path / "out"
    res = run_scenario(write(tmp_path, text), out, progress=False)
    assert sorted(res.signals) == ["driver.u_l", "driver.u_r", "plant.v", "plant.x"]
    header = (out / "signals.csv").read_text().splitlines()[0]
    assert header == "time,driver.u_r,driver.u_l,plant.x,plant.v"


def test_simulation_as_context_manager_terminates(tmp_path, wmr_fmu):
    text = OPEN_LOOP.format(stop=1.0, driver_step=0.1).replace(
        'type = "components.plants:PythonRobotPlant"', f'fmu = "{wmr_fmu}"')
    with Simulation.from_file(write(tmp_path, text)) as sim:
        sim.run_until(0.5)
        plant = sim.system.components["plant"]
        extraction = plant._extraction
        assert extraction.folder.is_dir() and extraction.users >= 1
    # The instance is freed and the extraction released (kept for reuse by later runs in
    # this process; removed when the process ends).
    assert plant.backend is None and plant._extraction is None
    assert extraction.users == 0
    with pytest.raises(RuntimeError, match="closed"):
        sim.step()


def test_a_plot_failure_keeps_the_run(tmp_path, monkeypatch):
    import wmr_cosim.output.plots as plots

    def broken(*a, **k):
        raise ValueError("no display for you")

    monkeypatch.setattr(plots, "plot_signals", broken)
    out = tmp_path / "out"
    res = run_scenario(write(tmp_path, OPEN_LOOP.format(stop=0.5, driver_step=0.1)), out,
                       progress=False)
    assert res.ok
    m = json.loads((out / "metrics.json").read_text())
    assert m["events"][-1]["kind"] == "plot_failed" and "no display" in m["events"][-1]["message"]


EMITTER = '''
import math


class Emitter:
    """Outputs a, b, c: row k of ``rows`` at its k-th step (strings: float("inf") etc.)."""

    sampled = True
    inputs = ()
    outputs = ("a", "b", "c")

    def __init__(self, rows, fast=False):
        named = {"text": "text", "none": None}
        self.rows = [[(named[v] if v in named else float(v)) if isinstance(v, str) else v
                      for v in r] for r in rows]
        self.k = 0
        if fast:
            self.get_output_values = lambda: list(self.rows[min(self.k, len(self.rows) - 1)])

    def initialize(self, t0, step):
        self.k = 0

    def set_inputs(self, values):
        pass

    def do_step(self, t, h):
        self.k = int(round(t / h))

    def get_outputs(self):
        return dict(zip(self.outputs, self.rows[min(self.k, len(self.rows) - 1)]))

    def terminate(self):
        pass
'''


@pytest.fixture(scope="module")
def emitter_dir(tmp_path_factory):
    """A folder holding the Emitter's module (one per run: a module is imported once)."""
    folder = tmp_path_factory.mktemp("emitter")
    (folder / "emitter_mod.py").write_text(EMITTER)
    return folder


def _emit(tmp_path, folder, rows, fast):
    text = f"""
[simulation]
stop_time = {0.1 * (len(rows) - 1)}
base_step = 0.1
[components.emitter]
type = "emitter_mod:Emitter"
step = 0.1
parameters = {{ rows = {json.dumps(rows)}, fast = {str(fast).lower()} }}
"""
    sim = Simulation(load_scenario(write(tmp_path, text)), allow_modules=[folder])
    return sim.run(progress=False)


@pytest.mark.parametrize("fast", [False, True])
def test_finite_check_accepts_an_overflowing_sum_of_finite_outputs(tmp_path, emitter_dir,
                                                                   fast):
    """The one-sum finite test fails on 1e308 + 1e308 = inf; the values are then checked
    one by one and, all finite, recorded as they are."""
    rows = [[1.0, 2.0, 3.0], [1e308, 1e308, -1.0], [-1e308, -1e308, 2.0], [0.5, 1, True]]
    res = _emit(tmp_path, emitter_dir, rows, fast)
    assert res.ok, res.error
    assert [res.signals[f"emitter.{v}"].tolist() for v in "abc"] == \
        [[r[j] for r in rows] for j in range(3)]


@pytest.mark.parametrize("fast", [False, True])
@pytest.mark.parametrize("bad, message", [
    (["inf", 1.0, 2.0], "output 'a' is inf (not finite)"),
    ([1.0, "-inf", "inf"], "output 'b' is -inf (not finite)"),
    ([1.0, 2.0, "nan"], "output 'c' is nan (not finite)"),
    ([1.0, "nan", "text"], "output 'b' is nan (not finite)"),
    (["text", "nan", 1.0], "TypeError: must be real number, not str"),
    ([1.0, "none", 2.0], "TypeError: must be real number, not NoneType"),
])
def test_non_finite_outputs_are_refused_naming_the_first(tmp_path, emitter_dir, fast, bad,
                                                         message):
    """Never a non-finite value on the bus: the error names the component, the first
    bad output and the time, as the value-by-value check always did."""
    res = _emit(tmp_path, emitter_dir, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], bad], fast)
    assert not res.ok
    ev = [e for e in res.metrics["events"] if e["kind"] == "error"]
    assert ev[0]["component"] == "emitter" and ev[0]["time"] == pytest.approx(0.2)
    assert ev[0]["message"] == message
    assert len(res.time) == 2  # the rows before the failing step
