"""The isolation host's shared-memory step path (orchestrator/hosting/fmi/host.py, host_loop.c).

An isolated FMU's steps go through a region shared with its process instead of a pipe
round trip. These tests check that it is really used, that it changes nothing (results
bit-identical to the FMU in this process, FMI 2 and 3, with inputs that change, outputs
read again after a change, and scenario events), that every failure is still reported as
through the pipe (a segfault, a hang past ``timeout_s``, an error status, a request to
stop, a process killed from outside, an answer in the region that breaks the protocol),
and that the pipe path still works when the fast path is turned off.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

import numpy as np
import pytest
from test_isolation import faults as isolation_faults
from wmr_cosim import Simulation, load_scenario
from wmr_cosim.hosting.fmi import protocol

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the shared-memory channel is Linux only")

# Voltages that change (with sign changes) every 0.1 s: the inputs travel with the steps;
# with L_a = 0 the motor currents are direct feedthrough of the voltages, so the master
# reads the outputs again after each change (a read through the region).
OPEN_LOOP = '''name = "{name}"
connections = [["d.u_r", "p.u_r"], ["d.u_l", "p.u_l"]]
[simulation]
stop_time = {stop}
base_step = 0.02
[components.d]
type = "components.sources:Schedule"
step = 0.02
[components.d.parameters]
times = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
u_r = [6.0, -3.0, 12.0, 0.0, 4.5, -8.0]
u_l = [5.0, 7.0, -12.0, 2.0, 4.5, 3.0]
[components.p]
fmu = "{fmu}"
step = 0.02
isolation = "{isolation}"
{extra}
'''

EVENTS = '''[[events]]
time = 0.24
set = { "p.tau_d_v" = 30.0 }
[[events]]
time = 0.4
set = { "p.m_c" = 45.0, "p.tau_d_w" = -2.0 }
'''


def open_loop(tmp_path, fmu: str, isolation: str, stop: float = 0.6, extra: str = "",
              events: str = "", name: str = "s"):
    p = tmp_path / f"{name}_{isolation}.toml"
    p.write_text(OPEN_LOOP.format(name=name, fmu=fmu, isolation=isolation, stop=stop,
                                  extra=extra) + events)
    return p


def faults(tmp_path, fmu, mode: int, extra: str = "", stop: float = 1.0):
    """The fault FMU in a process of its own (tests/test_isolation.py's scenario)."""
    return isolation_faults(tmp_path, fmu, mode, "process", extra=extra, stop=stop,
                            name=f"faults{mode}")


def started(path, component: str):
    """An initialised simulation of ``path`` and the component's backend."""
    sim = Simulation.from_file(path, plots=False)
    sim.initialize()
    return sim, sim.system.components[component].backend


def test_the_fast_path_is_used(tmp_path):
    sim, b = started(open_loop(tmp_path, "wmr", "process"), "p")
    res = sim.run(progress=False)
    assert res.ok, res.error
    assert b.ipc == "shared-memory" and b.ipc_note is None
    # 30 steps, and a read after each of the 6 changes of the voltages (feedthrough).
    assert b.fast_requests >= 30
    waits = b.ipc_waits
    assert sum(waits[k] for k in ("spun", "slept")) <= b.fast_requests
    assert waits["late"] <= waits["spun"]


@pytest.mark.parametrize("cores", [1, 2])
def test_a_child_spins_long_only_with_a_core_to_spare(tmp_path, monkeypatch, cores):
    """One isolated FMU and two cores: its child may spin through a controller's sample;
    on one core (or with as many isolated FMUs as cores) it spins only briefly."""
    import wmr_cosim.hosting.fmi.host as host

    monkeypatch.setattr(host, "usable_cores", lambda: cores)
    sim, b = started(open_loop(tmp_path, "wmr", "process"), "p")
    assert sim.run(progress=False).ok
    want = host._SPIN["child_long_s"] if cores == 2 else host._SPIN["child_s"]
    assert b.child_spin_s == want and host._SPIN["child_long_s"] > host._SPIN["child_s"]
    assert b not in host._LIVE  # freed with the run


def test_the_wake_ups_after_sleeps_are_timed(tmp_path, monkeypatch):
    """With no spinning on either side, and a pause between the steps so that the child
    is asleep when the next one comes, the waits are sleeps, and each side reports how
    long its wake-ups took (the bench's notes explain slow steps with them)."""
    import time

    import wmr_cosim.hosting.fmi.host as host

    monkeypatch.setitem(host._SPIN, "parent_s", 0.0)
    monkeypatch.setitem(host._SPIN, "child_s", 0.0)
    monkeypatch.setitem(host._SPIN, "child_long_s", 0.0)
    sim, b = started(open_loop(tmp_path, "wmr", "process"), "p")
    for _ in range(30):
        sim.step()
        time.sleep(0.002)
    waits = b.ipc_waits
    assert sim.run(progress=False).ok
    assert waits["spun"] == waits["child_spun"] == 0
    # (an answer already there at the first look, as after a preemption, is no sleep)
    assert waits["slept"] >= 1 and waits["child_slept"] >= 1
    # a wake-up takes at least a system call and at most what a whole step may take
    assert 0.1 < waits["wake_us"] < 1e6 and 0.1 < waits["child_wake_us"] < 1e6


@pytest.mark.parametrize("fmu", ["wmr", "wmr3"])
@pytest.mark.parametrize("events", ["", EVENTS], ids=["plain", "events"])
def test_isolated_results_are_bit_identical(tmp_path, fmu, events):
    runs = {}
    for isolation in ("none", "process"):
        sim, b = started(open_loop(tmp_path, fmu, isolation, events=events), "p")
        runs[isolation] = sim.run(progress=False)
        assert runs[isolation].ok, runs[isolation].error
        if isolation == "process":
            assert b.ipc == "shared-memory"
    a, b = runs["none"], runs["process"]
    np.testing.assert_array_equal(a.time, b.time)
    assert set(a.signals) == set(b.signals)
    for name in a.signals:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert np.ptp(a["p.i_r"]) > 1.0  # the currents followed the voltage steps


def test_outputs_read_after_a_batched_step_are_the_new_ones(tmp_path):
    """The master's batch stepper steps the isolated FMU without Python; a read of the
    outputs afterwards must not answer from what an earlier read through the region
    cached (here the read after the voltage change at 0.4 s)."""
    sims = {}
    for isolation in ("none", "process"):
        sim, b = started(open_loop(tmp_path, "wmr", isolation, stop=1.0), "p")
        sim.run_until(0.5)
        sims[isolation] = sim.system.components["p"].get_output_values()
        if isolation == "process":
            assert sim.master.batches[0]["components"] == ["p"]
            assert b.fast_requests >= 25
        sim.close()
    assert sims["process"] == sims["none"]


def test_a_closed_link_is_refused_in_c():
    """A batch job that outlived its region (unmapped: the link's region is NULL) posts
    nothing and reads as a dead child instead of touching freed memory."""
    lib, _ = protocol.loop_library()
    link = protocol.Link(r=None, n_out=2)
    out = (ctypes.c_double * 2)(1.0, 2.0)
    lib.wmr_ipc_post(ctypes.byref(link), protocol.OP_STEP, 0.0, 0.1)
    assert link.seq == 0
    assert lib.wmr_ipc_collect(ctypes.byref(link), out, 2) == protocol.WAIT_DEAD
    assert list(out) == [1.0, 2.0]


def test_the_pipe_fallback_when_turned_off(tmp_path, monkeypatch):
    plain = Simulation.from_file(open_loop(tmp_path, "wmr", "none"), plots=False)
    ref = plain.run(progress=False)
    monkeypatch.setenv("WMR_COSIM_NO_FAST_IPC", "1")
    sim, b = started(open_loop(tmp_path, "wmr", "process"), "p")
    res = sim.run(progress=False)
    assert res.ok, res.error
    assert b.ipc == "pipe" and "WMR_COSIM_NO_FAST_IPC" in b.ipc_note
    assert b.fast_requests == 0 and b.ipc_waits is None
    for name in ref.signals:
        np.testing.assert_array_equal(ref[name], res[name], err_msg=name)


@pytest.mark.parametrize("fmu_name, function", [("Faults2", "fmi2DoStep"),
                                                ("Faults3", "fmi3DoStep")])
def test_faults_segfault_through_the_fast_path(tmp_path, test_fmu, fmu_name, function):
    sim, b = started(faults(tmp_path, test_fmu(fmu_name), 1), "f")
    assert sim.master.batches[0]["components"] == ["f"]  # stepped by the C batch stepper
    res = sim.run(progress=False)
    assert b.ipc == "shared-memory"
    assert not res.ok and "signal SIGSEGV" in res.error and function in res.error
    assert res.metrics["end_time"] == pytest.approx(0.5)
    np.testing.assert_allclose(res["f.y"], np.arange(6) * 0.1, atol=1e-12)


def test_faults_hang_is_killed_after_timeout_s(tmp_path, test_fmu):
    sim, b = started(faults(tmp_path, test_fmu("Faults2"), 4, extra="timeout_s = 0.5"), "f")
    start = time.monotonic()
    res = sim.run(progress=False)
    assert time.monotonic() - start < 20
    assert b.ipc == "shared-memory"
    assert not res.ok and "timeout_s = 0.5 s" in res.error and "was killed" in res.error
    assert res.metrics["end_time"] == pytest.approx(0.5)


@pytest.mark.parametrize("fmu_name, function", [("Faults2", "fmi2DoStep"),
                                                ("Faults3", "fmi3DoStep")])
def test_faults_error_status_through_the_fast_path(tmp_path, test_fmu, fmu_name, function):
    sim, b = started(faults(tmp_path, test_fmu(fmu_name), 5), "f")
    res = sim.run(progress=False)
    assert b.ipc == "shared-memory"
    assert not res.ok and "fails on purpose" in res.error and function in res.error
    assert res.metrics["end_time"] == pytest.approx(0.5)


@pytest.mark.parametrize("fmu_name", ["Stop2", "Stop3"])
def test_a_request_to_stop_through_the_fast_path(tmp_path, test_fmu, fmu_name):
    """fmi2Discard with fmi2Terminated, FMI 3's terminateSimulation: answered on the pipe
    after the region's request, the same outcome as in this process (an Integer/Int32
    output travels in the region too)."""
    results = {}
    for isolation in ("none", "process"):
        p = tmp_path / f"stop_{isolation}.toml"
        p.write_text(f'''name = "stop"
[simulation]
stop_time = 1.0
base_step = 0.1
[components.s]
fmu = "{test_fmu(fmu_name)}"
step = 0.1
isolation = "{isolation}"
''')
        sim, b = started(p, "s")
        results[isolation] = res = sim.run(progress=False)
        assert res.ok, res.error
        if isolation == "process":
            assert b.ipc == "shared-memory" and b.fast_requests > 0
    a, b = results["none"], results["process"]
    assert a.metrics["stop_request"] == b.metrics["stop_request"]
    assert b.metrics["stop_request"]["component"] == "s"
    for name in a.signals:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    np.testing.assert_array_equal(b["s.counter"], a["s.counter"])


def test_a_child_killed_between_steps_is_reported(tmp_path):
    sim, b = started(open_loop(tmp_path, "wmr", "process", stop=2.0), "p")
    sim.run_until(0.4)
    assert b.ipc == "shared-memory"
    os.kill(b.pid, signal.SIGKILL)
    res = sim.run(progress=False)
    assert not res.ok and "signal SIGKILL" in res.error and "'p'" in res.error
    # The rows before the kill; the voltages change at 0.4, so the failure is the read
    # of the outputs after that change, before the row of 0.4.
    assert 0.38 - 1e-9 <= res.metrics["end_time"] <= 0.4 + 1e-9


def test_a_child_killed_during_a_step_is_reported(tmp_path, test_fmu):
    """The parent is waiting in C (a step that hangs); the kill ends the wait."""
    sim, b = started(faults(tmp_path, test_fmu("Faults2"), 4), "f")
    assert b.ipc == "shared-memory"
    box = {}
    runner = threading.Thread(target=lambda: box.setdefault("res", sim.run(progress=False)))
    runner.start()
    try:
        deadline = time.monotonic() + 20
        while sim.time < 0.5 - 1e-9 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)  # inside the step that never returns
        os.kill(b.pid, signal.SIGKILL)
        runner.join(timeout=20)
    finally:
        if runner.is_alive():
            os.kill(b.pid, signal.SIGKILL)
            runner.join(timeout=20)
    res = box["res"]
    assert not res.ok and "signal SIGKILL" in res.error and "fmi2DoStep" in res.error


@pytest.mark.parametrize("ack, code", [(0x5A5A5A5A, protocol.CODE_DONE), (None, 7)],
                         ids=["garbage-ack", "garbage-code"])
def test_an_answer_breaking_the_protocol_ends_the_child(tmp_path, ack, code):
    """What a hostile child could write into the region: a sequence number that is
    neither the last nor the current one, or an unknown reply code. The child is stopped
    so that it cannot overwrite what the test writes in its place."""
    sim, b = started(open_loop(tmp_path, "wmr", "process", stop=2.0), "p")
    sim.run_until(0.2)
    fast = b._fast
    os.kill(b.pid, signal.SIGSTOP)
    words = (ctypes.c_uint32 * 2).from_address(fast.addr + protocol.ACK_OFFSET)
    words[0] = ack if ack is not None else (fast.link.seq + 1) & protocol.MASK
    words[1] = code
    start = time.monotonic()
    res = sim.run(progress=False)
    assert time.monotonic() - start < 10
    assert not res.ok and "invalid answer" in res.error and "was killed" in res.error
    assert 0.18 - 1e-9 <= res.metrics["end_time"] <= 0.2 + 1e-9
    assert b._child.proc.poll() is not None  # killed, though stopped


def test_inputs_waiting_in_the_slot_go_first_over_the_pipe(tmp_path):
    """A pipe call (a get of other variables) after a write that waits in the slot: the
    write reaches the FMU first, as it would through the pipe."""
    sc = load_scenario(open_loop(tmp_path, "wmr", "process"))
    sim = Simulation(sc, plots=False)
    sim.initialize()
    comp = sim.system.components["p"]
    b = comp.backend
    sim.run_until(0.1)
    comp.set_inputs({"tau_d_v": 12.5})  # a binding of its own: staged in the slot
    var = comp._element["tau_d_v"][0]
    assert b._fast.link.in_key != 0
    assert b.get(var.fmi_type, [var.vr]) == [12.5]
    assert b._fast.link.in_key == 0
    res = sim.run(progress=False)
    assert res.ok, res.error


def test_the_spinning_policy():
    """host_loop.c's adaptive spinning, driven without timing anything: one long wait
    among short ones (a controller's sample every few plant steps) does not stop the
    spinning; ``runouts_max`` in a row do, for a number of waits that doubles with each
    miss in a row; an answer seen late (the spinner was descheduled) is a miss at once;
    a prompt answer resets it all."""
    lib, _ = protocol.loop_library()
    policy = {"late_s": 15e-6, "pauses": 64, "backoff_max": 8, "runouts_max": 3}
    s = protocol.spin(50e-6, policy)
    for _ in range(10):          # every third wait is long: never a miss
        lib.wmr_spin_ran_out(ctypes.byref(s))
        lib.wmr_spin_result(ctypes.byref(s), 1.0, 1.0 + 1e-6)
        lib.wmr_spin_result(ctypes.byref(s), 1.0, 1.0 + 1e-6)
        assert s.skip == 0 and s.backoff == 1
    skips = []
    for _ in range(5 * 3):       # spins that all run out: a miss every third
        lib.wmr_spin_ran_out(ctypes.byref(s))
        skips.append(s.skip)
        s.skip = 0
    assert skips == [0, 0, 1, 0, 0, 2, 0, 0, 4, 0, 0, 8, 0, 0, 8]
    lib.wmr_spin_result(ctypes.byref(s), 1.0, 1.0 + 1e-6)   # prompt: back to the start
    assert (s.skip, s.backoff, s.runouts) == (0, 1, 0)
    lib.wmr_spin_result(ctypes.byref(s), 1.0, 1.0 + 1e-3)   # late: a miss at once
    assert (s.skip, s.backoff, s.late) == (1, 2, 1)
    assert s.spun == 2 * 10 + 2


STAY, GO, BACK = 0, 1, 2  # host_loop.c's PLACE_STAY, PLACE_GO, PLACE_BACK


def _drive_placement(lib, pl, sleepy, other_thread=0):
    """Feed host_loop.c's placement policy one answer per item of ``sleepy`` (True: the
    parent slept for it), playing the part of the system calls (a pinned pair is a
    non-zero ``tid``, and going together sets ``left`` as place_after does); the
    actions, and the counter of sleeps carried on ``pl``."""
    acts = []
    for s in sleepy:
        pl._slept = getattr(pl, "_slept", 0) + int(s)
        act = lib.wmr_place_next(ctypes.byref(pl), pl._slept, other_thread)
        if act == GO:
            pl.tid, pl.left = 1, (0 if pl.mode == protocol.PLACE_MODES["always"]
                                  else pl.hold_now)
        elif act == BACK:
            pl.tid = 0
        acts.append(act)
    return acts


def test_the_placement_policy():
    """host_loop.c's placement, driven without timing anything: the two go to one CPU
    only after two windows in a row in which the parent slept for more than a quarter of
    the answers; after the hold they go apart for a window, and back for twice as long
    if it still sleeps (up to the most), or the hold starts again from the first; a
    request posted beside other FMUs' steps, or collected by another thread, keeps them
    apart; "off" never moves them, "always" at the first answer."""
    lib, _ = protocol.loop_library()
    policy = {"place": "auto", "place_window": 4, "place_hold": 8, "place_hold_max": 32}
    pl = protocol.place(12345, policy)
    assert GO not in _drive_placement(lib, pl, [False] * 100)       # spinning pays
    assert GO not in _drive_placement(lib, pl, [True] * 4 + [False] * 4 + [True] * 4)
    acts = _drive_placement(lib, pl, [True] * 4)  # second slow window in a row
    assert acts[-1] == GO and acts[:-1] == [STAY] * 3 and pl.tid == 1
    acts = _drive_placement(lib, pl, [True] * 8)  # together: the hold, then apart
    assert acts == [STAY] * 7 + [BACK] and pl.hold_now == 16 and pl.together == 8
    acts = _drive_placement(lib, pl, [True] * 4)  # still slow: back, for 16 this time
    assert acts == [STAY] * 3 + [GO] and pl.left == 16
    assert _drive_placement(lib, pl, [False] * 16)[-1] == BACK and pl.hold_now == 32
    assert _drive_placement(lib, pl, [True] * 4)[-1] == GO
    assert _drive_placement(lib, pl, [False] * 32)[-1] == BACK and pl.hold_now == 32
    assert _drive_placement(lib, pl, [False] * 4) == [STAY] * 4  # spinning pays again
    assert pl.hold_now == 8 and pl.streak == 0
    assert int(pl.moves) == 0  # counted by the system calls' side only

    pl = protocol.place(12345, policy)
    pl.shared = 1                                   # others step beside it
    assert GO not in _drive_placement(lib, pl, [True] * 4)
    pl.shared = 1
    assert GO not in _drive_placement(lib, pl, [True] * 4)
    assert _drive_placement(lib, pl, [True] * 8)[-1] == GO
    pl.shared = 1
    assert _drive_placement(lib, pl, [True]) == [BACK] and pl.streak == 0
    _drive_placement(lib, pl, [True] * 8)
    assert pl.tid == 1
    assert _drive_placement(lib, pl, [True], other_thread=1) == [BACK]

    off = protocol.place(12345, dict(policy, place="off"))
    assert set(_drive_placement(lib, off, [True] * 50)) == {STAY}
    always = protocol.place(12345, dict(policy, place="always"))
    assert _drive_placement(lib, always, [False] * 50) == [GO] + [STAY] * 49


def _two_cpus():
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("placement needs two usable CPUs")


def test_placement_pins_both_to_one_cpu_and_gives_the_cpus_back(tmp_path, monkeypatch):
    """Together, the parent's thread and the child run on one CPU (the same results to
    the bit); the end of the run gives the thread its CPUs back."""
    import wmr_cosim.hosting.fmi.host as host

    _two_cpus()
    before = os.sched_getaffinity(0)
    runs = {}
    for mode in ("always", "off"):
        monkeypatch.setitem(host._SPIN, "place", mode)
        sim, b = started(open_loop(tmp_path, "wmr", "process", name=mode), "p")
        for _ in range(5):
            sim.step()
        mine, child = os.sched_getaffinity(0), os.sched_getaffinity(b.pid)
        if mode == "always":
            assert len(mine) == 1 and mine == child
        else:
            assert mine == before and len(child) > 1
        res = sim.run(progress=False)
        assert res.ok, res.error
        assert os.sched_getaffinity(0) == before
        waits = b.ipc_waits
        assert waits["moves"] == (1 if mode == "always" else 0)
        assert (waits["together"] >= 30) == (mode == "always")
        runs[mode] = res
    for name in ("plant.x", "plant.theta", "plant.omega"):
        name = name.replace("plant", "p")
        np.testing.assert_array_equal(runs["always"][name], runs["off"][name])


def test_placement_gives_the_cpus_back_when_the_child_is_killed(tmp_path, test_fmu,
                                                                 monkeypatch):
    """A step that hangs while the two share a CPU: the child is killed after timeout_s
    and the parent's thread gets its CPUs back."""
    import wmr_cosim.hosting.fmi.host as host

    _two_cpus()
    before = os.sched_getaffinity(0)
    monkeypatch.setitem(host._SPIN, "place", "always")
    sim, b = started(faults(tmp_path, test_fmu("Faults2"), 4, extra="timeout_s = 0.5"), "f")
    sim.step()
    assert len(os.sched_getaffinity(0)) == 1
    res = sim.run(progress=False)
    assert not res.ok and "was killed" in res.error
    assert os.sched_getaffinity(0) == before


@pytest.mark.parametrize("beside", [False, True], ids=["alone", "beside"])
def test_placement_keeps_apart_an_fmu_stepping_beside_others(tmp_path, monkeypatch, beside):
    """With a parent that never spins (so that it sleeps for most answers), an isolated
    FMU stepped alone goes to the master's CPU; stepped by the batch stepper together
    with an in-process FMU it never does: the two steps would no longer overlap."""
    import wmr_cosim.hosting.fmi.host as host

    _two_cpus()
    monkeypatch.setitem(host._SPIN, "parent_s", 0.0)
    monkeypatch.setitem(host._SPIN, "place_window", 4)
    monkeypatch.setitem(host._SPIN, "place_hold", 8)
    path = tmp_path / "two.toml"
    text = ('name = "two"\n[simulation]\nstop_time = 1.0\nbase_step = 0.02\nworkers = 1\n'
            '[components.a]\nfmu = "wmr"\nstep = 0.02\nisolation = "process"\n'
            'parameters = { u_r = 6.0, u_l = 5.0 }\n')
    if beside:
        text += ('[components.b]\nfmu = "wmr"\nstep = 0.02\nisolation = "none"\n'
                 'parameters = { u_r = 4.0, u_l = 5.0 }\n')
    path.write_text(text)
    sim, b = started(path, "a")
    assert [len(batch["components"]) for batch in sim.master.batches] == [2 if beside else 1]
    assert sim.run(progress=False).ok
    waits = b.ipc_waits
    if beside:
        assert waits["moves"] == 0 and waits["together"] == 0
    else:
        assert waits["moves"] >= 1 and waits["together"] >= 8


def test_placement_turned_off_or_refused_by_the_environment(tmp_path, monkeypatch):
    """``WMR_COSIM_PLACE=off`` keeps the two apart; another value is refused before
    the run starts, naming the variable and what it takes."""
    import wmr_cosim.hosting.fmi.host as host

    _two_cpus()
    monkeypatch.setitem(host._SPIN, "place", "always")
    monkeypatch.setenv(host.PLACE_ENV, "off")
    sim, b = started(open_loop(tmp_path, "wmr", "process"), "p")
    assert sim.run(progress=False).ok
    assert b.ipc_waits["moves"] == 0
    monkeypatch.setenv(host.PLACE_ENV, "sometimes")
    sim = Simulation.from_file(open_loop(tmp_path, "wmr", "process", name="bad"),
                               plots=False)
    try:
        with pytest.raises(Exception, match="WMR_COSIM_PLACE = 'sometimes': expected "
                                            "'auto' or 'off'"):
            sim.initialize()
    finally:
        sim.close()  # it holds what a simulation holds (BLAS limited to one thread)
