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
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_runner import start_command
from process_tree import Tracked, descendants
from test_isolation import command, faults, finished
from wmr_cosim import Simulation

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


def run(path: Path, out: Path, *extra: str, env: dict | None = None,
        timeout: float = 60.0) -> tuple[int, str, str]:
    """The command on ``path``: ``(exit status, stdout, stderr)``; past ``timeout`` s it
    is killed with everything it started, and the test fails."""
    proc = command(path, out, *extra, env=env)
    with Tracked() as tracked:
        try:
            return finished(proc, timeout)
        except subprocess.TimeoutExpired:
            tracked.add_tree(proc.pid)
            raise AssertionError(f"the command did not end within {timeout} s") from None
        finally:
            close(proc)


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
            # mode 9 steps on after starting its process: a run long enough that it is
            # still running when killed, however fast the machine steps it
            stop = 1e6 if case == "fmu-started" else 3600.0
            proc, rows = command(faults(tmp_path, test_fmu("Faults2"), mode, isolation,
                                        stop=stop), out), 6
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
            host = sim.system.components["f"].backend.pid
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
    proc = start_command("sweep", str(study), "--out", str(tmp_path / "out"),
                         "--workers", "2")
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


# -- 2. how many processes a system starts is bounded, and they start fast -----------------
def many(tmp_path: Path, fmu: Path, n: int, isolation: str = "") -> Path:
    """A scenario of ``n`` instances of ``fmu`` (with ``isolation``, TOML, when given)."""
    lines = ['name = "many"', "[simulation]", "stop_time = 0.2", "base_step = 0.1"]
    for i in range(n):
        lines += [f"[components.f{i}]", f'fmu = "{fmu}"', "step = 0.1", isolation]
    p = tmp_path / f"many{n}.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_more_processes_than_the_bound_are_refused_before_any_starts(tmp_path, test_fmu):
    """Four isolated FMUs (by default: FMU files run in processes of their own) against a
    bound of three: exit 2 with the count, the memory estimate, the bound and how to
    raise it; no FMU was loaded anywhere, nothing was written. The command line raises
    the bound; a scenario cannot."""
    marker = tmp_path / "loaded"
    env = dict(os.environ, WMR_COSIM_MAX_PROCESSES="3", WMR_TEST_CONSTRUCTOR_MARKER=str(marker))
    path, out = many(tmp_path, test_fmu("Faults2"), 4), tmp_path / "out"
    code, _, err = run(path, out, env=env)
    assert code == 2, err
    assert "4 components would each run in a process of its own (f0, f1, f2 and 1 more)" \
        in err and "about 64 MB" in err and "more than the 3 processes" in err, err
    assert "--max-processes 4" in err and "WMR_COSIM_MAX_PROCESSES=4" in err
    assert not marker.exists() and not (out / "signals.csv").exists()
    code, _, err = run(path, out, "--max-processes", "4", env=env)
    assert code == 0, err
    assert len(marker.read_text().splitlines()) == 4  # one load in each FMU's process
    code, _, err = run(path, tmp_path / "o2", "--set", "limits.max_processes=10", env=env)
    assert code == 2 and "limits" in err, err


def test_the_option_holds_for_its_run_only(tmp_path, test_fmu, monkeypatch, capsys):
    """``--max-processes`` in this process (``main`` called from Python): the run gets
    the bound, the environment keeps its own afterwards."""
    from wmr_cosim.cli.main import main

    monkeypatch.setenv("WMR_COSIM_MAX_PROCESSES", "1")
    path = many(tmp_path, test_fmu("Faults2"), 2)
    assert main(["run", str(path), "--out", str(tmp_path / "a"), "--no-plots"]) == 2
    assert main(["run", str(path), "--out", str(tmp_path / "b"), "--no-plots",
                 "--max-processes", "2"]) == 0
    assert os.environ["WMR_COSIM_MAX_PROCESSES"] == "1"
    assert main(["run", str(path), "--out", str(tmp_path / "c"), "--no-plots",
                 "--max-processes", "0"]) == 2
    assert "--max-processes" in capsys.readouterr().err


def test_children_start_as_interpreters_where_no_fork_server_can_run(tmp_path, test_fmu,
                                                                     monkeypatch):
    """Where a fork server cannot be started, each child is an interpreter of its own,
    a child of this process."""
    from wmr_cosim.hosting import child

    def refuse(*args, **kwargs):
        raise OSError("no such sockets here")

    monkeypatch.setattr(child, "_FORKING", [True])
    monkeypatch.setattr(child, "_SERVERS", {})
    monkeypatch.setattr(child.socket, "socketpair", refuse)
    sim = Simulation.from_file(faults(tmp_path, test_fmu("Faults2"), 0, "process"),
                               plots=False)
    try:
        sim.run_until(0.3)
        pid = sim.system.components["f"].backend.pid
        parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        res = sim.run(progress=False)
    finally:
        sim.close()
    assert parent == os.getpid() and res.ok and not child._FORKING[0]


@pytest.mark.parametrize("value", ["0", "many", "-3"])
def test_a_bad_bound_is_bad_input(tmp_path, test_fmu, value):
    env = dict(os.environ, WMR_COSIM_MAX_PROCESSES=value)
    code, _, err = run(many(tmp_path, test_fmu("Faults2"), 1), tmp_path / "out", env=env)
    assert code == 2 and "WMR_COSIM_MAX_PROCESSES" in err and repr(value) in err, err


def test_the_bound_counts_only_what_gets_a_process(tmp_path, test_fmu, monkeypatch):
    """FMUs in the master's process, and model-exchange FMUs named without an interface
    (which run in-process), start no process."""
    from wmr_cosim import load_scenario
    from wmr_cosim.hosting.child import check_process_count

    monkeypatch.setenv("WMR_COSIM_MAX_PROCESSES", "1")
    check_process_count(load_scenario(many(tmp_path, test_fmu("Faults2"), 3,
                                           'isolation = "none"')))
    check_process_count(load_scenario(many(tmp_path, test_fmu("BouncingBall2"), 3)))
    with pytest.raises(ValueError, match="2 components would each run"):
        check_process_count(load_scenario(many(tmp_path, test_fmu("Faults2"), 2)))


def test_the_default_bound_follows_the_cores_and_the_memory(monkeypatch):
    import wmr_cosim.hosting.cores
    from wmr_cosim.hosting import child

    monkeypatch.setattr(wmr_cosim.hosting.cores, "usable_cores", lambda: 2)
    monkeypatch.setattr(child, "_available_mb", lambda: None)
    assert child.default_process_limit() == 2 * child.PER_CORE
    monkeypatch.setattr(child, "_available_mb", lambda: 1024.0)
    assert child.default_process_limit() == int(1024 * child.MEMORY_SHARE /
                                                child.CHILD_MB["fmu"])
    monkeypatch.delenv("WMR_COSIM_MAX_PROCESSES", raising=False)
    assert child.process_limit()[0] == child.default_process_limit()


def test_isolated_fmus_are_forked_from_one_fork_server(tmp_path, test_fmu):
    """Eight isolated FMUs are children of one fork server (not of this process), and
    start in less time than four interpreters with the host's imports would."""
    sim = Simulation.from_file(many(tmp_path, test_fmu("Faults2"), 8), plots=False)
    try:
        start = time.monotonic()
        sim.initialize()
        took = time.monotonic() - start
        parents = {int(Path(f"/proc/{c.backend.pid}/stat").read_text().rsplit(")", 1)[1]
                       .split()[1]) for c in sim.system.components.values()}
    finally:
        sim.close()
    assert len(parents) == 1 and os.getpid() not in parents
    start = time.monotonic()
    subprocess.run([sys.executable, "-c", "import wmr_cosim.hosting.fmi.host_child, "
                    "wmr_cosim.hosting.fmi.fmi2, wmr_cosim.hosting.fmi.fmi3"],
                   check=True, timeout=60)
    assert took < 4 * (time.monotonic() - start), took


# -- 3. timeout_s bounds every call and the receiving of its reply -------------------------
@pytest.mark.parametrize("mode, words", [
    (4, "instantiate did not return within timeout_s = 2 s"),  # asleep for 60 s
    (10, "instantiate did not return within timeout_s = 2 s"),  # 400 bytes in 40 s
    (11, "what is not a reply (code b'o', length 1073741824) during instantiate"),
], ids=["asleep", "trickle", "1GiB"])
def test_timeout_s_bounds_instantiation_and_receiving(tmp_path, test_fmu, mode, words):
    out = tmp_path / "out"
    env = dict(os.environ, WMR_TEST_FAULT_IN_INSTANTIATE=str(mode),
               WMR_TEST_FAULT_SECONDS="60")
    start = time.monotonic()
    code, _, err = run(faults(tmp_path, test_fmu("Faults2"), 0, "process",
                              extra="timeout_s = 2.0"), out, env=env, timeout=45)
    assert time.monotonic() - start < 20
    assert code == 1 and words in err and "'f'" in err, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and words in m["error"]


def test_garbage_during_initialisation_is_a_failed_run(tmp_path, test_fmu):
    """A well-formed reply whose payload is junk, written by the FMU during instantiate:
    a failed run (exit 1, metrics.json), as a crash there is, not bad input."""
    out = tmp_path / "out"
    env = dict(os.environ, WMR_TEST_FAULT_IN_INSTANTIATE="12")
    code, _, err = run(faults(tmp_path, test_fmu("Faults2"), 0, "process"), out, env=env)
    assert code == 1, err
    assert "answered instantiate with what is not a reply" in err and "'f'" in err, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and "not a reply" in m["error"]


def test_a_long_reply_costs_time_in_proportion(tmp_path):
    """Receiving a reply takes time in proportion to its length: one twelve times as
    long takes far less than 144 times as long (it was copied at every chunk)."""
    from wmr_cosim.hosting.child import ChildProcess
    from wmr_cosim.hosting.fmi.protocol import CALL, ERR

    child = ChildProcess("wmr_cosim.hosting.fmi.host_child", "the test's child", RuntimeError)
    took = []
    try:
        for mb in (4, 48):
            name = "x" * (mb << 20)  # echoed in the error's message
            start = time.monotonic()
            child.send(CALL, json.dumps({"m": name, "a": []}).encode())
            code, payload = child.recv("a long reply", 60)
            took.append(time.monotonic() - start)
            assert code == ERR and len(payload) > mb << 20
    finally:
        child.kill()
        child.close()
    assert took[1] < 40 * took[0], took
