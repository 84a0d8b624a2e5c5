"""The child process of the isolation host: runs one FMU instance for its parent.

Started by :class:`wmr_cosim.hosting.fmi.host.ProcessBackend` (forked from a fork server, or
as ``python -m wmr_cosim.hosting.fmi.host_child READ_FD WRITE_FD PARENT_PID``; see
:mod:`wmr_cosim.hosting.child`); it builds the in-process
backend of the FMU (:mod:`.fmi2` / :mod:`.fmi3`) and answers the parent's commands until
the parent closes the pipe. The FMU's native code runs only here: a crash, an ``exit``
or a hang ends this process, and the parent reports it.

The wire format is :mod:`.protocol`. Replies never carry anything the parent would
execute: JSON and packed doubles only, since a misbehaving FMU may have corrupted this
process.

When the parent asks for it at ``start_stepping``, steps come through shared memory
instead of the pipe: this process then waits in the C loop of ``host_loop.c``
(:class:`_FastLoop`), which sets the inputs, steps and gets the outputs without Python,
and comes back here for pipe messages and for any request that did not simply succeed,
which is answered on the pipe exactly as a piped step would be.
"""

from __future__ import annotations

import base64
import ctypes
import json
import os
import struct
import sys
from pathlib import Path
from typing import Any

from wmr_cosim.hosting.fmi import protocol as p
from wmr_cosim.hosting.fmi.backend import DISCARD, WARNING, FmiError, IoGroup, StepOutcome
from wmr_cosim.hosting.fmi.protocol import CALL, ERR, HEAD, OK, OUTCOME, READ, STEP, STEPPED, WRITE

__all__ = ["PRELOAD", "serve"]

#: What a fork server of this module imports before it forks children
#: (:mod:`wmr_cosim.hosting.child`): each child's open then loads only the FMU (lxml: what
#: FMPy imports to read a model description).
PRELOAD = ("wmr_cosim.hosting.fmi.description", "wmr_cosim.hosting.fmi.fmi2",
           "wmr_cosim.hosting.fmi.fmi3",
           "lxml.etree")

_HEAD = HEAD
_DOUBLES = ("Real", "Float64")


class _Channel:
    def __init__(self, rfd: int, wfd: int) -> None:
        self.rfd, self.wfd = rfd, wfd
        self.buf = bytearray()
        #: Messages read since the shared-memory channel opened (the parent counts them
        #: too: the C loop returns here while it has sent more).
        self.count = 0

    def recv(self) -> tuple[bytes, bytes] | None:
        """The next request, or None when the parent closed the pipe. Reads as much as
        is there in one call: a step's request and a preceding write often arrive
        together."""
        buf = self.buf
        while True:
            if len(buf) >= _HEAD.size:
                n, code = _HEAD.unpack_from(buf)
                end = _HEAD.size + n
                if len(buf) >= end:
                    msg = bytes(buf[_HEAD.size:end])
                    del buf[:end]
                    self.count += 1
                    return code, msg
            chunk = os.read(self.rfd, 65536)
            if not chunk:
                return None
            buf += chunk

    def send(self, code: bytes, payload: bytes = b"") -> None:
        data = _HEAD.pack(len(payload), code) + payload
        while data:
            data = data[os.write(self.wfd, data):]


def _jsonable(value: Any) -> Any:
    if isinstance(value, bytes):
        return {"__bytes__": base64.b64encode(value).decode()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def _unjson(value: Any) -> Any:
    if isinstance(value, dict) and "__bytes__" in value:
        return base64.b64decode(value["__bytes__"])
    if isinstance(value, list):
        return [_unjson(v) for v in value]
    return value


def _address(dll, name: str) -> int:
    """The address of the library function ``name`` (as FMPy loaded it)."""
    return ctypes.cast(getattr(dll, name), ctypes.c_void_p).value


class _FastLoop:
    """This end of the shared-memory step channel (see :mod:`.protocol`).

    Parameters
    ----------
    server : _Server
        Whose backend, bindings and pipe the loop uses.
    spec : dict
        From the parent: ``region`` (the file to map), ``size``, ``in_offset``,
        ``out_offset`` (bytes), ``in_cap`` (input values), ``library`` (the compiled
        ``host_loop.c``), ``spin`` (the spinning policy: ``child_s``, ``late_s``,
        ``pauses``, ``backoff_max``, ``runouts_max``; see :func:`.protocol.spin`).

    Raises
    ------
    Exception
        Whenever the channel cannot be used (the parent then steps through the pipe).
    """

    def __init__(self, server: _Server, spec: dict) -> None:
        b = server.backend
        if not sys.platform.startswith("linux"):
            raise RuntimeError("the shared-memory channel needs Linux (futex)")
        if b.interface != "co-simulation" or getattr(b, "instance", None) is None:
            raise RuntimeError("not an instantiated co-simulation FMU")
        out_groups: list[IoGroup] = []
        types = p.OUT_TYPES.get(b.fmi_version, {})
        if server.step_read is not None:
            ins, outs = server.groups[server.step_read]
            if ins or any(g.fmi_type not in types for g in outs):
                raise RuntimeError("the step's outputs have a type a double cannot hold")
            out_groups = outs
        self.lib, _ = p.loop_library(spec["library"])
        self.size = int(spec["size"])
        self.in_cap = int(spec["in_cap"])
        in_off, out_off = int(spec["in_offset"]), int(spec["out_offset"])
        if out_off + 8 * sum(g.n_values for g in out_groups) > self.size or \
                in_off + 8 * self.in_cap > self.size:
            raise ValueError("the region is too small for its slots")
        dll = b.dll
        names = ("fmi2DoStep", "fmi2SetReal") if b.fmi_version == 2 else \
            ("fmi3DoStep", "fmi3SetFloat64")
        self.set_name = names[1]
        c = self.ctx = p.ChildLoop()
        c.comp = b.instance
        c.do_step, c.set = (_address(dll, n) for n in names)
        # The getters bind_io would call (the same functions; their names for messages).
        self.get_names: list[str] = []
        outs = (p.OutputGroup * max(1, len(out_groups)))()
        self._out_keep: list = [outs]
        for o, g in zip(outs, out_groups):
            fn, ctype, _, name = b.raw("get", g.fmi_type)
            vr = (ctypes.c_uint * len(g.vrs))(*g.vrs)
            buf = (ctype * g.n_values)()
            self._out_keep += [vr, buf]
            self.get_names.append(name)
            o.get = ctypes.cast(fn, ctypes.c_void_p).value
            o.vr, o.nvr, o.n = ctypes.cast(vr, ctypes.POINTER(ctypes.c_uint)), len(g.vrs), \
                g.n_values
            o.type, o.buf = types[g.fmi_type], ctypes.addressof(buf)
        c.outs = ctypes.cast(outs, ctypes.POINTER(p.OutputGroup))
        c.n_outs = len(out_groups)
        c.in_cap = self.in_cap
        c.fmi = b.fmi_version
        c.req_fd = server.ch.rfd
        c.spin = p.spin(spec["spin"]["child_s"], spec["spin"])
        self._keep: list = []
        self.update_inputs(server.groups)
        # Mapped last: nothing above can leave a mapping behind when it fails.
        fd = os.open(spec["region"], os.O_RDWR)
        try:
            if os.fstat(fd).st_size < self.size:
                raise ValueError("the region's file is shorter than its layout")
            self.addr = self.lib.wmr_ipc_map(fd, self.size)
        finally:
            os.close(fd)
        if not self.addr:
            raise OSError("mapping the region failed")
        self.ins_addr = self.addr + in_off
        self.out_addr = self.addr + out_off
        self.in_area = (ctypes.c_double * self.in_cap).from_address(self.ins_addr)

    def update_inputs(self, groups: dict[int, tuple[list[IoGroup], list[IoGroup]]]) -> None:
        """Give the C loop every binding (by key) whose inputs a request may carry: one
        group of 64-bit reals and no outputs."""
        n = max(groups, default=0)
        table = (p.InputBinding * max(1, n))()
        keep: list = [table]
        for key, (ins, outs) in groups.items():
            if fast_input(ins, outs):
                vr = (ctypes.c_uint * len(ins[0].vrs))(*ins[0].vrs)
                keep.append(vr)
                e = table[key - 1]
                e.vr, e.nvr, e.n, e.ok = ctypes.cast(vr, ctypes.POINTER(ctypes.c_uint)), \
                    len(ins[0].vrs), ins[0].n_values, 1
        self.ctx.ins = ctypes.cast(table, ctypes.POINTER(p.InputBinding))
        self.ctx.n_ins = n
        self._keep = keep

    def serve(self, consumed: int, passive: bool) -> int:
        """Run the C loop until Python is needed (a ``SERVE_*`` code of :mod:`.protocol`)."""
        c = self.ctx
        c.consumed = consumed & p.MASK
        c.passive = 1 if passive else 0
        return self.lib.wmr_ipc_serve(self.addr, self.ins_addr, self.out_addr,
                                      ctypes.byref(c))

    def ack(self, code: int = p.CODE_PIPE) -> None:
        """Acknowledge the request the loop handed over (its answer is on the pipe)."""
        self.lib.wmr_ipc_ack(self.addr, self.ctx.seq, code)

    def close(self) -> None:
        if self.addr:
            self.lib.wmr_ipc_unmap(self.addr, self.size)
            self.addr = 0


def fast_input(inputs: list[IoGroup], outputs: list[IoGroup]) -> bool:
    """Whether a binding's values can travel in a shared-memory request."""
    return len(inputs) == 1 and not outputs and inputs[0].fmi_type in _DOUBLES and \
        inputs[0].n_values <= p.IN_CAP


class _Server:
    """Holds the backend, its FMU states and bound exchange functions."""

    def __init__(self, ch: _Channel) -> None:
        self.ch = ch
        self.backend = None
        self.states: dict[int, Any] = {}
        self.next_state = 1
        self.io: dict[int, tuple[Any, Any, bool, int]] = {}
        self.groups: dict[int, tuple[list[IoGroup], list[IoGroup]]] = {}
        self.step_read: int | None = None
        self.step = None
        self.log_sent = 0
        self.deferred: FmiError | None = None
        self.fast: _FastLoop | None = None

    # -- commands (CALL) ---------------------------------------------------------------
    def open(self, info_path: str, interface: str, folder: str, name: str,
             logging_on: bool, fmi_version: int, structural: dict) -> None:
        from wmr_cosim.hosting.fmi.description import read_fmu

        info = read_fmu(info_path).resolve_shapes(structural)
        if fmi_version == 3:
            from wmr_cosim.hosting.fmi.fmi3 import Fmi3Backend as Backend
        else:
            from wmr_cosim.hosting.fmi.fmi2 import Fmi2Backend as Backend
        self.backend = Backend(info, interface, Path(folder), name, logging_on=logging_on)

    def bind(self, inputs: list, outputs: list, for_step: bool) -> dict:
        groups_in = [IoGroup(t, tuple(v), n) for t, v, n in inputs]
        groups_out = [IoGroup(t, tuple(v), n) for t, v, n in outputs]
        write, read = self.backend.io(groups_in, groups_out)
        doubles_in = all(g.fmi_type in _DOUBLES for g in groups_in)
        doubles_out = all(g.fmi_type in _DOUBLES for g in groups_out)
        n_out = sum(g.n_values for g in groups_out)
        key = len(self.io) + 1
        self.io[key] = (write, read, doubles_in and doubles_out, n_out)
        self.groups[key] = (groups_in, groups_out)
        if for_step:
            self.step_read = key
        if self.fast is not None:
            self.fast.update_inputs(self.groups)
        return {"id": key, "packed": doubles_in and doubles_out,
                "fast_in": fast_input(groups_in, groups_out)}

    def get_state(self, into: int | None = None) -> int:
        handle = self.backend.get_state(self.states.get(into) if into else None)
        if into:
            self.states[into] = handle
            return into
        key = self.next_state
        self.next_state += 1
        self.states[key] = handle
        return key

    def set_state(self, key: int) -> None:
        self.backend.set_state(self.states[key])

    def free_state(self, key: int) -> None:
        self.backend.free_state(self.states.pop(key))

    def serialize_state(self, key: int) -> bytes:
        return self.backend.serialize_state(self.states[key])

    def deserialize_state(self, data: bytes) -> int:
        key = self.next_state
        self.next_state += 1
        self.states[key] = self.backend.deserialize_state(data)
        return key

    def do_step(self, t: float, h: float, rollback: bool = False) -> dict:
        out = self.backend.do_step(t, h, rollback)
        return {"status": out.status, "time": out.time}

    def start_stepping(self, fast: dict | None = None) -> dict | None:
        """Bind the hot-path step; with ``fast`` (see :class:`_FastLoop`) also open the
        shared-memory channel: ``{"fast": True}``, or ``{"fast": False, "why": ...}``
        when it cannot be used (the pipe then carries the steps)."""
        self.step = self.backend.step_function()
        self._end_fast()
        if fast is None:
            return None
        try:
            self.fast = _FastLoop(self, fast)
        except Exception as exc:  # any reason: the parent falls back to the pipe
            return {"fast": False, "why": f"{type(exc).__name__}: {exc}"}
        self.ch.count = 0  # the parent counts its messages from its reply on
        return {"fast": True}

    def last_outcome(self) -> dict:
        out = self.backend.last_outcome()
        return {"status": out.status, "time": out.time}

    def free(self) -> None:
        self._end_fast()  # the instance the loop steps is gone
        self.backend.free()

    def _end_fast(self) -> None:
        if self.fast is not None:
            self.fast.close()
            self.fast = None

    # -- loop ----------------------------------------------------------------------------
    def _new_log(self) -> list[str]:
        log = list(self.backend.log) if self.backend is not None else []
        # The log is bounded: send what is new since the last reply (approximately, by
        # count; a bounded deque may have dropped the oldest lines).
        new = log[self.log_sent:] if self.log_sent <= len(log) else log
        self.log_sent = len(log)
        return new

    def reply_error(self, exc: BaseException) -> None:
        if isinstance(exc, FmiError):
            err = {"type": "FmiError", "function": exc.function, "status": exc.status,
                   "detail": exc.detail}
        else:
            err = {"type": type(exc).__name__, "detail": str(exc)}
        self.ch.send(ERR, json.dumps({"error": err, "log": self._new_log()}).encode())

    def _raise_deferred(self) -> None:
        if self.deferred is not None:
            exc, self.deferred = self.deferred, None
            raise exc

    def _write(self, key: int, values) -> None:
        write, _, _, _ = self.io[key]
        try:
            write(values)
        except FmiError as exc:
            self.deferred = exc  # reported with the next synchronous call

    def _step_reply(self, t: float, h: float) -> None:
        self._raise_deferred()
        ch = self.ch
        if self.step(t, h):
            if self.step_read is not None:
                _, read, packed, n = self.io[self.step_read]
                vals = read()
                ch.send(STEPPED, struct.pack(f"<{n}d", *vals) if packed else
                        json.dumps(vals).encode())
            else:
                ch.send(STEPPED)
        else:
            ch.send(OUTCOME, json.dumps(self.last_outcome()).encode())

    def _read_reply(self, key: int) -> None:
        self._raise_deferred()
        _, read, packed, n = self.io[key]
        vals = read()
        self.ch.send(OK, struct.pack(f"<{n}d", *vals) if packed else
                     json.dumps(vals).encode())

    def handle(self, code: bytes, payload: bytes) -> None:
        """Answer one pipe request (errors become ``ERR`` replies)."""
        try:
            if code == STEP:
                t, h = struct.unpack("<dd", payload)
                self._step_reply(t, h)
            elif code == WRITE:
                key = struct.unpack_from("<I", payload)[0]
                packed = self.io[key][2]
                body = payload[4:]
                self._write(key, struct.unpack(f"<{len(body) // 8}d", body) if packed
                            else json.loads(body))
            elif code == READ:
                self._read_reply(struct.unpack("<I", payload)[0])
            elif code == CALL:
                req = json.loads(payload)
                self._raise_deferred()
                method = req["m"]
                if method in ("open", "bind", "get_state", "set_state", "free_state",
                              "serialize_state", "deserialize_state", "do_step",
                              "start_stepping", "last_outcome", "free"):
                    result = getattr(self, method)(*_unjson(req["a"]))
                else:
                    result = getattr(self.backend, method)(*_unjson(req["a"]))
                self.ch.send(OK, json.dumps({"result": _jsonable(result),
                                             "log": self._new_log()}).encode())
            else:
                raise ValueError(f"unknown request {code!r}")
        except Exception as exc:  # reported to the parent, which decides
            self.reply_error(exc)

    # -- the shared-memory channel ---------------------------------------------------------
    def _odd_outcome(self, c: p.ChildLoop) -> StepOutcome:
        """What a step the C loop handed over came to, as the backend's own
        ``step_function`` would have said (raises FmiError for a failure)."""
        b = self.backend
        if b.fmi_version == 2:
            return b.outcome(c.status, c.t)
        if c.status > DISCARD:
            raise FmiError("fmi3DoStep", c.status, b.last_message())
        reached = c.last if c.early else c.t + c.h
        return StepOutcome("terminate" if c.terminate else
                           ("discard" if c.status == DISCARD else "early"),
                           reached if c.terminate else c.last)

    def _fast_odd(self, fast: _FastLoop) -> None:
        """Answer on the pipe a request the C loop did not finish, then acknowledge it."""
        c = fast.ctx
        try:
            if c.stage == p.STAGE_SET:
                raise FmiError(fast.set_name, c.status, self.backend.last_message())
            if c.stage == p.STAGE_GET and 0 <= c.group < len(fast.get_names):
                raise FmiError(fast.get_names[c.group], c.status, self.backend.last_message())
            if c.stage != p.STAGE_STEP or c.status <= WARNING and not (c.terminate or
                                                                        c.early):
                raise ValueError(f"malformed shared-memory request (stage {c.stage})")
            out = self._odd_outcome(c)
            self.ch.send(OUTCOME, json.dumps({"status": out.status,
                                              "time": out.time}).encode())
        except Exception as exc:
            self.reply_error(exc)
        fast.ack()

    def _fast_python(self, fast: _FastLoop) -> None:
        """Answer a request in Python, on the pipe (while a write's failure waits to be
        reported), then acknowledge it."""
        c = fast.ctx
        try:
            key, n = c.in_key, c.n_in
            if key:
                if key not in self.groups or not fast_input(*self.groups[key]) or \
                        n != self.groups[key][0][0].n_values:
                    raise ValueError("malformed shared-memory request (inputs)")
                self._write(key, fast.in_area[:n])
            if c.op == p.OP_STEP:
                self._step_reply(c.t, c.h)
            elif c.op == p.OP_READ and self.step_read is not None:
                self._read_reply(self.step_read)
            else:
                raise ValueError(f"malformed shared-memory request (operation {c.op})")
        except Exception as exc:
            self.reply_error(exc)
        fast.ack()

    def serve(self) -> None:
        ch = self.ch
        while True:
            fast = self.fast
            if fast is not None and not ch.buf:
                rc = fast.serve(ch.count, self.deferred is not None)
                if rc == p.SERVE_ODD:
                    self._fast_odd(fast)
                    continue
                if rc == p.SERVE_REQ:
                    self._fast_python(fast)
                    continue
                if rc == p.SERVE_INTR:
                    continue  # Python's signal handlers have run
            msg = ch.recv()
            if msg is None:
                return
            self.handle(*msg)


def serve(rfd: int, wfd: int) -> None:
    """Answer the parent's requests on the pipe pair until it closes it."""
    try:
        _Server(_Channel(rfd, wfd)).serve()
    except BrokenPipeError:
        pass  # the parent stopped reading (it was interrupted or died): nobody to answer


if __name__ == "__main__":  # pragma: no cover - run as the host process
    from wmr_cosim.hosting.child import watch_parent

    watch_parent(int(sys.argv[3]))
    serve(int(sys.argv[1]), int(sys.argv[2]))
