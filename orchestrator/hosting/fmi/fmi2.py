"""FMI 2.0 in this process: FMPy loads the library, this backend makes the calls.

FMPy's loader (``fmpy.fmi2.FMU2Slave`` / ``FMU2Model``) finds and loads the shared
library and declares every function's argument types; this backend calls the library's
functions directly and reads their status itself, because FMPy's wrappers raise on
``fmi2Discard``, which for ``fmi2DoStep`` is an answer (a refused step, or a request to
stop) rather than a failure, and because a Python wrapper per call costs as much as a
small FMU's step. The FMPy internals this relies on (``dll``, ``component``, declared
``argtypes``, ``addLoggerProxy``) are pinned by a contract test.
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

__all__ = ["Fmi2Backend"]

_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Enumeration": ctypes.c_int,
          "Boolean": ctypes.c_int, "String": ctypes.c_char_p}
_FUNC = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
         "Boolean": "Boolean", "String": "String"}
# fmi2StatusKind
_LAST_SUCCESSFUL_TIME, _TERMINATED = 2, 3


class Fmi2Backend:
    """One FMI 2.0 instance in this process.

    Parameters
    ----------
    info : FmuInfo
    interface : str
        ``"co-simulation"`` or ``"model-exchange"``.
    folder : Path
        The extracted FMU.
    instance_name : str
    logging_on : bool
        FMI debug logging (every call traced through the logger; slow).

    Notes
    -----
    Constructing the first backend of an extracted FMU loads its shared library, which
    runs its constructors: native code of the FMU runs from here on. Later instances
    share the loaded library (:func:`.backend.load_library`).
    """

    fmi_version = 2

    def __init__(self, info: FmuInfo, interface: str, folder: Path, instance_name: str,
                 logging_on: bool = False) -> None:
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        self.info = info
        self.interface = interface
        self.log = logs.new_log()
        self.logging_on = bool(logging_on)
        cls = FMU2Slave if interface == "co-simulation" else FMU2Model
        self.instance = None
        self._env = None
        self._fmu = None
        try:
            self._fmu, self._library = load_library(
                cls, str(folder), info.model_identifier(interface), info.token, instance_name)
        except Exception as exc:  # FMPy raises bare Exceptions when loading fails
            raise FmiError("loading the shared library", ERROR, str(exc)) from None
        self.dll = self._fmu.dll
        self._state_type = ctypes.c_void_p

    # -- helpers ---------------------------------------------------------------------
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

    # -- life cycle ------------------------------------------------------------------
    def instantiate(self) -> None:
        """``fmi2Instantiate``; raises FmiError (with the FMU's log) when it gives NULL."""
        cb, self._env = logs.fmi2_callbacks(self.log)
        self._callbacks = cb  # alive as long as the instance
        try:
            self._fmu.instantiate(callbacks=cb, loggingOn=self.logging_on)
        except Exception:
            raise FmiError("fmi2Instantiate", ERROR,
                           self.last_message() or "returned NULL") from None
        self.instance = self._fmu.component

    def enter_configuration(self) -> None:
        raise FmiError("configuration mode", ERROR, "FMI 2.0 has no configuration mode")

    exit_configuration = enter_configuration

    def setup(self, start: float, stop: float | None, tolerance: float | None) -> None:
        """``fmi2SetupExperiment``."""
        self._call("fmi2SetupExperiment", tolerance is not None,
                   0.0 if tolerance is None else float(tolerance), float(start),
                   stop is not None, 0.0 if stop is None else float(stop))

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode")

    def exit_initialization(self) -> None:
        self._call("fmi2ExitInitializationMode")

    def terminate(self) -> None:
        self._call("fmi2Terminate")

    def free(self) -> None:
        """``fmi2FreeInstance`` and unload; never calls into an instance that does not
        exist. Safe to call twice."""
        if self.instance is not None:
            comp, self.instance = self.instance, None
            try:
                self.dll.fmi2FreeInstance(comp)
            finally:
                self._fmu.component = None
        if self._env is not None:
            logs.unregister(self._env)
            self._env = None
        if self._fmu is not None:
            self._fmu = None
            unload_library(self._library)

    # -- values ----------------------------------------------------------------------
    def raw(self, direction: str, fmi_type: str):
        name = f"fmi2{'Set' if direction == 'set' else 'Get'}{_FUNC[fmi_type]}"
        return getattr(self.dll, name), _CTYPE[fmi_type], False, name

    def set(self, fmi_type: str, vrs: Sequence[int], values: Sequence[Any]) -> None:
        """Set variables of one type (``Real``, ``Integer``, ``Enumeration``, ``Boolean``,
        ``String``)."""
        fn, ctype, _, name = self.raw("set", fmi_type)
        n = len(vrs)
        if ctype is ctypes.c_char_p:
            values = [str(v).encode("utf-8") for v in values]
        elif fmi_type == "Boolean":
            values = [1 if v else 0 for v in values]
        status = fn(self.instance, (ctypes.c_uint32 * n)(*vrs), n, (ctype * n)(*values))
        self._check(name, status)

    def get(self, fmi_type: str, vrs: Sequence[int], n_values: int | None = None) -> list:
        """Get variables of one type, as Python values."""
        fn, ctype, _, name = self.raw("get", fmi_type)
        n = len(vrs)
        out = (ctype * n)()
        self._check(name, fn(self.instance, (ctypes.c_uint32 * n)(*vrs), n, out))
        vals = out[:]
        if ctype is ctypes.c_char_p:
            return [b.decode("utf-8", "replace") if b is not None else "" for b in vals]
        if fmi_type == "Boolean":
            return [bool(v) for v in vals]
        return vals

    def io(self, inputs: Sequence[IoGroup], outputs: Sequence[IoGroup]):
        """Bound set/get over preallocated arrays; see :func:`.backend.bind_io`."""
        return bind_io(inputs, outputs, self.raw, self.instance, self._check)

    # -- co-simulation -----------------------------------------------------------------
    def do_step(self, t: float, h: float, rollback: bool = False) -> StepOutcome:
        """``fmi2DoStep``; ``rollback``: the master may restore an earlier state."""
        status = self.dll.fmi2DoStep(self.instance, t, h, 0 if rollback else 1)
        if status <= WARNING:
            return StepOutcome("ok", t + h)
        return self.outcome(status, t)

    def outcome(self, status: int, t: float) -> StepOutcome:
        """What a step that did not return OK came to: a Discard is a refused step or,
        with ``fmi2Terminated``, a request to stop; anything else raises."""
        if status != DISCARD:
            raise FmiError("fmi2DoStep", status, self.last_message())
        terminated = ctypes.c_int(0)
        last = ctypes.c_double(t)
        if self.dll.fmi2GetBooleanStatus(self.instance, _TERMINATED,
                                          ctypes.byref(terminated)) > WARNING:
            terminated.value = 0
        if self.dll.fmi2GetRealStatus(self.instance, _LAST_SUCCESSFUL_TIME,
                                       ctypes.byref(last)) > WARNING:
            last.value = t
        return StepOutcome("terminate" if terminated.value else "discard", last.value)

    def step_function(self):
        """``step(t, h)`` bound to the library call for the hot path: True when the step
        reached ``t + h``; otherwise :meth:`last_outcome` says what happened."""
        raw, comp = self.dll.fmi2DoStep, self.instance

        def step(t: float, h: float) -> bool:
            status = raw(comp, t, h, 1)
            if status <= WARNING:
                return True
            self._pending = self.outcome(status, t)
            return False

        return step

    def last_outcome(self) -> StepOutcome:
        """What the last hot-path step that returned False came to."""
        return self._pending

    # -- FMU states --------------------------------------------------------------------
    def get_state(self, into: Any = None) -> Any:
        """``fmi2GetFMUstate``; ``into``, a state from an earlier call, is reused."""
        state = into if into is not None else ctypes.c_void_p()
        self._call("fmi2GetFMUstate", ctypes.byref(state))
        return state

    def set_state(self, state: Any) -> None:
        self._call("fmi2SetFMUstate", state)

    def free_state(self, state: Any) -> None:
        self._call("fmi2FreeFMUstate", ctypes.byref(state))

    def serialize_state(self, state: Any) -> bytes:
        try:
            return bytes(self._fmu.serializeFMUstate(state))
        except Exception as exc:
            raise FmiError("fmi2SerializeFMUstate", ERROR,
                           self.last_message() or str(exc)) from None

    def deserialize_state(self, data: bytes) -> Any:
        try:
            return self._fmu.deSerializeFMUstate(bytes(data))
        except Exception as exc:
            raise FmiError("fmi2DeSerializeFMUstate", ERROR, self.last_message() or str(exc)) \
                from None

    # -- model exchange ----------------------------------------------------------------
    def set_time(self, t: float) -> None:
        self._call("fmi2SetTime", t)

    def set_continuous_states(self, x, n: int) -> None:
        """``x``: a ctypes pointer to (or array of) ``n`` doubles."""
        self._call("fmi2SetContinuousStates", x, n)

    def get_continuous_states(self, x, n: int) -> None:
        self._call("fmi2GetContinuousStates", x, n)

    def get_derivatives(self, dx, n: int) -> None:
        self._call("fmi2GetDerivatives", dx, n)

    def get_event_indicators(self, z, n: int) -> None:
        self._call("fmi2GetEventIndicators", z, n)

    def get_nominals(self, x, n: int) -> None:
        self._call("fmi2GetNominalsOfContinuousStates", x, n)

    def enter_event_mode(self) -> None:
        self._call("fmi2EnterEventMode")

    def enter_continuous_time_mode(self) -> None:
        self._call("fmi2EnterContinuousTimeMode")

    def update_discrete_states(self) -> tuple[bool, bool, bool, bool, bool, float]:
        """``fmi2NewDiscreteStates``: (more needed, terminate, nominals changed, values
        changed, next event time defined, next event time)."""
        from fmpy.fmi2 import fmi2EventInfo

        info = fmi2EventInfo()
        self._call("fmi2NewDiscreteStates", ctypes.byref(info))
        return (bool(info.newDiscreteStatesNeeded), bool(info.terminateSimulation),
                bool(info.nominalsOfContinuousStatesChanged),
                bool(info.valuesOfContinuousStatesChanged), bool(info.nextEventTimeDefined),
                float(info.nextEventTime))

    def completed_integrator_step(self) -> tuple[bool, bool]:
        """``fmi2CompletedIntegratorStep``: (enter event mode, terminate)."""
        enter, term = ctypes.c_int(0), ctypes.c_int(0)
        self._call("fmi2CompletedIntegratorStep", 1, ctypes.byref(enter), ctypes.byref(term))
        return bool(enter.value), bool(term.value)

    def number_of_states(self) -> tuple[int, int]:
        """(continuous states, event indicators), as the model description says."""
        md = self.info.md
        return int(md.numberOfContinuousStates or len(md.derivatives)), \
            int(md.numberOfEventIndicators or 0)

