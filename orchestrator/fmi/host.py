"""The isolation host: an FMU instance in a child process, behind the backend interface.

:class:`ProcessBackend` offers the same methods as the in-process backends
(:mod:`.backend`); each call is a request to a child process
(:mod:`.host_child`) that runs the FMU. What the FMU does to its process (a segfault,
``abort()``, ``exit()``, a step that never returns) ends only the child: the call then
raises :class:`HostDied` naming the FMI call, the signal or exit status, and the master
ends the run with its results. With ``timeout_s``, a call that takes longer kills the
child the same way. A stop request (Ctrl-C, SIGTERM) while the child is busy kills it
within half a second (:data:`STOP`).

Cost: one round trip through a pipe per step (the outputs come back with the step's
reply; unchanged inputs are not sent; changed ones travel without waiting for an
answer). Replies are JSON and packed doubles only: the child may run misbehaving native
code, so nothing it sends is executed here. Isolation contains crashes, hangs and exits;
it is not a sandbox: the child runs with your rights.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..child import STOP, ChildProcess
from . import logs
from .backend import ERROR, FmiError, IoGroup, StepOutcome
from .description import FmuInfo
from .protocol import CALL, ERR, OUTCOME, READ, STEP, STEPPED, WRITE

__all__ = ["HostDied", "ProcessBackend", "STOP"]

#: Longest wait for calls other than a step when a step timeout is set (s).
_CALL_TIMEOUT_MIN = 60.0


class HostDied(FmiError):
    """The FMU's process ended (or was killed) during a call; the message says how."""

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
        Longest wall time of one step (s); past it the child is killed.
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
        self._step_io: int | None = None
        self._step_packed = True
        self._pending: StepOutcome | None = None
        self._child = ChildProcess("orchestrator.fmi.host_child", "the FMU's process",
                                   HostDied)
        self._send, self._recv = self._child.send, self._child.recv
        self._call("open", str(info.path), interface, str(folder), instance_name,
                   bool(logging_on), info.fmi_version, dict(structural or {}))

    # -- transport (orchestrator.child) ---------------------------------------------
    def _timeout(self, step: bool) -> float | None:
        if self.timeout_s is None:
            return None
        return self.timeout_s if step else max(self.timeout_s, _CALL_TIMEOUT_MIN)

    def _error(self, payload: bytes):
        body = json.loads(payload)
        self.log.extend(body.get("log", ()))
        err = body["error"]
        if err["type"] == "FmiError":
            raise FmiError(err["function"], err["status"], err["detail"])
        raise FmiError(err["type"], ERROR, err["detail"])

    def _call(self, method: str, *args, step: bool = False) -> Any:
        self._cached = None
        self._send(CALL, json.dumps({"m": method, "a": [_enc(a) for a in args]}).encode())
        code, payload = self._recv(method, self._timeout(step))
        if code == ERR:
            self._error(payload)
        body = json.loads(payload)
        self.log.extend(body.get("log", ()))
        return _dec(body["result"])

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
        """Bound exchange over the pipe: writes are sent without waiting for an answer
        (a failure is reported by the next call); the first output-only binding also
        comes back with every step's reply, so reading after a step costs nothing."""
        for_step = not inputs and self._step_io is None
        spec = self._call("bind", [[g.fmi_type, list(g.vrs), g.n_values] for g in inputs],
                          [[g.fmi_type, list(g.vrs), g.n_values] for g in outputs], for_step)
        key, packed = spec["id"], spec["packed"]
        prefix = struct.pack("<I", key)
        n_out = sum(g.n_values for g in outputs)
        if for_step:
            self._step_io, self._step_packed = key, packed

        def write(values) -> None:
            self._cached = None
            body = struct.pack(f"<{len(values)}d", *values) if packed else \
                json.dumps(list(values)).encode()
            self._send(WRITE, prefix + body)

        def read() -> list:
            if for_step and self._cached is not None:
                return self._cached
            self._send(READ, prefix)
            code, payload = self._recv("reading outputs", self._timeout(False))
            if code == ERR:
                self._error(payload)
            vals = list(struct.unpack(f"<{n_out}d", payload)) if packed else \
                json.loads(payload)
            if for_step:
                self._cached = vals
            return vals

        return write, read

    def do_step(self, t: float, h: float, rollback: bool = False) -> StepOutcome:
        out = self._call("do_step", t, h, rollback, step=True)
        return StepOutcome(out["status"], out["time"])

    def step_function(self):
        """``step(t, h) -> bool`` as the in-process backends give it: one round trip,
        the outputs coming back with the reply."""
        self._call("start_stepping")
        pack = struct.Struct("<dd").pack
        send, recv = self._send, self._recv
        what = "fmi2DoStep" if self.fmi_version == 2 else "fmi3DoStep"

        def step(t: float, h: float) -> bool:
            send(STEP, pack(t, h))
            code, payload = recv(what, self.timeout_s)
            if code == STEPPED:
                if self._step_io is not None:
                    self._cached = list(struct.unpack(f"<{len(payload) // 8}d", payload)) \
                        if self._step_packed else json.loads(payload)
                return True
            self._cached = None
            if code == OUTCOME:
                out = json.loads(payload)
                self._pending = StepOutcome(out["status"], out["time"])
                return False
            self._error(payload)

        return step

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
        if self._child.alive():
            try:
                self._call("free")
            except (FmiError, HostDied, KeyboardInterrupt):
                pass
        self._child.close()

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self._child.pid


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
