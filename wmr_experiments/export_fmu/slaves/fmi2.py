"""The PythonFMU slave of a component exported by ``wmr-cosim export-fmu``.

Copied into every FMU as ``resources/<module>.py``, with the class ``ExportedComponent``
renamed to the FMU's model identifier. The work is done by
``resources/wmr_export/runtime.py`` (``SampledRuntime``), and
``resources/wmr_export/export.json`` says what the component is.
"""

import importlib.util
import os
import sys

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

_RUNTIME = f"{__name__}_runtime"
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_STATUS = {"ok": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}


def _runtime(resources):
    mod = sys.modules.get(_RUNTIME)
    if mod is None:
        path = os.path.join(resources, "wmr_export", "runtime.py")
        spec = importlib.util.spec_from_file_location(_RUNTIME, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[_RUNTIME] = mod
        spec.loader.exec_module(mod)
    return mod


class ExportedComponent(Fmi2Slave):
    author = "wmr-cosim export-fmu"
    description = "a component exported by wmr-cosim export-fmu"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        rt = _runtime(self.resources)
        self._rt = rt.slave_runtime(self, _STATUS, DefaultExperiment)
        rt.register_variables(self, self._rt, _TYPES, Fmi2Causality, Fmi2Variability)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._rt.setup(start_time)

    def exit_initialization_mode(self):
        self._rt.exit_initialization()

    def do_step(self, current_time, step_size):
        return self._rt.do_step(current_time, step_size)

    def terminate(self):
        self._rt.terminate()
