"""Faults during a run: the master stops with a clear message and loses nothing.

For each fault the run stops (or, for a QP failure, carries on with the controller's
fallback), ``signals.csv`` holds every row up to the fault and reads back, and
``metrics.json`` says what happened. The console command turns them into one line on
stderr and exit status 1 (130 for an interruption); a component that cannot even be
initialised is refused with exit status 2, before any file is written.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_runner import start_command
from wmr_cosim import Simulation, run_scenario
from wmr_cosim.cli.main import main
from wmr_cosim.output.observers import read_signals_csv

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "paper_case1.toml"

FAULTY = """
connections = [["source.u_r", "plant.u_r"], ["source.u_l", "plant.u_l"]]
[simulation]
stop_time = 3.0
base_step = 0.02
[components.source]
type = "fault_components:Faulty"
step = 0.1
parameters = {{ how = "{how}", at = {at} }}
[components.plant]
{plant}
step = 0.02
parameters = {{ h_max = 0.01 }}
"""
PY_PLANT = 'type = "components.plants:PythonRobotPlant"'


def faulty(tmp_path: Path, how: str, at: float, plant: str = PY_PLANT) -> Path:
    p = tmp_path / f"{how}.toml"
    p.write_text(FAULTY.format(how=how, at=at, plant=plant))
    return p


def check_written(out: Path, last_time: float, n_rows: int) -> dict:
    """signals.csv reads back with rows up to ``last_time``; returns metrics.json."""
    t, sig = read_signals_csv(out / "signals.csv")
    assert len(t) == n_rows
    if n_rows:
        assert t[-1] == pytest.approx(last_time)
        assert all(np.all(np.isfinite(v)) for v in sig.values())
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False
    assert metrics["end_time"] == pytest.approx(last_time if n_rows else 0.0)
    return metrics


@pytest.mark.parametrize("how, at, needle", [
    ("raise", 1.0, "ZeroDivisionError"),
    ("missing", 1.0, "KeyError"),
    ("text", 1.0, "TypeError"),
])
def test_component_that_fails_mid_run(tmp_path, capsys, how, at, needle):
    out = tmp_path / "out"
    rc = main(["run", str(faulty(tmp_path, how, at)), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "'source'" in err and "t = 1 s" in err and needle in err, err
    m = check_written(out, 0.98, 50)
    ev = [e for e in m["events"] if e["kind"] == "error"]
    assert len(ev) == 1 and ev[0]["component"] == "source" and ev[0]["time"] == 1.0
    assert m["error"] and "source" in m["error"]


def test_failure_on_the_first_step_leaves_a_readable_empty_csv(tmp_path):
    out = tmp_path / "out"
    res = run_scenario(faulty(tmp_path, "raise", 0.0), out, progress=False, plots=True)
    assert not res.ok and len(res.time) == 0
    header = (out / "signals.csv").read_text().splitlines()
    assert header == ["time," + ",".join(res.signals)]
    m = check_written(out, 0.0, 0)
    assert m["events"][-1]["time"] == 0.0


def test_component_that_cannot_initialise_is_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["run", str(faulty(tmp_path, "init", 0.0)), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "components.source" in err and "/dev/robot0" in err
    assert not (out / "signals.csv").exists() and not out.exists()


def test_python_api_keeps_results_of_a_failed_initialisation(tmp_path):
    """Through the API an initialisation failure is an error in the results, as any."""
    sim = Simulation.from_file(faulty(tmp_path, "init", 0.0), out_dir=tmp_path / "o")
    res = sim.run(progress=False)
    assert not res.ok and "initialisation failed" in res.error
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["completed"] is False


def test_plain_string_events_of_a_user_component_do_not_break_metrics(tmp_path):
    out = tmp_path / "out"
    res = run_scenario(faulty(tmp_path, "string_events", 2.5), out, progress=False,
                       plots=False)
    assert res.ok
    m = json.loads((out / "metrics.json").read_text())
    notes = [e for e in m["events"] if e.get("component") == "source"]
    assert [e["message"] for e in notes] == ["note at t = 2.50", "note at t = 2.60",
                                             "note at t = 2.70", "note at t = 2.80",
                                             "note at t = 2.90", "note at t = 3.00"]


def test_nan_on_a_connection_through_the_console(tmp_path, capsys):
    text = """
connections = [["plant.x", "probe.x"], ["probe.u_r", "plant.u_r"], ["probe.u_l", "plant.u_l"]]
[simulation]
stop_time = 3.0
base_step = 0.02
[components.probe]
type = "probe_components:Probe"
step = 0.1
parameters = { nan_at = 1.5, gain = 1.0 }
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.02
parameters = { x0 = 1.0, h_max = 0.01 }
"""
    p = tmp_path / "nan.toml"
    p.write_text(text)
    out = tmp_path / "out"
    rc = main(["run", str(p), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1, err
    assert "'probe'" in err and "'u_r'" in err and "nan" in err and "t = 1.5 s" in err
    m = check_written(out, 1.48, 75)
    assert m["events"][-1] == {"time": 1.5, "component": "probe", "kind": "error",
                               "message": "output 'u_r' is nan (not finite)"}


def test_fmu_do_step_error_through_the_console(tmp_path, capsys, wmr_fmu):
    """The WMR FMU refuses a step whose state overflows: fmi2Error from fmi2DoStep."""
    text = f"""
connections = [["plant.x", "probe.x"], ["probe.u_r", "plant.u_r"], ["probe.u_l", "plant.u_l"]]
[simulation]
stop_time = 3.0
base_step = 0.02
[components.probe]
type = "probe_components:Probe"
step = 0.1
parameters = {{ gain = 1.0, huge_at = 1.0 }}
[components.plant]
fmu = "{wmr_fmu}"
step = 0.02
parameters = {{ x0 = 1.0 }}
"""
    p = tmp_path / "fmu.toml"
    p.write_text(text)
    out = tmp_path / "out"
    rc = main(["run", str(p), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1, err
    assert "'plant'" in err and "doStep" in err and "t = 1 s" in err
    assert "the FMU said" in err  # the FMU's own logged reason is passed on
    m = check_written(out, 1.0, 51)
    assert m["events"][-1]["component"] == "plant" and m["events"][-1]["time"] == 1.0


def test_qp_failure_in_a_full_paper_run_falls_back_and_is_reported(tmp_path, capsys):
    """Clarabel limited to one interior-point iteration fails every QP of the NMPC: the
    controller applies its fallback plan each time, the run completes, and metrics.json
    lists one solver_fallback event per sample."""
    out = tmp_path / "out"
    rc = main(["run", str(CASE1), "--out", str(out), "--no-plots",
               "--set", "simulation.stop_time=3",
               "--set", "components.controller.parameters.solver_options={max_iter = 1}"])
    capsys.readouterr()
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is True and m["error"] is None
    fallbacks = [e for e in m["events"] if e["kind"] == "solver_fallback"]
    assert len(fallbacks) == 31  # every controller sample, t = 0, 0.1, ..., 3.0
    assert [round(e["time"], 9) for e in fallbacks] == [round(0.1 * k, 9) for k in range(31)]
    assert all(e["component"] == "controller" and "MaxIterations" in e["message"]
               for e in fallbacks)
    t, sig = read_signals_csv(out / "signals.csv")
    assert len(t) == 151 and t[-1] == 3.0
    for c in ("controller.u_r", "controller.u_l"):
        assert np.all(np.isfinite(sig[c])) and np.max(np.abs(sig[c])) <= 12.0
    assert all(np.all(np.isfinite(v)) for v in sig.values())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_run_writes_its_results(tmp_path, sig):
    """Ctrl-C, or a scheduler's SIGTERM, in the middle of a long run loses nothing."""
    out = tmp_path / "out"
    proc = start_command("run", str(CASE1), "--set", "simulation.stop_time=3600", "--no-plots",
                         "--out", str(out), cwd=REPO)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait for a few flushed blocks of rows
            csv = out / "signals.csv"
            if csv.exists() and csv.stat().st_size > 400_000:
                break
            time.sleep(0.1)
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    t, sig_values = read_signals_csv(out / "signals.csv")
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and m["events"][-1]["kind"] == "interrupted"
    # every row up to the interruption is on disk: none of the pending rows was lost
    assert len(t) > 500 and np.allclose(np.diff(t), 0.02)
    assert m["end_time"] == t[-1] and math.isfinite(m["mse_position"])
