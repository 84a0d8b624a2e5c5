"""Adapters that give FMUs and Python objects the component interface.

- :class:`FMUComponent`: any FMI 2.0 or FMI 3.0 co-simulation FMU through FMPy.
- :func:`load_python_component`: a ``module:Class`` from a scenario, built with its
  parameters as keyword arguments.

Both expose the attributes of :class:`orchestrator.component.Component`.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import itertools
import math
import shutil
import tempfile
import weakref
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import ComponentError, ScenarioError

__all__ = ["FMUComponent", "load_python_component", "read_fmu_description"]

#: FMU log messages kept per instance (the newest).
LOG_KEEP = 200

BUILTIN_FMUS = ("wmr", "wmr3", "unicycle")


def resolve_fmu(target: str, base_dir: Path) -> Path:
    """Path of the FMU a scenario names.

    Parameters
    ----------
    target : str
        A built-in name (``wmr``, ``wmr3``, ``unicycle``: built on demand into
        ``build/fmus``) or a path to an ``.fmu`` file.
    base_dir : Path
        Folder a relative path is looked up in first (the scenario's), then the
        working directory.

    Returns
    -------
    Path
        The file (which may not exist: the caller reports that).
    """
    if target.lower() in BUILTIN_FMUS and not target.lower().endswith(".fmu"):
        from fmus.build import ensure_fmu

        return Path(ensure_fmu(target.lower()))
    path = Path(target).expanduser()
    if not path.is_absolute():
        candidates = [base_dir / path, Path.cwd() / path]
        path = next((c for c in candidates if c.exists()), candidates[0])
    return path


def read_fmu_description(path: Path):
    """Read an FMU's model description with FMPy; raise ValueError when it is no FMU."""
    import zipfile

    from fmpy import read_model_description

    if not path.is_file():
        raise ValueError(f"no such FMU file {str(path)!r}")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{str(path)!r} is not an FMU (not a zip archive)")
    with zipfile.ZipFile(path) as z:
        if "modelDescription.xml" not in z.namelist():
            raise ValueError(f"{str(path)!r} is not an FMU (no modelDescription.xml inside)")
    try:
        return read_model_description(str(path), validate=False)
    except Exception as exc:  # FMPy raises bare Exceptions for broken descriptions
        raise ValueError(f"{str(path)!r}: cannot read modelDescription.xml ({exc})") from None


class FMUComponent:
    """An FMI 2.0/3.0 co-simulation FMU as a co-simulation component.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.
    name : str
        Instance name (the component's name in the scenario).
    parameters : mapping of str to float, int, bool or str
        Start values applied after instantiation, before initialisation mode is entered
        (where FMI 2.0 and 3.0 allow setting every non-constant parameter, whatever its
        ``initial`` attribute), by our variable names.
    mapping : mapping of str to str
        Our variable name -> the FMU's variable name, for FMUs that use other names.
    source : str
        The scenario file, for error messages.

    Notes
    -----
    Inputs and outputs of type Real (FMI 2) or Float64 (FMI 3) are connected and
    recorded; variables of other types can be set as parameters only.

    Raises
    ------
    ScenarioError
        When the file is not a usable co-simulation FMU or a parameter name is unknown.
    """

    sampled = False
    #: Instantiate with FMI debug logging on. Off by default: an FMU that traces every
    #: call through the logger callback costs a Python callback per FMI call (more than
    #: the FMU's own step for small models); errors are logged either way by FMUs that
    #: follow the standard's advice, and kept in :attr:`log`.
    debug_logging = False

    def __init__(self, path: Path, name: str, parameters: Mapping[str, Any] | None = None,
                 mapping: Mapping[str, str] | None = None, source: str = "<scenario>",
                 retries: int = 0) -> None:

        key = f"components.{name}.fmu"
        try:
            md = read_fmu_description(path)
        except ValueError as exc:
            raise ScenarioError(source, key, str(exc)) from None
        if md.coSimulation is None:
            raise ScenarioError(source, key, f"{path.name} has no co-simulation interface "
                                "(model exchange only); expected an FMI co-simulation FMU")
        self._check_binary(path, md, source, key)
        self.retries = int(retries)
        if self.retries and not getattr(md.coSimulation, "canGetAndSetFMUstate", False):
            raise ScenarioError(source, f"components.{name}.retries", f"{path.name} cannot "
                                "get and set its FMU state, which retrying a step needs; "
                                "expected retries = 0")
        self.events: list[dict[str, Any]] = []
        self._saved = None
        self.path = path
        self.name = name
        self.source = source
        self.description = md
        self.fmi_version = md.fmiVersion
        self.map = dict(mapping or {})
        self.reverse_map = {v: k for k, v in self.map.items()}
        self.variables = {v.name: v for v in md.modelVariables}
        for ours, theirs in self.map.items():
            if theirs not in self.variables:
                raise ScenarioError(source, f"components.{name}.map.{ours}",
                                    f"the FMU {path.name} has no variable {theirs!r}")
        self._unzipdir: str | None = None
        self._fmu = None
        self.inputs = tuple(self._ours(v.name) for v in md.modelVariables
                            if v.causality == "input" and v.type in ("Real", "Float64"))
        self.outputs = tuple(self._ours(v.name) for v in md.modelVariables
                             if v.causality == "output" and v.type in ("Real", "Float64"))
        self.parameter_names = tuple(self._ours(v.name) for v in md.modelVariables
                                     if v.causality in ("parameter", "input")
                                     and v.variability != "constant")
        self.parameters = dict(parameters or {})
        for pname, value in self.parameters.items():
            pkey = f"components.{name}.parameters.{pname}"
            var = self.variables.get(self.map.get(pname, pname))
            if var is None or var.causality not in ("parameter", "input", "calculatedParameter"):
                raise ScenarioError(source, pkey, f"the FMU {path.name} has no parameter "
                                    f"{pname!r}; expected one of {sorted(self.parameter_names)}")
            if var.variability == "constant" or var.causality == "calculatedParameter":
                raise ScenarioError(source, pkey, f"{pname!r} is {var.causality}/"
                                    f"{var.variability} in {path.name} and cannot be set")
            problem = _value_problem(var.type, value)
            if problem:
                raise ScenarioError(source, pkey, f"{pname!r} is a {var.type} variable of "
                                    f"{path.name}; {problem}, got {value!r}")
        # The newest messages only: an FMU logging every call would fill memory on a
        # long run, and an error's explanation is among the last ones.
        self.log: deque[str] = deque(maxlen=LOG_KEEP)
        self._in_vrs: list[int] = []
        self._out_vrs: list[int] = []
        self.time = 0.0

    @staticmethod
    def _check_binary(path: Path, md, source: str, key: str) -> None:
        import zipfile

        from fmus.validate import binary_path

        lib = binary_path(md.fmiVersion, md.coSimulation.modelIdentifier)
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
        if lib not in names:
            found = sorted({n.split("/")[1] for n in names
                            if n.startswith("binaries/") and n.count("/") >= 2})
            raise ScenarioError(source, key, f"{path.name} has no binary for this platform "
                                f"(expected {lib}; it has binaries for "
                                f"{found or 'no platform'})")

    def _ours(self, fmu_name: str) -> str:
        return self.reverse_map.get(fmu_name, fmu_name)

    def _vr(self, ours: str) -> int:
        return self.variables[self.map.get(ours, ours)].valueReference

    # -- lifecycle -------------------------------------------------------------------
    def initialize(self, t0: float, step: float) -> None:
        """Extract, instantiate, apply parameters and initialise the FMU at ``t0`` (s)."""
        from fmpy import extract

        md = self.description
        cs = md.coSimulation
        binary = Path(self.path)
        self._unzipdir = tempfile.mkdtemp(prefix=f"wmr-cosim-{self.name}-")
        # A component dropped without terminate() must not leave its files behind.
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._unzipdir, True)
        extract(str(binary), self._unzipdir)
        kwargs = dict(guid=md.guid, unzipDirectory=self._unzipdir,
                      modelIdentifier=cs.modelIdentifier, instanceName=self.name)
        try:
            if self.fmi_version.startswith("3"):
                from fmpy.fmi3 import FMU3Slave

                self._fmu = FMU3Slave(**kwargs)
                self._fmu.instantiate(logMessage=self._log3)
            else:
                from fmpy import calloc, free
                from fmpy.fmi2 import (
                    FMU2Slave,
                    fmi2CallbackAllocateMemoryTYPE,
                    fmi2CallbackFreeMemoryTYPE,
                    fmi2CallbackFunctions,
                )
                from fmpy.logging import addLoggerProxy

                self._fmu = FMU2Slave(**kwargs)
                cb = fmi2CallbackFunctions()
                cb.logger = _fmi2_dispatch_logger()
                cb.componentEnvironment = _register_log_sink(self)
                cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
                cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
                addLoggerProxy(ctypes.byref(cb))
                self._callbacks = cb  # keep alive as long as the instance
                self._fmu.instantiate(callbacks=cb, loggingOn=bool(self.debug_logging))
                self._fmu.setupExperiment(startTime=t0)
            self._apply_parameters()
            if self.fmi_version.startswith("3"):
                # FMI 3 has no setupExperiment: the start time comes with this call.
                self._fmu.enterInitializationMode(startTime=t0)
            else:
                self._fmu.enterInitializationMode()
            self._fmu.exitInitializationMode()
        except Exception as exc:
            raise ComponentError(self.name, t0, self._explain("initialisation", exc)) from None
        self.time = t0
        self._in_vrs = [self._vr(n) for n in self.inputs]
        self._out_vrs = [self._vr(n) for n in self.outputs]
        self._prepare_buffers()

    def _apply_parameters(self) -> None:
        for pname, value in self.parameters.items():
            var = self.variables[self.map.get(pname, pname)]
            vr = [var.valueReference]
            t = var.type
            if t == "Float32":
                self._fmu.setFloat32(vr, [float(value)])
            elif t in ("Real", "Float64"):
                if self.fmi_version.startswith("3"):
                    self._fmu.setFloat64(vr, [float(value)])
                else:
                    self._fmu.setReal(vr, [float(value)])
            elif t in ("Integer", "Enumeration") and not self.fmi_version.startswith("3"):
                self._fmu.setInteger(vr, [int(value)])
            elif t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64",
                       "UInt64", "Enumeration"):
                # FMI 3 enumerations are Int64 values.
                setter = getattr(self._fmu, f"set{'Int64' if t == 'Enumeration' else t}")
                setter(vr, [int(value)])
            elif t == "Boolean":
                self._fmu.setBoolean(vr, [bool(value)])
            elif t == "String":
                self._fmu.setString(vr, [str(value)])

    def _prepare_buffers(self) -> None:
        # Pre-built ctypes arrays: building them per call costs more than the FMU step.
        n_in, n_out = len(self._in_vrs), len(self._out_vrs)
        self._in_vr_arr = (ctypes.c_uint * n_in)(*self._in_vrs)
        self._in_val_arr = (ctypes.c_double * n_in)()
        self._out_vr_arr = (ctypes.c_uint * n_out)(*self._out_vrs)
        self._out_val_arr = (ctypes.c_double * n_out)()
        self._in_index = {n: i for i, n in enumerate(self.inputs)}
        f = self._fmu
        comp = f.component
        in_vr, in_val, out_vr, out_val = (self._in_vr_arr, self._in_val_arr,
                                          self._out_vr_arr, self._out_val_arr)
        if self.fmi_version.startswith("3"):
            self._set = lambda: f.fmi3SetFloat64(comp, in_vr, n_in, in_val, n_in)
            self._get = lambda: f.fmi3GetFloat64(comp, out_vr, n_out, out_val, n_out)

            def step3(t, h):
                _event, terminate, early, last_time = f.doStep(t, h)
                if terminate or early:
                    why = "asked to terminate" if terminate else "returned early"
                    raise RuntimeError(f"the FMU {why} at t = {last_time} s; this master "
                                       "steps on a fixed grid and cannot continue")

            self._step = step3
            return
        # FMI 2: the library's functions directly (FMPy has set their argument types),
        # with FMPy's status check: its Python wrapper per call costs as much as a
        # small FMU's doStep, and the master makes three calls per step.
        from fmpy.fmi1 import FMICallException

        dll = f.dll
        raw_set, raw_get, raw_step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
        if not all(getattr(fn, "argtypes", None) for fn in (raw_set, raw_get, raw_step)):
            self._set = lambda: f.fmi2SetReal(comp, in_vr, n_in, in_val)
            self._get = lambda: f.fmi2GetReal(comp, out_vr, n_out, out_val)
            self._step = lambda t, h: f.fmi2DoStep(comp, t, h, 1)
            return

        def set_real():
            status = raw_set(comp, in_vr, n_in, in_val)
            if status > 1:  # fmi2Discard, fmi2Error, fmi2Fatal, as FMPy checks
                raise FMICallException(function="fmi2SetReal", status=status)

        def get_real():
            status = raw_get(comp, out_vr, n_out, out_val)
            if status > 1:
                raise FMICallException(function="fmi2GetReal", status=status)

        def do_step(t, h):
            status = raw_step(comp, t, h, 1)
            if status > 1:
                raise FMICallException(function="fmi2DoStep", status=status)

        self._set, self._get, self._step = set_real, get_real, do_step

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set real inputs by our names (SI units)."""
        arr, index = self._in_val_arr, self._in_index
        for n, v in values.items():
            arr[index[n]] = v
        self._push_inputs()

    def _push_inputs(self) -> None:
        if self._in_vrs:
            try:
                self._set()
            except Exception as exc:
                raise ComponentError(self.name, self.time, self._explain("set inputs", exc)) \
                    from None

    def input_setter(self, names):
        """A function ``write(values)`` that sets the inputs ``names`` (in that order).

        The master's fast path: it binds the connected inputs once instead of passing a
        dict at every step. Same effect as :meth:`set_inputs` with those names.
        """
        pos = [self.inputs.index(n) for n in names]

        def write(values) -> None:
            arr = self._in_val_arr
            for p, v in zip(pos, values):
                arr[p] = v
            self._push_inputs()

        return write

    def do_step(self, t: float, h: float) -> None:
        """Integrate the FMU from ``t`` to ``t + h`` (s).

        With ``retries > 0`` the FMU state is saved before the step; a failed step is
        redone from it in 2, 4, ... equal sub-steps, at most ``retries`` times, and each
        retry is recorded in :attr:`events`.
        """
        if self.retries:
            self._step_with_retries(t, h)
        else:
            try:
                self._step(t, h)
            except Exception as exc:
                raise ComponentError(self.name, t, self._explain("doStep", exc)) from None
        self.time = t + h

    def _step_with_retries(self, t: float, h: float) -> None:
        self._saved = self._fmu.getFMUState() if self._saved is None else \
            self._save_into(self._saved)
        try:
            self._step(t, h)
            return
        except Exception as exc:
            first = self._explain("doStep", exc)
        for attempt in range(1, self.retries + 1):
            n = 2 ** attempt
            try:
                self._fmu.setFMUState(self._saved)
                for i in range(n):
                    # Sub-step times from the step's start, so they meet t + h exactly.
                    t_i = t + h * i / n
                    self._step(t_i, t + h * (i + 1) / n - t_i)
            except Exception:
                continue
            self.events.append({"time": t, "kind": "fmu_step_retried", "message":
                                f"doStep({t:.6g}, {h:.6g}) failed ({first}); redone from the "
                                f"saved FMU state in {n} sub-steps (retry {attempt})"})
            return
        raise ComponentError(self.name, t, f"{first}; still failing after {self.retries} "
                             f"retries from the saved FMU state")

    def _save_into(self, state):
        # Reuse the FMU's state buffer: get-FMU-state updates a state it is handed.
        get = self._fmu.fmi3GetFMUState if self.fmi_version.startswith("3") else \
            self._fmu.fmi2GetFMUstate
        get(self._fmu.component, ctypes.byref(state))
        return state

    def get_output_values(self) -> list[float]:
        """Current real outputs in the order of :attr:`outputs` (the master's fast path)."""
        if self._out_vrs:
            try:
                self._get()
            except Exception as exc:
                raise ComponentError(self.name, self.time, self._explain("get outputs", exc)) \
                    from None
        return self._out_val_arr[:]

    def get_outputs(self) -> dict[str, float]:
        """Current real outputs by our names."""
        return dict(zip(self.outputs, self.get_output_values()))

    def get_state(self):
        """Save the FMU state (FMI get-FMU-state); ``None`` if the FMU cannot."""
        cs = self.description.coSimulation
        if not getattr(cs, "canGetAndSetFMUstate", False):
            return None
        return self._fmu.getFMUState()

    def set_state(self, state, time: float) -> None:
        """Restore a state saved by :meth:`get_state` taken at ``time`` (s)."""
        self._fmu.setFMUState(state)
        self.time = time

    def free_state(self, state) -> None:
        """Release a saved FMU state."""
        self._fmu.freeFMUState(state)

    def terminate(self) -> None:
        """Terminate and free the instance and remove the extracted files."""
        if self._fmu is not None:
            if self._saved is not None:
                with contextlib.suppress(Exception):
                    self._fmu.freeFMUState(self._saved)
                self._saved = None
            try:
                self._fmu.terminate()
            except Exception:  # an FMU in error state may refuse; freeing is what matters
                pass
            try:
                self._fmu.freeInstance()
            except Exception:
                pass
            self._fmu = None
            # The bound library calls would now touch a freed instance: refuse instead.
            self._set = self._get = self._step = _terminated
        if self._unzipdir:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    # -- logging ---------------------------------------------------------------------
    def _log3(self, env, status, category, message):
        self.log.append(_decode(message))

    def _explain(self, what: str, exc: Exception) -> str:
        detail = f"; the FMU said: {self.log[-1]}" if self.log else ""
        return f"{what} failed ({exc}){detail}"


# FMPy's native logger proxy keeps ONE global pointer to the Python logger of the last
# callbacks it was given. A logger bound to one component would dangle once that
# component is freed, and every later FMU message in the process (any FMPy user's) would
# call freed memory. So one module-level logger, alive for good, is what the proxy sees;
# it routes each message by the component environment to its component's log.
_LOG_SINKS: dict[int, Any] = {}
_LOG_ENV = itertools.count(1)
_DISPATCH2 = None


def _fmi2_dispatch_logger():
    global _DISPATCH2
    if _DISPATCH2 is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE, printLogMessage

        def dispatch(env, instance, status, category, message):
            sink = _LOG_SINKS.get(env or 0)
            if sink is not None:
                sink(message)
            else:  # an FMU instantiated elsewhere with FMPy's default callbacks
                printLogMessage(env, instance, status, category, message)

        _DISPATCH2 = fmi2CallbackLoggerTYPE(dispatch)
    return _DISPATCH2


def _register_log_sink(comp: FMUComponent) -> int:
    """A component-environment id whose messages go to ``comp.log`` while it lives."""
    env = next(_LOG_ENV)
    ref = weakref.ref(comp)

    def sink(message) -> None:
        c = ref()
        if c is not None:
            c.log.append(_decode(message))

    _LOG_SINKS[env] = sink
    weakref.finalize(comp, _LOG_SINKS.pop, env, None)
    return env


_FLOAT_TYPES = ("Real", "Float64", "Float32")
_INT_TYPES = ("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32",
              "UInt32", "Int64", "UInt64")


def _value_problem(fmi_type: str, value: Any) -> str | None:
    """What is wrong with ``value`` for a variable of ``fmi_type``, or None when it fits."""
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if fmi_type in _FLOAT_TYPES:
        if not is_number or not math.isfinite(float(value)):
            return "expected a finite number"
    elif fmi_type in _INT_TYPES:
        if not (is_number and math.isfinite(float(value)) and float(value) == int(value)):
            return "expected an integer"
        if fmi_type.startswith("UInt") and value < 0:
            return "expected an integer >= 0"
    elif fmi_type == "Boolean":
        if not isinstance(value, bool):
            return "expected true or false"
    elif fmi_type == "String":
        if not isinstance(value, str):
            return "expected a string"
    else:
        return "variables of this type cannot be set from a scenario"
    return None


def _terminated(*_args) -> None:
    raise RuntimeError("the FMU instance is terminated")


def _decode(message) -> str:
    if isinstance(message, bytes):
        return message.decode("utf-8", "replace")
    return str(message)


def load_python_component(type_path: str, parameters: Mapping[str, Any], name: str,
                          source: str = "<scenario>"):
    """Import ``module:Class`` and build it with ``parameters`` as keyword arguments.

    Raises
    ------
    ScenarioError
        When the module or class cannot be found, the object lacks the component
        interface, or its constructor refuses the parameters.
    """
    key = f"components.{name}.type"
    module_name, _, attr = type_path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ScenarioError(source, key, f"cannot import module {module_name!r} ({exc})") \
            from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise ScenarioError(source, key, f"module {module_name!r} has no {attr!r}")
    try:
        obj = cls(**dict(parameters))
    except (TypeError, ValueError, KeyError) as exc:
        raise ScenarioError(source, f"components.{name}.parameters", str(exc)) from None
    missing = [a for a in ("inputs", "outputs", "initialize", "set_inputs", "do_step",
                           "get_outputs") if not hasattr(obj, a)]
    if missing:
        raise ScenarioError(source, key, f"{type_path} lacks the component interface "
                            f"(missing {missing}); see orchestrator.component")
    if not hasattr(obj, "sampled"):
        obj.sampled = True
    return obj
