"""The child process of the isolation host: runs one FMU instance for its parent.

Started by :class:`orchestrator.fmi.host.ProcessBackend` as
``python -m orchestrator.fmi.host_child READ_FD WRITE_FD``; it builds the in-process
backend of the FMU (:mod:`.fmi2` / :mod:`.fmi3`) and answers the parent's commands until
the parent closes the pipe. The FMU's native code runs only here: a crash, an ``exit``
or a hang ends this process, and the parent reports it.

The wire format is :mod:`.protocol`. Replies never carry anything the parent would
execute: JSON and packed doubles only, since a misbehaving FMU may have corrupted this
process.
"""

from __future__ import annotations

import base64
import json
import os
import struct
import sys
from pathlib import Path
from typing import Any

from .backend import FmiError, IoGroup
from .protocol import CALL, ERR, HEAD, OK, OUTCOME, READ, STEP, STEPPED, WRITE

__all__ = ["serve"]

_HEAD = HEAD


class _Channel:
    def __init__(self, rfd: int, wfd: int) -> None:
        self.rfd, self.wfd = rfd, wfd
        self.buf = b""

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
                    self.buf = buf[end:]
                    return code, buf[_HEAD.size:end]
            chunk = os.read(self.rfd, 65536)
            if not chunk:
                return None
            buf = buf + chunk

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


class _Server:
    """Holds the backend, its FMU states and bound exchange functions."""

    def __init__(self, ch: _Channel) -> None:
        self.ch = ch
        self.backend = None
        self.states: dict[int, Any] = {}
        self.next_state = 1
        self.io: dict[int, tuple[Any, Any, bool, int]] = {}
        self.step_read: int | None = None
        self.step = None
        self.log_sent = 0
        self.deferred: FmiError | None = None

    # -- commands (CALL) ---------------------------------------------------------------
    def open(self, info_path: str, interface: str, folder: str, name: str,
             logging_on: bool, fmi_version: int, structural: dict) -> None:
        from .description import read_fmu

        info = read_fmu(info_path).resolve_shapes(structural)
        if fmi_version == 3:
            from .fmi3 import Fmi3Backend as Backend
        else:
            from .fmi2 import Fmi2Backend as Backend
        self.backend = Backend(info, interface, Path(folder), name, logging_on=logging_on)

    def bind(self, inputs: list, outputs: list, for_step: bool) -> dict:
        groups_in = [IoGroup(t, tuple(v), n) for t, v, n in inputs]
        groups_out = [IoGroup(t, tuple(v), n) for t, v, n in outputs]
        write, read = self.backend.io(groups_in, groups_out)
        doubles_in = all(g.fmi_type in ("Real", "Float64") for g in groups_in)
        doubles_out = all(g.fmi_type in ("Real", "Float64") for g in groups_out)
        n_out = sum(g.n_values for g in groups_out)
        key = len(self.io) + 1
        self.io[key] = (write, read, doubles_in and doubles_out, n_out)
        if for_step:
            self.step_read = key
        return {"id": key, "packed": doubles_in and doubles_out}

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

    def start_stepping(self) -> None:
        self.step = self.backend.step_function()

    def last_outcome(self) -> dict:
        out = self.backend.last_outcome()
        return {"status": out.status, "time": out.time}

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

    def serve(self) -> None:
        ch = self.ch
        while True:
            msg = ch.recv()
            if msg is None:
                return
            code, payload = msg
            try:
                if code == STEP:
                    t, h = struct.unpack("<dd", payload)
                    if self.deferred is not None:
                        exc, self.deferred = self.deferred, None
                        raise exc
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
                elif code == WRITE:
                    key = struct.unpack_from("<I", payload)[0]
                    write, _, packed, _ = self.io[key]
                    body = payload[4:]
                    try:
                        write(struct.unpack(f"<{len(body) // 8}d", body) if packed
                              else json.loads(body))
                    except FmiError as exc:
                        self.deferred = exc  # reported with the next synchronous call
                elif code == READ:
                    key = struct.unpack("<I", payload)[0]
                    if self.deferred is not None:
                        exc, self.deferred = self.deferred, None
                        raise exc
                    _, read, packed, n = self.io[key]
                    vals = read()
                    ch.send(OK, struct.pack(f"<{n}d", *vals) if packed else
                            json.dumps(vals).encode())
                elif code == CALL:
                    req = json.loads(payload)
                    if self.deferred is not None:
                        exc, self.deferred = self.deferred, None
                        raise exc
                    method = req["m"]
                    if method in ("open", "bind", "get_state", "set_state", "free_state",
                                  "serialize_state", "deserialize_state", "do_step",
                                  "start_stepping", "last_outcome"):
                        result = getattr(self, method)(*_unjson(req["a"]))
                    else:
                        result = getattr(self.backend, method)(*_unjson(req["a"]))
                    ch.send(OK, json.dumps({"result": _jsonable(result),
                                            "log": self._new_log()}).encode())
                else:
                    raise ValueError(f"unknown request {code!r}")
            except Exception as exc:  # reported to the parent, which decides
                self.reply_error(exc)


def serve(rfd: int, wfd: int) -> None:
    """Answer the parent's requests on the pipe pair until it closes it."""
    _Server(_Channel(rfd, wfd)).serve()


if __name__ == "__main__":  # pragma: no cover - run as the host process
    serve(int(sys.argv[1]), int(sys.argv[2]))
