"""Nothing of a run outlives it, and nothing of it grows without a bound.

- Every process of a run (the supervised worker, an isolated FMU's or Python component's
  process and its fork server, what an FMU's native code started) ends within about two
  seconds of the command's end, however the command ends: SIGKILL on its pid (a CI
  timeout, the OOM killer) included; and the output folder's lock is free then. The
  same for ``sweep`` and its local workers.
- How many processes a system starts is bounded before any starts.
- ``timeout_s`` bounds every call of an isolated FMU (instantiation included) and the
  receiving of its replies; a reply's length is bounded; garbage in a reply during
  initialisation is a failed run.

The misbehaviour comes from the kit's Faults2 FMU (``mode``, and
``WMR_TEST_FAULT_IN_INSTANTIATE`` for instantiate). Every process a test sees is killed
at its end, passed or failed (tests/support/process_tree.py), and every wait is bounded.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from process_tree import Tracked, descendants
from test_isolation import command, faults

from orchestrator import Simulation

pytestmark = pytest.mark.skipif(not (sys.platform.startswith("linux") and
                                     Path("/proc").is_dir()), reason="Linux processes")

REPO = Path(__file__).resolve().parents[1]
#: How long after the command's end its processes may take to end (s).
GONE_S = 2.5


def wait_rows(proc: subprocess.Popen, out: Path, rows: int, timeout: float = 60.0) -> None:
    """Wait until ``signals.csv`` holds ``rows`` rows (and the header)."""
    deadline = time.monotonic() + timeout
    csv = out / "signals.csv"
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"the command ended early: {proc.returncode}, "
                                 f"{proc.stderr.read()}")
        if csv.exists() and len(csv.read_text().splitlines()) > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {rows} rows within {timeout} s")


def lock_is_free(out: Path) -> bool:
    """Whether the output folder's lock can be taken now (there is none, or nobody
    holds it)."""
    try:
        fd = os.open(out / ".wmr-cosim.lock", os.O_RDWR)
    except FileNotFoundError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


def kill_when_running(tracked: Tracked, proc: subprocess.Popen, least: int) -> None:
    """Track the command's processes (at least ``least`` of them), then SIGKILL the
    command alone and wait for it."""
    found = tracked.add_tree(proc.pid)
    assert len(found) >= least, found
    proc.kill()
    proc.wait(timeout=10)


def close(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
    for stream in (proc.stdout, proc.stderr):
        stream.close()


def cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def paper_controller_in_a_process(out: Path) -> subprocess.Popen:
    return command(REPO / "scenarios" / "paper_case1.toml", out,
                   "--set", "simulation.stop_time=3600",
                   "--set", 'components.controller.isolation="process"')


# -- 1. a killed run leaves nothing running ----------------------------------------------
@pytest.mark.parametrize("case, least", [("fmu-process", 4), ("fmu-none", 2),
                                         ("controller-process", 4), ("fmu-started", 5)])
def test_a_killed_run_leaves_no_process_and_a_free_lock(tmp_path, test_fmu, case, least):
    """SIGKILL on the command's pid: while an isolated FMU hangs in doStep (the command,
    its worker, the fork server and the FMU's process), while one in the worker hangs,
    while the paper's controller runs in a process of its own, and while an FMU's
    process has started one of its own (it is in that process's group)."""
    out = tmp_path / "out"
    with Tracked() as tracked:
        if case == "controller-process":
            proc, rows = paper_controller_in_a_process(out), 20
        else:
            mode, isolation = (9, "process") if case == "fmu-started" else \
                (4, case.split("-")[1])
            proc, rows = command(faults(tmp_path, test_fmu("Faults2"), mode, isolation,
                                        stop=3600.0), out), 6
        try:
            wait_rows(proc, out, rows)
            time.sleep(0.5)  # stuck in the step at 0.5 s, or running on
            kill_when_running(tracked, proc, least)
            left = tracked.wait_gone(GONE_S)
        finally:
            close(proc)
        assert not left, f"still running {GONE_S} s after the command: {left}"
        assert lock_is_free(out)


def test_what_an_fmu_started_ends_with_a_run_that_ends_normally(tmp_path, test_fmu):
    """A process started by an isolated FMU's native code ends when the run closes."""
    sim = Simulation.from_file(faults(tmp_path, test_fmu("Faults2"), 9, "process"),
                               plots=False)
    with Tracked() as tracked:
        try:
            sim.run_until(0.7)
            host = sim.system.components["f"]._backend.pid
            assert len(tracked.add_tree(host)) >= 2  # the FMU's process and its own
        finally:
            sim.close()
        left = tracked.wait_gone(GONE_S)
        assert not left, left


def test_a_killed_sweep_leaves_no_process(tmp_path, test_fmu):
    """SIGKILL on ``sweep``'s pid while its two local workers each run an isolated FMU
    stuck in doStep: the workers, their fork servers and the FMUs' processes end."""
    pytest.importorskip("distributed")
    scenario = faults(tmp_path, test_fmu("Faults2"), 4, "process", stop=3600.0)
    study = tmp_path / "study.toml"
    study.write_text(f'scenario = "{scenario.name}"\nplots = false\nsamples = 4\nseed = 1\n'
                     '[vary]\n"components.f.parameters.fault_time" = { choice = [0.1, 0.2] }\n')
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "sweep", str(study),
                             "--out", str(tmp_path / "out"), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with Tracked() as tracked:
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and proc.poll() is None:
                hosts = [p for p, _ in descendants(proc.pid) if b"serve_forks" in cmdline(p)]
                if len(hosts) >= 4:  # two fork servers and a child of each
                    break
                time.sleep(0.1)
            time.sleep(1.0)  # their steps are stuck by now
            kill_when_running(tracked, proc, 7)
            left = tracked.wait_gone(GONE_S)
        finally:
            close(proc)
        assert not left, f"still running {GONE_S} s after the command: {left}"
