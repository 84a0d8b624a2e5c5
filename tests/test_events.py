"""Scenario events (``[[events]]``): values set at given times during a run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scenario_builder import write_scenario
from wmr_components.robot_model import RobotParameters, integrate
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main

BASE = '''name = "ev"
connections = [["d.u_r", "p.u_r"], ["d.u_l", "p.u_l"]]
[simulation]
stop_time = 2.0
base_step = 0.02
[components.d]
type = "components.sources:Schedule"
step = 0.02
parameters = {{ times = [0.0], u_r = [6.0], u_l = [5.0] }}
[components.p]
fmu = "{fmu}"
step = 0.02
isolation = "none"
parameters = {{ h_max = 0.001 }}
{events}
'''


def write(tmp_path, fmu, events="", name="s"):
    """The scenario with ``events``; the plant runs in this process (events through an
    isolated FMU are tested in tests/test_isolation_fast.py)."""
    return write_scenario(tmp_path, BASE.format(fmu=fmu, events=events), name=name)


def test_a_payload_change_at_a_time(tmp_path, wmr_fmu):
    """m_c = 45 kg from t = 1 s: the run equals the unchanged one up to 1 s and, after,
    an independent integration of the equations with the new mass."""
    ev = '[[events]]\ntime = 1.0\nset = { "p.m_c" = 45.0 }\n'
    with_ev = Simulation.from_file(write(tmp_path, wmr_fmu, ev)).run(progress=False)
    plain = Simulation.from_file(write(tmp_path, wmr_fmu, name="plain")).run(progress=False)
    assert with_ev.ok and plain.ok
    t = with_ev.time
    before = t <= 1.0 + 1e-12
    np.testing.assert_array_equal(with_ev["p.v"][before], plain["p.v"][before])
    assert abs(with_ev["p.v"][-1] - plain["p.v"][-1]) > 1e-3
    state = np.array([with_ev[f"p.{k}"][before][-1] for k in ("x", "y", "theta", "v",
                                                                "omega")])
    heavy = RobotParameters(m_c=45.0)
    for _ in range(50):  # 1 s in 0.02 s steps, the FMU's RK4 scheme
        state = integrate(heavy, state, [6.0, 5.0], 0.02, h_max=0.001)
    np.testing.assert_allclose(state[3], with_ev["p.v"][-1], rtol=1e-12)
    ev_log = [e for e in with_ev.metrics["events"] if e["kind"] == "scenario_event"]
    assert len(ev_log) == 1 and ev_log[0]["time"] == 1.0 and "m_c" in ev_log[0]["message"]


@pytest.mark.parametrize("events, words", [
    ('[[events]]\ntime = 1.0\nset = { "p.x0" = 1.0 }\n', "only tunable parameters"),
    ('[[events]]\ntime = 1.0\nset = { "p.u_r" = 1.0 }\n', "connected input"),
    ('[[events]]\ntime = 1.0\nset = { "p.m_c" = "heavy" }\n', "expected a finite number"),
    ('[[events]]\ntime = 1.01\nset = { "p.m_c" = 40.0 }\n', "not on the grid"),
    ('[[events]]\ntime = 5.0\nset = { "p.m_c" = 40.0 }\n', "outside the run"),
    ('[[events]]\ntime = 1.0\nset = { "q.m_c" = 40.0 }\n', "naming one of the components"),
    ('[[events]]\ntime = 1.0\nset = { "d.u_r" = 1.0 }\n', "no set_parameters"),
    ('[[events]]\ntime = 1.0\n', "takes 'time'"),
])
def test_bad_events_are_refused(tmp_path, wmr_fmu, capsys, events, words):
    p = write(tmp_path, wmr_fmu, events)
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert words in err and "events[0]" in err, err


def test_unconnected_input_set_by_an_event(tmp_path, wmr_fmu):
    """A disturbance force applied at 1 s through an input no connection writes."""
    ev = '[[events]]\ntime = 1.0\nset = { "p.tau_d_v" = 30.0 }\n'
    out = tmp_path / "out"
    assert main(["run", str(write(tmp_path, wmr_fmu, ev)), "--out", str(out),
                 "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert any(e["kind"] == "scenario_event" for e in m["events"])
