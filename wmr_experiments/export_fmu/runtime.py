"""The FMU side of an export: runs inside the importing process, next to the slave class.

This file is copied into every exported FMU as ``resources/wmr_export/runtime.py`` and
loaded there by the slave script (``slaves/fmi2.py``, ``slaves/fmi3.py``), so it imports
only the standard library. :class:`SampledRuntime` is the component inside the FMU:
its parameters, inputs and outputs, and the sample grid of the timing rules that
:mod:`wmr_experiments.export_fmu` describes; :func:`load_bundled_class` imports the
component's class from the code bundled in ``resources/wmr_export/lib``.
"""

from __future__ import annotations

import copy
import importlib
import importlib.machinery
import importlib.util
import json
import math
import sys
from pathlib import Path
from typing import Any

__all__ = ["EXPORT_DIR", "EXPORT_FORMAT", "GRID_TOLERANCE", "SampledRuntime",
           "load_bundled_class", "register_variables", "slave_runtime"]

#: Folder below ``resources/`` that holds the export's data, runtime and bundled code.
EXPORT_DIR = "wmr_export"
#: Format of ``export.json``.
EXPORT_FORMAT = 1
#: Sample instants are matched to communication points within this fraction of ``T``.
GRID_TOLERANCE = 1e-6


class SampledRuntime:
    """The component inside the FMU: parameters, inputs, outputs and the sample grid.

    The PythonFMU (or PythonFMU3) slave class of the export holds one and forwards the
    FMI calls to it; the timing is that of :mod:`wmr_experiments.export_fmu`.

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
        a component without inputs (the timing of :mod:`wmr_experiments.export_fmu`)."""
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
            # The first sample reads the inputs as they stand now (the timing rules).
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
        if name.split(".")[0] not in self.tops:
            return None
        where = [self.lib] if "." not in name else path
        return importlib.machinery.PathFinder.find_spec(name, where)


# -- what the slave scripts share (PythonFMU and PythonFMU3 name their types apart) -------
def slave_runtime(slave, status: dict, default_experiment) -> SampledRuntime:
    """The runtime of the PythonFMU(3) ``slave`` (its FMU's ``resources``), logging
    through the slave with ``status`` (``"ok"``, ``"warning"``, ``"error"`` -> the
    package's status), and the slave's default experiment from ``export.json``
    (``default_experiment``: the package's ``DefaultExperiment`` class)."""
    rt = SampledRuntime(slave.resources, lambda message, level: slave.log(message,
                                                                          status[level]))
    de = rt.spec["default_experiment"]
    slave.default_experiment = default_experiment(start_time=de["start"],
                                                  stop_time=de["stop"], step_size=de["step"])
    return rt


def register_variables(slave, rt: SampledRuntime, types: dict, causality, variability) -> None:
    """Register ``rt``'s variables with ``slave``, in their order: ``types`` maps
    ``Real``, ``Integer``, ``Boolean``, ``String`` to the package's variable classes,
    ``causality`` and ``variability`` are its enumerations."""
    for v in rt.variables:
        var = types[v["type"]](v["name"], causality=getattr(causality, v["causality"]),
                               variability=getattr(variability, v["variability"]),
                               description=v["description"])
        var.getter = rt.getter(v["name"])
        var.setter = None if v["causality"] == "output" else rt.setter(v["name"])
        slave.register_variable(var, nested=False)
