"""FMI 3.0 in this process: FMPy loads the library, this backend makes the calls.

As :mod:`.fmi2`: FMPy's ``FMU3Slave`` / ``FMU3Model`` load the library and declare
argument types; the calls are made directly so that statuses are read here (a
``terminateSimulation`` from ``fmi3DoStep`` is a request to stop, not a failure) and the
hot path costs one ctypes call per exchange. Every FMI 3.0 value type is supported for
setting and getting, arrays included (``nValues`` counts the elements); ``Binary`` goes
through FMPy's helpers (it is for parameters only); ``Clock`` is not supported.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wmr_cosim.hosting.fmi import logs
from wmr_cosim.hosting.fmi.backend import (
    DISCARD,
    ERROR,
    WARNING,
    FmiError,
    IoGroup,
    StepOutcome,
    bind_io,
    load_library,
    unload_library,
)
from wmr_cosim.hosting.fmi.description import FmuInfo

__all__ = ["Fmi3Backend"]

_CTYPE = {
    "Float32": ctypes.c_float, "Float64": ctypes.c_double,
    "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16,
    "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
    "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64, "Enumeration": ctypes.c_int64,
    "Boolean": ctypes.c_bool, "String": ctypes.c_char_p,
}
_FUNC = {t: ("Int64" if t == "Enumeration" else t) for t in _CTYPE}


class Fmi3Backend:
    """One FMI 3.0 instance in this process; parameters as :class:`.fmi2.Fmi2Backend`."""

    fmi_version = 3

    def __init__(self, info: FmuInfo, interface: str, folder: Path, instance_name: str,
                 logging_on: bool = False) -> None:
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        self.info = info
        self.interface = interface
        self.log = logs.new_log()
        self.logging_on = bool(logging_on)
        cls = FMU3Slave if interface == "co-simulation" else FMU3Model
        self.instance = None
        self._fmu = None
        self._experiment = (0.0, None, None)
        try:
            self._fmu, self._library = load_library(
                cls, str(folder), info.model_identifier(interface), info.token, instance_name)
        except Exception as exc:  # FMPy raises bare Exceptions when loading fails
            raise FmiError("loading the shared library", ERROR, str(exc)) from None
        self.dll = self._fmu.dll

    def last_message(self) -> str:
        return self.log[-1] if self.log else ""

    def _check(self, name: str, status: int) -> None:
        if status > WARNING:
            raise FmiError(name, status, self.last_message())

    def _call(self, name: str, *args) -> int:
        if self.instance is None:
            raise FmiError(name, ERROR, "the instance does not exist")
        status = getattr(self.dll, name)(self.instance, *args)
        if status > WARNING:
            raise FmiError(name, status, self.last_message())
        return status

    def _log_message(self, env, status, category, message) -> None:
        self.log.append(logs.decode(message))

    # -- life cycle ------------------------------------------------------------------
    def instantiate(self) -> None:
        """``fmi3InstantiateCoSimulation`` / ``...ModelExchange``; raises FmiError (with
        the FMU's log) when it gives NULL."""
        name = ("fmi3InstantiateCoSimulation" if self.interface == "co-simulation"
                else "fmi3InstantiateModelExchange")
        try:
            self._fmu.instantiate(loggingOn=self.logging_on, logMessage=self._log_message)
        except Exception:
            raise FmiError(name, ERROR, self.last_message() or "returned NULL") from None
        self.instance = self._fmu.component

    def enter_configuration(self) -> None:
        self._call("fmi3EnterConfigurationMode")

    def exit_configuration(self) -> None:
        self._call("fmi3ExitConfigurationMode")

    def setup(self, start: float, stop: float | None, tolerance: float | None) -> None:
        """Remember the experiment: FMI 3 passes it to ``fmi3EnterInitializationMode``."""
        self._experiment = (float(start), stop, tolerance)

    def enter_initialization(self) -> None:
        start, stop, tol = self._experiment
        self._call("fmi3EnterInitializationMode", tol is not None,
                   0.0 if tol is None else float(tol), start, stop is not None,
                   0.0 if stop is None else float(stop))

    def exit_initialization(self) -> None:
        self._call("fmi3ExitInitializationMode")

    def terminate(self) -> None:
        self._call("fmi3Terminate")

    def free(self) -> None:
        """``fmi3FreeInstance`` and unload; never calls into an instance that does not
        exist. Safe to call twice."""
        if self.instance is not None:
            comp, self.instance = self.instance, None
            try:
                self.dll.fmi3FreeInstance(comp)
            finally:
                self._fmu.component = None
        if self._fmu is not None:
            self._fmu = None
            unload_library(self._library)

    # -- values ----------------------------------------------------------------------
    def raw(self, direction: str, fmi_type: str):
        if fmi_type not in _CTYPE:
            raise FmiError(f"fmi3{direction.title()}{fmi_type}", ERROR,
                           f"values of type {fmi_type} are not exchanged by this master")
        name = f"fmi3{'Set' if direction == 'set' else 'Get'}{_FUNC[fmi_type]}"
        return getattr(self.dll, name), _CTYPE[fmi_type], True, name

    def set(self, fmi_type: str, vrs: Sequence[int], values: Sequence[Any]) -> None:
        """Set variables of one type; ``values`` are every element, flattened."""
        if fmi_type == "Binary":
            try:
                self._fmu.setBinary(list(vrs), [bytes(v) for v in values])
            except Exception:
                raise FmiError("fmi3SetBinary", ERROR, self.last_message()) from None
            return
        fn, ctype, _, name = self.raw("set", fmi_type)
        n = len(values)
        if ctype is ctypes.c_char_p:
            values = [str(v).encode("utf-8") for v in values]
        status = fn(self.instance, (ctypes.c_uint32 * len(vrs))(*vrs), len(vrs),
                    (ctype * n)(*values), n)
        self._check(name, status)

    def get(self, fmi_type: str, vrs: Sequence[int], n_values: int | None = None) -> list:
        """Get variables of one type: ``n_values`` elements in all (default one each)."""
        if fmi_type == "Binary":
            try:
                return list(self._fmu.getBinary(list(vrs), n_values))
            except Exception:
                raise FmiError("fmi3GetBinary", ERROR, self.last_message()) from None
        fn, ctype, _, name = self.raw("get", fmi_type)
        n = len(vrs) if n_values is None else int(n_values)
        out = (ctype * n)()
        self._check(name, fn(self.instance, (ctypes.c_uint32 * len(vrs))(*vrs), len(vrs), out, n))
        vals = out[:]
        if ctype is ctypes.c_char_p:
            return [b.decode("utf-8", "replace") if b is not None else "" for b in vals]
        return vals

    def io(self, inputs: Sequence[IoGroup], outputs: Sequence[IoGroup]):
        """Bound set/get over preallocated arrays; see :func:`.backend.bind_io`."""
        return bind_io(inputs, outputs, self.raw, self.instance, self._check)

    # -- co-simulation -----------------------------------------------------------------
    def do_step(self, t: float, h: float, rollback: bool = False) -> StepOutcome:
        """``fmi3DoStep``; ``rollback``: the master may restore an earlier state."""
        event = ctypes.c_bool(False)
        terminate = ctypes.c_bool(False)
        early = ctypes.c_bool(False)
        last = ctypes.c_double(t + h)
        status = self.dll.fmi3DoStep(self.instance, t, h, not rollback, ctypes.byref(event),
                                      ctypes.byref(terminate), ctypes.byref(early),
                                      ctypes.byref(last))
        if status > DISCARD:
            raise FmiError("fmi3DoStep", status, self.last_message())
        reached = last.value if early.value else t + h
        if terminate.value:
            return StepOutcome("terminate", reached)
        if status == DISCARD:
            return StepOutcome("discard", last.value)
        if early.value:
            return StepOutcome("early", last.value)
        return StepOutcome("ok", t + h)

    def step_function(self):
        """``step(t, h)`` for the hot path: True when the step simply reached ``t + h``;
        otherwise the caller asks :meth:`do_step` what happened (the step is not
        redone: :meth:`last_outcome` reports it)."""
        raw, comp = self.dll.fmi3DoStep, self.instance
        event, terminate, early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
        last = ctypes.c_double()
        refs = (ctypes.byref(event), ctypes.byref(terminate), ctypes.byref(early),
                ctypes.byref(last))

        def step(t: float, h: float) -> bool:
            status = raw(comp, t, h, True, *refs)
            if status <= WARNING and not (terminate.value or early.value):
                return True
            if status > DISCARD:
                raise FmiError("fmi3DoStep", status, self.last_message())
            reached = last.value if early.value else t + h
            self._pending = StepOutcome(
                "terminate" if terminate.value else ("discard" if status == DISCARD
                                                      else "early"),
                reached if terminate.value else last.value)
            return False

        return step

    def last_outcome(self) -> StepOutcome:
        """What the last hot-path step that returned False came to."""
        return self._pending

    # -- FMU states --------------------------------------------------------------------
    def get_state(self, into: Any = None) -> Any:
        """``fmi3GetFMUState``; ``into``, a state from an earlier call, is reused."""
        state = into if into is not None else ctypes.c_void_p()
        self._call("fmi3GetFMUState", ctypes.byref(state))
        return state

    def set_state(self, state: Any) -> None:
        self._call("fmi3SetFMUState", state)

    def free_state(self, state: Any) -> None:
        self._call("fmi3FreeFMUState", ctypes.byref(state))

    def serialize_state(self, state: Any) -> bytes:
        try:
            return bytes(self._fmu.serializeFMUState(state))
        except Exception as exc:
            raise FmiError("fmi3SerializeFMUState", ERROR,
                           self.last_message() or str(exc)) from None

    def deserialize_state(self, data: bytes) -> Any:
        try:
            return self._fmu.deserializeFMUState(bytes(data))
        except Exception as exc:
            raise FmiError("fmi3DeserializeFMUState", ERROR, self.last_message() or str(exc)) \
                from None

    # -- model exchange ----------------------------------------------------------------
    def set_time(self, t: float) -> None:
        self._call("fmi3SetTime", t)

    def set_continuous_states(self, x, n: int) -> None:
        """``x``: a ctypes pointer to (or array of) ``n`` doubles."""
        self._call("fmi3SetContinuousStates", x, n)

    def get_continuous_states(self, x, n: int) -> None:
        self._call("fmi3GetContinuousStates", x, n)

    def get_derivatives(self, dx, n: int) -> None:
        self._call("fmi3GetContinuousStateDerivatives", dx, n)

    def get_event_indicators(self, z, n: int) -> None:
        self._call("fmi3GetEventIndicators", z, n)

    def get_nominals(self, x, n: int) -> None:
        self._call("fmi3GetNominalsOfContinuousStates", x, n)

    def enter_event_mode(self) -> None:
        self._call("fmi3EnterEventMode")

    def enter_continuous_time_mode(self) -> None:
        self._call("fmi3EnterContinuousTimeMode")

    def update_discrete_states(self) -> tuple[bool, bool, bool, bool, bool, float]:
        """``fmi3UpdateDiscreteStates``: (more needed, terminate, nominals changed,
        values changed, next event time defined, next event time)."""
        flags = [ctypes.c_bool(False) for _ in range(5)]
        nxt = ctypes.c_double(0.0)
        self._call("fmi3UpdateDiscreteStates", *(ctypes.byref(f) for f in flags),
                   ctypes.byref(nxt))
        return (*(bool(f.value) for f in flags), float(nxt.value))

    def completed_integrator_step(self) -> tuple[bool, bool]:
        """``fmi3CompletedIntegratorStep``: (enter event mode, terminate)."""
        enter, term = ctypes.c_bool(False), ctypes.c_bool(False)
        self._call("fmi3CompletedIntegratorStep", True, ctypes.byref(enter),
                   ctypes.byref(term))
        return bool(enter.value), bool(term.value)

    def number_of_states(self) -> tuple[int, int]:
        """(continuous states, event indicators), asked of the instance."""
        nx, nz = ctypes.c_size_t(0), ctypes.c_size_t(0)
        self._call("fmi3GetNumberOfContinuousStates", ctypes.byref(nx))
        self._call("fmi3GetNumberOfEventIndicators", ctypes.byref(nz))
        return int(nx.value), int(nz.value)

