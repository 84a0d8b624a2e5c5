"""``wmr-cosim export-fmu``: a Python component of a scenario as a co-simulation FMU.

Any component a scenario names by ``type = "module:Class"`` (the NMPC
``components.nmpc:NMPCController``, the LQR baseline, the reference
``components.references:ReferenceComponent``, a disturbance, a schedule) becomes an FMI
2.0 co-simulation FMU built with PythonFMU, or an FMI 3.0 one built with PythonFMU3
(``fmi_version=3``), with the scenario's parameters baked in: the component's
``parameters`` table plus the values of the scenario's ``[shared]`` table whose names
its constructor takes, exactly as the engine passes them.

What the FMU holds
------------------
- ``modelDescription.xml``: PythonFMU's, post-processed (see :func:`_finish_fmi2`) so
  that it passes ``fmpy.validation.validate_fmu`` and tells an importer what it needs:
  units (``UnitDefinitions`` and a ``unit`` on every variable whose unit is known),
  descriptions, ``DefaultExperiment`` (the scenario's start and stop time, the
  component's step as ``stepSize``), a ``ModelStructure`` that lists every output with
  ``dependencies=""`` (an output changes only in ``doStep``, never when an input is set,
  so it closes no algebraic loop) also as an ``InitialUnknown``, start values written
  with all 17 digits (PythonFMU writes 16, which does not give the same double back), and
  a ``VendorAnnotations`` entry naming the scenario, the component and its sample step.
  Scalar parameters are FMU parameters at their baked values: the leaves of the given
  values (``Np``, ``model.m_c``, ``trajectory.center[1]``, ``Q[2]``) and the
  constructor's scalar defaults; one named like an input or output is
  ``parameters.<name>`` (the disturbance's ``tau_d_v``).
- ``binaries/``: PythonFMU's export library under the model identifier.
- ``resources/``: the slave script, a copy of the ``pythonfmu`` runtime, and
  ``resources/wmr_export/``: ``export.json`` (the class, the baked parameters, the
  variables, the sample step), ``runtime.py`` (a copy of this file: the FMU side of the
  export is :class:`SampledRuntime` below) and ``lib/``: the project code the component
  imports, found by following its imports (the whole ``components`` package, and from
  ``fmus`` what it imports: ``fmus/plant_table.py`` with ``fmus/wmr/variables.toml``).
  The FMU loads that copy, not whatever ``components`` the importing process has: the
  bundled modules are imported while the host's modules of those names are set aside,
  and put back afterwards, so the FMU behaves like the version that exported it even in
  a process that has another version of the project loaded (our own master included).
- ``documentation/index.html``: these facts in short.

What it needs where it runs
---------------------------
PythonFMU's library does not contain a Python: it calls into the Python interpreter of
the importing process (``needsExecutionTool = true``), so the FMU runs in Python-based
importers (FMPy, libcosimpy, ecospy, this master) whose interpreter has the third-party
packages the bundled code imports installed: numpy, scipy, qpsolvers, clarabel and
control for the controllers (``export.json`` lists them with the versions of the
exporting machine, and the FMU says which are missing if one is). Python >= 3.10.

Timing (the same in every master)
---------------------------------
The FMU keeps the component's own sample grid ``t_k = t0 + k T`` (``T`` the
component's step in the scenario, ``t0`` the start time): stepped at any communication
step ``h`` it recomputes only at its sample instants, with a tolerance of ``1e-6 T``
for floating point, and holds its outputs in between.

- A component *with inputs* (a controller) samples at the ``doStep(t, h)`` whose
  interval ``[t, t + h)`` holds ``t_k``, from the inputs set before that step; the new
  outputs are read after the step, so they describe ``t + h`` like every FMU's: the
  controller's voltage reaches the plant one communication step later than in our
  master, where the in-process controller is sampled. Before its first sample's result
  its outputs are 0. Its first sample (``t0``) reads the inputs as they stood when
  initialisation ended, i.e. what the importer set in initialisation mode (libcosim and
  our master exchange the connected values there) or else the inputs' start values
  (which ``export-ssp`` gives in the SSV), not what an importer sets just before the
  first ``doStep``: FMPy's SSP simulation sets every connector to 0.0 then.
- A component *without inputs* (a reference, a disturbance, a schedule) needs nothing
  from the step, so it computes ahead: after ``doStep(t, h)`` its outputs are its sample
  at the last ``t_k <= t + h``, and after initialisation the one at ``t0``; it outputs
  exactly what the in-process component outputs at every communication point.
- A component with ``sampled = False`` is stepped as it is: ``do_step(t, h)``.

Example
-------
>>> from wmr_experiments.export_fmu import export_fmu                      # doctest: +SKIP
>>> export_fmu("scenarios/paper_case1.toml", "controller", "NMPC.fmu")     # doctest: +SKIP

This module imports only the standard library at its top: it is also the FMU's runtime.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import importlib.util
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

__all__ = ["EXPORT_DIR", "SampledRuntime", "builder", "export_fmu", "validate_fmu_file"]

#: Folder below ``resources/`` that holds the export's data, runtime and bundled code.
EXPORT_DIR = "wmr_export"
#: Format of ``export.json``.
EXPORT_FORMAT = 1
#: Sample instants are matched to communication points within this fraction of ``T``.
GRID_TOLERANCE = 1e-6
#: Top-level packages of the project that a bundle may carry.
PROJECT_PACKAGES = ("components", "fmus", "orchestrator")
#: Data files of bundled packages (relative to the package) that the code reads.
PACKAGE_DATA = {"fmus": ("wmr/variables.toml",), "components": ("fuzzy_native.c",)}

_FMI_TYPES = {"real": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"}
_ZERO = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}


# =====================================================================================
# The FMU side: runs inside the importing process, next to the PythonFMU slave class.
# =====================================================================================

class SampledRuntime:
    """The component inside the FMU: parameters, inputs, outputs and the sample grid.

    The PythonFMU (or PythonFMU3) slave class written by :func:`export_fmu` holds one
    and forwards the FMI calls to it; the timing is the module docstring's.

    Parameters
    ----------
    resources : str or Path
        The FMU's ``resources`` folder.
    log : callable, optional
        ``log(message, level)`` with ``level`` ``"ok"``, ``"warning"`` or ``"error"``:
        the FMU's logger.

    Attributes
    ----------
    variables : list of dict
        ``name``, ``type`` (``Real``, ``Integer``, ``Boolean``, ``String``),
        ``causality`` (``parameter``, ``input``, ``output``), ``description``, ``start``.
    """

    def __init__(self, resources: str | Path, log=None) -> None:
        self.folder = Path(resources) / EXPORT_DIR
        self.spec = json.loads((self.folder / "export.json").read_text(encoding="utf-8"))
        if self.spec.get("format") != EXPORT_FORMAT:
            raise RuntimeError(f"{self.folder / 'export.json'}: format "
                               f"{self.spec.get('format')!r}, this runtime reads "
                               f"{EXPORT_FORMAT}")
        self._log = log or (lambda message, level: None)
        self.T = float(self.spec["sample_step"])
        self.start_time = float(self.spec.get("start_time", 0.0))
        self.variables = self.spec["variables"]
        self.values: dict[str, Any] = {v["name"]: v["start"] for v in self.variables}
        self._inputs = [v["name"] for v in self.variables if v["causality"] == "input"]
        self._outputs = [v["name"] for v in self.variables if v["causality"] == "output"]
        self.component = None
        self._next_k = 0
        self._latched: dict[str, Any] | None = None
        self._seen_events = 0
        self._warned_grid = False

    # -- variable access (the slave's getters and setters) ----------------------------
    def getter(self, name: str):
        """A function returning the current value of variable ``name``."""
        values = self.values
        return lambda: values[name]

    def setter(self, name: str):
        """A function setting variable ``name``."""
        values = self.values
        kind = next(v["type"] for v in self.variables if v["name"] == name)
        cast = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind]

        def set_value(value) -> None:
            values[name] = cast(value)

        return set_value

    # -- life cycle ------------------------------------------------------------------
    def setup(self, start_time: float) -> None:
        """The importer's start time (s), from ``setupExperiment`` or
        ``fmi3EnterInitializationMode``."""
        if start_time is not None and math.isfinite(start_time):
            self.start_time = float(start_time)

    def exit_initialization(self) -> None:
        """Build the component with the parameters as set, and take the first sample of
        a component without inputs (module docstring)."""
        try:
            self._start()
        except Exception as exc:
            self._log(f"{type(exc).__name__}: {exc}", "error")
            raise

    def _start(self) -> None:
        spec = self.spec
        params = copy.deepcopy(spec["parameters"])
        for p in spec["exposed"]:
            value = self.values[p["name"]]
            if value != p["start"]:
                _assign(params, p["path"], value)
        cls = load_bundled_class(self.folder, spec["module"], spec["class"],
                                 spec["packages"], spec.get("requires", {}))
        comp = cls(**params)
        if list(comp.inputs) != self._inputs or list(comp.outputs) != self._outputs:
            raise RuntimeError(f"{spec['type']}: inputs {list(comp.inputs)} and outputs "
                               f"{list(comp.outputs)} differ from the exported ones "
                               f"{self._inputs}, {self._outputs}")
        self.component = comp
        t0 = self.start_time
        comp.initialize(t0, self.T)
        self._next_k = 0
        if not spec["sampled"]:
            self._read_outputs()
        elif self._inputs:
            # The first sample reads the inputs as they stand now (module docstring).
            self._latched = {n: self.values[n] for n in self._inputs}
        else:
            self._sample(0, t0, None)
            self._next_k = 1

    def do_step(self, t: float, h: float) -> bool:
        """One communication step from ``t`` over ``h`` (s); True on success."""
        try:
            self._step(float(t), float(h))
        except Exception as exc:
            self._log(f"doStep({t}, {h}): {type(exc).__name__}: {exc}", "error")
            raise
        return True

    def _step(self, t: float, h: float) -> None:
        comp = self.component
        if comp is None:
            raise RuntimeError("doStep before initialisation ended")
        if not self.spec["sampled"]:
            comp.set_inputs({n: self.values[n] for n in self._inputs})
            comp.do_step(t, h)
            self._read_outputs()
            self._forward_events()
            return
        T, t0 = self.T, self.start_time
        tol = GRID_TOLERANCE * T
        computed = 0
        if self._inputs:
            # Instants in [t, t + h): sampled from the inputs set before this step.
            while True:
                k = self._next_k
                s = _instant(t0, T, k)
                if s >= t + h - tol:
                    break
                if s < t - tol and not self._warned_grid:
                    self._warned_grid = True
                    self._log(f"the sample at t = {s:.9g} s falls before this step's "
                              f"start {t:.9g} s (the importer skipped it); it is taken "
                              "now", "warning")
                inputs = self._latched if k == 0 else None
                self._sample(k, s, inputs)
                self._next_k = k + 1
                computed += 1
        else:
            # Instants in (t, t + h]: no inputs needed, so computed ahead.
            while True:
                k = self._next_k
                s = _instant(t0, T, k)
                if s > t + h + tol:
                    break
                self._sample(k, s, None)
                self._next_k = k + 1
                computed += 1
        if computed > 1 and not self._warned_grid:
            self._warned_grid = True
            self._log(f"communication step {h:.9g} s spans {computed} samples of "
                      f"{T:.9g} s; all but the last one's outputs are never seen",
                      "warning")

    def _sample(self, k: int, s: float, inputs: dict[str, Any] | None) -> None:
        comp = self.component
        if self._inputs:
            comp.set_inputs(inputs if inputs is not None
                            else {n: self.values[n] for n in self._inputs})
        comp.do_step(s, self.T)
        self._read_outputs()
        self._forward_events()

    def _read_outputs(self) -> None:
        outs = self.component.get_outputs()
        for name in self._outputs:
            self.values[name] = outs[name]

    def _forward_events(self) -> None:
        events = getattr(self.component, "events", None)
        if not events:
            self._seen_events = 0
            return
        if len(events) < self._seen_events:
            self._seen_events = 0
        for ev in list(events)[self._seen_events:]:
            if isinstance(ev, dict):
                text = (f"t = {ev.get('time', '?')}: {ev.get('kind', 'event')}: "
                        f"{ev.get('message', '')}")
            else:
                text = str(ev)
            self._log(text, "warning")
        self._seen_events = len(events)

    def terminate(self) -> None:
        """Release the component."""
        comp, self.component = self.component, None
        if comp is not None:
            comp.terminate()


def _instant(t0: float, T: float, k: int) -> float:
    """The ``k``-th sample instant (s), computed afresh (no accumulated rounding)."""
    return t0 + k * T


def _assign(params: dict, path: list, value: Any) -> None:
    """Set ``value`` at ``path`` (keys and 0-based indices) in nested ``params``."""
    node: Any = params
    for i, key in enumerate(path[:-1]):
        nxt = path[i + 1]
        if isinstance(node, dict) and key not in node:
            node[key] = [] if isinstance(nxt, int) else {}
        node = node[key]
    node[path[-1]] = value


def load_bundled_class(folder: Path, module: str, attr: str, packages: list[str],
                       requires: dict[str, str] | None = None) -> type:
    """The class ``module:attr`` imported from the bundle ``folder / "lib"``.

    The host's modules of the bundled top-level ``packages`` are set aside while the
    bundle is imported and put back afterwards, so that the FMU runs its own copy of
    the code whatever the importing process has loaded. The loaded class keeps its own
    module objects; a second call for the same bundle returns the same class.

    Raises
    ------
    RuntimeError
        When a third-party package of ``requires`` cannot be imported.
    """
    lib = str(Path(folder) / "lib")
    key = (lib, module, attr)
    cached = _BUNDLES.get(key)
    if cached is not None:
        return cached
    missing = []
    for name in requires or {}:
        if importlib.util.find_spec(name) is None:
            missing.append(name)
    if missing:
        raise RuntimeError(f"this FMU runs Python code that needs {sorted(requires)} in the "
                           f"importing Python ({sys.executable}); missing: {missing} "
                           f"(pip install {' '.join(missing)})")
    tops = set(packages)
    saved = {n: m for n, m in sys.modules.items() if n.split(".")[0] in tops}
    for n in saved:
        del sys.modules[n]
    finder = _BundleFinder(lib, tops)
    sys.meta_path.insert(0, finder)
    try:
        cls = getattr(importlib.import_module(module), attr)
    finally:
        try:
            sys.meta_path.remove(finder)
        except ValueError:
            pass
        for n in [n for n in sys.modules if n.split(".")[0] in tops]:
            del sys.modules[n]
        sys.modules.update(saved)
    _BUNDLES[key] = cls
    return cls


_BUNDLES: dict[tuple[str, str, str], type] = {}


class _BundleFinder:
    """Finds the bundled top-level packages (and their modules) in the bundle only, ahead
    of every other finder (an editable install's finder, say), while they are loaded."""

    def __init__(self, lib: str, tops: set[str]) -> None:
        self.lib = lib
        self.tops = tops

    def find_spec(self, name, path=None, target=None):
        import importlib.machinery

        if name.split(".")[0] not in self.tops:
            return None
        where = [self.lib] if "." not in name else path
        return importlib.machinery.PathFinder.find_spec(name, where)


# =====================================================================================
# The exporter.
# =====================================================================================

#: Units of parameters by their leaf name (the plant table gives those of ``model.*``).
_PARAMETER_UNITS = {"T": "s", "u_min": "V", "u_max": "V", "t_on": "s", "tau_d_v": "N",
                    "tau_d_w": "N.m", "times": "s", "h_max": "s", "jac_h_max": "s"}
_TRAJECTORY_UNITS = {"center": "m", "start": "m", "radius": "m", "amplitude": "m",
                     "omega": "rad/s", "phase": "rad", "heading": "rad", "speed": "m/s"}

_SLAVE_FMI2 = '''\
"""PythonFMU slave: {type_path} as component {name!r} of {scenario!r}.

Written by wmr-cosim export-fmu; the work is done by {export_dir}/runtime.py (see there).
"""

import importlib.util
import os
import sys

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

_RUNTIME = "{module}_runtime"
_TYPES = {{"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}}
_STATUS = {{"ok": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}}


def _runtime(resources):
    mod = sys.modules.get(_RUNTIME)
    if mod is None:
        path = os.path.join(resources, "{export_dir}", "runtime.py")
        spec = importlib.util.spec_from_file_location(_RUNTIME, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[_RUNTIME] = mod
        spec.loader.exec_module(mod)
    return mod


class {cls}(Fmi2Slave):
    author = "wmr-cosim export-fmu"
    description = {description!r}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._rt = _runtime(self.resources).SampledRuntime(
            self.resources, lambda message, level: self.log(message, _STATUS[level]))
        de = self._rt.spec["default_experiment"]
        self.default_experiment = DefaultExperiment(start_time=de["start"],
                                                    stop_time=de["stop"],
                                                    step_size=de["step"])
        for v in self._rt.variables:
            causality = getattr(Fmi2Causality, v["causality"])
            variability = getattr(Fmi2Variability, v["variability"])
            setter = None if v["causality"] == "output" else self._rt.setter(v["name"])
            self.register_variable(_TYPES[v["type"]](
                v["name"], causality=causality, variability=variability,
                description=v["description"], getter=self._rt.getter(v["name"]),
                setter=setter), nested=False)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._rt.setup(start_time)

    def exit_initialization_mode(self):
        self._rt.exit_initialization()

    def do_step(self, current_time, step_size):
        return self._rt.do_step(current_time, step_size)

    def terminate(self):
        self._rt.terminate()
'''

_SLAVE_FMI3 = '''\
"""PythonFMU3 slave: {type_path} as component {name!r} of {scenario!r}.

Written by wmr-cosim export-fmu; the work is done by {export_dir}/runtime.py (see there).
"""

import importlib.util
import os
import sys

from pythonfmu3 import Boolean, Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64, Int32
from pythonfmu3 import String
from pythonfmu3.default_experiment import DefaultExperiment
from pythonfmu3.enums import Fmi3Status

_RUNTIME = "{module}_runtime"
_TYPES = {{"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}}
_STATUS = {{"ok": Fmi3Status.ok, "warning": Fmi3Status.warning, "error": Fmi3Status.error}}


def _runtime(resources):
    mod = sys.modules.get(_RUNTIME)
    if mod is None:
        path = os.path.join(resources, "{export_dir}", "runtime.py")
        spec = importlib.util.spec_from_file_location(_RUNTIME, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[_RUNTIME] = mod
        spec.loader.exec_module(mod)
    return mod


class {cls}(Fmi3Slave):
    author = "wmr-cosim export-fmu"
    description = {description!r}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._rt = _runtime(self.resources).SampledRuntime(
            self.resources, lambda message, level: self.log(message, _STATUS[level]))
        de = self._rt.spec["default_experiment"]
        self.default_experiment = DefaultExperiment(start_time=de["start"],
                                                    stop_time=de["stop"],
                                                    step_size=de["step"])
        self.time = de["start"]
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time"), nested=False)
        for v in self._rt.variables:
            causality = getattr(Fmi3Causality, v["causality"])
            variability = getattr(Fmi3Variability, v["variability"])
            setter = None if v["causality"] == "output" else self._rt.setter(v["name"])
            var = _TYPES[v["type"]](v["name"], causality=causality, variability=variability,
                                    description=v["description"])
            var.getter = self._rt.getter(v["name"])
            var.setter = setter
            self.register_variable(var, nested=False)

    def setup_experiment(self, start_time):
        self._rt.setup(start_time)

    def enter_initialization_mode(self):
        pass

    def exit_initialization_mode(self):
        self._rt.exit_initialization()

    def do_step(self, current_time, step_size):
        ok = self._rt.do_step(current_time, step_size)
        self.time = current_time + step_size
        return ok

    def terminate(self):
        self._rt.terminate()
'''


def export_fmu(scenario, component: str, out: str | Path, overrides=(), fmi_version: int = 2,
               model_identifier: str | None = None, allow_modules=()) -> Path:
    """Export ``component`` of ``scenario`` as a co-simulation FMU (module docstring).

    Parameters
    ----------
    scenario : str, Path or orchestrator.scenario.Scenario
        A scenario file (or a shipped scenario's name), or a loaded scenario.
    component : str
        The component's name in the scenario; it must have ``type = "module:Class"``.
    out : str or Path
        The ``.fmu`` file to write (its folder is created).
    overrides : sequence of str
        ``--set`` values applied to the scenario file first.
    fmi_version : int
        2 (PythonFMU) or 3 (PythonFMU3).
    model_identifier : str, optional
        Default: the component's name.
    allow_modules : iterable of path
        Folders whose modules the component's ``type`` may name (as ``run --allow-module``).

    Returns
    -------
    Path
        The FMU, validated with ``fmpy.validation.validate_fmu``.

    Raises
    ------
    orchestrator.errors.MissingExtra
        Without PythonFMU (PythonFMU3 for FMI 3), before anything is built.
    orchestrator.errors.ScenarioError
        For a component that cannot be exported (unknown, an FMU, refusing its
        parameters, a parameter named like an input or output).
    RuntimeError
        When the FMU PythonFMU built does not validate.
    """
    from orchestrator.errors import ScenarioError
    from orchestrator.python_component import load_python_component, named_parameters, resolve_class
    from orchestrator.scenario import Scenario, load_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, list(overrides))
    spec = sc.components.get(component)
    if spec is None:
        raise ScenarioError(sc.source, "--component", f"no component {component!r}; expected "
                            f"one of {list(sc.components)}")
    key = f"components.{component}"
    if spec.kind != "python":
        raise ScenarioError(sc.source, f"{key}.fmu", f"{component!r} is an FMU already "
                            f"({spec.target}); export-fmu exports Python components")
    if fmi_version not in (2, 3):
        raise ScenarioError("--fmi-version", "", f"expected 2 or 3, got {fmi_version!r}")
    builder(fmi_version)  # before anything is built or written
    cls = resolve_class(spec.target, component, sc.source, allow_modules)
    params = dict(spec.parameters)
    takes = named_parameters(cls)
    for k, v in sc.shared.items():
        if k in takes and k not in params:
            params[k] = copy.deepcopy(v)
    obj = load_python_component(spec.target, params, component, sc.source, allow_modules)
    try:
        inputs, outputs = list(obj.inputs), list(obj.outputs)
        kinds = dict(getattr(obj, "kinds", None) or {})
        sampled = bool(getattr(obj, "sampled", True))
        doc = (cls.__doc__ or "").strip().splitlines()
    finally:
        obj.terminate()
    ident = model_identifier or component
    if not ident.isidentifier():
        raise ScenarioError("--model-identifier", "", f"{ident!r} is not an identifier")
    variables, exposed = _variables(sc, component, cls, params, inputs, outputs, kinds, sampled)
    module, attr = spec.target.split(":")
    bundle = _bundle_files(module)
    requires = _third_party(bundle)
    summary = doc[0] if doc else spec.target
    description = (f"{summary} ({spec.target}, component {component!r} of scenario "
                   f"{sc.name!r}; {'sampled every' if sampled else 'step'} {spec.step:g} s)")
    export = {
        "format": EXPORT_FORMAT, "type": spec.target, "module": module, "class": attr,
        "component": component, "scenario": sc.name, "scenario_source": sc.source,
        "sample_step": spec.step, "sampled": sampled, "start_time": sc.start_time,
        "default_experiment": {"start": sc.start_time, "stop": sc.stop_time,
                               "step": spec.step},
        "parameters": params, "exposed": exposed, "variables": variables,
        "packages": sorted({p.split("/")[0].removesuffix(".py") for p in bundle}),
        "requires": requires,
        "fmi_version": fmi_version,
    }
    blob = json.dumps(export, sort_keys=True, default=str)
    digest = hashlib.sha256(blob.encode() + b"".join(
        (_source_root(p) / p).read_bytes() for p in sorted(bundle))).hexdigest()[:12]
    py_module = f"wmr_{re.sub(r'[^A-Za-z0-9_]', '_', component)}_{digest}"
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return _build(out, ident, py_module, export, bundle, description, fmi_version)


def _variables(sc, component, cls, params, inputs, outputs, kinds, sampled):
    """The FMU's variables (parameters, inputs, outputs) and the exposed parameters."""
    from fmus.plant_table import table
    from orchestrator.errors import ScenarioError

    plant = {v.name: v for v in table().variables}
    variables, exposed = [], []
    names = set(inputs) | set(outputs)
    for name, path, value, given in _leaves(cls, params):
        if name in names:
            # A parameter named like an input or output (StepDisturbance's tau_d_v).
            name = f"parameters.{name}"
        if name in names or any(v["name"] == name for v in variables):
            raise ScenarioError(sc.source, f"components.{component}.parameters.{path[0]}",
                                f"parameter {name!r} clashes with another variable of the "
                                "FMU")
        ftype = _fmi_type(value)
        origin = "scenario value" if given else "the class's default"
        variables.append({"name": name, "type": ftype, "causality": "parameter",
                          "variability": "fixed", "start": value,
                          "unit": _parameter_unit(path, plant) if ftype == "Real" else "",
                          "description": f"parameter {name} of {cls.__name__} ({origin}; "
                                         "as exported)"})
        exposed.append({"name": name, "path": path, "start": value})
    for causality, group in (("input", inputs), ("output", outputs)):
        for name in group:
            kind = kinds.get(name, "real")
            ftype = _FMI_TYPES.get(kind)
            if ftype is None:
                raise ScenarioError(sc.source, f"components.{component}.type",
                                    f"{name!r} is of kind {kind!r}; an FMU variable is "
                                    "real, integer, boolean or string")
            p = plant.get(name)
            what = p.description if p is not None and p.description else name
            if causality == "output":
                held = "held between samples" if sampled else "at the step's end"
                desc = f"{what} ({held})"
            else:
                desc = f"{what} (measured)" if sampled else what
            variables.append({
                "name": name, "type": ftype, "causality": causality,
                "variability": "discrete" if (causality == "output" and sampled
                                              or ftype != "Real") else "continuous",
                "start": _ZERO[ftype], "unit": p.unit if p is not None and ftype == "Real"
                else "", "description": desc})
    return variables, exposed


def _leaves(cls, params):
    """``(FMU name, path, value, given)`` of every scalar parameter: the leaves of the
    given (nested) values and the scalar defaults of the constructor not given."""
    import inspect

    def walk(value, name, path):
        if isinstance(value, dict):
            for k, v in value.items():
                if isinstance(k, str) and re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", k):
                    yield from walk(v, f"{name}.{k}" if name else k, [*path, k])
        elif isinstance(value, list):
            for i, v in enumerate(value):
                if isinstance(v, list):
                    for j, w in enumerate(v):
                        if _scalar(w):
                            yield f"{name}[{i + 1},{j + 1}]", [*path, i, j], w
                elif _scalar(v):
                    yield f"{name}[{i + 1}]", [*path, i], v
        elif _scalar(value):
            yield name, path, value

    out = []
    for k, v in params.items():
        out += [(n, p, x, True) for n, p, x in walk(v, k, [k])]
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        sig = None
    if sig is not None:
        for p in sig.parameters.values():
            if p.name in params or p.default is inspect.Parameter.empty:
                continue
            if _scalar(p.default) and p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                                 inspect.Parameter.KEYWORD_ONLY):
                out.append((p.name, [p.name], p.default, False))
    return out


def _scalar(v) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, bool) or isinstance(v, str):
        return True
    return isinstance(v, int) and -2**31 <= v < 2**31


def _fmi_type(v) -> str:
    if isinstance(v, bool):
        return "Boolean"
    if isinstance(v, int):
        return "Integer"
    if isinstance(v, float):
        return "Real"
    return "String"


def _parameter_unit(path: list, plant: dict) -> str:
    if not isinstance(path[-1], str) and len(path) >= 2:
        leaf = path[-2] if isinstance(path[-2], str) else ""
    else:
        leaf = path[-1]
    if path[0] in ("model", "oracle_model") and leaf in plant:
        return plant[leaf].unit
    if path[0] == "trajectory":
        return _TRAJECTORY_UNITS.get(leaf, "")
    return _PARAMETER_UNITS.get(leaf, "")


def _project_root() -> Path:
    return Path(__file__).resolve().parent.parent


def _source_root(rel: str) -> Path:
    """The folder that ``rel`` (a bundle path like ``components/nmpc.py``) is relative to."""
    top = rel.split("/")[0].removesuffix(".py")
    spec = importlib.util.find_spec(top)
    if spec is None or not spec.origin:
        raise RuntimeError(f"cannot find the project package {top!r} to bundle")
    origin = Path(spec.origin).resolve()
    return origin.parent.parent if origin.name == "__init__.py" else origin.parent


def _module_file(name: str) -> tuple[str, Path] | None:
    """``(bundle path, file)`` of a project module, or None when it is not one."""
    top = name.split(".")[0]
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    origin = Path(spec.origin).resolve()
    root = _source_root(top)
    try:
        rel = origin.relative_to(root).as_posix()
    except ValueError:
        return None
    return rel, origin


def _bundle_files(module: str) -> list[str]:
    """Bundle paths (relative to their source root) of the project code ``module``
    imports: its package (for ``components``: the whole package), the project modules
    it imports, transitively, each package's ``__init__.py`` and its data files."""
    import ast

    top = module.split(".")[0]
    tops = set(PROJECT_PACKAGES) | {top}
    files: dict[str, Path] = {}
    todo = [module]
    if top == "components":
        root = _source_root("components") / "components"
        todo += [f"components.{p.stem}" for p in sorted(root.glob("*.py"))
                 if p.stem != "__init__"]
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        found = _module_file(name)
        if found is None:
            continue
        rel, path = found
        files[rel] = path
        parts = name.split(".")
        for i in range(1, len(parts)):
            todo.append(".".join(parts[:i]))
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            todo += [t for t in targets if t.split(".")[0] in tops]
    out = set(files)
    for rel in list(files):
        pkg = rel.split("/")[0]
        for data in PACKAGE_DATA.get(pkg, ()):
            if (_source_root(pkg) / pkg / data).is_file():
                out.add(f"{pkg}/{data}")
    return sorted(out)


def _third_party(bundle: list[str]) -> dict[str, str]:
    """Third-party top-level packages the bundled code imports, with their versions."""
    import ast
    from importlib import metadata

    names: set[str] = set()
    for rel in bundle:
        if not rel.endswith(".py"):
            continue
        tree = ast.parse((_source_root(rel) / rel).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    std = set(getattr(sys, "stdlib_module_names", ()))
    own = {r.split("/")[0].removesuffix(".py") for r in bundle}
    out = {}
    dists = None
    for n in sorted(names - std - own - {"__future__"}):
        if n in ("tomli",) and sys.version_info >= (3, 11):
            continue
        if importlib.util.find_spec(n) is None:
            continue
        try:
            out[n] = metadata.version(n)
            continue
        except metadata.PackageNotFoundError:
            pass
        if dists is None:
            dists = metadata.packages_distributions()
        out[n] = ""
        for d in dists.get(n, []):
            try:
                out[n] = metadata.version(d)
                break
            except metadata.PackageNotFoundError:
                continue
    return out


def builder(fmi_version: int = 2, what: str | None = None):
    """PythonFMU's (FMI 2) or PythonFMU3's (FMI 3) ``FmuBuilder`` class.

    Parameters
    ----------
    fmi_version : int
        2 or 3.
    what : str, optional
        The command that needs it, for the message (default: ``export-fmu``).

    Raises
    ------
    MissingExtra
        When that package is not installed (the ``interop`` extra).
    """
    from orchestrator.errors import MissingExtra

    try:
        if fmi_version == 2:
            from pythonfmu.builder import FmuBuilder
        else:
            from pythonfmu3.builder import FmuBuilder
    except ImportError:
        if what is None:
            what = "export-fmu" if fmi_version == 2 else "export-fmu --fmi-version 3"
        raise MissingExtra(what, "PythonFMU" if fmi_version == 2 else "PythonFMU3",
                           "interop") from None
    return FmuBuilder


def _build(out: Path, ident: str, py_module: str, export: dict, bundle: list[str],
           description: str, fmi_version: int) -> Path:
    import shutil
    import tempfile

    FmuBuilder = builder(fmi_version)
    template = _SLAVE_FMI2 if fmi_version == 2 else _SLAVE_FMI3
    with tempfile.TemporaryDirectory(prefix="wmr-export-") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{py_module}.py"
        script.write_text(template.format(
            type_path=export["type"], name=export["component"], scenario=export["scenario"],
            export_dir=EXPORT_DIR, module=py_module, cls=ident, description=description),
            encoding="utf-8")
        folder = tmp / EXPORT_DIR
        (folder / "lib").mkdir(parents=True)
        for rel in bundle:
            target = folder / "lib" / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(_source_root(rel) / rel, target)
        shutil.copyfile(Path(__file__).resolve(), folder / "runtime.py")
        (folder / "export.json").write_text(json.dumps(export, indent=1, default=str) + "\n",
                                            encoding="utf-8")
        built_dir = tmp / "built"
        saved_path = list(sys.path)
        saved = {n: sys.modules.pop(n) for n in (py_module, f"{py_module}_runtime")
                 if n in sys.modules}
        try:
            built = Path(FmuBuilder.build_FMU(script, dest=built_dir, project_files=[folder]))
        except Exception as exc:  # noqa: BLE001 - re-raised with context
            raise RuntimeError(f"PythonFMU failed to build {out.name}: "
                               f"{type(exc).__name__}: {exc}") from exc
        finally:
            sys.path[:] = saved_path
            for n in (py_module, f"{py_module}_runtime"):
                sys.modules.pop(n, None)
            sys.modules.update(saved)
        _finish(built, export, description, fmi_version)
        tmp_out = out.with_name(out.name + ".tmp")
        shutil.copyfile(built, tmp_out)
        tmp_out.replace(out)
    problems = validate_fmu_file(out)
    if problems:
        raise RuntimeError(f"the exported {out} does not validate: " + "; ".join(problems))
    return out


def validate_fmu_file(path: str | Path) -> list[str]:
    """``fmpy.validation.validate_fmu`` on ``path``: the problems, empty when valid."""
    from fmpy.validation import validate_fmu

    return [str(p) for p in validate_fmu(str(path))]


def _finish(fmu: Path, export: dict, description: str, fmi_version: int) -> None:
    """Post-process the model description PythonFMU(3) wrote (module docstring) and add
    ``documentation/index.html``, in place."""
    import xml.etree.ElementTree as ET
    import zipfile

    with zipfile.ZipFile(fmu) as zf:
        members = [(info, zf.read(info)) for info in zf.infolist()]
    names = [info.filename for info, _ in members]
    index = names.index("modelDescription.xml")
    root = ET.fromstring(members[index][1])
    if fmi_version == 2:
        _finish_fmi2(root, export, description)
    else:
        _finish_fmi3(root, export, description)
    ET.indent(root, space="  ")
    text = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    members[index] = (members[index][0], text)
    doc = _documentation(export, description).encode("utf-8")
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in members:
            if info.filename == "documentation/index.html":
                continue
            zf.writestr(info, data)
        zf.writestr("documentation/index.html", doc)
    tmp.replace(fmu)


def _units_used(export: dict) -> list[str]:
    from fmus.plant_table import table

    units = table().units
    used = []
    for v in export["variables"]:
        u = v.get("unit")
        if u and u in units and u not in used:
            used.append(u)
    return used


def _unit_elements(parent, export: dict, fmi3: bool) -> None:
    import xml.etree.ElementTree as ET

    from fmus.plant_table import table

    units = table().units
    for u in _units_used(export):
        unit = ET.SubElement(parent, "Unit", name=u)
        ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in units[u].items()})


def _start_text(v: dict) -> str | None:
    value = v["start"]
    if v["type"] == "Real":
        return repr(float(value))
    if v["type"] == "Boolean":
        return "true" if value else "false"
    return str(value)


def _vendor(root, export: dict) -> Any:
    import xml.etree.ElementTree as ET

    tool = ET.Element("Tool", name="wmr-cosim")
    ET.SubElement(tool, "Export", {
        "type": export["type"], "component": export["component"],
        "scenario": export["scenario"], "sampleStep": repr(export["sample_step"]),
        "sampled": "true" if export["sampled"] else "false",
        "timing": ("samples at t0 + k*sampleStep; outputs after the doStep that holds a "
                   "sample instant (inputs) or computed ahead (no inputs)")})
    return tool


def _finish_fmi2(root, export: dict, description: str) -> None:
    import xml.etree.ElementTree as ET

    root.set("description", description)
    root.set("author", "wmr-cosim export-fmu")
    root.set("generationTool", f"wmr-cosim export-fmu ({root.get('generationTool', '')})")
    children = list(root)
    cs = root.find("CoSimulation")
    pos = children.index(cs) + 1
    if _units_used(export) and root.find("UnitDefinitions") is None:
        unit_defs = ET.Element("UnitDefinitions")
        _unit_elements(unit_defs, export, fmi3=False)
        root.insert(pos, unit_defs)
    if root.find("VendorAnnotations") is None:
        va = ET.Element("VendorAnnotations")
        va.append(_vendor(root, export))
        mv = list(root).index(root.find("ModelVariables"))
        root.insert(mv, va)
    by_name = {v["name"]: v for v in export["variables"]}
    outputs = []
    for i, sv in enumerate(root.find("ModelVariables").findall("ScalarVariable"), start=1):
        v = by_name[sv.get("name")]
        typ = sv[0]
        if v.get("unit") and typ.tag == "Real":
            typ.set("unit", v["unit"])
        if v["causality"] in ("parameter", "input"):
            typ.set("start", _start_text(v))
        if v["causality"] == "output":
            outputs.append(i)
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    if outputs:
        out_el = ET.SubElement(ms, "Outputs")
        init_el = ET.SubElement(ms, "InitialUnknowns")
        for i in outputs:
            ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
            ET.SubElement(init_el, "Unknown", index=str(i), dependencies="")


def _finish_fmi3(root, export: dict, description: str) -> None:
    import xml.etree.ElementTree as ET

    root.set("description", description)
    root.set("author", "wmr-cosim export-fmu")
    root.set("generationTool", f"wmr-cosim export-fmu ({root.get('generationTool', '')})")
    cs = root.find("CoSimulation")
    # PythonFMU3 0.3.4 writes the last option's value for every co-simulation flag; the
    # runtime takes any communication step.
    cs.set("canHandleVariableCommunicationStepSize", "true")
    pos = list(root).index(cs) + 1
    if _units_used(export) and root.find("UnitDefinitions") is None:
        unit_defs = ET.Element("UnitDefinitions")
        _unit_elements(unit_defs, export, fmi3=True)
        root.insert(pos, unit_defs)
    by_name = {v["name"]: v for v in export["variables"]}
    outputs = []
    for var in root.find("ModelVariables"):
        v = by_name.get(var.get("name"))
        if v is None:
            continue
        if v.get("unit") and var.tag == "Float64":
            var.set("unit", v["unit"])
        if v["causality"] in ("parameter", "input"):
            if var.tag == "String":
                var.attrib.pop("start", None)
                for child in list(var):
                    var.remove(child)
                ET.SubElement(var, "Start", value=_start_text(v))
            else:
                var.set("start", _start_text(v))
        if v["causality"] == "output":
            outputs.append(var.get("valueReference"))
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    for vr in outputs:
        ET.SubElement(ms, "Output", valueReference=vr, dependencies="")
    for vr in outputs:
        ET.SubElement(ms, "InitialUnknown", valueReference=vr, dependencies="")


def _documentation(export: dict, description: str) -> str:
    import html

    rows = "".join(f"<tr><td>{html.escape(v['name'])}</td><td>{v['causality']}</td>"
                   f"<td>{v['type']}</td><td>{html.escape(v.get('unit') or '')}</td>"
                   f"<td>{html.escape(v['description'])}</td></tr>"
                   for v in export["variables"])
    req = ", ".join(f"{k} {v}".strip() for k, v in export["requires"].items()) or "none"
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(export['component'])}</title></head>
<body>
<h1>{html.escape(export['component'])}: {html.escape(export['type'])}</h1>
<p>{html.escape(description)}</p>
<p>Exported by <code>wmr-cosim export-fmu</code> from scenario
<code>{html.escape(export['scenario'])}</code>, with its parameters baked in.</p>
<h2>Timing</h2>
<p>The component keeps its own sample grid t0 + k &times; {export['sample_step']!r} s. With
inputs, it samples in the doStep whose interval holds an instant, from the inputs set
before it, and its new outputs appear after that step (one communication step later than a
sampled component in wmr-cosim's master); its outputs are 0 until then, and its first sample
reads the inputs as they stood when initialisation ended. Without inputs, it computes ahead:
after each doStep its outputs are the sample at the last instant up to the step's end.</p>
<h2>Requirements</h2>
<p>The FMU runs Python in the importing process (needsExecutionTool): Python &gt;= 3.10 with
{html.escape(req)} installed (versions of the exporting machine). The project code it runs
is in <code>resources/{EXPORT_DIR}/lib</code>.</p>
<h2>Variables</h2>
<table border="1"><tr><th>name</th><th>causality</th><th>type</th><th>unit</th>
<th>description</th></tr>{rows}</table>
</body></html>
"""
