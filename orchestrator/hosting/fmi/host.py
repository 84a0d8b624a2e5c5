"""The isolation host: an FMU instance in a child process, behind the backend interface.

:class:`ProcessBackend` offers the same methods as the in-process backends
(:mod:`.backend`); each call is a request to a child process
(:mod:`.host_child`) that runs the FMU. What the FMU does to its process (a segfault,
``abort()``, ``exit()``, a step that never returns) ends only the child: the call then
raises :class:`HostDied` naming the FMI call, the signal or exit status, and the master
ends the run with its results. With ``timeout_s``, a call that takes longer kills the
child the same way. A stop request (Ctrl-C, SIGTERM) while the child is busy kills it
within half a second (:data:`STOP`).

Cost: the steps go through shared memory (:mod:`.protocol`, ``host_loop.c``): the
parent writes the request (t, h and the changed inputs) into a region both processes
map, the child's C loop, spinning for a while after each step and then asleep on a
futex, sets the inputs, steps, gets the outputs and answers in the region; the parent
waits in C too (spinning, then asleep on a futex in slices, watching the child's end of
the reply pipe, so that a dead child, a timeout or a stop request is seen as with the
pipe). A step costs far less than a pipe round trip (docs/bench.md); and no Python either
when the master's C batch stepper (:mod:`.native`) steps the FMU, as it does FMUs in
this process: it posts the requests of all its isolated FMUs, steps the others, then
collects the answers (:meth:`ProcessBackend.batch_job`). Whatever is not a plain
successful step (an error, a Discard, a request to stop, a failed get) is answered on the
pipe, as every other call is. Without a C compiler, off Linux, when setting up the region
fails, or with the environment variable ``WMR_COSIM_NO_FAST_IPC=1``, every step is one
round trip through the pipe instead (the outputs coming back with the step's reply;
unchanged inputs are not sent; changed ones travel without waiting for an answer);
:attr:`ProcessBackend.ipc` says which is used.

Replies are JSON and packed doubles only, and of the shared region the parent reads only
numbers: the child may run misbehaving native code, so nothing it sends is executed
here, and an acknowledgement or reply code it should not have written ends it as a
crash would. Isolation contains crashes, hangs and exits; it is not a sandbox: the child
runs with your rights.
"""

from __future__ import annotations

import base64
import ctypes
import json
import os
import struct
import sys
import tempfile
import time
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wmr_cosim.hosting.child import POLL, STOP, ChildProcess
from wmr_cosim.hosting.cores import usable_cores
from wmr_cosim.hosting.fmi import logs
from wmr_cosim.hosting.fmi import protocol as p
from wmr_cosim.hosting.fmi.backend import ERROR, FmiError, IoGroup, StepOutcome
from wmr_cosim.hosting.fmi.description import FmuInfo
from wmr_cosim.hosting.fmi.protocol import CALL, ERR, OK, OUTCOME, READ, STEP, STEPPED, WRITE

__all__ = ["HostDied", "ProcessBackend", "STOP"]

#: What reading a reply that is not one raises (what the child sends may come from
#: misbehaving native code).
_GARBAGE = (ValueError, KeyError, TypeError, IndexError, AttributeError, struct.error)
#: Set (to anything but ``0``) to keep the steps on the pipe.
NO_FAST_ENV = "WMR_COSIM_NO_FAST_IPC"
#: Set to ``off`` (or ``auto``, the default) to choose the placement of ``_SPIN["place"]``.
PLACE_ENV = "WMR_COSIM_PLACE"
#: The adaptive spinning of the two ends (``host_loop.c``'s ``wmr_spin``): how long the
#: parent spins for a step's answer and the child for the next request before sleeping
#: (s; the parent's about a small FMU's step; the child's a few times the master's own
#: work between two steps, its reference, recording and bookkeeping, so that the next
#: request usually comes while it spins), the child's budget when every isolated FMU of the
#: process can have a core of its own beside the master (see :func:`_child_spin_s`), how
#: late a spinner may see an answer before it counts as having been descheduled (s),
#: the spin turns per yield of the CPU (a pause instruction at the others), the longest
#: run of waits without spinning after misses in a row, and how many spins in a row may
#: run out before that counts as a miss.
#: Then where the two run (``host_loop.c``'s ``wmr_place``): ``place`` ``"auto"`` pins
#: the parent's thread and the child to one CPU, without spinning, when the parent slept
#: for more than a quarter of the answers in each of two windows of ``place_window`` in
#: a row, and lets them apart again for a window after ``place_hold`` answers, a hold
#: that doubles up to ``place_hold_max`` while the trial windows still sleep (requests);
#: ``"off"`` never, ``"always"`` from the first answer on.
_SPIN = {"parent_s": 50e-6, "child_s": 300e-6, "child_long_s": 1e-3, "late_s": 15e-6,
         "pauses": 64, "backoff_max": 256, "runouts_max": 8,
         "place": "auto", "place_window": 256, "place_hold": 2048, "place_hold_max": 65536}
#: The process backends of this process whose child runs (each may spin on a core).
_LIVE: weakref.WeakSet = weakref.WeakSet()


def _child_spin_s() -> float:
    """How long a child spins for its next request (s): ``child_long_s`` when this
    process's isolated FMUs number fewer than its cores, so that each can spin on a core
    of its own beside the master and the wait through a controller's sample ends without
    a wake-up, which on a virtual machine costs more than the spin (docs/bench.md);
    ``child_s`` otherwise, so that more children than spare cores do not crowd
    the master."""
    return _SPIN["child_long_s"] if len(_LIVE) < usable_cores() else _SPIN["child_s"]


def _place_mode() -> str:
    """The placement mode: :data:`PLACE_ENV` when set, else ``_SPIN["place"]``.

    Raises
    ------
    ValueError
        When :data:`PLACE_ENV` is set to anything but ``auto`` or ``off``.
    """
    value = os.environ.get(PLACE_ENV)
    if value is None:
        return _SPIN["place"]
    if value.strip().lower() not in ("auto", "off"):
        raise ValueError(f"{PLACE_ENV} = {value!r}: expected 'auto' or 'off'")
    return value.strip().lower()


class HostDied(FmiError):
    """The FMU's process ended (or was killed) during a call; the message says how."""

    #: Native code ended the process: a crash, not a refusal of the call.
    crashed = True

    def __init__(self, message: str) -> None:
        super().__init__("the FMU's process", ERROR, message)
        self.args = (message,)

    def __str__(self) -> str:
        return self.detail


class ProcessBackend:
    """One FMU instance in a child process (see the module docstring).

    Parameters
    ----------
    info : FmuInfo
    interface : str
    folder : Path
        The extracted FMU.
    instance_name : str
    logging_on : bool
    timeout_s : float, optional
        Longest wall time of any call (s): loading the FMU, instantiating, initialising,
        each step, terminating, and the receiving of each reply; past it the child is
        killed.
    structural : dict, optional
        Structural parameter values the shapes were resolved with.
    """

    def __init__(self, info: FmuInfo, interface: str, folder: Path, instance_name: str,
                 logging_on: bool = False, timeout_s: float | None = None,
                 structural: dict | None = None) -> None:
        self.info = info
        self.fmi_version = info.fmi_version
        self.interface = interface
        self.name = instance_name
        self.log = logs.new_log()
        self.timeout_s = timeout_s
        self._cached: list | None = None
        self._cached_at = -1  # the request the cached outputs answered (-1: the pipe's)
        self._step_io: int | None = None
        self._step_packed = True
        self._pending: StepOutcome | None = None
        self._step_n_out = 0
        self._step_groups: list[str] = []
        self._step_convert: list[tuple[Any, int, int]] = []
        #: ``"shared-memory"`` once the steps go through the shared region, else
        #: ``"pipe"``; :attr:`ipc_note` says why the pipe when it was meant otherwise.
        self.ipc = "pipe"
        self.ipc_note: str | None = None
        self._answered = 0  # requests of regions closed, and answers after a second wait
        self._fast: _Region | None = None
        #: how long the child spins for its next request (s; set with the region)
        self.child_spin_s = 0.0
        self._waits: dict[str, int] | None = None
        self._child = ChildProcess("wmr_cosim.hosting.fmi.host_child", "the FMU's process",
                                   HostDied, timeout=timeout_s)
        self._send, self._recv = self._child.send, self._child.recv
        _LIVE.add(self)
        self._call("open", str(info.path), interface, str(folder), instance_name,
                   bool(logging_on), info.fmi_version, dict(structural or {}))

    # -- transport (wmr_cosim.hosting.child) ---------------------------------------------
    def _reply(self, what: str, timeout: float | None, decode) -> Any:
        """The next reply to ``what``, read by ``decode(code, payload)``; an error reply
        raises its :class:`FmiError`, and a reply that cannot be read ends the child as
        a crash would."""
        code, payload = self._recv(what, timeout)
        try:
            if code == ERR:
                raise self._failure(payload)
            return decode(code, payload)
        except _GARBAGE as exc:
            child = self._child
            child.kill()
            raise HostDied(f"{child.label} answered {what} with what is not a reply "
                           f"({type(exc).__name__}: {exc}); {child.label} was killed") \
                from None

    def _failure(self, payload: bytes) -> FmiError:
        """The error an ``ERR`` reply carries."""
        body = json.loads(payload)
        self.log.extend(body.get("log", ()))
        err = body["error"]
        if err["type"] == "FmiError":
            return FmiError(err["function"], err["status"], err["detail"])
        return FmiError(err["type"], ERROR, err["detail"])

    def _result(self, code: bytes, payload: bytes) -> Any:
        """A call's result from its reply."""
        if code != OK:
            raise ValueError(f"reply code {code!r} to a call")
        body = json.loads(payload)
        self.log.extend(body.get("log", ()))
        return _dec(body["result"])

    def _call(self, method: str, *args) -> Any:
        self._cached = None
        self._send(CALL, json.dumps({"m": method, "a": [_enc(a) for a in args]}).encode())
        return self._reply(method, self.timeout_s, self._result)

    # -- the backend interface ----------------------------------------------------------
    def instantiate(self) -> None:
        self._call("instantiate")

    def enter_configuration(self) -> None:
        self._call("enter_configuration")

    def exit_configuration(self) -> None:
        self._call("exit_configuration")

    def setup(self, start: float, stop: float | None, tolerance: float | None) -> None:
        self._call("setup", start, stop, tolerance)

    def enter_initialization(self) -> None:
        self._call("enter_initialization")

    def exit_initialization(self) -> None:
        self._call("exit_initialization")

    def terminate(self) -> None:
        self._call("terminate")

    def set(self, fmi_type: str, vrs: Sequence[int], values: Sequence[Any]) -> None:
        self._call("set", fmi_type, list(vrs), list(values))

    def get(self, fmi_type: str, vrs: Sequence[int], n_values: int | None = None) -> list:
        return self._call("get", fmi_type, list(vrs), n_values)

    def io(self, inputs: Sequence[IoGroup], outputs: Sequence[IoGroup]):
        """Bound exchange. Over the pipe, writes are sent without waiting for an answer
        (a failure is reported by the next call); the first output-only binding also
        comes back with every step's reply, so reading after a step costs nothing. With
        the shared region, a write of one group of reals waits in the request slot for
        the next step (or read of that binding), and that read comes through the region
        too."""
        for_step = not inputs and self._step_io is None
        spec = self._call("bind", [[g.fmi_type, list(g.vrs), g.n_values] for g in inputs],
                          [[g.fmi_type, list(g.vrs), g.n_values] for g in outputs], for_step)
        key, packed = spec["id"], spec["packed"]
        fast_in = bool(spec.get("fast_in"))
        prefix = struct.pack("<I", key)
        n_out = sum(g.n_values for g in outputs)
        n_in = sum(g.n_values for g in inputs)
        if for_step:
            self._step_io, self._step_packed, self._step_n_out = key, packed, n_out
            self._step_groups = [g.fmi_type for g in outputs]
            # Where the region's doubles become the values the pipe would carry.
            self._step_convert = []
            at = 0
            for g in outputs:
                conv = p.out_convert(g.fmi_type)
                if conv is not None:
                    self._step_convert.append((conv, at, at + g.n_values))
                at += g.n_values

        def write(values) -> None:
            self._cached = None
            fast = self._fast
            if fast_in and fast is not None:
                link = fast.link
                if link.in_key and link.in_key != key:
                    self._flush()
                fast.inputs[:n_in] = values
                link.in_key, link.n_in = key, n_in
                return
            body = struct.pack(f"<{len(values)}d", *values) if packed else \
                json.dumps(list(values)).encode()
            self._send(WRITE, prefix + body)

        def read() -> list:
            if for_step:
                fast = self._fast
                if self._cached is not None and \
                        self._cached_at == (fast.link.seq if fast is not None else -1):
                    return self._cached
                if fast is not None:
                    return self._fast_read()
            self._send(READ, prefix)
            vals = self._reply("reading outputs", self.timeout_s,
                               lambda code, payload: _values(code, payload, packed, n_out))
            if for_step:
                self._keep(vals)
            return vals

        return write, read

    def do_step(self, t: float, h: float, rollback: bool = False) -> StepOutcome:
        out = self._call("do_step", t, h, rollback)
        return StepOutcome(out["status"], out["time"])

    def step_function(self):
        """``step(t, h) -> bool`` as the in-process backends give it: through the shared
        region when it can be set up (see the module docstring), else one round trip
        through the pipe, the outputs coming back with the reply."""
        old = self._fast  # stepping again: the child leaves the earlier region
        if self._open_region():
            if old is not None:
                self._close_region(old)
            return self._fast_step
        self._call("start_stepping")
        if old is not None:
            self._close_region(old)
            self._fast, self._send, self.ipc = None, self._child.send, "pipe"
        pack = struct.Struct("<dd").pack
        send, reply = self._send, self._reply
        what = "fmi2DoStep" if self.fmi_version == 2 else "fmi3DoStep"

        def step(t: float, h: float) -> bool:
            send(STEP, pack(t, h))
            return reply(what, self.timeout_s, self._step_reply)

        return step

    def _step_reply(self, code: bytes, payload: bytes) -> bool:
        """A step's reply from the pipe: True when the step reached ``t + h``."""
        if code == STEPPED:
            if self._step_io is not None:
                self._keep(_values(code, payload, self._step_packed, self._step_n_out,
                                   STEPPED))
            return True
        self._cached = None
        if code != OUTCOME:
            raise ValueError(f"reply code {code!r} to a step")
        out = json.loads(payload)
        self._pending = StepOutcome(out["status"], out["time"])
        return False

    # -- the shared-memory channel (protocol.py, host_loop.c) ------------------------------
    def _open_region(self) -> bool:
        """Map a region, ask the child to start stepping through it; False (with
        :attr:`ipc_note`) when the pipe must carry the steps instead."""
        if os.environ.get(NO_FAST_ENV, "") not in ("", "0"):
            self.ipc_note = f"{NO_FAST_ENV} is set"
            return False
        if not sys.platform.startswith("linux"):
            self.ipc_note = "the shared-memory channel needs Linux"
            return False
        place = _place_mode() if usable_cores() > 1 else "off"
        types = p.OUT_TYPES.get(self.fmi_version, {})
        if self._step_io is not None and any(t not in types for t in self._step_groups):
            self.ipc_note = "an output has a type a double cannot hold exactly"
            return False
        try:
            lib, lib_path = p.loop_library()
        except Exception as exc:  # no compiler, odd platform: the pipe does the same work
            self.ipc_note = f"host_loop.c could not be built: {type(exc).__name__}: {exc}"
            return False
        n_out = self._step_n_out if self._step_io is not None else 0
        size, in_off, out_off = p.region_layout(lib, n_out)
        folder = "/dev/shm" if os.access("/dev/shm", os.W_OK | os.X_OK) else None
        try:
            fd, path = tempfile.mkstemp(prefix="wmr-cosim-ipc-", dir=folder)
        except OSError as exc:
            self.ipc_note = f"no file for the shared region: {exc}"
            return False
        region = None
        self.child_spin_s = _child_spin_s()
        try:
            try:
                os.ftruncate(fd, size)
                addr = lib.wmr_ipc_map(fd, size)
            finally:
                os.close(fd)
            if not addr:
                self.ipc_note = "mapping the shared region failed"
                return False
            # The parent's end of the reply pipe: the C wait sees it hang up when the
            # child is gone (ChildProcess reads replies from it; it is only polled here).
            region = _Region(lib, addr, size, in_off, out_off, n_out, self._child._r,
                             _Region.first_wait(self.timeout_s), self._child.pid, place)
            answer = self._call("start_stepping", {
                "region": path, "size": size, "in_offset": in_off, "out_offset": out_off,
                "in_cap": p.IN_CAP, "library": str(lib_path),
                "spin": dict(_SPIN, child_s=self.child_spin_s)})
        except OSError as exc:
            if region is not None:
                region.close(True)
            self.ipc_note = f"setting up the shared region failed: {exc}"
            return False
        except BaseException:
            if region is not None:
                region.close(True)
            raise
        finally:
            os.unlink(path)  # both processes have it mapped (or gave up)
        if not (isinstance(answer, dict) and answer.get("fast")):
            region.close(True)
            self.ipc_note = str(answer.get("why") if isinstance(answer, dict) else answer)
            return False
        self._fast = region
        self._send = self._send_counted
        self.ipc = "shared-memory"
        self._what = "fmi2DoStep" if self.fmi_version == 2 else "fmi3DoStep"
        return True

    def _send_counted(self, code: bytes, payload: bytes = b"") -> None:
        """A pipe message while the region is in use: inputs waiting in the slot go
        first (as a write), and the region counts the message so that the child's loop
        leaves C to read it."""
        fast = self._fast
        if fast is None:
            self._child.send(code, payload)
            return
        if fast.link.in_key:
            self._flush()
        fast.pipes = (fast.pipes + 1) & p.MASK
        fast.lib.wmr_ipc_notify(fast.addr, fast.pipes)
        self._child.send(code, payload)

    def _flush(self) -> None:
        """Send the inputs waiting in the slot through the pipe."""
        link = self._fast.link
        key, n = link.in_key, link.n_in
        link.in_key = link.n_in = 0
        self._send_counted(WRITE, struct.pack(f"<I{n}d", key, *self._fast.inputs[:n]))

    def _keep(self, outputs: list) -> None:
        """Cache the step binding's outputs as the answer to the last request."""
        self._cached = outputs
        self._cached_at = self._fast.link.seq if self._fast is not None else -1

    def _fast_step(self, t: float, h: float) -> bool:
        """One step through the shared region (see :meth:`step_function`)."""
        fast = self._fast
        rc = fast.request(fast.link_addr, p.OP_STEP, t, h)
        if rc == p.WAIT_DONE:
            if self._step_io is not None:
                self._keep(fast.outputs[:fast.n_out] if not self._step_convert else
                           self._converted(fast))
            return True
        return self._fast_finish(rc, p.OP_STEP, self._what, self.timeout_s)

    def _converted(self, fast: _Region) -> list:
        """The reply's outputs as the pipe would carry them (integers, booleans)."""
        vals = fast.outputs[:fast.n_out]
        for conv, a, b in self._step_convert:
            vals[a:b] = map(conv, vals[a:b])
        return vals

    def _fast_read(self) -> list:
        """The step binding's outputs through the shared region (after a write made the
        step's copy stale): the inputs waiting in the slot are set, then read."""
        fast = self._fast
        rc = fast.request(fast.link_addr, p.OP_READ, 0.0, 0.0)
        return self._fast_finish(rc, p.OP_READ, "reading outputs", self.timeout_s)

    def _fast_finish(self, rc: int, op: int, what: str, timeout: float | None):
        """Wait on for the last request posted (``rc``: how its first wait in C ended),
        as :meth:`ChildProcess.recv` waits on the pipe (death, ``timeout`` (s), stop
        requests), then take its answer: the outputs in the region, or the reply on the
        pipe."""
        fast = self._fast
        child = self._child
        link = fast.link
        seq, start = link.seq, link.posted  # CLOCK_MONOTONIC, as time.monotonic()
        later = 0  # 1 once the wait is Python's: the C collect counted only its own
        while True:
            if rc == p.WAIT_DONE:
                self._answered += later
                vals = self._converted(fast)
                if self._step_io is not None:
                    self._keep(vals)
                return True if op == p.OP_STEP else vals
            if rc == p.WAIT_PIPE:
                self._answered += 1
                if op == p.OP_STEP:
                    return self._reply(what, timeout, self._step_reply)
                vals = self._reply(what, timeout, lambda code, payload: _values(
                    code, payload, self._step_packed, fast.n_out))
                self._keep(vals)
                return vals
            if rc == p.WAIT_DEAD:
                child.died(what)
            if rc == p.WAIT_BAD:
                child.kill()
                raise HostDied(f"{child.label} wrote an invalid answer to {what} into the "
                               f"shared region; {child.label} was killed")
            left = None if timeout is None else timeout - (time.monotonic() - start)
            if left is not None and left <= 0:
                child.kill()
                raise HostDied(f"{what} did not return within timeout_s = {timeout:g} s; "
                               f"{child.label} was killed")
            if STOP.is_set():
                child.kill()
                raise KeyboardInterrupt(f"stopped while {what} was running; {child.label} "
                                        "was killed")
            rc = fast.wait(fast.addr, fast.spin_addr, seq, 0,
                           POLL if left is None else min(POLL, left), link.reply_fd)
            later = 1

    def last_outcome(self) -> StepOutcome:
        return self._pending

    def get_state(self, into: Any = None) -> int:
        return self._call("get_state", into)

    def set_state(self, state: int) -> None:
        self._call("set_state", state)

    def free_state(self, state: int) -> None:
        self._call("free_state", state)

    def serialize_state(self, state: int) -> bytes:
        return self._call("serialize_state", state)

    def deserialize_state(self, data: bytes) -> int:
        return self._call("deserialize_state", bytes(data))

    def free(self) -> None:
        """Free the instance and end the child (killed if it does not end at once)."""
        _LIVE.discard(self)
        if self._child.alive():
            try:
                self._call("free")
            except (FmiError, HostDied, KeyboardInterrupt):
                pass
        self._child.close()
        if self._fast is not None:
            self._waits = self._fast.counts()
            self._close_region(self._fast)
            self._fast = None

    def _close_region(self, fast: _Region) -> None:
        self._answered += int(fast.link.done)
        fast.close(self._child.alive())

    @property
    def fast_requests(self) -> int:
        """Requests answered through the shared region (steps and reads)."""
        return self._answered + (int(self._fast.link.done) if self._fast is not None else 0)

    # -- the master's batch stepper (wmr_cosim.hosting.fmi.native) -------------------------
    def batch_job(self) -> dict | None:
        """What the master's C batch stepper needs to step this instance through the
        shared region (``comp``: the channel's parent end, ``do_step``/``get``: post and
        collect a request, ``n_values``: the step binding's outputs, ``keep``: what
        must outlive the job), or None without the region or when outputs need
        converting. Call after :meth:`step_function` and :meth:`io`."""
        fast = self._fast
        if fast is None or self._step_io is None or self._step_convert:
            return None
        lib = fast.lib
        return {"comp": fast.link_addr,
                "do_step": ctypes.cast(lib.wmr_ipc_post, ctypes.c_void_p).value,
                "get": ctypes.cast(lib.wmr_ipc_collect, ctypes.c_void_p).value,
                "n_values": fast.n_out, "keep": fast}

    def finish_batched(self, status: int, out) -> bool:
        """Finish a batch step whose first wait in C did not simply end (``status``:
        how it ended): wait on as :meth:`step_function`'s steps do; when the step reached
        its end, put its outputs into ``out`` (a ctypes pointer to doubles) and return
        True; False for another outcome (:meth:`last_outcome`).

        Raises
        ------
        HostDied
            The child died, broke the protocol, or timed out; or the region is closed.
        """
        fast = self._fast
        if fast is None:
            raise HostDied(f"{self._what} through a closed shared region")
        if not self._fast_finish(status, p.OP_STEP, self._what, self.timeout_s):
            return False
        for k, v in enumerate(self._cached):
            out[k] = v
        return True

    @property
    def ipc_waits(self) -> dict[str, float] | None:
        """How the waits for the shared region ended (None without it): answers seen
        while spinning (``spun``; ``late``: of them, seen late by a spin the scheduler had
        interrupted), answers that needed a sleep (``slept``) and their mean wake-up
        (``wake_us``: from the child's answer to this side running again, us), for this
        side, and the same for the child's waits for requests (``child_spun``, ...: as
        the child reports them, for information only)."""
        if self._fast is not None:
            return self._fast.counts()
        return self._waits

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self._child.pid


class _Region:
    """The parent's end of the shared-memory step channel: the mapping, the slots as
    ctypes arrays, the parent's own sequence number and message count (the region's
    copies are the child's to spoil)."""

    def __init__(self, lib, addr: int, size: int, in_off: int, out_off: int,
                 n_out: int, reply_fd: int, wait_s: float, child: int, place: str) -> None:
        self.lib, self.addr, self.size = lib, addr, size
        self.request, self.wait = lib.wmr_ipc_request, lib.wmr_ipc_wait
        self.inputs = (ctypes.c_double * p.IN_CAP).from_address(addr + in_off)
        self.outputs = (ctypes.c_double * max(1, n_out)).from_address(addr + out_off)
        self.n_out = n_out
        self.spin = p.spin(_SPIN["parent_s"], _SPIN)
        self.spin_addr = ctypes.addressof(self.spin)
        self.place = p.place(child, dict(_SPIN, place=place))
        self.link = p.Link(r=addr, sp=self.spin_addr, outputs=addr + out_off, n_out=n_out,
                           wait_s=wait_s, reply_fd=reply_fd,
                           place=ctypes.addressof(self.place))
        self.link_addr = ctypes.addressof(self.link)
        self.pipes = 0

    @staticmethod
    def first_wait(timeout: float | None) -> float:
        """How long the first C wait of a request may take (s) before Python looks at
        stop requests and the timeout."""
        return POLL if timeout is None else min(POLL, timeout)

    def counts(self) -> dict[str, int]:
        """This side's wait counts and the child's (see :attr:`ProcessBackend.ipc_waits`)."""
        out = self.spin.counts()
        child = p.wait_counts(*(ctypes.c_uint64 * 4).from_address(self.addr + p.COUNTS_OFFSET))
        out.update({f"child_{k}": v for k, v in child.items()})
        out.update({"together": int(self.place.together), "moves": int(self.place.moves)})
        return out

    def close(self, child_alive: bool) -> None:
        """Give the parent's thread (and the child, when ``child_alive``) their CPUs
        back and unmap the region."""
        self.lib.wmr_place_apart(ctypes.byref(self.place), self.addr or None,
                                 int(child_alive))
        if self.addr:
            self.link.r = None  # a batch job still holding the link finds it closed
            self.lib.wmr_ipc_unmap(self.addr, self.size)
            self.addr = 0


def _values(code: bytes, payload: bytes, packed: bool, n: int, expected: bytes = OK) -> list:
    """The ``n`` output values of a reply of code ``expected`` (packed doubles or
    JSON)."""
    if code != expected:
        raise ValueError(f"reply code {code!r} where {expected!r} was expected")
    if packed:
        return list(struct.unpack(f"<{n}d", payload))
    vals = json.loads(payload)
    if not isinstance(vals, list) or len(vals) != n:
        raise ValueError(f"{n} values expected")
    return vals


def _enc(value: Any) -> Any:
    if isinstance(value, bytes):
        return {"__bytes__": base64.b64encode(value).decode()}
    if isinstance(value, (list, tuple)):
        return [_enc(v) for v in value]
    return value


def _dec(value: Any) -> Any:
    if isinstance(value, dict) and "__bytes__" in value:
        return base64.b64decode(value["__bytes__"])
    if isinstance(value, list):
        return [_dec(v) for v in value]
    return value
