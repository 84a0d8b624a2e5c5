"""A Python component in a process of its own (``isolation = "process"`` on a ``type``).

:class:`ProcessComponent` is a component to the master like any other; each call is a
request to a child process (:mod:`wmr_cosim.hosting.python_host_child`) that builds and runs
the real component. Two things come of it:

- **Parallel steps.** :meth:`ProcessComponent.start_step` sends a step and returns; the
  master starts every such component due at a tick (those whose inputs do not wait for
  another's outputs of the same tick) and then collects the replies, so the steps of,
  say, eight robots' controllers run on all cores at once. Results are bit-identical to
  running them one after the other in this process.
- **Containment.** A component that crashes its interpreter, exits or hangs (with
  ``timeout_s``) ends its child only: the run ends with exit 1 naming it and the time,
  every completed row kept, as for an isolated FMU.

Cost: per step one write of the changed inputs (no reply awaited) and one round trip,
the outputs coming back with the step's reply. Parameters cross the pipe as JSON (TOML's
numbers, strings, booleans, lists and tables). What the child reports (events, step
times) is fetched when the component terminates.
"""

from __future__ import annotations

import builtins
import json
import os
import struct
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from wmr_cosim.errors import ComponentError, ScenarioError
from wmr_cosim.hosting import blas
from wmr_cosim.hosting.child import START_TIMEOUT_S, ChildProcess
from wmr_cosim.hosting.fmi.protocol import CALL, ERR, STEP, STEPPED, WRITE
from wmr_cosim.hosting.python_component import allowed_folders, resolve_class
from wmr_cosim.hosting.python_host_child import fact_key

__all__ = ["ProcessComponent", "ComponentProcessDied"]

_PACK_TH = struct.Struct("<dd").pack


class ComponentProcessDied(RuntimeError):
    """The component's process ended (or was killed) during a call."""


class _Fact:
    """A shared fact held in the child, compared by :func:`fact_key` (a trajectory by
    its spec)."""

    __hash__ = None  # type: ignore[assignment]

    def __init__(self, key: Any) -> None:
        self.key = key

    def __eq__(self, other: object) -> bool:
        other_key = other.key if isinstance(other, _Fact) else fact_key(other)
        return json.dumps(self.key, sort_keys=True) == json.dumps(other_key, sort_keys=True)

    def __repr__(self) -> str:
        return f"{self.key[1]!r}"


class ProcessComponent:
    """The component ``type_path`` built and run in a child process.

    Parameters
    ----------
    type_path : str
        ``"module:Class"``, checked here first (:func:`resolve_class`), then built in the
        child with the same allowed folders.
    parameters : mapping
        Constructor keyword arguments (JSON values).
    name : str
        The component's name in the scenario.
    source : str
        The scenario file, for messages.
    allow_modules : iterable of path
        Folders whose modules may be named (as for an in-process component).
    shared : mapping, optional
        The scenario's ``[shared]`` table.
    timeout_s : float, optional
        Longest wall time of any call (s): initialising, each step, reading outputs,
        terminating, and the receiving of each reply; past it the child is killed and
        the run ends. Building the component (importing its module) may take
        :data:`wmr_cosim.hosting.child.START_TIMEOUT_S` if that is longer.

    Raises
    ------
    ScenarioError
        As an in-process component would (module not allowed; parameters refused, from
        :meth:`ready`), and for parameters that cannot cross to another process.

    Notes
    -----
    The constructor starts the process and sends the build request; :meth:`ready` waits
    for it, so that :func:`wmr_cosim.master.system.build_system` builds all such components
    of a system at once.
    """

    def __init__(self, type_path: str, parameters: Mapping[str, Any], name: str,
                 source: str = "<scenario>", allow_modules: Iterable[str | Path] = (),
                 shared: Mapping[str, Any] | None = None,
                 timeout_s: float | None = None) -> None:
        self.name = name
        self.source = source
        self.timeout_s = timeout_s
        self.isolation = "process"
        folders = [str(f) for f in allowed_folders(allow_modules)]
        resolve_class(type_path, name, source, folders)  # refuse before starting a child
        try:
            params = json.loads(json.dumps(dict(parameters)))
            shared_values = json.loads(json.dumps(dict(shared or {})))
        except (TypeError, ValueError) as exc:
            raise ScenarioError(source, f"components.{name}.parameters", "a component in a "
                                "process of its own takes numbers, strings, booleans, lists "
                                f"and tables as parameters ({exc})") from None
        self._child: ChildProcess | None = None
        self._cached: list | None = None
        self._in_flight = False  # a step was sent and its reply not read yet
        self._terminated = False
        self.events: list = []
        self.step_times: list[float] = []
        # One BLAS thread in the child too (wmr_cosim.hosting.blas says why).
        self._child = ChildProcess("wmr_cosim.hosting.python_host_child",
                                   f"the process of component {name!r}", ComponentProcessDied,
                                   env=blas.child_environment(os.environ), timeout=timeout_s)
        # Sent now, answered in ready(): components of a system are built in parallel.
        self._child.send(CALL, json.dumps({"m": "open", "a": [
            type_path, params, name, source, folders, shared_values]}).encode())
        self._opening = True
        self.inputs = self.outputs = ()

    def ready(self) -> ProcessComponent:
        """Wait until the component is built in its process (see :meth:`__init__`); the
        interface attributes are set from then on. Returns self.

        Raises
        ------
        ScenarioError
            When the component refused its parameters.
        """
        if not self._opening:
            return self
        self._opening = False
        timeout = self.timeout_s
        try:
            code, payload = self._child.recv("building the component", None if timeout is
                                             None else max(timeout, START_TIMEOUT_S))
            if code == ERR:
                self._raise(payload, "building the component")
            desc = json.loads(payload)["result"]
        except BaseException:
            self._child.kill()
            self._child.close()
            self._terminated = True
            raise
        self.inputs = tuple(desc["inputs"])
        self.outputs = tuple(desc["outputs"])
        self.sampled = desc["sampled"]
        self.kinds = desc["kinds"]
        self.feedthrough = {k: tuple(v) for k, v in desc["feedthrough"].items()}
        self.holds_inputs = desc["holds_inputs"]
        self.optional_inputs = tuple(desc["optional_inputs"])
        self.reread_after_set = desc["reread_after_set"]
        self._packed = desc["packed"]
        self._n_out = len(self.outputs)
        self.shared_facts = tuple(desc["shared_facts"])
        for fact, key in desc["shared_facts"].items():
            setattr(self, fact, _Fact(key))
        for method in desc["has"]:  # offered only where the component has them
            setattr(self, method, getattr(self, "_" + method))
        self.time = 0.0

    # -- transport -----------------------------------------------------------------------
    def _raise(self, payload: bytes, what: str):
        err = json.loads(payload)["error"]
        if "key" in err:
            raise ScenarioError(self.source, err["key"], err["message"])
        cls = getattr(builtins, str(err["type"]), None)
        if not (isinstance(cls, type) and issubclass(cls, Exception)) or \
                issubclass(cls, (ScenarioError, OSError)):
            cls = RuntimeError
            raise cls(f"{err['type']}: {err['detail']} (in {what}, in the component's "
                      "process)")
        raise cls(f"{err['detail']} (in {what}, in the component's process)")

    def _call(self, method: str, *args, what: str | None = None) -> Any:
        if self._in_flight:  # a run that failed elsewhere left a step's reply unread
            try:
                self.finish_step()
            except (ComponentError, ComponentProcessDied, RuntimeError, ValueError):
                pass
        self._cached = None
        what = what or method
        self._child.send(CALL, json.dumps({"m": method, "a": list(args)}).encode())
        code, payload = self._child.recv(what, self.timeout_s)
        if code == ERR:
            self._raise(payload, what)
        return json.loads(payload)["result"]

    def _died(self, t: float, exc: ComponentProcessDied):
        raise ComponentError(self.name, t, str(exc)) from None

    # -- the component interface -----------------------------------------------------------
    def initialize(self, t0: float, step: float) -> None:
        """Initialise the component in its process (s)."""
        self.time = t0
        try:
            self._call("initialize", t0, step)
        except ComponentProcessDied as exc:
            self._died(t0, exc)

    def set_inputs(self, values: Mapping[str, Any]) -> None:
        """Set inputs by name (one round trip)."""
        try:
            self._call("set_inputs", {k: _plain(v) for k, v in values.items()})
        except ComponentProcessDied as exc:
            self._died(self.time, exc)

    def input_setter(self, names: tuple[str, ...]):
        """A function taking values in the order of ``names``, sent without waiting for
        an answer (a failure is reported by the next call)."""
        self._call("bind_inputs", list(names))
        send = self._child.send

        def write(values) -> None:
            self._cached = None
            send(WRITE, json.dumps([_plain(v) for v in values]).encode())

        return write

    def start_step(self, t: float, h: float) -> None:
        """Send the step from ``t`` by ``h`` (s) and return at once; :meth:`finish_step`
        waits for it."""
        self._cached = None
        self._step = (t, h)
        self._child.send(STEP, _PACK_TH(t, h))
        self._in_flight = True

    def finish_step(self) -> None:
        """Wait for the step :meth:`start_step` sent; its outputs come with the reply."""
        t, h = self._step
        self._in_flight = False
        try:
            code, payload = self._child.recv("do_step", self.timeout_s)
        except ComponentProcessDied as exc:
            self._died(t, exc)
        if code == ERR:
            self._raise(payload, f"do_step at t = {t:.6g} s")
        if code != STEPPED:
            raise ComponentError(self.name, t, f"unexpected reply {code!r} to a step")
        self._cached = list(struct.unpack(f"<{self._n_out}d", payload)) if self._packed \
            else json.loads(payload)
        self.time = t + h

    def do_step(self, t: float, h: float) -> None:
        """One step from ``t`` by ``h`` (s), waiting for it."""
        self.start_step(t, h)
        self.finish_step()

    def get_output_values(self) -> list:
        """The outputs in the order of ``outputs`` (from the last step's reply when
        nothing was set since)."""
        if self._cached is not None:
            return self._cached
        self._child.send(CALL, json.dumps({"m": "get_outputs", "a": []}).encode())
        try:
            code, payload = self._child.recv("get_outputs", self.timeout_s)
        except ComponentProcessDied as exc:
            self._died(self.time, exc)
        if code == ERR:
            self._raise(payload, "get_outputs")
        vals = list(struct.unpack(f"<{self._n_out}d", payload)) if self._packed else \
            json.loads(payload)["result"]
        self._cached = vals
        return vals

    def get_outputs(self) -> dict[str, Any]:
        """The outputs by name."""
        return dict(zip(self.outputs, self.get_output_values()))

    def _get_state(self) -> int:
        return self._call("get_state")

    def _set_state(self, key: int) -> None:
        self._call("set_state", key)

    def _set_parameters(self, values: Mapping[str, Any]) -> None:
        self._call("set_parameters", {k: _plain(v) for k, v in values.items()})

    def _set_values(self, values: Mapping[str, Any]) -> None:
        self._call("set_values", {k: _plain(v) for k, v in values.items()})

    def terminate(self) -> None:
        """Fetch what the component recorded, terminate it and end its process. Safe to
        call twice and after the process died."""
        if self._terminated or self._child is None:
            return
        self._terminated = True
        if self._opening:  # never built: nothing to ask
            self._child.kill()
            self._child.close()
            return
        try:
            if self._child.alive():
                report = self._call("report")
                self.events = list(report["events"])
                self.step_times = list(report["step_times"])
                self._call("terminate")
        except (ComponentProcessDied, KeyboardInterrupt):
            pass
        finally:
            self._child.close()

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self._child.pid


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    return value
