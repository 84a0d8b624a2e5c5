"""The child process of a Python component in a process of its own.

Started by :class:`wmr_cosim.hosting.python_host.ProcessComponent` (forked from a fork
server, or as ``python -m wmr_cosim.hosting.python_host_child READ_FD WRITE_FD PARENT_PID``;
see :mod:`wmr_cosim.hosting.child`). The first request builds
the component exactly as in the parent's process would (:func:`load_python_component`,
with the same allowed folders, so the same classes are allowed and refused); then it
answers the parent's calls until the parent closes the pipe.

Wire format: :mod:`wmr_cosim.hosting.fmi.protocol`. Replies carry JSON and packed doubles
only, never anything the parent would execute.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import traceback
from collections import OrderedDict
from typing import Any

from wmr_cosim.hosting.fmi.host_child import _Channel
from wmr_cosim.hosting.fmi.protocol import CALL, ERR, OK, STEP, STEPPED, WRITE

__all__ = ["PRELOAD", "after_fork", "serve", "fact_key"]

#: What a fork server of this module imports before it forks children
#: (:mod:`wmr_cosim.hosting.child`); the component's own module is imported in each child.
PRELOAD = ("wmr_cosim.hosting.python_component", "numpy")

#: Component states kept for ``set_state`` (the oldest are dropped beyond this).
KEEP_STATES = 16
#: Optional methods the parent may call when the component has them.
OPTIONAL = ("get_state", "set_state", "set_parameters", "set_values")


def fact_key(value: Any) -> Any:
    """A JSON value that stands for a shared fact in comparisons across processes: a
    trajectory's ``spec()`` where there is one, else its ``repr``."""
    spec = getattr(value, "spec", None)
    if callable(spec):
        try:
            return ["spec", spec()]
        except Exception:
            pass
    if value is None or isinstance(value, (bool, int, float, str)):
        return ["value", value]
    return ["repr", repr(value)]


def _jsonable(value: Any) -> Any:
    """Plain JSON of what a component reports (numpy scalars and arrays included)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


class _Server:
    def __init__(self, ch: _Channel) -> None:
        self.ch = ch
        self.comp = None
        self.names_in: tuple[str, ...] = ()
        self.outputs: tuple[str, ...] = ()
        self.packed = True
        self.states: OrderedDict[int, Any] = OrderedDict()
        self.next_state = 1
        self.deferred: BaseException | None = None

    # -- calls ---------------------------------------------------------------------------
    def open(self, type_path: str, parameters: dict, name: str, source: str,
             allow_modules: list, shared: dict) -> dict:
        from wmr_cosim.hosting.python_component import load_python_component

        comp = load_python_component(type_path, parameters, name, source, allow_modules,
                                     shared)
        self.comp = comp
        self.outputs = tuple(comp.outputs)
        kinds = dict(getattr(comp, "kinds", None) or {})
        self.packed = all(kinds.get(n, "real") == "real" for n in comp.outputs)
        facts = {f: fact_key(getattr(comp, f, None))
                 for f in (getattr(comp, "shared_facts", ()) or ())}
        return {
            "inputs": list(comp.inputs), "outputs": list(comp.outputs),
            "sampled": bool(getattr(comp, "sampled", True)), "kinds": kinds,
            "feedthrough": {k: list(v) for k, v in
                            (getattr(comp, "feedthrough", None) or {}).items()},
            "holds_inputs": bool(getattr(comp, "holds_inputs", False)),
            "optional_inputs": list(getattr(comp, "optional_inputs", ()) or ()),
            "reread_after_set": bool(getattr(comp, "reread_after_set", True)),
            "shared_facts": facts,
            "has": [m for m in OPTIONAL if callable(getattr(comp, m, None))],
            "packed": self.packed,
        }

    def bind_inputs(self, names: list) -> None:
        self.names_in = tuple(names)

    def initialize(self, t0: float, step: float) -> None:
        self.comp.initialize(t0, step)

    def set_inputs(self, values: dict) -> None:
        self.comp.set_inputs(values)

    def get_outputs(self) -> Any:
        return self._outputs()

    def get_state(self) -> int:
        key = self.next_state
        self.next_state += 1
        self.states[key] = self.comp.get_state()
        while len(self.states) > KEEP_STATES:
            self.states.popitem(last=False)
        return key

    def set_state(self, key: int) -> None:
        if key not in self.states:
            raise RuntimeError(f"state {key} is no longer held (the component's process "
                               f"keeps the last {KEEP_STATES})")
        self.comp.set_state(self.states[key])

    def set_parameters(self, values: dict) -> None:
        self.comp.set_parameters(values)

    def set_values(self, values: dict) -> None:
        self.comp.set_values(values)

    def report(self) -> dict:
        """What the component recorded: its events and step times."""
        events = list(getattr(self.comp, "events", None) or ())
        times = [float(x) for x in (getattr(self.comp, "step_times", None) or ())]
        return {"events": _jsonable(events), "step_times": times}

    def terminate(self) -> None:
        self.comp.terminate()

    # -- loop ----------------------------------------------------------------------------
    def _outputs(self) -> Any:
        outs = self.comp.get_outputs()
        return [outs[n] for n in self.outputs]

    def _send_outputs(self, code: bytes) -> None:
        vals = self._outputs()
        if self.packed:
            self.ch.send(code, struct.pack(f"<{len(vals)}d", *map(float, vals)))
        else:
            self.ch.send(code, json.dumps(_jsonable(vals)).encode())

    def reply_error(self, exc: BaseException) -> None:
        from wmr_cosim.errors import ScenarioError

        err = {"type": type(exc).__name__, "detail": str(exc),
               "where": "".join(traceback.format_exception(exc)[-3:])[-2000:]}
        if isinstance(exc, ScenarioError):
            err.update(key=exc.key, message=exc.message)
        self.ch.send(ERR, json.dumps({"error": err}).encode())

    def serve(self) -> None:
        ch = self.ch
        while True:
            msg = ch.recv()
            if msg is None:
                return
            code, payload = msg
            try:
                if code == STEP:
                    if self.deferred is not None:
                        exc, self.deferred = self.deferred, None
                        raise exc
                    t, h = struct.unpack("<dd", payload)
                    self.comp.do_step(t, h)
                    self._send_outputs(STEPPED)
                elif code == WRITE:
                    values = json.loads(payload)
                    try:
                        self.comp.set_inputs(dict(zip(self.names_in, values)))
                    except Exception as exc:  # reported with the next synchronous call
                        self.deferred = exc
                elif code == CALL:
                    if self.deferred is not None:
                        exc, self.deferred = self.deferred, None
                        raise exc
                    req = json.loads(payload)
                    method = req["m"]
                    if method not in ("open", "bind_inputs", "initialize", "set_inputs",
                                      "get_outputs", "get_state", "set_state",
                                      "set_parameters", "set_values", "report", "terminate"):
                        raise ValueError(f"unknown call {method!r}")
                    result = getattr(self, method)(*req["a"])
                    if method == "get_outputs" and self.packed:
                        ch.send(OK, struct.pack(f"<{len(result)}d", *map(float, result)))
                    else:
                        ch.send(OK, json.dumps({"result": _jsonable(result)}).encode())
                else:
                    raise ValueError(f"unknown request {code!r}")
            except Exception as exc:  # reported to the parent, which decides
                self.reply_error(exc)


def after_fork() -> None:
    """In a child forked from a fork server: numpy's global generator draws its own
    numbers, as in a process of its own (the fork copied the server's)."""
    import numpy

    numpy.random.seed()


def serve(rfd: int, wfd: int) -> None:
    """Answer the parent's requests on the pipe pair until it closes it."""
    try:
        _Server(_Channel(rfd, wfd)).serve()
    except BrokenPipeError:
        pass  # the parent stopped reading (it was interrupted or died): nobody to answer


if __name__ == "__main__":  # pragma: no cover - run as the component's process
    from wmr_cosim.hosting.child import watch_parent

    watch_parent(int(sys.argv[3]))
    serve(int(sys.argv[1]), int(sys.argv[2]))
