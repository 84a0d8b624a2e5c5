"""A bad FMU or a hostile scenario costs one run, never the results or the machine.

Crashes, exits, aborts and hangs come from the kit's Faults2/Faults3 FMUs (tests/testfmus),
chosen by their ``mode`` parameter, run through the real command (``python -m
orchestrator run``: supervised) in a child process of the test.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_runner import run_command, start_command
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main
from wmr_cosim.output.observers import read_signals_csv

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX processes")

MODES = {"segfault": (1, "signal SIGSEGV"), "abort": (2, "signal SIGABRT"),
         "exit0": (3, "status 0"), "exit3": (6, "status 3")}


def faults(tmp_path, fmu, mode: int, isolation: str, extra: str = "", stop: float = 1.0,
           name: str = "faults") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(f'''name = "{name}"
[simulation]
stop_time = {stop}
base_step = 0.1
[components.f]
fmu = "{fmu}"
step = 0.1
isolation = "{isolation}"
parameters = {{ mode = {mode}, fault_time = 0.5 }}
{extra}
''')
    return p


def command(path, out, *extra, **kw):
    """The real command in a child process (argv from the command line: supervised)."""
    return start_command("run", str(path), "--out", str(out), "--no-plots", *extra, **kw)


def finished(proc, timeout=60):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


# -- 2. crashes, exits and aborts end the run with its results ------------------------
@pytest.mark.parametrize("isolation", ["none", "process"])
@pytest.mark.parametrize("fault", sorted(MODES))
@pytest.mark.parametrize("fmu_name", ["Faults2", "Faults3"])
def test_a_crash_costs_the_run_not_its_results(tmp_path, test_fmu, isolation, fault, fmu_name):
    mode, words = MODES[fault]
    out = tmp_path / "out"
    code, _, err = finished(command(faults(tmp_path, test_fmu(fmu_name), mode, isolation), out))
    assert code == 1, err
    assert "'f'" in err and words in err and "0.5" in err, err
    assert "Traceback" not in err
    t, sig = read_signals_csv(out / "signals.csv")
    np.testing.assert_allclose(t, np.arange(6) * 0.1, atol=1e-12)  # every completed step
    np.testing.assert_allclose(sig["f.y"], t, atol=1e-12)
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and words in m["error"] and m["end_time"] == 0.5
    assert any(e["component"] == "f" for e in m["events"])


def test_an_error_after_a_time_is_a_failed_run(tmp_path, test_fmu):
    out = tmp_path / "out"
    code, _, err = finished(command(faults(tmp_path, test_fmu("Faults2"), 5, "none"), out))
    assert code == 1 and "fails on purpose" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and m["end_time"] == 0.5


def test_a_hang_is_killed_after_timeout_s(tmp_path, test_fmu):
    out = tmp_path / "out"
    start = time.monotonic()
    code, _, err = finished(command(faults(tmp_path, test_fmu("Faults2"), 4, "process",
                                           extra="timeout_s = 1.0"), out))
    assert code == 1 and "timeout_s = 1 s" in err and "'f'" in err
    assert time.monotonic() - start < 30
    t, _ = read_signals_csv(out / "signals.csv")
    assert t[-1] == pytest.approx(0.5)


# -- 3. signals end a run within a second, even while a step is stuck -----------------
@pytest.mark.parametrize("isolation", ["none", "process"])
def test_sigterm_during_a_stuck_fmu_step(tmp_path, test_fmu, isolation):
    out = tmp_path / "out"
    proc = command(faults(tmp_path, test_fmu("Faults2"), 4, isolation, stop=10.0), out)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            csv = out / "signals.csv"
            if csv.exists() and len(csv.read_text().splitlines()) >= 7:  # rows to t = 0.5
                break
            time.sleep(0.05)
        time.sleep(0.3)  # now inside the step that never returns
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code, _, err = finished(proc, timeout=30)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 130, err
    assert took < 1.5, took
    assert "interrupted" in err
    t, _ = read_signals_csv(out / "signals.csv")
    assert t[-1] == pytest.approx(0.5)
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False


def probe_before_plant(tmp_path, probe: str, params: str, stop: float) -> Path:
    """A scenario whose ``probe_components`` class ``probe`` (with ``params``, TOML) feeds
    ``u_r`` of a Python plant, 0.1 s steps."""
    p = tmp_path / "s.toml"
    p.write_text(f'''name = "probe"
connections = [["probe.u_r", "plant.u_r"]]
[simulation]
stop_time = {stop}
base_step = 0.1
[components.probe]
type = "probe_components:{probe}"
step = 0.1
parameters = {{ {params} }}
[components.plant]
type = "components.plants:PythonRobotPlant"
step = 0.1
''')
    return p


@pytest.mark.parametrize("code", [0, 2])
def test_a_python_component_calling_sys_exit_ends_its_run_only(tmp_path, code):
    """``sys.exit()`` inside an in-process component's step is that component's failure:
    exit 1 with its name, the exit and the time, the rows before it, and metrics.json
    saying the run did not complete (not a silent exit with the placeholder)."""
    p = probe_before_plant(tmp_path, "Exits", f"at = 0.5, code = {code}", stop=2.0)
    out = tmp_path / "out"
    code_, _, err = finished(command(p, out))
    assert code_ == 1, err
    assert "component 'probe' failed at t = 0.5 s" in err and f"SystemExit({code})" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and "SystemExit" in m["error"]
    assert len((out / "signals.csv").read_text().splitlines()) == 1 + 5  # t = 0 .. 0.4


def test_a_stop_that_reaches_the_terminate_keeps_the_results(tmp_path, test_fmu):
    """An isolated FMU that sends SIGTERM to the run's process: the run stops at the next
    tick and its terminate is cut short too, and still the results are written (exit
    130; the rows, metrics.json with the interruption, no lock left). Before, the stop
    raised out of the terminate and left the placeholder metrics.json and the lock.
    The FMU signals its parent, which is the run's process when children are started
    as interpreters of their own (a fork server's child would signal the fork server)."""
    out = tmp_path / "out"
    code, _, err = finished(command(faults(tmp_path, test_fmu("Faults2"), 8, "process"), out,
                                    env=dict(os.environ, WMR_COSIM_FORK_SERVER="0")))
    assert code == 130, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and "interrupted" in m["error"]
    assert m["end_time"] == pytest.approx(0.5)
    assert not (out / ".wmr-cosim.lock").exists()


@pytest.mark.parametrize("isolation", ["process", "none"])
def test_a_crash_in_instantiate_is_a_failed_run(tmp_path, test_fmu, isolation):
    """A segmentation fault inside fmi2Instantiate, isolated or not: exit 1 (a crash, not
    bad input), naming the component, the signal and t = 0, and metrics.json saying the
    run did not complete and why."""
    out = tmp_path / "out"
    proc = command(faults(tmp_path, test_fmu("Faults2"), 0, isolation), out,
                   env=dict(os.environ, WMR_TEST_FAULT_IN_INSTANTIATE="1"))
    code, _, err = finished(proc)
    assert code == 1, err
    assert "component 'f'" in err and "SIGSEGV" in err and "t = 0 s" in err, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and "SIGSEGV" in m["error"]
    assert not (out / ".wmr-cosim.lock").exists()


def test_sigterm_during_a_stuck_python_component(tmp_path):
    p = probe_before_plant(tmp_path, "Stuck", "at = 0.5", stop=10.0)
    out = tmp_path / "out"
    proc = command(p, out)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            csv = out / "signals.csv"
            if csv.exists() and len(csv.read_text().splitlines()) >= 6:
                break
            time.sleep(0.05)
        time.sleep(0.3)
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code, _, err = finished(proc, timeout=30)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 130 and took < 1.5, (code, took, err)
    assert "'probe'" in err


# -- 4. durability --------------------------------------------------------------------
def test_metrics_json_exists_from_the_start(tmp_path, test_fmu):
    out = tmp_path / "out"
    sim = Simulation.from_file(faults(tmp_path, test_fmu("Faults2"), 0, "none"), out_dir=out)
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False
    sim.run_until(0.3)
    t, _ = read_signals_csv(out / "signals.csv")  # the rows so far, already on disk
    assert len(t) == 3  # rows of t = 0, 0.1, 0.2; the row of 0.3 comes with its tick
    res = sim.run(progress=False)
    assert res.ok and json.loads((out / "metrics.json").read_text())["completed"] is True


# -- 1. a scenario's type never runs arbitrary code -----------------------------------
BASE = '''name = "t"
[simulation]
stop_time = 0.2
base_step = 0.1
[components.x]
type = "{type}"
step = 0.1
parameters = {params}
'''


@pytest.mark.parametrize("target, params, words", [
    ("os:system", '{{ command = "touch {marker}" }}', "not allowed"),
    ("subprocess:getoutput", '{{ cmd = "touch {marker}" }}', "not allowed"),
    ("builtins:open", '{{ file = "{marker}", mode = "w" }}', "not allowed"),
    ("os:remove", '{{ path = "{marker}" }}', "not allowed"),
    ("json:JSONDecoder", "{{}}", "not allowed"),
    ("components.checks:finite", "{{}}", "not a class"),
    ("components.checks:Mapping", "{{}}", "imported into"),
])
def test_type_names_only_allowed_classes(tmp_path, capsys, target, params, words):
    marker = tmp_path / "marker"
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(type=target, params=params.format(marker=marker)))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert words in err and "components.x.type" in err, err
    assert not marker.exists()
    # The same through --set, on a harmless scenario.
    q = tmp_path / "q.toml"
    q.write_text(BASE.format(type="components.sources:Schedule",
                             params="{ times = [0.0], u = [1.0] }"))
    assert main(["run", str(q), "--out", str(tmp_path / "o2"), "--set",
                 f"components.x.type={target}"]) == 2
    assert not marker.exists()


def test_allow_module_names_a_folder_of_ones_own(tmp_path, capsys):
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "mine_x7.py").write_text('''
class Source:
    sampled = True
    inputs = ()
    outputs = ("y",)
    def initialize(self, t0, step): pass
    def set_inputs(self, values): pass
    def do_step(self, t, h): pass
    def get_outputs(self): return {"y": 1.0}
    def terminate(self): pass
''')
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(type="mine_x7:Source", params="{}"))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "--allow-module" in capsys.readouterr().err
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--allow-module",
                 str(mods)]) == 0


# -- 5. escapes -----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../escape", "/abs/path", "..", "a/b"])
def test_a_scenario_name_stays_inside_results(tmp_path, name, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(type="components.sources:Schedule",
                             params="{ times = [0.0], u = [1.0] }").replace(
        'name = "t"', f"name = {json.dumps(name)}"))
    assert main(["run", str(p)]) == 0
    written = [q for q in tmp_path.rglob("signals.csv")]
    assert len(written) == 1 and (tmp_path / "results") in written[0].parents
    assert written[0].parent.parent == tmp_path / "results"


# -- 6. one run per output folder -----------------------------------------------------
def test_a_second_run_on_a_folder_in_use_is_refused(tmp_path, test_fmu, capsys):
    out = tmp_path / "out"
    sim = Simulation.from_file(faults(tmp_path, test_fmu("Faults2"), 0, "none"), out_dir=out)
    other = run_command("run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none", name="b")),
                        "--out", str(out), timeout=60)
    assert other.returncode == 2 and "in use by another run" in other.stderr
    sim.run(progress=False)
    assert main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none", name="c")),
                 "--out", str(out), "--no-plots"]) == 0


def test_a_stale_lock_is_taken_over(tmp_path, test_fmu):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / ".wmr-cosim.lock").write_text(f"{dead.pid}\n")
    assert main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none")),
                 "--out", str(out), "--no-plots"]) == 0
    assert not (out / ".wmr-cosim.lock").exists()
    # a lock file naming a live process that does not hold the lock (a reused pid)
    (out / ".wmr-cosim.lock").write_text(f"{os.getppid()}\n")
    assert main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none")),
                 "--out", str(out), "--no-plots"]) == 0


def test_a_lock_path_that_is_a_folder_is_bad_input(tmp_path, test_fmu, capsys):
    out = tmp_path / "out"
    (out / ".wmr-cosim.lock").mkdir(parents=True)
    assert main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none")),
                 "--out", str(out), "--no-plots"]) == 2
    assert ".wmr-cosim.lock" in capsys.readouterr().err


def test_only_one_of_many_racing_runs_takes_a_stale_lock(tmp_path):
    """Eight processes at once on a folder whose lock file a killed run left: one takes
    it, the seven others are refused while it holds it."""
    out = tmp_path / "out"
    out.mkdir()
    (out / ".wmr-cosim.lock").write_text("999999999\n")
    go = tmp_path / "go"
    script = (
        "import os, sys, time\n"
        "from wmr_cosim.errors import ScenarioError\n"
        "from wmr_cosim.output.outdir import OutputLock\n"
        f"while not os.path.exists({str(go)!r}): time.sleep(0.001)\n"
        f"lock = OutputLock({str(out)!r})\n"
        "try:\n"
        "    lock.acquire()\n"
        "except ScenarioError:\n"
        "    print('refused'); sys.exit(0)\n"
        "print('took', flush=True); time.sleep(2.0); lock.release()\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                              text=True, env=env) for _ in range(8)]
    time.sleep(1.0)  # all started and waiting
    go.write_text("")
    said = sorted(p.communicate(timeout=60)[0].strip() for p in procs)
    assert said == ["refused"] * 7 + ["took"], said


# -- 7. resource bounds ---------------------------------------------------------------
def _loop2_with(path: Path, test_fmu, extra: dict[str, bytes]) -> Path:
    """The Loop2 test FMU copied to ``path`` (deflated) with the members ``extra``."""
    with zipfile.ZipFile(test_fmu("Loop2")) as src, \
            zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item))
        for name, data in extra.items():
            dst.writestr(name, data)
    return path


def _one_fmu(tmp_path, fmu: Path, more: str = "") -> Path:
    """A 0.2 s scenario of the one FMU ``fmu`` (component ``l``), with the TOML ``more``."""
    p = tmp_path / "s.toml"
    p.write_text(f'[simulation]\nstop_time = 0.2\nbase_step = 0.1\n{more}'
                 f'[components.l]\nfmu = "{fmu}"\nstep = 0.1\n')
    return p


def test_an_fmu_that_expands_too_far_is_refused(tmp_path, test_fmu, capsys):
    # 64 MB of zeros, about 64 KB compressed
    bomb = _loop2_with(tmp_path / "bomb.fmu", test_fmu, {"resources/zeros.bin": bytes(
        64 * 2**20)})
    assert bomb.stat().st_size < 2**20
    p = _one_fmu(tmp_path, bomb, "[limits]\nfmu_extract_mb = 16\n")
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "expands to 64" in err and "fmu_extract_mb" in err


def test_an_fmu_of_too_many_members_is_refused(tmp_path, test_fmu, capsys, monkeypatch):
    """A small archive of many empty files (an inode bomb) is refused before anything is
    extracted; the message gives the count, the limit and how to raise it."""
    many = _loop2_with(tmp_path / "many.fmu", test_fmu,
                       {f"resources/empty{k}": b"" for k in range(300)})
    monkeypatch.setenv("WMR_COSIM_MAX_FMU_MEMBERS", "200")
    p = _one_fmu(tmp_path, many)
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "members, more than the limit of 200" in err and "WMR_COSIM_MAX_FMU_MEMBERS" in err
    monkeypatch.setenv("WMR_COSIM_MAX_FMU_MEMBERS", "many")
    assert main(["run", str(p), "--out", str(tmp_path / "o2")]) == 2
    assert "expected a whole number of members > 0" in capsys.readouterr().err
    monkeypatch.delenv("WMR_COSIM_MAX_FMU_MEMBERS")
    assert main(["run", str(p), "--out", str(tmp_path / "o3"), "--no-plots"]) == 0


@pytest.mark.parametrize("mode", [0, 3], ids=["completed", "exit-in-fmu"])
def test_a_run_leaves_no_extracted_fmu_behind(tmp_path, test_fmu, mode):
    """The command's extracted FMUs are gone when it ends: after a run that completed,
    and after one whose worker was ended by exit(0) inside the FMU (the supervisor
    removes what the worker left)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = command(faults(tmp_path, test_fmu("Faults2"), mode, "none"), tmp_path / "out",
                   env=dict(os.environ, TMPDIR=str(tmp)))
    code, _, err = finished(proc)
    assert code == (0 if mode == 0 else 1), err
    assert not list(tmp.glob("wmr-cosim-fmus-*")), sorted(tmp.iterdir())


def test_a_run_too_large_to_write_is_refused(tmp_path, capsys, monkeypatch):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(type="components.sources:Schedule",
                             params="{ times = [0.0], u = [1.0] }").replace(
        "stop_time = 0.2", "stop_time = 2e7").replace("base_step = 0.1", "base_step = 0.02")
        .replace("step = 0.1", "step = 0.02"))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "limits.max_csv_mb" in err and "MB" in err
    from wmr_cosim import load_scenario
    from wmr_cosim.errors import ScenarioError

    with pytest.raises(ScenarioError, match="max_memory_mb"):
        Simulation(load_scenario(p))  # in-memory results have their own bound
    monkeypatch.setenv("WMR_COSIM_MAX_CSV_MB", "1e9")  # the user raises it, not the scenario
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--set",
                 "limits.max_csv_mb=1e9", "--set", "simulation.stop_time=0.2"]) == 0


# -- 8. exit codes of bad input -------------------------------------------------------
@pytest.mark.parametrize("text, key", [
    (BASE.replace("stop_time = 0.2", "stop_time = " + "9" * 400), "simulation.stop_time"),
    ("a = " + "[" * 1000 + "]" * 1000 + "\n", "nests"),
    ("[" + ".".join(["a"] * 1000) + "]\nb = 1\n", "more than 32 levels deep"),
], ids=["400-digit number", "1000 nested arrays", "1000 dotted keys"])
def test_absurd_values_are_bad_input(tmp_path, capsys, text, key):
    p = tmp_path / "s.toml"
    p.write_text(text.format(type="components.sources:Schedule",
                             params="{ times = [0.0], u = [1.0] }") if "{type}" in text else text)
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert key in err and "Error" not in err.split(":")[0]


def test_a_huge_integer_parameter_is_named(tmp_path, capsys):
    """A parameter no FMI type or array holds (400 digits), by --set or in a list:
    exit 2 naming that parameter, not its table."""
    big = "9" * 400
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(type="components.sources:Schedule",
                             params="{ times = [0.0], u = [1.0] }"))
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--set",
                 f"components.x.parameters.u=[1.0, {big}]"]) == 2
    err = capsys.readouterr().err
    assert "components.x.parameters.u[1]" in err and "400 digits" in err, err


def test_bad_output_folders_are_bad_input(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(type="components.sources:Schedule",
                             params="{ times = [0.0], u = [1.0] }"))
    for system in ("/proc", "/dev", "/sys/kernel", "/dev/shm/../null"):
        assert main(["run", str(p), "--out", system]) == 2
        assert "the system's folder" in capsys.readouterr().err
    if Path("/dev/shm").is_dir() and os.access("/dev/shm", os.W_OK):  # a memory disk: fine
        import tempfile

        from wmr_cosim.output.outdir import prepare_out_dir

        with tempfile.TemporaryDirectory(dir="/dev/shm") as shm:
            assert prepare_out_dir(Path(shm) / "r") is True
    out = tmp_path / "o"
    (out / "signals.csv").mkdir(parents=True)
    assert main(["run", str(p), "--out", str(out)]) == 2
    assert "signals.csv" in capsys.readouterr().err


def test_a_byte_order_mark_is_accepted(tmp_path):
    p = tmp_path / "s.toml"
    p.write_bytes(b"\xef\xbb\xbf" + BASE.format(type="components.sources:Schedule",
                                                 params="{ times = [0.0], u = [1.0] }").encode())
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--no-plots"]) == 0


def test_a_full_disk_names_the_file_and_ends_the_run(tmp_path, test_fmu, capsys,
                                                     monkeypatch):
    import errno

    import wmr_cosim.output.observers as observers

    room = {"left": 60}

    class FullDisk:  # signals.csv gets 60 bytes, the last row in part: then ENOSPC
        def __getattr__(self, name):
            return getattr(os, name)

        @staticmethod
        def write(fd, data):
            if os.readlink(f"/proc/self/fd/{fd}").endswith("signals.csv"):
                if room["left"] <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                n = os.write(fd, data[:room["left"]])
                room["left"] -= n
                return n
            return os.write(fd, data)

    monkeypatch.setattr(observers, "os", FullDisk())
    out = tmp_path / "out"
    code = main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none")), "--out",
                 str(out), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 1 and "signals.csv" in err and "No space left" in err and "t = " in err, err
    text = (out / "signals.csv").read_text()
    lines = text.splitlines()
    assert text.endswith("\n") and len(lines) >= 2  # whole rows only: the part was cut
    assert len({line.count(",") for line in lines}) == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and "signals.csv" in m["error"]


def test_a_disk_full_before_the_run_is_bad_input(tmp_path, test_fmu, capsys, monkeypatch):
    """No room for even the lock: exit 2 (nothing ran), naming the file; no lock left."""
    import errno

    def full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "pwrite", full)
    out = tmp_path / "out"
    assert main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none")), "--out",
                 str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert ".wmr-cosim.lock" in err and "No space left" in err
    assert not (out / ".wmr-cosim.lock").exists()


def test_metrics_json_is_written_in_its_reserved_room_on_a_full_disk(tmp_path,
                                                                      monkeypatch):
    """The placeholder metrics.json holds blanks after its JSON: when no new file can be
    made (a full disk), the final JSON is written over it in place, still valid."""
    import errno

    from wmr_cosim.output import outdir

    path = tmp_path / "metrics.json"
    outdir.write_json_atomic(path, {"completed": False}, reserve=4096)
    assert path.stat().st_size == 4096 and json.loads(path.read_text()) == {
        "completed": False}

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(outdir.tempfile, "mkstemp", full)
    final = {"completed": False, "error": "the disk is full", "rows": list(range(100))}
    outdir.write_json_atomic(path, final)
    assert json.loads(path.read_text()) == final and path.stat().st_size == 4096
    too_big = {"rows": list(range(2000))}  # more than the room: the error, named
    with pytest.raises(OSError, match="metrics.json: No space left"):
        outdir.write_json_atomic(path, too_big)
    assert json.loads(path.read_text()) == final


def test_result_files_are_never_written_through_a_link(tmp_path, test_fmu, capsys):
    """A symbolic link planted as signals.csv or metrics.json is refused (exit 2, before
    anything runs): the file it points to stays as it was."""
    victim = tmp_path / "victim.txt"
    victim.write_text("mine\n")
    for name in ("signals.csv", "metrics.json"):
        out = tmp_path / f"out-{name}"
        out.mkdir()
        os.symlink(victim, out / name)
        code = main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none")),
                     "--out", str(out), "--no-plots"])
        err = capsys.readouterr().err
        assert code == 2 and name in err and "symbolic link" in err, err
        assert victim.read_text() == "mine\n"


def test_the_result_files_get_the_same_permissions(tmp_path, test_fmu):
    """metrics.json (written atomically through a temporary file) is as readable as
    signals.csv: what the umask leaves of rw-rw-rw-, not the temporary file's 0600."""
    out = tmp_path / "out"
    assert main(["run", str(faults(tmp_path, test_fmu("Faults2"), 0, "none")), "--out",
                 str(out), "--no-plots"]) == 0
    mask = os.umask(0o022)
    os.umask(mask)
    for name in ("signals.csv", "metrics.json"):
        assert (out / name).stat().st_mode & 0o777 == 0o666 & ~mask, name


# -- 9. one thread at a time ----------------------------------------------------------
def test_concurrent_use_of_one_simulation_is_refused(tmp_path, test_fmu):
    sim = Simulation.from_file(faults(tmp_path, test_fmu("Faults2"), 0, "none", stop=1000.0))
    sim.initialize()
    errors = []

    calls = [lambda: sim.run_until(500.0), sim.step, sim.close, sim.results, sim.discard]

    def other():
        for call in calls:
            try:
                call()
            except RuntimeError as exc:
                errors.append(str(exc))

    th = threading.Thread(target=other)
    with sim._exclusive():  # this thread is inside the simulation
        th.start()
        th.join()
        sim.step()  # the thread inside may go on
    # closing (or taking the results) under a run in another thread would free the
    # FMUs the run is stepping
    assert len(errors) == len(calls) and all("another thread" in e for e in errors)
    sim.close()


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (a reaped-late orphan)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
@pytest.mark.parametrize("isolated", ["fmu", "python"])
def test_a_child_ends_when_its_parent_is_killed(tmp_path, test_fmu, isolated):
    """The parent killed by SIGKILL while its child is stuck in a step (an FMU's native
    doStep, or a Python component's loop): the child, in a session of its own, ends
    itself within a second instead of outliving the run."""
    if isolated == "fmu":
        path, name = faults(tmp_path, test_fmu("Faults2"), 4, "process"), "f"
    else:
        path = probe_before_plant(tmp_path, "Stuck", "at = 0.5", stop=10.0)
        text = path.read_text().replace('type = "probe_components:Stuck"',
                                        'type = "probe_components:Stuck"\n'
                                        'isolation = "process"')
        path.write_text(text)
        name = "probe"
    script = (
        "import sys\n"
        "from wmr_cosim import Simulation\n"
        f"sim = Simulation.from_file({str(path)!r}, plots=False)\n"
        "sim.initialize()\n"
        f"comp = sim.system.components[{name!r}]\n"
        "host = getattr(comp, 'backend', None) or comp\n"
        "print(host.pid, flush=True)\n"
        "sim.run(progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            text=True, env=dict(os.environ, PYTHONPATH=os.pathsep.join(
                                sys.path)))
    try:
        pid = int(proc.stdout.readline())
        time.sleep(1.5)  # the step at 0.5 s is stuck by now
        assert _running(pid)
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and _running(pid):
            time.sleep(0.05)
        assert not _running(pid), "the child outlived its parent"
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("fast", [True, False], ids=["shared-memory", "pipe"])
def test_an_fmu_writing_into_the_reply_pipe_is_caught(tmp_path, test_fmu, monkeypatch,
                                                      fast):
    """An FMU (in its own process) that writes bytes into file descriptors it does not
    own, the reply pipe among them: read as a reply, they end the child with a message
    saying so, at once, instead of a wait for a message that never comes. With steps on
    the pipe that is the step's failure; with steps through the shared region the bytes
    are found by the terminate at the end, which the run's events report."""
    if not fast:
        monkeypatch.setenv("WMR_COSIM_NO_FAST_IPC", "1")
    sim = Simulation.from_file(faults(tmp_path, test_fmu("Faults2"), 7, "process"),
                               plots=False)
    start = time.monotonic()
    res = sim.run(progress=False)
    assert time.monotonic() - start < 30
    what = "wrote into its reply pipe what is not a reply"
    if fast:
        assert res.ok, res.error
        (ev,) = [e for e in res.metrics["events"] if e["kind"] == "terminate_failed"]
        assert ev["component"] == "f" and what in ev["message"]
    else:
        assert not res.ok and what in res.error and "was killed" in res.error
        assert res.metrics["end_time"] == pytest.approx(0.5)
