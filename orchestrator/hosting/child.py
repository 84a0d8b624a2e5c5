"""A child process of ours that answers requests on a pipe pair.

Used by the two process hosts: an FMU in a process of its own
(:mod:`wmr_cosim.hosting.fmi.host`) and a Python component in a process of its own
(:mod:`wmr_cosim.hosting.python_host`). The child runs ``MODULE.serve(READ_FD, WRITE_FD)``
in a session of its own (so that killing its process group kills what it started),
with this package importable from where the parent found it. The wire format is
:mod:`wmr_cosim.hosting.fmi.protocol`.

**How a child starts.** On Linux it is forked from a *fork server*: one process per
module and environment, started on first use, that has imported the module and what it
names in ``PRELOAD``, so that each further child costs a fork instead of an interpreter
start and its imports, and shares their memory with the others (a forked child calls the
module's ``after_fork()`` when it has one); the fork server reaps its children and
relays their exit statuses. Elsewhere (or with
:data:`FORK_SERVER_ENV` ``= 0``) each child is ``python -m MODULE READ_FD WRITE_FD
PARENT_PID``. How many children a system may start is bounded before any starts
(:func:`check_process_count`).

**How a child ends.** With its run, however the run ends: a child watches its parent
and the *owner* that asked for it (:func:`watch_parent`: the parent's pid, and a pipe
whose write end only the owner holds, which reads as ended once the owner is gone, by
any signal), and on Linux the kernel kills it when its fork server ends
(``PR_SET_PDEATHSIG``). A fork server watches its owner the same way and kills its
children first. Once a child has ended, its process group is killed too, so that what
its native code started ends with it.

Waiting for a reply gives up when the child dies (the error names the signal or the exit
status), when a timeout passes (the child is killed; the timeout bounds the whole call:
sending the request, waiting, and receiving a reply however slowly it comes), or when
:data:`STOP` is set (a stop request of the run: the child is killed within :data:`POLL`
seconds and the wait raises ``KeyboardInterrupt``).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import gc
import importlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import weakref
from collections.abc import Callable
from pathlib import Path

from wmr_cosim.hosting.fmi.protocol import HEAD, MAX_PAYLOAD, REPLIES

__all__ = ["ChildProcess", "FORK_SERVER_ENV", "MAX_PROCESSES_ENV", "POLL", "STOP",
           "check_process_count", "default_process_limit", "how_it_ended", "kill_children",
           "parent_death_signal", "process_limit", "set_process_limit", "watch_parent"]

#: Set (by the run's signal handler) to make waiting calls give up.
STOP = threading.Event()
#: Seconds between checks of :data:`STOP` while waiting for a child.
POLL = 0.1
#: Seconds between a child's checks that its parent lives.
PARENT_POLL = 0.25
#: A child's exit status when it ends because its parent is gone.
EXIT_ORPHANED = 70
#: Longest wait for a child process to start (s): a fork server's interpreter and
#: imports the first time, a fork after that. This is the host's own code, not the
#: component's, so a component's ``timeout_s`` does not bound it.
START_TIMEOUT_S = 60.0
#: Set to ``0`` to start every child as an interpreter of its own (no fork server).
FORK_SERVER_ENV = "WMR_COSIM_FORK_SERVER"
#: Bytes read from a reply pipe at a time.
READ_CHUNK = 1 << 16
#: The parent ends of the children of this process that may still run.
_RUNNING: weakref.WeakSet = weakref.WeakSet()
#: The most child processes one system may start (a whole number >= 1); ``wmr-cosim run
#: --max-processes N`` sets it for its run. Never a scenario key: a scenario is the very
#: input the bound protects the machine from.
MAX_PROCESSES_ENV = "WMR_COSIM_MAX_PROCESSES"
#: An upper estimate of the memory one child takes of its own (MB), by kind: an isolated
#: FMU's process besides what its FMU allocates, and a Python component's with its
#: module's imports (docs/bench.md has what was measured).
CHILD_MB = {"fmu": 16, "python": 64}
#: The default bound: children per usable core (they mostly wait, but each spins a while
#: for its next request, and each costs the master a wait), the share of the available
#: memory they may take, and the descriptors the owner keeps for itself beside the two
#: pipe ends per child.
PER_CORE, MEMORY_SHARE, OWN_FDS = 32, 0.5, 256


def parent_death_signal(sig: int) -> bool:
    """Have the kernel send ``sig`` to this process when the thread that started it
    ends (Linux ``PR_SET_PDEATHSIG``); False where there is no such thing.

    Only for a process started by a thread that lives as long as the process (a main
    thread): the kernel watches the thread, not the process.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return False
    return prctl(1, int(sig), 0, 0, 0) == 0  # 1: PR_SET_PDEATHSIG


def watch_parent(parent: int, period: float = PARENT_POLL, alive_fd: int | None = None,
                 grace: float = 0.0, before_exit: Callable[[], None] | None = None) -> None:
    """End this process (status :data:`EXIT_ORPHANED`) once ``parent`` (a process id)
    is no longer its parent, or ``alive_fd`` (the read end of a pipe whose write end
    only the owner holds) reads as ended: within ``period`` s of that, plus ``grace``
    s in which the main thread may still end the process its own way, and after
    ``before_exit()``.

    A child runs in a session of its own, so a signal to its parent's process group does
    not reach it, and a parent killed by SIGKILL cannot stop it. Without this, a child
    stuck in an FMU's step or a component's would outlive the run and keep its files and
    the caller's pipes open. The check runs on a thread of its own, which keeps running
    while the main thread is inside native code (ctypes lets go of the interpreter).
    """
    poller = None
    if alive_fd is not None:
        poller = select.poll()
        poller.register(alive_fd, select.POLLIN)

    def check() -> None:
        while os.getppid() == parent:
            if poller is None:
                time.sleep(period)
            elif poller.poll(period * 1000):  # nobody writes: readable means ended
                break
        if grace > 0:
            time.sleep(grace)
        if before_exit is not None:
            with contextlib.suppress(BaseException):
                before_exit()
        os._exit(EXIT_ORPHANED)

    threading.Thread(target=check, name="wmr-cosim-parent-watch", daemon=True).start()


def kill_children() -> None:
    """Kill every child of this process that may still run, with what it started (for a
    process about to end abruptly, which cannot wait for them to see it gone)."""
    for child in list(_RUNNING):
        if child.proc.returncode is None:  # not reaped: its pid is still its own
            with contextlib.suppress(Exception):
                _kill_group(child.proc.pid)


def _kill_group(pid: int) -> None:
    """SIGKILL to the process group of ``pid`` (a child that leads its own), or to
    ``pid`` when there is no such group."""
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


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
        The child's module, whose ``serve(read_fd, write_fd)`` the child runs.
    label : str
        What the child is, for messages (``"the FMU's process"``).
    died : callable
        Builds the exception raised when the child is gone, from the message.
    env : dict, optional
        The child's environment (default: this process's); ``PYTHONPATH`` gains the
        project's folder either way.
    timeout : float, optional
        Longest wait for room in the request pipe (s; None: no bound), as a call's
        ``timeout_s`` bounds the reply.

    Raises
    ------
    Exception
        What ``died`` builds, when the child cannot be started.
    """

    def __init__(self, module: str, label: str, died: Callable[[str], Exception],
                 env: dict[str, str] | None = None, timeout: float | None = None) -> None:
        self.label = label
        self._error = died
        self.timeout = timeout
        env = dict(os.environ if env is None else env)
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        r_req, w_req = os.pipe()
        r_rep, w_rep = os.pipe()
        try:
            self.proc = _start(module, env, r_req, w_rep)
        except BaseException as exc:
            for fd in (w_req, r_rep):
                os.close(fd)
            if isinstance(exc, OSError):
                raise died(f"{label} could not be started: {exc}") from None
            raise
        finally:
            os.close(r_req)
            os.close(w_rep)
        _RUNNING.add(self)
        self._w, self._r = w_req, r_rep
        os.set_blocking(r_rep, False)
        os.set_blocking(w_req, False)
        self._reply = select.poll()
        self._reply.register(r_rep, select.POLLIN)
        self._room = select.poll()
        self._room.register(w_req, select.POLLOUT)
        self._buf = bytearray()

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self.proc.pid

    def send(self, code: bytes, payload: bytes = b"", what: str = "a request") -> None:
        """Send one request (without waiting for an answer); while the pipe is full,
        wait for room as :meth:`recv` waits for a reply (death, :attr:`timeout`,
        :data:`STOP`)."""
        data = memoryview(HEAD.pack(len(payload), code) + payload)
        start = None
        while data:
            try:
                data = data[os.write(self._w, data):]
                continue
            except BlockingIOError:
                pass
            except OSError:  # a broken pipe: the child is gone
                self.died(what)
            start = time.monotonic() if start is None else start
            self._room.poll(self._slice(start, self.timeout, what,
                                        f"{self.label} did not take {what}") * 1000)

    def recv(self, what: str, timeout: float | None) -> tuple[bytes, bytes]:
        """The next reply ``(code, payload)``; ``what`` names the call for messages,
        ``timeout`` (s) bounds the wait and the receiving (None: no bound)."""
        buf = self._buf
        start = time.monotonic()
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
                    reply = bytes(buf[HEAD.size:end])
                    del buf[:end]
                    return code, reply
            try:
                chunk = os.read(self._r, READ_CHUNK)
            except BlockingIOError:
                chunk = None
            except OSError:
                chunk = b""
            if chunk == b"":
                self.died(what)
            if chunk:  # however the bytes come, never past the timeout
                buf += chunk
                self._check(start, timeout, what)
                continue
            self._reply.poll(self._slice(start, timeout, what) * 1000)

    def _check(self, start: float, timeout: float | None, what: str,
               late: str | None = None) -> float | None:
        """Seconds left of ``timeout`` since ``start`` (None: no bound); kill the child
        and raise when none are left (``late`` says what did not happen in time, by
        default that ``what`` did not return) or a stop was requested."""
        left = None if timeout is None else timeout - (time.monotonic() - start)
        if left is not None and left <= 0:
            self.kill()
            raise self._error(f"{late or what + ' did not return'} within timeout_s = "
                              f"{timeout:g} s; {self.label} was killed")
        if STOP.is_set():
            self.kill()
            raise KeyboardInterrupt(f"stopped while {what} was running; {self.label} "
                                    "was killed")
        return left

    def _slice(self, start: float, timeout: float | None, what: str,
               late: str | None = None) -> float:
        """How long the next wait may take (s): :data:`POLL`, or less when the timeout
        is nearer (see :meth:`_check`)."""
        left = self._check(start, timeout, what, late)
        return POLL if left is None else min(POLL, left)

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
            _kill_group(self.proc.pid)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=START_TIMEOUT_S)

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
        _RUNNING.discard(self)


# -- how many children a system may start -------------------------------------------------
def default_process_limit() -> int:
    """The most child processes one system may start unless :data:`MAX_PROCESSES_ENV`
    says otherwise: :data:`PER_CORE` per usable core, as many as :data:`MEMORY_SHARE` of
    the available memory holds at :data:`CHILD_MB` each, and as many as the open-file
    limit leaves pipe ends for, whichever is least; at least 1."""
    from wmr_cosim.hosting.cores import usable_cores

    bounds = [PER_CORE * usable_cores()]
    memory = _available_mb()
    if memory is not None:
        bounds.append(int(memory * MEMORY_SHARE / CHILD_MB["fmu"]))
    try:
        import resource

        files = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
        if files != resource.RLIM_INFINITY:
            bounds.append((files - OWN_FDS) // 2)
    except (ImportError, OSError, ValueError):
        pass
    return max(1, min(bounds))


def _available_mb() -> float | None:
    """Memory available to this process now (MB): the system's (``MemAvailable``), or
    less where a control group bounds it; None where neither can be read."""
    found = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                found.append(int(line.split()[1]) / 1024)
        group = Path("/proc/self/cgroup").read_text().splitlines()[0].split("::", 1)[1]
        folder = Path("/sys/fs/cgroup") / group.strip().lstrip("/")
        top = (folder / "memory.max").read_text().strip()
        if top != "max":
            used = int((folder / "memory.current").read_text())
            found.append((int(top) - used) / 2**20)
    except (OSError, IndexError, ValueError):
        pass
    return min(found) if found else None


def process_limit() -> tuple[int, str]:
    """The most child processes one system may start, and where that comes from.

    Raises
    ------
    ScenarioError
        Naming :data:`MAX_PROCESSES_ENV`, when it is set to anything but a whole number
        >= 1.
    """
    from wmr_cosim.errors import ScenarioError

    raw = os.environ.get(MAX_PROCESSES_ENV, "").strip()
    if not raw:
        return default_process_limit(), (f"the default for this machine's cores and "
                                         f"memory; {MAX_PROCESSES_ENV} is not set")
    if not raw.isdigit() or int(raw) < 1:
        raise ScenarioError(MAX_PROCESSES_ENV, "", "expected a whole number >= 1 (the most "
                            f"processes one system may start), got {raw!r}")
    return int(raw), f"set by {MAX_PROCESSES_ENV} or --max-processes"


def set_process_limit(n: int | None) -> Callable[[], None]:
    """Set :data:`MAX_PROCESSES_ENV` to ``n`` (the command line's ``--max-processes``;
    None: leave it); returns what puts the previous value back.

    Raises
    ------
    ScenarioError
        Naming ``--max-processes``, when ``n`` is below 1.
    """
    from wmr_cosim.errors import ScenarioError

    if n is None:
        return lambda: None
    if n < 1:
        raise ScenarioError("--max-processes", "", f"expected a whole number >= 1, got {n}")
    previous = os.environ.get(MAX_PROCESSES_ENV)
    os.environ[MAX_PROCESSES_ENV] = str(n)

    def restore() -> None:
        if previous is None:
            os.environ.pop(MAX_PROCESSES_ENV, None)
        else:
            os.environ[MAX_PROCESSES_ENV] = previous

    return restore


def check_process_count(scenario) -> None:
    """Refuse a system that would start more child processes than :func:`process_limit`
    allows, before any starts.

    Parameters
    ----------
    scenario : wmr_cosim.scenario.schema.Scenario

    Raises
    ------
    ScenarioError
        Naming the count, the components, the memory they would take, the bound, where
        it comes from and how to raise it.
    """
    from wmr_cosim.errors import ScenarioError

    kinds, unsure = _children(scenario)
    limit, origin = process_limit()
    if len(kinds) > limit:  # an FMU named without an interface may be model exchange only
        for name in unsure:
            if not _offers_co_simulation(scenario, name):
                del kinds[name]
    n = len(kinds)
    if n <= limit:
        return
    names = list(kinds)
    shown = ", ".join(names[:3]) + (f" and {n - 3} more" if n > 3 else "")
    mb = sum(CHILD_MB[k] for k in kinds.values())
    raise ScenarioError(scenario.source, "components", f"{n} components would each run "
                        f"in a process of its own ({shown}), about {mb:,} MB of memory, more "
                        f"than the {limit} processes one system may start here ({origin}); "
                        f"raise the bound with `wmr-cosim run --max-processes {n}` or "
                        f"{MAX_PROCESSES_ENV}={n}, or run some of them in the master's "
                        "process (isolation = \"none\")")


def _children(scenario) -> tuple[dict[str, str], list[str]]:
    """The components of ``scenario`` that get a process of their own (name -> ``fmu``
    or ``python``), as the system builder decides, and those of them whose FMU's
    interfaces decide it (named without an interface)."""
    from wmr_cosim.hosting.fmi.builtins import is_builtin

    kinds, unsure = {}, []
    for name in scenario.order:
        spec = scenario.components[name]
        kind = "fmu" if spec.kind == "fmu" else "python"
        if spec.isolation == "process":
            kinds[name] = kind
        elif spec.isolation is None and kind == "fmu" and \
                spec.interface != "model-exchange" and not is_builtin(spec.target):
            kinds[name] = kind
            if spec.interface is None:
                unsure.append(name)
    return kinds, unsure


def _offers_co_simulation(scenario, name: str) -> bool:
    """Whether the FMU of component ``name`` offers co-simulation (an FMU that cannot be
    read counts as none: building the system says why)."""
    from wmr_cosim.hosting.fmi.builtins import resolve_fmu
    from wmr_cosim.hosting.fmi.description import read_fmu

    spec = scenario.components[name]
    try:
        info = read_fmu(resolve_fmu(spec.target, scenario.base_dir),
                        scenario.extract_limit_bytes)
        return "co-simulation" in info.interfaces()
    except Exception:
        return False


# -- starting children ---------------------------------------------------------------------
_SERVERS: dict[tuple, _ForkServer] = {}
_SERVERS_OF = [os.getpid()]  # the process the fork servers in _SERVERS belong to
_SERVERS_LOCK = threading.Lock()
_SERVER_MAIN = ("import sys; from wmr_cosim.hosting.child import serve_forks; "
                "serve_forks(*sys.argv[1:])")
_FORKING = [True]  # False once a fork server could not be started in this process


@atexit.register
def _end_servers() -> None:
    """At this process's exit: end its fork servers (they would see it gone anyway)."""
    if _SERVERS_OF[0] == os.getpid():
        for server in list(_SERVERS.values()):
            server.close()


def _start(module: str, env: dict[str, str], read_fd: int, write_fd: int):
    """Start a child serving ``read_fd``/``write_fd``: its process (``pid``, ``poll()``,
    ``wait(timeout)``, ``returncode``, as :class:`subprocess.Popen` has them)."""
    if _FORKING[0] and sys.platform.startswith("linux") and hasattr(socket, "send_fds") \
            and env.get(FORK_SERVER_ENV, "") != "0":
        for attempt in (1, 2):  # a server that ended since its last child: a new one
            try:
                server = _server(module, env)
            except OSError:  # none can run here (a sandbox without such sockets, say)
                _FORKING[0] = False
                break
            try:
                return _Forked(server, server.fork(read_fd, write_fd))
            except OSError:
                if attempt == 2 or not server.ended:
                    raise
    return subprocess.Popen(
        [sys.executable, "-m", module, str(read_fd), str(write_fd), str(os.getpid())],
        pass_fds=(read_fd, write_fd), env=env, stdin=subprocess.DEVNULL,
        start_new_session=True)


def _server(module: str, env: dict[str, str]) -> _ForkServer:
    """The fork server of ``module`` with environment ``env`` (started on first use;
    idle ones of other environments are ended)."""
    key = (module, tuple(sorted(env.items())))
    with _SERVERS_LOCK:
        if _SERVERS_OF[0] != os.getpid():  # a forked copy of the process that had them
            _SERVERS.clear()
            _SERVERS_OF[0] = os.getpid()
        server = _SERVERS.get(key)
        if server is not None and not server.ended:
            return server
        for other, old in list(_SERVERS.items()):
            if old.ended or old.idle():
                old.close()
                del _SERVERS[other]
        server = _SERVERS[key] = _ForkServer(module, env)
        return server


class _ForkServer:
    """The owner's end of one fork server (see the module docstring): a datagram socket
    for fork requests and exit statuses, and the write end of the pipe that tells the
    server and its children that the owner lives."""

    def __init__(self, module: str, env: dict[str, str]) -> None:
        self.lock = threading.Lock()
        self.exits: dict[int, int] = {}  # pid -> wait status
        self.children: set[int] = set()
        self.ended = False
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        alive_r, self._alive = os.pipe()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", _SERVER_MAIN, module, str(theirs.fileno()),
                 str(alive_r), str(os.getpid())],
                pass_fds=(theirs.fileno(), alive_r), env=env, stdin=subprocess.DEVNULL,
                start_new_session=True)
        except BaseException:
            mine.close()
            os.close(self._alive)
            raise
        finally:
            theirs.close()
            os.close(alive_r)
        self.sock = mine
        self._poller = select.poll()
        self._poller.register(mine, select.POLLIN)
        try:
            with self.lock:
                self._until(lambda msg: "ready" in msg, "starting")
        except BaseException:
            self.close()
            raise

    def idle(self) -> bool:
        """No child of this server may still run."""
        with self.lock:
            self._drain(0.0)
            return self.children <= set(self.exits)

    def fork(self, read_fd: int, write_fd: int) -> int:
        """Fork a child serving the two descriptors; its pid."""
        fds = [read_fd, write_fd, *(_or_null(fd) for fd in (1, 2))]
        try:
            with self.lock:
                try:
                    socket.send_fds(self.sock, [json.dumps({"cwd": os.getcwd()}).encode()],
                                    fds)
                except OSError as exc:
                    self.close()
                    raise OSError(f"the fork server is gone ({exc})") from None
                msg = self._until(lambda m: "pid" in m or "error" in m, "forking")
        finally:
            for fd in fds[2:]:
                if fd > 2:
                    os.close(fd)
        if "error" in msg:
            raise OSError(msg["error"])
        return int(msg["pid"])

    def status(self, pid: int, wait_s: float) -> int | None:
        """The wait status of child ``pid`` once it has ended (None before), waiting up
        to ``wait_s`` s for it."""
        deadline = time.monotonic() + wait_s
        while True:
            with self.lock:
                self._drain(0.0)
                if pid in self.exits or self.ended:
                    return self.exits.get(pid, signal.SIGKILL)  # gone with its server
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._drain(min(POLL, left))
                if pid in self.exits:
                    return self.exits[pid]

    def forget(self, pid: int) -> None:
        with self.lock:
            self.children.discard(pid)
            self.exits.pop(pid, None)

    def _until(self, done: Callable[[dict], bool], doing: str) -> dict:
        """The next message that is ``done`` (others are exit statuses, recorded); for at
        most :data:`START_TIMEOUT_S` s, and not past a stop request."""
        start = time.monotonic()
        while True:
            for msg in self._drain(POLL):
                if done(msg):
                    return msg
            if self.ended:
                raise OSError(f"the fork server ended while {doing}")
            if time.monotonic() - start > START_TIMEOUT_S:
                self.close()
                raise OSError(f"the fork server did not answer within "
                              f"{START_TIMEOUT_S:g} s while {doing}")
            if STOP.is_set():
                raise KeyboardInterrupt(f"stopped while a child process was {doing}")

    def _drain(self, wait_s: float) -> list[dict]:
        """Read the messages there are (after waiting up to ``wait_s`` s for one),
        recording exit statuses; returns the others."""
        out = []
        if self.ended or not self._poller.poll(wait_s * 1000):
            return out
        while True:
            try:
                data = self.sock.recv(4096, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return out
            except OSError:
                data = b""
            if not data:
                self.close()
                return out
            msg = json.loads(data)
            if "exit" in msg:
                self.exits[int(msg["exit"])] = int(msg["status"])
            else:
                out.append(msg)

    def close(self) -> None:
        """End the server (its children end with it: the kernel kills them)."""
        if self.ended and self.proc.returncode is not None:
            return
        self.ended = True
        with contextlib.suppress(OSError):
            self.sock.close()
        if self._alive >= 0:
            with contextlib.suppress(OSError):
                os.close(self._alive)
            self._alive = -1
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=2.0)
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _or_null(fd: int) -> int:
    """A duplicate of ``fd``, or of the null device when ``fd`` is not open."""
    try:
        return os.dup(fd)
    except OSError:
        return os.open(os.devnull, os.O_WRONLY)


class _Forked:
    """A child of a fork server, as far as its owner needs a :class:`subprocess.Popen`."""

    def __init__(self, server: _ForkServer, pid: int) -> None:
        self.server, self.pid = server, pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        return self.wait(0.0, check=False)

    def wait(self, timeout: float | None = None, check: bool = True) -> int | None:
        if self.returncode is None:
            st = self.server.status(self.pid, START_TIMEOUT_S if timeout is None else
                                    timeout)
            if st is None:
                if check:
                    raise subprocess.TimeoutExpired(f"child {self.pid}", timeout or 0.0)
                return None
            self.returncode = os.waitstatus_to_exitcode(st)
            self.server.forget(self.pid)
        return self.returncode


# -- the fork server's side -------------------------------------------------------------------
def serve_forks(module: str, sock_fd: str, alive_fd: str, owner: str) -> None:
    """The fork server (see the module docstring): import ``module`` and its
    ``PRELOAD``, then fork a child for each request on the socket ``sock_fd`` until
    the owner (process id ``owner``) is gone or closes the socket; never returns."""
    import warnings

    warnings.filterwarnings("ignore", category=DeprecationWarning)  # fork with threads
    for fd in (0, 1, 2):  # so that no descriptor received takes their place
        try:
            os.fstat(fd)
        except OSError:
            os.dup2(os.open(os.devnull, os.O_RDWR), fd)
    served = importlib.import_module(module)
    for name in getattr(served, "PRELOAD", ()):
        importlib.import_module(name)
    gc.freeze()  # the imports' objects stay put: their pages stay shared with children
    sock = socket.socket(fileno=int(sock_fd))
    alive, owner_pid = int(alive_fd), int(owner)
    wake_r, wake_w = os.pipe()
    for fd in (wake_r, wake_w):
        os.set_blocking(fd, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    poller = select.poll()
    for fd in (sock.fileno(), alive, wake_r):
        poller.register(fd, select.POLLIN)
    children: set[int] = set()
    sock.send(json.dumps({"ready": os.getpid()}).encode())
    try:
        while os.getppid() == owner_pid:
            ready = {fd for fd, _ in poller.poll(PARENT_POLL * 1000)}
            if alive in ready:
                break
            with contextlib.suppress(OSError):
                os.read(wake_r, 4096)
            _reap(children, sock)
            if sock.fileno() in ready:
                try:
                    data, fds, _, _ = socket.recv_fds(sock, 4096, 4)
                except OSError:
                    break
                if not data:
                    break
                _fork_one(served, json.loads(data), fds, children, sock,
                          (sock, alive, wake_r, wake_w))
    finally:
        for pid in children:
            _kill_group(pid)
        os._exit(0)


def _reap(children: set[int], sock: socket.socket) -> None:
    """Reap the children that ended, kill what they left in their process groups, and
    tell the owner their statuses."""
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        children.discard(pid)
        with contextlib.suppress(OSError):  # the group outlives its leader only so long
            os.killpg(pid, signal.SIGKILL)  # as a member lives: it is still this one's
        with contextlib.suppress(OSError):
            sock.send(json.dumps({"exit": pid, "status": status}).encode())


def _fork_one(served, request: dict, fds: list[int], children: set[int],
              sock: socket.socket, server_fds: tuple) -> None:
    """Fork the child ``request`` asks for (``fds``: its two pipe ends, its stdout and
    stderr) and answer with its pid."""
    try:
        if len(fds) != 4:
            raise OSError(f"a fork request with {len(fds)} descriptors instead of 4")
        server = os.getpid()
        pid = os.fork()
        if pid == 0:
            _child_main(served, request, fds, server, server_fds)
        children.add(pid)
        answer = {"pid": pid}
    except OSError as exc:
        answer = {"error": f"{type(exc).__name__}: {exc}"}
    finally:
        for fd in fds:
            os.close(fd)
    with contextlib.suppress(OSError):
        sock.send(json.dumps(answer).encode())


def _child_main(served, request: dict, fds: list[int], server: int,
                server_fds: tuple) -> None:
    """A child just forked from the fork server: become what ``python -m MODULE`` would
    have been, serve, and end (never returns)."""
    code = 1
    try:
        os.setsid()
        parent_death_signal(signal.SIGKILL)
        if os.getppid() != server:  # the server ended before the line above
            os._exit(EXIT_ORPHANED)
        signal.set_wakeup_fd(-1)
        for signum in (signal.SIGCHLD, signal.SIGTERM):
            signal.signal(signum, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sock, alive, wake_r, wake_w = server_fds
        sock.close()
        os.close(wake_r)
        os.close(wake_w)
        read_fd, write_fd, out, err = fds
        null = os.open(os.devnull, os.O_RDONLY)
        for fd, target in ((null, 0), (out, 1), (err, 2)):
            os.dup2(fd, target)
            os.close(fd)
        with contextlib.suppress(OSError):
            os.chdir(request.get("cwd") or ".")
        after_fork = getattr(served, "after_fork", None)
        if callable(after_fork):
            after_fork()
        watch_parent(server, alive_fd=alive)
        served.serve(read_fd, write_fd)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
