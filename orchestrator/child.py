"""A child process of ours that answers requests on a pipe pair.

Used by the two process hosts: an FMU in a process of its own
(:mod:`orchestrator.fmi.host`) and a Python component in a process of its own
(:mod:`orchestrator.python_host`). The child is ``python -m MODULE READ_FD WRITE_FD
PARENT_PID``, started in a session of its own (so that killing it kills what it
started), with this package importable from where the parent found it; it ends itself
when its parent is gone (:func:`watch_parent`). The wire format is
:mod:`orchestrator.fmi.protocol`.

Waiting for a reply gives up when the child dies (the error names the signal or the exit
status), when a timeout passes (the child is killed), or when :data:`STOP` is set (a stop
request of the run: the child is killed within :data:`POLL` seconds and the wait raises
``KeyboardInterrupt``).
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from .fmi.protocol import HEAD, MAX_PAYLOAD, REPLIES

__all__ = ["ChildProcess", "POLL", "STOP", "how_it_ended", "watch_parent"]

#: Set (by the run's signal handler) to make waiting calls give up.
STOP = threading.Event()
#: Seconds between checks of :data:`STOP` while waiting for a child.
POLL = 0.1
#: Seconds between a child's checks that its parent lives.
PARENT_POLL = 0.25
#: A child's exit status when it ends because its parent is gone.
EXIT_ORPHANED = 70


def watch_parent(parent: int, period: float = PARENT_POLL) -> None:
    """In a child: end this process (status :data:`EXIT_ORPHANED`) within ``period`` s
    once ``parent`` (a process id) is no longer its parent.

    A child runs in a session of its own, so a signal to its parent's process group does
    not reach it, and a parent killed by SIGKILL cannot stop it. Without this, a child
    stuck in an FMU's step or a component's would outlive the run and keep its files and
    the caller's pipes open. The check runs on a thread of its own, which keeps running
    while the main thread is inside native code (ctypes lets go of the interpreter).
    """
    def check() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(EXIT_ORPHANED)
            time.sleep(period)

    threading.Thread(target=check, name="wmr-cosim-parent-watch", daemon=True).start()


def how_it_ended(code: int | None) -> str:
    """``"was ended by signal SIGSEGV"``, ``"exited with status 3"``, ... for a return code."""
    if code is None:
        return "is still running"
    if code < 0:
        try:
            return f"was ended by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"was ended by signal {-code}"
    return f"exited with status {code}"


class ChildProcess:
    """The parent's end of one child (see the module docstring).

    Parameters
    ----------
    module : str
        The child's module, run with ``python -m``.
    label : str
        What the child is, for messages (``"the FMU's process"``).
    died : callable
        Builds the exception raised when the child is gone, from the message.
    env : dict, optional
        The child's environment (default: this process's); ``PYTHONPATH`` gains the
        project's folder either way.
    """

    def __init__(self, module: str, label: str, died: Callable[[str], Exception],
                 env: dict[str, str] | None = None) -> None:
        self.label = label
        self._error = died
        r_req, w_req = os.pipe()
        r_rep, w_rep = os.pipe()
        env = dict(os.environ if env is None else env)
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", module, str(r_req), str(w_rep), str(os.getpid())],
                pass_fds=(r_req, w_rep), env=env, stdin=subprocess.DEVNULL,
                start_new_session=True)
        finally:
            os.close(r_req)
            os.close(w_rep)
        self._w, self._r = w_req, r_rep
        os.set_blocking(r_rep, False)
        self._buf = b""

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self.proc.pid

    def send(self, code: bytes, payload: bytes = b"") -> None:
        """Send one request (without waiting for an answer)."""
        data = HEAD.pack(len(payload), code) + payload
        try:
            while data:
                data = data[os.write(self._w, data):]
        except (BrokenPipeError, OSError):
            self.died("a request")

    def recv(self, what: str, timeout: float | None) -> tuple[bytes, bytes]:
        """The next reply ``(code, payload)``; ``what`` names the call for messages,
        ``timeout`` (s) bounds the wait (None: no bound)."""
        buf = self._buf
        start = None
        while True:
            if len(buf) >= HEAD.size:
                n, code = HEAD.unpack_from(buf)
                if code not in REPLIES or n > MAX_PAYLOAD:
                    self.kill()
                    raise self._error(
                        f"{self.label} wrote into its reply pipe what is not a reply "
                        f"(code {code!r}, length {n}) during {what}: native code in it "
                        f"writes into file descriptors it does not own; {self.label} was "
                        "killed")
                end = HEAD.size + n
                if len(buf) >= end:
                    self._buf = buf[end:]
                    return code, bytes(buf[HEAD.size:end])
            try:
                chunk = os.read(self._r, 65536)
            except BlockingIOError:
                chunk = None
            except OSError:
                chunk = b""
            if chunk:
                buf = buf + chunk
                continue
            if chunk == b"":
                self._buf = buf
                self.died(what)
            # Nothing yet: wait on the pipe, in slices so that a stop request is seen.
            now = time.monotonic()
            if start is None:
                start = now
            left = None if timeout is None else timeout - (now - start)
            if left is not None and left <= 0:
                self.kill()
                raise self._error(f"{what} did not return within timeout_s = {timeout:g} s; "
                                  f"{self.label} was killed")
            if STOP.is_set():
                self.kill()
                raise KeyboardInterrupt(f"stopped while {what} was running; {self.label} "
                                        "was killed")
            select.select([self._r], [], [], POLL if left is None else min(POLL, left))

    def died(self, what: str):
        """Raise the error saying how the child ended during ``what``."""
        try:
            code = self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.kill()
            code = self.proc.returncode
        raise self._error(f"{self.label} {how_it_ended(code)} during {what}")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        """Kill the child and what it started."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except OSError:
                self.proc.kill()
            self.proc.wait()

    def close(self) -> None:
        """Close the pipes (the child ends when it sees that) and reap it; killed if it
        has not ended within two seconds."""
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass
        self._w = self._r = -1
        try:
            self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.kill()
