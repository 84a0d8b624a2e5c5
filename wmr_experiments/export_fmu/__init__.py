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
- ``modelDescription.xml``: PythonFMU's, finished (:mod:`.model_description`) so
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
- ``resources/``: the slave script (``slaves/fmi2.py`` or ``slaves/fmi3.py`` of this
  package, its class named after the model identifier), a copy of the ``pythonfmu``
  runtime, and ``resources/wmr_export/``: ``export.json`` (the class, the baked
  parameters, the variables, the sample step; no path of the machine that built it),
  ``runtime.py`` (a copy of :mod:`.runtime`: the FMU side of the export,
  :class:`~.runtime.SampledRuntime`) and ``lib/``: the project code the component
  imports, found by following its imports (:mod:`.bundle`: the whole ``components``
  package, and from ``fmus`` what it imports: ``fmus/plant_table.py`` with
  ``fmus/wmr/variables.toml``).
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

The package's modules: :mod:`.builder` (:func:`export_fmu`), :mod:`.variables` (the
FMU's variables), :mod:`.bundle` (what goes in), :mod:`.model_description` (finishing
it), :mod:`.runtime` (what runs in the FMU, standard library only) and the slave
scripts in ``slaves/`` (package data).
"""


from .builder import builder, export_fmu, validate_fmu_file
from .runtime import EXPORT_DIR, SampledRuntime, load_bundled_class

__all__ = ["EXPORT_DIR", "SampledRuntime", "builder", "export_fmu", "load_bundled_class",
           "validate_fmu_file"]
