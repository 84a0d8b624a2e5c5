"""The PythonFMU3 slave of a component exported by ``wmr-cosim export-fmu``.

Copied into every FMU as ``resources/<module>.py``, with the class ``ExportedComponent``
renamed to the FMU's model identifier. The work is done by
``resources/wmr_export/runtime.py`` (``SampledRuntime``), and
``resources/wmr_export/export.json`` says what the component is.
"""

import importlib.util
import os
import sys

from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability, Int32, String
from pythonfmu3.default_experiment import DefaultExperiment
from pythonfmu3.enums import Fmi3Status

_RUNTIME = f"{__name__}_runtime"
_TYPES = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}
_STATUS = {"ok": Fmi3Status.ok, "warning": Fmi3Status.warning, "error": Fmi3Status.error}


def _runtime(resources):
    mod = sys.modules.get(_RUNTIME)
    if mod is None:
        path = os.path.join(resources, "wmr_export", "runtime.py")
        spec = importlib.util.spec_from_file_location(_RUNTIME, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[_RUNTIME] = mod
        spec.loader.exec_module(mod)
    return mod


class ExportedComponent(Fmi3Slave):
    author = "wmr-cosim export-fmu"
    description = "a component exported by wmr-cosim export-fmu"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        rt = _runtime(self.resources)
        self._rt = rt.slave_runtime(self, _STATUS, DefaultExperiment)
        self.time = self._rt.spec["default_experiment"]["start"]
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time"), nested=False)
        rt.register_variables(self, self._rt, _TYPES, Fmi3Causality, Fmi3Variability)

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
