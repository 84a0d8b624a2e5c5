"""Python components in processes of their own (``isolation = "process"`` on a ``type``):
the same results as in this process, steps that really run at the same time, and a
crash, exit, hang or exception that costs the run and nothing else.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from wmr_cosim.cli.main import main
from wmr_cosim.output.observers import read_signals_csv


def write(tmp_path, text: str, name: str = "s") -> str:
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return str(p)


def run(path, out, *extra):
    code = main(["run", str(path), "--out", str(out), "--no-plots", *extra])
    metrics = json.loads((out / "metrics.json").read_text()) \
        if (out / "metrics.json").exists() else None
    sig = read_signals_csv(out / "signals.csv") if (out / "signals.csv").exists() else None
    return code, sig, metrics


def test_paper_controller_in_a_process_gives_the_same_run(tmp_path):
    """Case 1 for 3 s with the NMPC and the reference in processes of their own: every
    recorded value equals the in-process run's, bit for bit; the controller's step times
    and the metrics come back from its process."""
    args = ["--set", "simulation.stop_time=3"]
    code, (t, local), m_local = run("paper_case1", tmp_path / "local", *args)
    assert code == 0
    code, (t2, hosted), m = run("paper_case1", tmp_path / "hosted", *args, "--set",
                                'components.controller.isolation="process"', "--set",
                                'components.reference.isolation="process"')
    assert code == 0 and m["completed"]
    np.testing.assert_array_equal(t, t2)
    assert set(local) == set(hosted)
    for key in local:
        np.testing.assert_array_equal(hosted[key], local[key], err_msg=key)
    assert m["mse_position"] == m_local["mse_position"]
    assert m["controller_step_ms_median"] is not None and m["controller_step_ms_median"] > 0


BUSY = '''name = "busy"
connections = [{conns}]
[simulation]
stop_time = 0.5
base_step = 0.1
algorithm = "{algorithm}"
workers = {workers}
[components.a]
type = "probe_components:Busy"
step = 0.1
isolation = "process"
parameters = {{ gain = 2.0, hold_s = {hold} }}
[components.b]
type = "probe_components:Busy"
step = 0.1
isolation = "{iso_b}"
parameters = {{ gain = 3.0, hold_s = {hold} }}
[components.c]
type = "probe_components:Busy"
step = 0.1
isolation = "process"
parameters = {{ gain = 5.0, hold_s = {hold} }}
'''


def _overlaps(tmp_path, workers: int) -> np.ndarray:
    """Per tick, whether all three components' step intervals overlapped in wall time."""
    p = write(tmp_path, BUSY.format(conns="", algorithm="jacobi", hold=0.3, iso_b="process",
                                    workers=workers), f"w{workers}")
    code, (t, sig), m = run(p, tmp_path / f"out{workers}")
    assert code == 0 and m["completed"]
    assert {e["kind"] for e in m["events"]} >= {"busy_ready"}
    starts = np.vstack([sig[f"{c}.start"] for c in "abc"])
    ends = np.vstack([sig[f"{c}.end"] for c in "abc"])
    return starts.max(axis=0) < ends.min(axis=0)


def test_steps_in_processes_overlap_in_time(tmp_path):
    """Jacobi, three components holding (sleeping, not computing) their step 0.3 s each,
    three workers: the three steps' wall-clock intervals overlap. A heavily loaded
    machine may start a child late now and then, so most ticks, not all, are asked."""
    overlapped = _overlaps(tmp_path, 3)
    assert overlapped.sum() >= len(overlapped) / 2, overlapped


def test_workers_bound_the_steps_in_flight(tmp_path):
    """With two workers at most two of the three steps are in flight at once, so the
    three never overlap all together (the default on a 2-core machine)."""
    assert not _overlaps(tmp_path, 2).any()


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_dependencies_within_a_tick_are_kept(tmp_path, algorithm):
    """a -> b -> c within the tick (Gauss-Seidel: c sees b's output of the same tick),
    b in this process and a, c in their own: the values equal the all-in-process run."""
    conns = '["a.y", "b.u"], ["b.y", "c.u"]'
    hosted = write(tmp_path, BUSY.format(conns=conns, algorithm=algorithm, hold=0.0,
                                         iso_b="none", workers='"auto"'), "hosted")
    text = BUSY.format(conns=conns, algorithm=algorithm, hold=0.0, iso_b="none",
                       workers='"auto"')
    local = write(tmp_path, text.replace('isolation = "process"', 'isolation = "none"'), "local")
    code, (t, a), _ = run(hosted, tmp_path / "h")
    code2, (_, b), _ = run(local, tmp_path / "l")
    assert code == code2 == 0
    for key in ("a.y", "b.y", "c.y"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    if algorithm == "gauss-seidel":  # c.y = 5 (b.y + t) with b.y of the same tick
        np.testing.assert_allclose(a["c.y"], 5.0 * (a["b.y"] + t), rtol=1e-15)


DIES = '''name = "dies"
connections = [["src.u_r", "plant.u_r"]]
[simulation]
stop_time = 1.0
base_step = 0.1
[components.src]
type = "probe_components:Dies"
step = 0.1
isolation = "process"
{extra}
parameters = {{ at = 0.5, how = "{how}" }}
[components.plant]
fmu = "wmr"
step = 0.1
'''


@pytest.mark.parametrize("how, needle", [("exit", "exited with status 3"),
                                         ("segfault", "SIGSEGV"),
                                         ("raise", "ValueError")])
def test_a_component_that_dies_costs_the_run_only(tmp_path, how, needle):
    p = write(tmp_path, DIES.format(how=how, extra=""))
    code, (t, sig), m = run(p, tmp_path / "out")
    assert code == 1
    assert m["completed"] is False
    assert "'src'" in m["error"] and "0.5" in m["error"] and needle in m["error"]
    assert t[-1] == pytest.approx(0.4)  # every row before the failure
    assert "plant.x" in sig


def test_a_hung_component_is_killed_by_its_timeout(tmp_path):
    p = write(tmp_path, '''name = "stuck"
connections = [["src.u_r", "plant.u_r"]]
[simulation]
stop_time = 1.0
base_step = 0.1
[components.src]
type = "probe_components:Stuck"
step = 0.1
timeout_s = 1.0
parameters = { at = 0.3 }
[components.plant]
fmu = "wmr"
step = 0.1
''')
    code, (t, _), m = run(p, tmp_path / "out")
    assert code == 1
    assert "timeout_s = 1 s" in m["error"] and "'src'" in m["error"]
    assert t[-1] == pytest.approx(0.2)


def test_refused_parameters_are_bad_input(tmp_path, capsys):
    p = write(tmp_path, DIES.format(how="sideways", extra=""))
    assert main(["run", p, "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "components.src.parameters" in err and "sideways" in err
    assert not (tmp_path / "out" / "signals.csv").exists()


def test_not_allowed_module_is_refused_before_a_process_starts(tmp_path, capsys):
    p = write(tmp_path, DIES.format(how="exit", extra="").replace(
        "probe_components:Dies", "os:system"))
    assert main(["run", p, "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    assert "is not allowed" in capsys.readouterr().err


def test_timeout_needs_a_process(tmp_path, capsys):
    p = write(tmp_path, DIES.format(how="exit", extra="timeout_s = 2").replace(
        'isolation = "process"', 'isolation = "none"'))
    assert main(["run", p, "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    assert "components.src.timeout_s" in capsys.readouterr().err


def test_events_reach_a_component_in_a_process(tmp_path):
    p = write(tmp_path, BUSY.format(conns="", algorithm="jacobi", hold=0.0, iso_b="process",
                                    workers='"auto"')
              + '[[events]]\ntime = 0.2\nset = { "a.gain" = 10.0 }\n')
    code, (t, sig), m = run(p, tmp_path / "out")
    assert code == 0
    np.testing.assert_allclose(sig["a.y"], np.where(t >= 0.2 - 1e-12, 10.0, 2.0) * t)
