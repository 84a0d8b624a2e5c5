"""Any FMI 2.0 or 3.0 FMU as a co-simulation component.

:class:`FMUComponent` turns a backend (:mod:`wmr_cosim.hosting.fmi.backend`) into the
component interface of :mod:`wmr_cosim.master.component`. At check time it reads only the
model description (no native code runs): variables, types, shapes, parameters and the
scenario's use of them are checked and refused with a :class:`ScenarioError` naming the
key. At :meth:`FMUComponent.initialize` the FMU is extracted (once per file), its
library loaded and the instance created and brought into initialisation mode with the
scenario's parameters; the master then exchanges the connected inputs and calls
:meth:`FMUComponent.exit_initialization`.

Variables of every FMI type are connected and recorded (see the kinds of
:mod:`wmr_cosim.hosting.fmi.description`); FMI 3.0 arrays become one signal per element,
``name[i]`` / ``name[i,j]``. Binary variables can be set as parameters only; clocks are
not supported.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from wmr_cosim.errors import ComponentError, ScenarioError, StopRequested
from wmr_cosim.hosting.fmi import archive
from wmr_cosim.hosting.fmi.backend import FmiError, IoGroup, StepOutcome
from wmr_cosim.hosting.fmi.builtins import resolve_fmu
from wmr_cosim.hosting.fmi.description import (
    FmuFileError,
    FmuInfo,
    Variable,
    check_binary,
    element_names,
    read_fmu,
)

__all__ = ["FMUComponent", "resolve_fmu"]

#: Kinds a connection or a record list can use.
EXCHANGED = ("real", "integer", "boolean", "string")


class _Once:
    """Live instances of FMUs that may be instantiated only once per process."""

    live: dict[tuple[str, str], str] = {}


class FMUComponent:
    """An FMI 2.0/3.0 FMU as a co-simulation component.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.
    name : str
        Instance name (the component's name in the scenario).
    parameters : mapping
        Values applied after instantiation, before initialisation mode (structural
        parameters in configuration mode), by our variable names. TOML lists give
        array values (nested lists for 2-D, row-major).
    mapping : mapping of str to str
        Our variable name -> the FMU's variable name (arrays by their base name).
    source : str
        The scenario file, for messages.
    retries : int
        Redo a failed or refused step from the FMU state saved before it, in 2, 4, ...
        equal sub-steps, at most this many times.
    interface : str, optional
        ``"co-simulation"`` or ``"model-exchange"``; default: co-simulation when offered.
    stop_time : float, optional
        Passed to the FMU's experiment set-up (s).
    tolerance : float, optional
        Relative tolerance passed to the experiment set-up.
    isolation : str or None
        ``"none"``: the FMU runs in this process; ``"process"``: in a child process of
        its own (:mod:`wmr_cosim.hosting.fmi.host`), so that its crash, exit or hang costs the
        run, never this process. None: ``"none"`` for a ``trusted`` FMU (the project's
        own) and for model exchange (integrated by the master's solver), else
        ``"process"``.
    trusted : bool
        The FMU is one of the project's own builds.
    thread_safe : bool, optional
        Instances of this FMU file may step concurrently on several threads (default: only
        the project's own FMUs, known to keep no global state).
    timeout_s : float, optional
        With process isolation: the longest wall time of one step (s).
    atol : float, optional
        Model exchange: absolute tolerance of the states (default: ``rtol`` times each
        state's nominal value).

    Raises
    ------
    ScenarioError
        When the file is not a usable FMU or the scenario's use of it is wrong.
    """

    sampled = False
    #: An FMU keeps an input's value until it is set again: the master skips unchanged ones.
    holds_inputs = True
    #: Outputs may be read again after inputs are set at one communication point (FMI 2.0
    #: allows it; FMI 3.0 Step Mode does not, see __init__).
    reread_after_set = True
    #: FMI debug logging (every call traced through the logger; slow, off by default).
    debug_logging = False

    def __init__(self, path: Path, name: str, parameters: Mapping[str, Any] | None = None,
                 mapping: Mapping[str, str] | None = None, source: str = "<scenario>",
                 retries: int = 0, interface: str | None = None,
                 stop_time: float | None = None, tolerance: float | None = None,
                 extract_limit_bytes: int | None = None, isolation: str | None = "none",
                 timeout_s: float | None = None, atol: float | None = None,
                 trusted: bool = False, thread_safe: bool | None = None) -> None:
        self.path = Path(path)
        #: Instances of this FMU file may step on several threads at once.
        self.reentrant = bool(trusted if thread_safe is None else thread_safe)
        self.timeout_s = timeout_s
        self.name = name
        self.source = source
        self.stop_time = stop_time
        self.tolerance = tolerance
        self._limit = extract_limit_bytes
        key = f"components.{name}"
        try:
            info = read_fmu(self.path, extract_limit_bytes)
            self.interface = info.choose_interface(interface)
            check_binary(info, self.interface)
        except FmuFileError as exc:
            raise ScenarioError(source, f"{key}.fmu", str(exc)) from None
        clocks = [v.name for v in info.variables.values() if v.kind == "clock"]
        if clocks:
            raise ScenarioError(source, f"{key}.fmu", f"{info.name} has clock variables "
                                f"({', '.join(clocks)}); clocks and the event mode they need "
                                "are not supported by this master")
        self.model_exchange = self.interface == "model-exchange"
        if isolation is None:
            isolation = "none" if trusted or self.model_exchange else "process"
        self.isolation = isolation
        self.rtol = tolerance
        self.atol = atol
        if self.model_exchange and retries:
            raise ScenarioError(source, f"{key}.retries", "retries redo a co-simulation step "
                                "from a saved state; a model-exchange FMU is integrated by "
                                "the master's solver, which controls its own error: expected "
                                "retries = 0")
        if self.model_exchange:
            me = info.interface("model-exchange")
            self.needs_completed_step = bool(getattr(me, "needsCompletedIntegratorStep",
                                                     False)) if info.fmi_version == 3 else \
                not bool(getattr(me, "completedIntegratorStepNotNeeded", False))
        #: The integration group (set by the system builder for model-exchange FMUs).
        self.group = None
        self._deferred: list[tuple[str, Any]] = []
        self.map = dict(mapping or {})
        for ours, theirs in self.map.items():
            if theirs not in info.variables:
                raise ScenarioError(source, f"{key}.map.{ours}",
                                    f"the FMU {info.name} has no variable {theirs!r}")
        self._ours_of = {v: k for k, v in self.map.items()}
        self.parameters = dict(parameters or {})
        structural = self._structural(info)
        info = info.resolve_shapes(structural)
        self.info = info
        self.fmi_version = info.fmi_version
        self.description = info.md
        self.variables = info.variables
        self.events: list[dict[str, Any]] = []
        #: Why the FMU's terminate failed, when it did (see :meth:`terminate`).
        self.terminate_error: str | None = None
        self.retries = int(retries)
        self.can_save_state = bool(info.flag(self.interface, "canGetAndSetFMUstate"))
        self.variable_step = bool(info.flag(self.interface,
                                             "canHandleVariableCommunicationStepSize"))
        if self.retries and not self.can_save_state:
            raise ScenarioError(source, f"{key}.retries", f"{info.name} cannot get and set "
                                "its FMU state, which retrying a step needs; expected "
                                "retries = 0")
        if self.retries and not self.variable_step:
            raise ScenarioError(source, f"{key}.retries", f"{info.name} declares "
                                "canHandleVariableCommunicationStepSize = false, so a step "
                                "cannot be redone in sub-steps; expected retries = 0")
        # FMI 3.0: no fmi3Get after fmi3Set without fmi3DoStep in Step Mode (only in
        # initialisation or event mode, which this master does not use). Model exchange
        # computes outputs on demand in continuous-time mode, both versions.
        self.reread_after_set = self.fmi_version == 2 or self.model_exchange
        self.once_per_process = bool(info.flag(self.interface,
                                               "canBeInstantiatedOnlyOncePerProcess"))
        self.needs_execution_tool = bool(info.flag(self.interface, "needsExecutionTool"))
        self._ports()
        self._check_parameters(structural)
        self.backend = None
        self._extraction = None
        self._phase = "new"
        self._saved = None
        self.time = 0.0
        self.log: Sequence[str] = ()

    # -- check time ------------------------------------------------------------------
    def _ours(self, fmu_name: str) -> str:
        return self._ours_of.get(fmu_name, fmu_name)

    def _ports(self) -> None:
        """Inputs and outputs by element, with their kinds; what cannot be exchanged is
        kept aside with the reason, for the wiring check's messages."""
        self.inputs: tuple[str, ...]
        self.outputs: tuple[str, ...]
        ins, outs = [], []
        self.kinds: dict[str, str] = {}
        self.fmi_types: dict[str, str] = {}
        self.not_exchanged: dict[str, str] = {}
        self._element: dict[str, tuple[Variable, int]] = {}
        for v in self.info.variables.values():
            if v.causality not in ("input", "output"):
                continue
            ours = element_names(self._ours(v.name), v.shape)
            if v.kind not in EXCHANGED:
                why = ("clocks are not supported by this master" if v.kind == "clock" else
                       "Binary values can be set as parameters only")
                for e in ours:
                    self.not_exchanged[e] = f"{e!r} is a {v.fmi_type} {v.causality}: {why}"
                continue
            for i, e in enumerate(ours):
                if e in self.kinds:
                    raise ScenarioError(self.source, f"components.{self.name}.map",
                                        f"two variables of {self.info.name} are both named "
                                        f"{e!r} here; expected distinct names")
                self.kinds[e] = v.kind
                self.fmi_types[e] = v.fmi_type
                self._element[e] = (v, i)
                (ins if v.causality == "input" else outs).append(e)
        self.inputs = tuple(ins)
        self.outputs = tuple(outs)
        # Direct feedthrough by element: an array output depends on every element of the
        # inputs it lists (the model structure is per variable).
        self.feedthrough: dict[str, tuple[str, ...]] = {}
        for e in outs:
            v, _ = self._element[e]
            deps = []
            for d in self.info.depends.get(v.name, ()):
                dv = self.info.variables[d]
                if dv.kind in EXCHANGED:
                    deps.extend(element_names(self._ours(dv.name), dv.shape))
            self.feedthrough[e] = tuple(deps)

    def _structural(self, info: FmuInfo) -> dict[str, int]:
        out = {}
        for pname, value in self.parameters.items():
            var = info.variables.get(self.map.get(pname, pname))
            if var is not None and var.causality == "structuralParameter":
                problem = _value_problem(var, value)
                if problem:
                    raise ScenarioError(self.source, f"components.{self.name}.parameters."
                                        f"{pname}", f"{pname!r} is a structural {var.fmi_type}"
                                        f" parameter of {info.name}; {problem}")
                out[var.name] = int(value)
        return out

    def _check_parameters(self, structural: dict[str, int]) -> None:
        settable = ("parameter", "input", "structuralParameter")
        names = sorted(self._ours(v.name) for v in self.info.variables.values()
                       if v.causality in settable and v.variability != "constant")
        self._values: list[tuple[Variable, list[Any]]] = []
        for pname, value in self.parameters.items():
            pkey = f"components.{self.name}.parameters.{pname}"
            var = self.info.variables.get(self.map.get(pname, pname))
            if var is None:
                raise ScenarioError(self.source, pkey, f"the FMU {self.info.name} has no "
                                    f"parameter {pname!r}; expected one of {names}")
            if var.causality not in settable:
                raise ScenarioError(self.source, pkey, f"{pname!r} is {var.causality}/"
                                    f"{var.variability} in {self.info.name} and cannot be "
                                    "set")
            if var.variability == "constant":
                raise ScenarioError(self.source, pkey, f"{pname!r} is a constant of "
                                    f"{self.info.name} and cannot be set")
            flat = [value] if var.kind == "binary" and not var.shape else \
                _flatten(value, var.shape)
            if flat is None:
                shape = "x".join(map(str, var.shape))
                raise ScenarioError(self.source, pkey, f"{pname!r} is an array of shape "
                                    f"{shape} in {self.info.name}; expected a list of "
                                    f"{var.size} values (nested lists row by row for 2-D), "
                                    f"got {value!r}")
            for x in flat:
                problem = _value_problem(var, x)
                if problem:
                    raise ScenarioError(self.source, pkey, f"{pname!r} is a {var.fmi_type} "
                                        f"variable of {self.info.name}; {problem}, got "
                                        f"{value!r}")
            self._values.append((var, [_fmi_value(var, x) for x in flat]))

    # -- life cycle ------------------------------------------------------------------
    def initialize(self, t0: float, step: float) -> None:
        """Extract, load, instantiate, set the parameters and enter initialisation mode.

        The FMU's outputs can be read from here on; :meth:`exit_initialization` ends it.
        """
        if self.once_per_process and self.isolation == "none":
            key = (str(self.path.resolve()), self.info.model_identifier(self.interface))
            other = _Once.live.get(key)
            if other is not None and other != self.name:
                raise ComponentError(self.name, t0, f"{self.info.name} declares "
                                     "canBeInstantiatedOnlyOncePerProcess, and component "
                                     f"{other!r} already has an instance in this process")
            _Once.live[key] = self.name
        try:
            self._extraction = archive.extract(self.path, self._limit)
        except archive.ArchiveError as exc:
            raise ComponentError(self.name, t0, str(exc)) from None
        try:
            self.backend = self._open_backend()
            self.log = self.backend.log
            self._phase = "loaded"
            self.backend.instantiate()
            self._phase = "instantiated"
            if self.needs_execution_tool:
                self.events.append({"time": t0, "kind": "needs_execution_tool",
                                    "message": f"{self.info.name} declares needsExecutionTool"
                                    " = true: it needs its exporting tool on this machine"})
            structural = [(v, x) for v, x in self._values
                          if v.causality == "structuralParameter"]
            if structural:
                self.backend.enter_configuration()
                for var, values in structural:
                    self.backend.set(var.fmi_type, [var.vr], values)
                self.backend.exit_configuration()
            self.backend.setup(t0, self.stop_time, self.tolerance)
            for var, values in self._values:
                if var.causality != "structuralParameter":
                    self.backend.set(var.fmi_type, [var.vr], values)
            self.backend.enter_initialization()
            self._phase = "initialization"
        except FmiError as exc:
            err = ComponentError(self.name, t0, f"{self.info.name}: " + self._explain(
                "initialisation", exc) + self._log_tail())
            err.crashed = bool(getattr(exc, "crashed", False))  # not bad input: a crash
            raise err from None
        self.time = t0
        self._bind_outputs()
        self._step = self._first_step

    def _open_backend(self):
        if self.isolation == "process":
            from wmr_cosim.hosting.fmi.host import ProcessBackend

            structural = {v.name: int(x[0]) for v, x in self._values
                          if v.causality == "structuralParameter"}
            return ProcessBackend(self.info, self.interface, self._extraction.folder,
                                  self.name, logging_on=self.debug_logging,
                                  timeout_s=self.timeout_s, structural=structural)
        if self.fmi_version == 3:
            from wmr_cosim.hosting.fmi.fmi3 import Fmi3Backend as Backend
        else:
            from wmr_cosim.hosting.fmi.fmi2 import Fmi2Backend as Backend
        return Backend(self.info, self.interface, self._extraction.folder, self.name,
                       logging_on=self.debug_logging)

    def exit_initialization(self) -> None:
        """Leave initialisation mode (after the master set the connected inputs); a
        model-exchange FMU's group starts once all its members have left it."""
        try:
            self.backend.exit_initialization()
            self._phase = "step"
            if self.model_exchange:
                if self.group is None:
                    from wmr_cosim.master.model_exchange import MEGroup

                    self.group = MEGroup([self], [])
                self.group.exited(self)
                self._step = self._me_step
            else:
                self._step = self.backend.step_function()
        except FmiError as exc:
            raise ComponentError(self.name, self.time, self._explain("initialisation", exc)) \
                from None

    def _me_step(self, t: float, h: float) -> bool:
        self.group.advance(t, h)
        return True

    # -- the master's batch stepper (wmr_cosim.hosting.fmi.native) --------------------------
    def native_job(self) -> dict | None:
        """What the C batch stepper needs to step this instance, or None when it cannot
        (model exchange, retries, outputs that are not all 64-bit reals, an isolated FMU
        whose steps go through the pipe). An isolated FMU's job is a request through
        the shared region to its process (:meth:`.fmi.host.ProcessBackend.batch_job`)."""
        b = self.backend
        if self.model_exchange or self.retries:
            return None
        groups, positions = self._groups(self.outputs)
        if len(groups) > 1 or positions != list(range(len(positions))):
            return None
        if groups and groups[0].fmi_type not in ("Real", "Float64"):
            return None
        if self.isolation == "process":
            part = b.batch_job()
            if part is None:
                return None
            # Each instance has a process of its own: any thread may step it.
            return {**part, "vrs": [], "fmi": 0, "binary": str(self.path.resolve()),
                    "reentrant": True}
        # The in-process backend of the FMU's version (imported only for that version:
        # a system of FMI 2 FMUs never loads the FMI 3 backend).
        if getattr(b, "fmi_version", 2) == 3:
            from wmr_cosim.hosting.fmi.fmi3 import Fmi3Backend as InProcess
        else:
            from wmr_cosim.hosting.fmi.fmi2 import Fmi2Backend as InProcess
        if not isinstance(b, InProcess):
            return None
        dll = b.dll
        step_fn, get_fn = ("fmi2DoStep", "fmi2GetReal") if self.fmi_version == 2 else \
            ("fmi3DoStep", "fmi3GetFloat64")
        g = groups[0] if groups else None
        return {"comp": b.instance, "do_step": ctypes.cast(getattr(dll, step_fn),
                                                        ctypes.c_void_p).value,
                "get": ctypes.cast(getattr(dll, get_fn), ctypes.c_void_p).value,
                "vrs": list(g.vrs) if g else [], "n_values": g.n_values if g else 0,
                "fmi": self.fmi_version, "binary": str(self.path.resolve()),
                "reentrant": self.reentrant}

    def native_outcome(self, job, t: float, h: float) -> None:
        """Raise what a batch step that did not simply succeed means (as :meth:`do_step`
        would have); an isolated FMU's step is first waited for on (its outputs then go
        where the job's would have)."""
        if job.fmi == 0:
            try:
                if not self.backend.finish_batched(job.status, job.out):
                    self.outcome(self.backend.last_outcome(), t, h)
            except FmiError as exc:
                raise ComponentError(self.name, t, self._explain("doStep", exc)) from None
            return
        if job.stage == 1:
            raise ComponentError(self.name, t + h, self._explain(
                "get outputs", FmiError("get outputs", job.status)))
        if job.stage == 0:
            if self.fmi_version == 3:
                if job.status > 2:
                    raise ComponentError(self.name, t, self._explain(
                        "doStep", FmiError("fmi3DoStep", job.status)))
                reached = job.last if job.flags & 2 else t + h
                status = "terminate" if job.flags & 1 else (
                    "discard" if job.status == 2 else "early")
                self.outcome(StepOutcome(status, reached if status == "terminate"
                                          else job.last), t, h)
            else:
                try:
                    outcome = self.backend.outcome(job.status, t)
                except FmiError as exc:
                    raise ComponentError(self.name, t, self._explain("doStep", exc)) \
                        from None
                self.outcome(outcome, t, h)

    # -- values set during a run (scenario events) ---------------------------------------
    def settable_problem(self, name: str, value: Any, connected: set[str]) -> str | None:
        """Why ``name`` cannot be set to ``value`` during the run, or None when it can:
        a tunable parameter or an input no connection writes, with a value of its type."""
        var = self.info.variables.get(self.map.get(name, name))
        if var is None:
            return f"{self.info.name} has no variable {name!r}"
        if var.causality == "input":
            if any(e in connected for e in element_names(name, var.shape)):
                return f"{name!r} is a connected input: the connection sets it"
        elif not (var.causality == "parameter" and var.variability == "tunable"):
            return (f"{name!r} is a {var.variability} {var.causality} of {self.info.name}; "
                    "only tunable parameters and inputs can change during a run")
        flat = _flatten(value, var.shape)
        if flat is None:
            return f"{name!r} has shape {var.shape}; got {value!r}"
        for x in flat:
            problem = _value_problem(var, x)
            if problem:
                return f"{name!r} is a {var.fmi_type} variable; {problem}, got {value!r}"
        return None

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Set tunable parameters or inputs during the run (checked before it by
        :meth:`settable_problem`); takes effect from this instant."""
        for name, value in values.items():
            var = self.info.variables[self.map.get(name, name)]
            flat = [_fmi_value(var, x) for x in _flatten(value, var.shape)]
            try:
                self.backend.set(var.fmi_type, [var.vr], flat)
            except FmiError as exc:
                raise ComponentError(self.name, self.time, self._explain(
                    f"setting {name}", exc)) from None
            if self.model_exchange and self.group is not None:
                self.group.dirty = True

    # -- model exchange: inputs at communication points ---------------------------------
    def has_deferred(self) -> bool:
        """Inputs waiting for event mode (they are not continuous reals)."""
        return bool(self._deferred)

    def take_deferred(self) -> list[tuple[str, Any]]:
        out, self._deferred = self._deferred, []
        return out

    def write_now(self, name: str, value: Any) -> None:
        self._make_setter([name], direct=True)([value])

    def _first_step(self, t: float, h: float) -> bool:
        # Used without the master (which ends initialisation itself): end it here.
        self.exit_initialization()
        return self._step(t, h)

    def _groups(self, names: Sequence[str]) -> tuple[list[IoGroup], list[int]]:
        """IO groups (one per FMI type, variables in order) for element ``names``, and for
        each name its position in the flat value list of the groups."""
        by_type: dict[str, list[Variable]] = {}
        for n in names:
            v, _ = self._element[n]
            lst = by_type.setdefault(v.fmi_type, [])
            if v not in lst:
                lst.append(v)
        groups, offsets = [], {}
        k = 0
        for ftype, vars_ in by_type.items():
            for v in vars_:
                offsets[v.name] = k
                k += v.size
            groups.append(IoGroup(ftype, tuple(v.vr for v in vars_),
                                  sum(v.size for v in vars_)))
        positions = []
        for n in names:
            v, i = self._element[n]
            positions.append(offsets[v.name] + i)
        return groups, positions

    def _bind_outputs(self) -> None:
        groups, positions = self._groups(self.outputs)
        _, read = self.backend.io([], groups)
        if positions == list(range(len(positions))):
            self._read = read
        else:
            def reorder():
                vals = read()
                return [vals[p] for p in positions]
            self._read = reorder

    def _make_setter(self, names: Sequence[str], direct: bool = False):
        """``write(values)`` for inputs ``names`` (in that order), with range checks of
        integer inputs; whole arrays are written together (an array input is set by all
        its elements at once, so a connection of some elements keeps the others' values).

        Model exchange (unless ``direct``): a continuous real input is set at once (the
        group restarts its solver at the next step, the input having jumped); any other
        input waits for event mode at the next step (an input event)."""
        if not names:
            return lambda values: None
        if self.model_exchange and not direct:
            cont = [n for n in names if self.kinds[n] == "real"
                    and self._element[n][0].variability == "continuous"]
            write_cont = self._make_setter(cont, direct=True) if cont else None
            pos = [names.index(n) for n in cont]
            later = [(i, n) for i, n in enumerate(names) if n not in cont]

            def me_write(values):
                if self._phase != "step":  # initialisation mode takes every input
                    self._make_setter(names, direct=True)(values)
                    return
                if write_cont is not None:
                    write_cont([values[p] for p in pos])
                    if self.group is not None:
                        self.group.dirty = True
                self._deferred.extend((n, values[i]) for i, n in later)

            return me_write
        # Every element of each variable touched is written; untouched elements keep the
        # values they were last given (their start values at first).
        groups, positions = self._groups(names)
        write, _ = self.backend.io(groups, [])
        total = sum(g.n_values for g in groups)
        current = self._start_values(groups)
        checks = [(p, n, self._element[n][0]) for p, n in zip(positions, names)
                  if self.kinds[n] in ("integer", "boolean", "string")]
        kinds = [self.kinds[n] for n in names]
        if positions == list(range(total)) and not checks and all(k == "real" for k in kinds):
            return write

        def setter(values):
            buf = current
            for p, v in zip(positions, values):
                buf[p] = v
            for p, n, var in checks:
                buf[p] = self._converted(n, var, buf[p])
            write(buf)

        return setter

    def _start_values(self, groups: Sequence[IoGroup]) -> list[Any]:
        """Current values of every element of the groups' variables, so that elements no
        connection writes keep them: read from the FMU (the first write happens in
        initialisation mode, where every FMI version allows it), else the scenario's or
        the model description's start values."""
        given = {var.vr: values for var, values in self._values}
        by_vr = self.info.by_vr()
        out: list[Any] = []
        for g in groups:
            try:
                out.extend(self.backend.get(g.fmi_type, list(g.vrs), g.n_values))
                continue
            except FmiError:
                pass
            for vr in g.vrs:
                var = by_vr[vr]
                out.extend(given.get(vr) or _parse_start(var))
        return out

    def _converted(self, name: str, var: Variable, value: Any) -> Any:
        kind = var.kind
        if kind == "boolean":
            return bool(value)
        if kind == "string":
            return str(value)
        if isinstance(value, float):
            if not (math.isfinite(value) and value.is_integer()):
                raise ComponentError(self.name, self.time, f"input {name!r} ({var.fmi_type}) "
                                     f"got {value!r}, which is not a whole number")
            value = int(value)
        lo, hi = var.int_range or (-math.inf, math.inf)
        if not lo <= value <= hi:
            raise ComponentError(self.name, self.time, f"input {name!r} got {value}, outside "
                                 f"the range of {var.fmi_type} [{lo}, {hi}]")
        return int(value)

    # -- exchange --------------------------------------------------------------------
    def set_inputs(self, values: Mapping[str, Any]) -> None:
        """Set inputs by our names."""
        if not values:
            return
        names = list(values)
        write = self._make_setter(names)
        try:
            write([values[n] for n in names])
        except FmiError as exc:
            raise ComponentError(self.name, self.time, self._explain("set inputs", exc)) \
                from None

    def input_setter(self, names: Sequence[str]):
        """A function ``write(values)`` that sets the inputs ``names`` (in that order):
        the master's fast path, bound once instead of a dict at every exchange."""
        names = tuple(names)
        cache = {}

        def write(values) -> None:
            fn = cache.get("fn")
            if fn is None:
                fn = cache["fn"] = self._make_setter(names)
            try:
                fn(values)
            except FmiError as exc:
                raise ComponentError(self.name, self.time, self._explain("set inputs", exc)) \
                    from None

        return write

    def get_output_values(self) -> list[Any]:
        """Current outputs in the order of :attr:`outputs` (the master's fast path)."""
        try:
            return self._read()
        except FmiError as exc:
            raise ComponentError(self.name, self.time, self._explain("get outputs", exc)) \
                from None

    def get_outputs(self) -> dict[str, Any]:
        """Current outputs by our names."""
        return dict(zip(self.outputs, self.get_output_values()))

    # -- stepping --------------------------------------------------------------------
    def do_step(self, t: float, h: float) -> None:
        """Integrate from ``t`` to ``t + h`` (s).

        Raises
        ------
        StopRequested
            When the FMU asks to end the simulation (not a failure).
        ComponentError
            When the step fails (after the retries, if any).
        """
        if self.retries:
            if self._phase == "initialization":
                self.exit_initialization()
            self._step_with_retries(t, h)
        else:
            try:
                if not self._step(t, h):
                    self.outcome(self.backend.last_outcome(), t, h)
            except FmiError as exc:
                raise ComponentError(self.name, t, self._explain("doStep", exc)) from None
        self.time = t + h

    def outcome(self, outcome: StepOutcome, t: float, h: float) -> None:
        if outcome.status == "ok":
            return
        if outcome.status == "terminate":
            self.time = outcome.time
            raise StopRequested(self.name, outcome.time,
                                f"the FMU asked to end the simulation at t = "
                                f"{outcome.time:.9g} s (in the step from {t:.9g} s)")
        if outcome.status == "early":
            raise ComponentError(self.name, t, f"doStep({t:.6g}, {h:.6g}) returned early at "
                                 f"t = {outcome.time:.9g} s; this master steps on a fixed "
                                 "grid and cannot continue")
        raise ComponentError(self.name, t, self._explain(
            "doStep", FmiError("doStep", 2, self.log[-1] if self.log else
                               "the step was refused (Discard)")))

    def _step_with_retries(self, t: float, h: float) -> None:
        b = self.backend
        self._saved = b.get_state(self._saved)
        try:
            outcome = b.do_step(t, h, rollback=True)
            if outcome.status != "discard":
                self.outcome(outcome, t, h)
                return
            first = f"doStep refused the step ({self.log[-1] if self.log else 'Discard'})"
        except FmiError as exc:
            if _is_host_death(exc):  # nothing left to retry in
                raise ComponentError(self.name, t, self._explain("doStep", exc)) from None
            first = self._explain("doStep", exc)
        for attempt in range(1, self.retries + 1):
            n = 2 ** attempt
            try:
                b.set_state(self._saved)
                for i in range(n):
                    # Sub-step times from the step's start, so they meet t + h exactly.
                    t_i = t + h * i / n
                    outcome = b.do_step(t_i, t + h * (i + 1) / n - t_i, rollback=True)
                    if outcome.status == "terminate":
                        self.outcome(outcome, t_i, h / n)
                    if outcome.status != "ok":
                        raise FmiError("doStep", 2, "refused")
            except FmiError:
                continue
            self.events.append({"time": t, "kind": "fmu_step_retried", "message":
                                f"doStep({t:.6g}, {h:.6g}) failed ({first}); redone from the "
                                f"saved FMU state in {n} sub-steps (retry {attempt})"})
            return
        raise ComponentError(self.name, t, f"{first}; still failing after {self.retries} "
                             f"retries from the saved FMU state")

    # -- FMU states (rollback) -------------------------------------------------------
    def get_state(self):
        """Save the FMU state; None if the FMU cannot (or is integrated as model
        exchange, whose solver state is the master's)."""
        if not self.can_save_state or self.model_exchange:
            return None
        return self.backend.get_state()

    def set_state(self, state, time: float) -> None:
        """Restore a state saved by :meth:`get_state` taken at ``time`` (s)."""
        self.backend.set_state(state)
        self.time = time

    def free_state(self, state) -> None:
        """Release a saved FMU state."""
        self.backend.free_state(state)

    # -- end -------------------------------------------------------------------------
    def terminate(self) -> None:
        """Terminate (when the instance is in a state that allows it), free the instance
        and release the extracted files. Safe to call twice and after any failure.

        A failed FMU terminate does not raise: :attr:`terminate_error` says why (the
        master reports it for a run that had not failed before). A stop request
        (``KeyboardInterrupt``) during it is raised, after everything is freed.
        """
        failed = None
        if self.group is not None:
            self.group.free()
        b, self.backend = self.backend, None
        if b is not None:
            if self._saved is not None:
                with contextlib.suppress(Exception):
                    b.free_state(self._saved)
                self._saved = None
            if self._phase == "step":
                try:
                    b.terminate()
                except BaseException as exc:  # a stop request too: free it all first
                    failed = exc
            with contextlib.suppress(Exception):
                b.free()
            self._step = _terminated
            self._read = _terminated
        self._phase = "terminated"
        if self._extraction is not None:
            archive.release(self._extraction)
            self._extraction = None
        if self.once_per_process and self.isolation == "none":
            key = (str(self.path.resolve()), self.info.model_identifier(self.interface))
            if _Once.live.get(key) == self.name:
                del _Once.live[key]
        if isinstance(failed, Exception):
            self.terminate_error = f"terminate failed: {type(failed).__name__}: {failed}"
        elif failed is not None:
            raise failed

    def _log_tail(self, n: int = 5) -> str:
        """The FMU's last ``n`` log messages, for a failure during set-up."""
        lines = list(self.log)[-n:]
        return ("; its log ends: " + " | ".join(lines)) if len(lines) > 1 else ""

    def _explain(self, what: str, exc: Exception) -> str:
        text = str(exc)
        if isinstance(exc, FmiError) and not exc.detail and self.log:
            text += f"; the FMU said: {self.log[-1]}"
        return f"{what} failed ({text})"


def _is_host_death(exc: Exception) -> bool:
    from wmr_cosim.hosting.fmi.host import HostDied

    return isinstance(exc, HostDied)


def _terminated(*_args) -> None:
    raise FmiError("call", 3, "the FMU instance is terminated")


def _parse_start(var: Variable) -> list[Any]:
    """The model description's start value(s) of ``var`` as backend values (zeros,
    false or empty strings where it gives none)."""
    raw = var.start.split() if var.start and var.kind != "string" else \
        ([var.start] if var.start is not None else [])
    default = {"real": 0.0, "integer": 0, "boolean": False, "string": ""}[var.kind]
    out: list[Any] = []
    for i in range(var.size):
        text = raw[i] if i < len(raw) else (raw[-1] if raw else None)
        if text is None:
            out.append(default)
        elif var.kind == "real":
            out.append(float(text))
        elif var.kind == "integer":
            out.append(var.enumeration.get(text, None) if text in var.enumeration
                       else int(float(text)))
        elif var.kind == "boolean":
            out.append(text in ("true", "1"))
        else:
            out.append(text)
    return out


def _flatten(value: Any, shape: tuple[int, ...]) -> list[Any] | None:
    """``value`` as a flat row-major list for a variable of ``shape``; None if it does
    not fit (a scalar for a scalar variable gives a list of one)."""
    if not shape:
        return None if isinstance(value, list) else [value]
    if not isinstance(value, list) or len(value) != shape[0]:
        return None
    out: list[Any] = []
    for item in value:
        sub = _flatten(item, shape[1:]) if len(shape) > 1 else \
            (None if isinstance(item, list) else [item])
        if sub is None:
            return None
        out.extend(sub)
    return out


def _value_problem(var: Variable, value: Any) -> str | None:
    """What is wrong with one ``value`` for ``var``, or None when it fits."""
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    kind = var.kind
    if kind == "real":
        if not is_number or not math.isfinite(float(value)):
            return "expected a finite number"
    elif kind == "integer":
        if var.fmi_type == "Enumeration" and isinstance(value, str):
            if value not in var.enumeration:
                return f"expected one of the items {sorted(var.enumeration)} or an integer"
            return None
        if not is_number or (isinstance(value, float) and not (math.isfinite(value)
                                                                and value.is_integer())):
            return "expected an integer"
        lo, hi = var.int_range or (-math.inf, math.inf)
        if not lo <= int(value) <= hi:
            return f"expected an integer in [{lo}, {hi}]"
    elif kind == "boolean":
        if not isinstance(value, bool):
            return "expected true or false"
    elif kind == "string":
        if not isinstance(value, str):
            return "expected a string"
    elif kind == "binary":
        if not (isinstance(value, str) or (isinstance(value, list) and all(
                isinstance(b, int) and not isinstance(b, bool) and 0 <= b <= 255
                for b in value))):
            return "expected a string (its UTF-8 bytes) or a list of byte values 0..255"
    else:
        return "variables of this type cannot be set from a scenario"
    return None


def _fmi_value(var: Variable, value: Any) -> Any:
    """A checked scenario value as the backend takes it."""
    if var.kind == "real":
        return float(value)
    if var.kind == "integer":
        if isinstance(value, str):
            return var.enumeration[value]
        return int(value)
    if var.kind == "binary":
        return value.encode("utf-8") if isinstance(value, str) else bytes(value)
    return value
