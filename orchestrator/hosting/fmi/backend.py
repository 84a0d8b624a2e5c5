"""The interface every way of running an FMU offers, and what they share.

A *backend* runs one FMU instance: in this process through FMPy's loader
(:class:`.fmi2.Fmi2Backend`, :class:`.fmi3.Fmi3Backend`) or in a child process (the
isolation host). The component adapter talks to it only through these methods::

    instantiate()                                  create the instance (native code runs)
    enter_configuration() / exit_configuration()   FMI 3 structural parameters
    setup(start, stop, tolerance)                  the experiment (FMI 2 setupExperiment;
                                                   FMI 3 passes it on entering init mode)
    enter_initialization() / exit_initialization()
    set(fmi_type, vrs, values) / get(fmi_type, vrs, n_values) -> list
    io(inputs, outputs) -> (write, read)           bound calls for the master's hot path
    do_step(t, h) -> StepOutcome                   co-simulation
    get_state() / set_state(s) / free_state(s)
    serialize_state(s) -> bytes / deserialize_state(b)
    terminate() / free()
    log                                            the newest messages of the instance

Values are plain Python values in FMI order: arrays are flattened row-major, so an
array of 3 contributes 3 values for its one value reference. A failed call raises
:class:`FmiError` with the FMI function, its status and the FMU's last message.
"""

from __future__ import annotations

import contextlib
import copy
import ctypes
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from wmr_cosim.hosting.fmi.declare import fast_loader

__all__ = ["Backend", "FmiError", "IoGroup", "StepOutcome", "STATUS_NAMES", "bind_io",
           "keep_cwd"]

#: FMI status codes (the same numbers in FMI 2.0 and 3.0).
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
STATUS_NAMES = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class FmiError(RuntimeError):
    """An FMI call returned Error, Fatal or an unexpected Discard.

    Attributes
    ----------
    function : str
        The FMI function (``fmi2DoStep`` ...).
    status : int
    detail : str
        The FMU's last log message, or what the caller knows.
    """

    def __init__(self, function: str, status: int, detail: str = "") -> None:
        self.function = function
        self.status = status
        self.detail = detail
        name = STATUS_NAMES.get(status, f"illegal status {status}")
        msg = f"{function} returned {name}"
        if detail:
            msg += f"; the FMU said: {detail}"
        super().__init__(msg)


@dataclass(frozen=True)
class StepOutcome:
    """What a co-simulation step came to.

    Attributes
    ----------
    status : str
        ``"ok"`` (reached ``t + h``), ``"terminate"`` (the FMU asks to end the
        simulation: FMI 2 ``fmi2Discard`` with ``fmi2Terminated``, FMI 3
        ``terminateSimulation``), ``"discard"`` (the step was refused and may be redone
        smaller) or ``"early"`` (FMI 3 early return).
    time : float
        The time the FMU reached (s).
    """

    status: str
    time: float


@dataclass(frozen=True)
class IoGroup:
    """Values of one FMI type exchanged in one call: ``vrs`` and the total number of
    values (more than ``len(vrs)`` for arrays)."""

    fmi_type: str
    vrs: tuple[int, ...]
    n_values: int


class Backend(Protocol):
    """See the module docstring."""

    fmi_version: int
    interface: str
    log: Any

    def instantiate(self) -> None: ...
    def enter_configuration(self) -> None: ...
    def exit_configuration(self) -> None: ...
    def setup(self, start: float, stop: float | None, tolerance: float | None) -> None: ...
    def enter_initialization(self) -> None: ...
    def exit_initialization(self) -> None: ...
    def set(self, fmi_type: str, vrs: Sequence[int], values: Sequence[Any]) -> None: ...
    def get(self, fmi_type: str, vrs: Sequence[int], n_values: int) -> list[Any]: ...
    def io(self, inputs: Sequence[IoGroup], outputs: Sequence[IoGroup]
           ) -> tuple[Callable[[Sequence[Any]], None], Callable[[], list[Any]]]: ...
    def do_step(self, t: float, h: float) -> StepOutcome: ...
    def get_state(self) -> Any: ...
    def set_state(self, state: Any) -> None: ...
    def free_state(self, state: Any) -> None: ...
    def serialize_state(self, state: Any) -> bytes: ...
    def deserialize_state(self, data: bytes) -> Any: ...
    def terminate(self) -> None: ...
    def free(self) -> None: ...


@contextlib.contextmanager
def keep_cwd() -> Iterator[None]:
    """Restore the working directory afterwards: FMPy changes into an FMU's binaries
    folder to load it and stays there when loading fails, and that folder may later be
    deleted, which would leave the process nowhere."""
    try:
        cwd = os.getcwd()
    except OSError:
        cwd = None
    try:
        yield
    finally:
        if cwd is not None:
            with contextlib.suppress(OSError):
                if os.getcwd() != cwd:
                    os.chdir(cwd)


_LOADERS: dict[tuple[str, str, str], list] = {}
_LOADERS_LOCK = threading.Lock()


def load_library(cls: type, folder: str, identifier: str, token: str,
                 instance_name: str) -> tuple[Any, tuple[str, str, str]]:
    """FMPy's loader object (``cls``: ``FMU2Slave``, ``FMU3Model``, ...) for one instance.

    The first instance of an extracted FMU loads its shared library and declares the
    API's argument types (FMPy's declaration, read once per class:
    :func:`.declare.fast_loader`); later instances of the same extraction get a copy of that
    loader (the same library handle and declared functions, their own instance name and
    component), which makes the hundredth instance as cheap to create as a call to
    ``instantiate``. Pass the returned key to :func:`unload_library` when the instance is
    freed: the library is unloaded with its last instance.

    Raises
    ------
    Exception
        Whatever FMPy raises when the library cannot be loaded.
    """
    key = (cls.__name__, os.path.realpath(folder), identifier)
    with _LOADERS_LOCK:
        entry = _LOADERS.get(key)
        if entry is None:
            with keep_cwd():
                template = fast_loader(cls)(guid=token, unzipDirectory=str(folder),
                                            modelIdentifier=identifier,
                                            instanceName=instance_name)
            entry = _LOADERS[key] = [template, 0]
        entry[1] += 1
        loader = copy.copy(entry[0])
    loader.instanceName = instance_name
    loader.component = None
    loader.callbacks = None
    return loader, key


def unload_library(key: tuple[str, str, str]) -> None:
    """One instance fewer of the library loaded by :func:`load_library`; the last one
    unloads it (an unloadable library is left to the operating system)."""
    with _LOADERS_LOCK:
        entry = _LOADERS.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] > 0:
            return
        del _LOADERS[key]
    with contextlib.suppress(Exception):
        entry[0].freeLibrary()


def bind_io(inputs: Sequence[IoGroup], outputs: Sequence[IoGroup],
            raw: Callable[[str, str], tuple[Callable, Any, bool, str]], component: Any,
            check: Callable[[str, int], None]
            ) -> tuple[Callable[[Sequence[Any]], None], Callable[[], list[Any]]]:
    """Bound set and get calls over preallocated ctypes arrays (the master's hot path).

    Parameters
    ----------
    inputs, outputs : sequence of IoGroup
        The values :func:`write` takes and :func:`read` returns, in this order.
    raw : callable
        ``raw("set" | "get", fmi_type) -> (c_function, c_type, takes_n_values, name)``:
        the library's function, the ctypes element type, whether it takes ``nValues``
        (FMI 3) after the values, and the FMI function's name (for messages).
    component : ctypes value
        The instance handle passed first.
    check : callable
        ``check(function_name, status)`` raises :class:`FmiError` for a bad status.

    Returns
    -------
    write : callable
        ``write(values)`` sets every input value (in ``inputs`` order) in one call per
        group.
    read : callable
        ``read()`` returns every output value (in ``outputs`` order) as Python values.
    """
    def prepare(groups, direction):
        calls = []
        for g in groups:
            fn, ctype, with_n, fname = raw(direction, g.fmi_type)
            vr_arr = (ctypes.c_uint32 * len(g.vrs))(*g.vrs)
            val_arr = (ctype * g.n_values)()
            calls.append((fn, vr_arr, len(g.vrs), val_arr, g.n_values, with_n, fname,
                          ctype, g.fmi_type))
        return calls

    set_calls = prepare(inputs, "set")
    get_calls = prepare(outputs, "get")
    comp = component

    if len(set_calls) == 1 and set_calls[0][7] is ctypes.c_double:
        fn, vr_arr, nvr, val_arr, n, with_n, name, _, _ = set_calls[0]

        if with_n:
            def write(values):
                val_arr[:] = values
                status = fn(comp, vr_arr, nvr, val_arr, n)
                if status > WARNING:
                    check(name, status)
        else:
            def write(values):
                val_arr[:] = values
                status = fn(comp, vr_arr, nvr, val_arr)
                if status > WARNING:
                    check(name, status)
    else:
        def write(values):
            k = 0
            for fn, vr_arr, nvr, val_arr, n, with_n, name, ctype, _ in set_calls:
                chunk = values[k:k + n]
                k += n
                if ctype is ctypes.c_char_p:
                    chunk = [str(v).encode("utf-8") for v in chunk]
                val_arr[:] = chunk
                status = fn(comp, vr_arr, nvr, val_arr, n) if with_n else \
                    fn(comp, vr_arr, nvr, val_arr)
                if status > WARNING:
                    check(name, status)

    if len(get_calls) == 1 and get_calls[0][7] is ctypes.c_double:
        fn, vr_arr, nvr, val_arr, n, with_n, name, _, _ = get_calls[0]

        if with_n:
            def read():
                status = fn(comp, vr_arr, nvr, val_arr, n)
                if status > WARNING:
                    check(name, status)
                return val_arr[:]
        else:
            def read():
                status = fn(comp, vr_arr, nvr, val_arr)
                if status > WARNING:
                    check(name, status)
                return val_arr[:]
    else:
        def read():
            out: list[Any] = []
            for fn, vr_arr, nvr, val_arr, n, with_n, name, ctype, ftype in get_calls:
                status = fn(comp, vr_arr, nvr, val_arr, n) if with_n else \
                    fn(comp, vr_arr, nvr, val_arr)
                if status > WARNING:
                    check(name, status)
                vals = val_arr[:]
                if ctype is ctypes.c_char_p:
                    vals = [b.decode("utf-8", "replace") if b is not None else "" for b in vals]
                elif ftype == "Boolean":
                    vals = [bool(b) for b in vals]
                out.extend(vals)
            return out

    if not set_calls:
        def write(values):
            return None
    if not get_calls:
        def read():
            return []
    return write, read
