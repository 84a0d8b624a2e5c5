"""``wmr-cosim run`` in a supervised worker process: a crash costs the run, not its results.

The command's own process (the *supervisor*) checks the scenario, then forks a
*worker* that builds and runs the simulation exactly as the Python API does. The
worker streams ``signals.csv`` one write per row and keeps a small shared *beacon*
(the tick and the component it is stepping) up to date. The supervisor waits:

- the worker ends normally: its exit status is the command's (0, 1, 2 or 130), and
  what it printed is printed;
- the worker dies (an FMU's segfault or ``abort()`` in this process, an ``exit()``
  inside FMU code, ``os._exit`` anywhere): the supervisor writes ``metrics.json`` with
  ``completed = false`` and the reason, naming the component, the signal or exit status
  and the simulated time (from the beacon), with the metrics recomputed from every row
  on disk; exit status 1;
- a SIGTERM or Ctrl-C: the worker is asked to stop at the next tick boundary; if it
  does not end within :data:`GRACE_S` (a step stuck in native code or in a Python
  component) it is killed and the supervisor writes the results the same way; exit
  status 130.

An FMU with ``isolation = "process"`` is contained one level lower (its own child
process, :mod:`wmr_cosim.hosting.fmi.host`); the supervisor covers every in-process
component.

The worker ends with the supervisor, however the supervisor ends (even by SIGKILL, which
it cannot see coming): on Linux the kernel sends the worker a SIGTERM the moment the
supervisor is gone, which stops the run as a signal does (its results are written), and
a watch ends the worker :data:`GRACE_S` later if it still runs (a step stuck in native
code), after killing its children and removing its extracted FMUs. Its children end with
it (:mod:`wmr_cosim.hosting.child`), and the output folder's lock, which only the worker
holds, with them.
"""

from __future__ import annotations

import contextlib
import io
import json
import mmap
import os
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any

from wmr_cosim.hosting.child import EXIT_ORPHANED, kill_children, parent_death_signal, watch_parent
from wmr_cosim.hosting.fmi import archive

__all__ = ["GRACE_S", "Beacon", "run_supervised"]

#: Seconds a stopped worker has to end on its own before it is killed.
GRACE_S = 0.8


class Beacon:
    """Where the worker is: shared memory the supervisor reads after a crash.

    ``view[0]`` is the tick, ``view[1]`` the index + 1 of the component being called
    (0: none), ``view[2]`` 1 while a component call is in progress.
    """

    def __init__(self) -> None:
        self._mm = mmap.mmap(-1, mmap.PAGESIZE)
        self.view = memoryview(self._mm).cast("q")

    def mark(self, n: int, index: int) -> None:
        """The worker is calling component ``index`` (0-based) at tick ``n``."""
        v = self.view
        v[0] = n
        v[1] = index + 1

    def clear(self) -> None:
        """No component call in progress."""
        self.view[1] = 0

    @property
    def tick(self) -> int:
        return int(self.view[0])

    @property
    def component(self) -> int | None:
        k = int(self.view[1])
        return k - 1 if k > 0 else None


def _how(status: int) -> str:
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        return f"was ended by signal {name}"
    return f"exited with status {os.WEXITSTATUS(status)}"


def _worker(args, run_command, beacon: Beacon, wfd: int) -> int:
    """Run the scenario (in the forked worker) and report to the supervisor.

    ``run_command(args, on_ready=..., progress_stream=...)`` is the command's own body
    (the CLI passes it in, so that this module does not import the CLI).
    """
    from wmr_cosim.errors import ScenarioError, one_line

    out, err = io.StringIO(), io.StringIO()
    real_err = sys.stderr

    def send(msg: dict[str, Any]) -> None:
        data = (json.dumps(msg) + "\n").encode()
        with contextlib.suppress(OSError):
            while data:
                data = data[os.write(wfd, data):]

    def started(sim) -> None:
        sc = sim.scenario
        send({"started": {"out_dir": str(sim.out_dir), "components": list(sim.system.components),
                          "start": sc.start_time, "stop": sc.stop_time, "n_ticks": sc.n_ticks}})
        sim.master.beacon = beacon

    code = 1
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = run_command(args, on_ready=started, progress_stream=real_err)
            except ScenarioError as exc:
                print(f"error: {one_line(exc)}", file=sys.stderr)
                code = 2
            except KeyboardInterrupt:
                print("interrupted", file=sys.stderr)
                code = 130
            except Exception as exc:
                print(f"error: {type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
                code = 1
    finally:
        send({"done": {"code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}})
    return code


def run_supervised(args, run_command) -> int:
    """``wmr-cosim run`` with a supervisor (see the module docstring); the exit status.

    ``run_command`` runs the command in the worker (``wmr_cosim.cli.main.run_command``).
    """
    from wmr_cosim.scenario.schema import load_scenario

    load_scenario(args.scenario, args.overrides)  # bad input: exit 2 before any fork
    beacon = Beacon()
    rfd, wfd = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    supervisor = os.getpid()
    pid = os.fork()
    if pid == 0:  # the worker
        os.close(rfd)
        _end_with(supervisor)
        code = 1
        try:
            code = _worker(args, run_command, beacon, wfd)
        finally:
            with contextlib.suppress(BaseException):  # os._exit skips atexit
                archive.cleanup()
            os._exit(code)
    os.close(wfd)
    try:
        return _supervise(pid, rfd, beacon, args)
    finally:  # a worker that was killed left its extracted FMUs behind
        for root in archive.cache_roots(pid):
            shutil.rmtree(root, ignore_errors=True)


def _end_with(supervisor: int) -> None:
    """In the worker: end with the supervisor (process id ``supervisor``; see the module
    docstring)."""
    parent_death_signal(signal.SIGTERM)
    if os.getppid() != supervisor:  # it ended before the line above
        os._exit(EXIT_ORPHANED)
    watch_parent(supervisor, grace=GRACE_S, before_exit=_abandon)


def _abandon() -> None:
    """What a worker whose supervisor is gone does before it ends abruptly."""
    kill_children()
    archive.cleanup()


def _supervise(pid: int, rfd: int, beacon: Beacon, args) -> int:
    stop = {"signal": None, "at": None}

    def on_signal(signum, frame):
        if stop["signal"] is None:
            stop["signal"] = signum
            stop["at"] = time.monotonic()
            if signum == signal.SIGTERM:  # Ctrl-C reaches the worker by itself
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGTERM)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    buf, messages = b"", {}
    status = None
    try:
        while status is None:
            import select

            ready, _, _ = select.select([rfd], [], [], 0.05)
            if ready:
                chunk = os.read(rfd, 65536)
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    with contextlib.suppress(ValueError):
                        messages.update(json.loads(line))
            done, st = os.waitpid(pid, os.WNOHANG)
            if done:
                status = st
                break
            if stop["at"] is not None and time.monotonic() - stop["at"] > GRACE_S:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                _, status = os.waitpid(pid, 0)
        # The pipe may still hold the worker's last words.
        with contextlib.suppress(OSError):
            while True:
                chunk = os.read(rfd, 65536)
                if not chunk:
                    break
                buf += chunk
        for line in buf.split(b"\n"):
            with contextlib.suppress(ValueError):
                if line.strip():
                    messages.update(json.loads(line))
    finally:
        os.close(rfd)
        for s, h in previous.items():
            signal.signal(s, h)
    done = messages.get("done")
    if done is not None:
        sys.stdout.write(done["stdout"])
        sys.stderr.write(done["stderr"])
        return int(done["code"])
    interrupted = stop["signal"] is not None
    return _recover(messages.get("started"), beacon, status, interrupted, args)


def _recover(started: dict | None, beacon: Beacon, status: int, interrupted: bool,
             args) -> int:
    """The worker died without reporting: write what can be known, return 1 or 130."""
    from wmr_cosim.errors import one_line

    how = _how(status) if not interrupted else "was stopped (it did not end within " \
        f"{GRACE_S:g} s of the signal, so it was killed)"
    if started is None:
        print(f"error: the run's process {how} while it was being set up; nothing ran",
              file=sys.stderr)
        return 130 if interrupted else 1
    names = started["components"]
    n = beacon.tick
    t = started["start"] + (started["stop"] - started["start"]) * n / started["n_ticks"]
    comp = beacon.component
    who = f"component {names[comp]!r}" if comp is not None and comp < len(names) else \
        "the master"
    message = (f"{who} was in a call at t = {t:.6g} s when the run's process {how}"
               if not interrupted else
               f"interrupted at t = {t:.6g} s while {who} was in a call; the process {how}")
    out = Path(started["out_dir"])
    try:
        _write_recovered(out, args, message, t, names[comp] if comp is not None and
                         comp < len(names) else "master", interrupted)
    except Exception as exc:  # the message on stderr is still worth giving
        message += f" (the results could not be completed: {type(exc).__name__}: {exc})"
    print(f"results in {out}")
    print(f"error: {one_line(message)}", file=sys.stderr)
    return 130 if interrupted else 1


def _write_recovered(out: Path, args, message: str, t: float, component: str,
                     interrupted: bool) -> None:
    """``metrics.json`` after a crash: the metrics over the rows on disk (the worker's
    observers are gone), ``completed = false`` and the reason."""
    from wmr_cosim.output.analyses import context_of, make_analyses
    from wmr_cosim.output.metrics import jsonable
    from wmr_cosim.output.observers import read_signals_csv
    from wmr_cosim.output.outdir import LOCK_NAME, write_json_atomic
    from wmr_cosim.scenario.schema import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    time_, signals = read_signals_csv(out / "signals.csv") if (out / "signals.csv").exists() \
        else ([], {})
    analyses = list(make_analyses(sc.analyses, context_of(sc)).values())
    names = list(signals)
    for a in analyses:
        a.start(names, ["real"] * len(names), sc.start_time)
    cols = [signals[c] for c in names]
    for k in range(len(time_)):
        row = []
        for c in cols:
            v = c[k]
            row.append(float(v) if isinstance(v, (int, float)) or hasattr(v, "dtype") and
                       v.dtype.kind in "fiub" else 0.0)
        n = round((float(time_[k]) - sc.start_time) / sc.base_step)
        for a in analyses:
            a.record(n, float(time_[k]), row)
    m: dict[str, Any] = {}
    for a in analyses:
        m.update(a.result(None))
    end = float(time_[-1]) if len(time_) else sc.start_time
    kind = "interrupted" if interrupted else "error"
    m.update({"settle_time": sc.settle_time, "scenario": sc.name, "stop_time": sc.stop_time,
              "end_time": end, "simulated_time_s": end - sc.start_time, "completed": False,
              "error": message, "recovered": "the run's process ended without writing its "
              "results; the metrics are recomputed from the rows of signals.csv",
              "events": [{"time": t, "component": component, "kind": kind,
                          "message": message}]})
    write_json_atomic(out / "metrics.json", jsonable(m))
    with contextlib.suppress(OSError):
        (out / LOCK_NAME).unlink()
