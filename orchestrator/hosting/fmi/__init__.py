"""Hosting FMUs, one concern per module.

- :mod:`.archive` - the FMU file: safe extraction (size limit, no path escapes), one
  extraction per file however many instances use it.
- :mod:`.description` - what the model description says, read without running any of
  the FMU's code: interfaces, variables with their types and shapes, dependencies,
  capability flags, the default experiment.
- :mod:`.backend` - the small interface every way of running an FMU offers the
  component adapter (instantiate, set/get by type, step, FMU states, terminate, free),
  and the outcome of a step.
- :mod:`.fmi2`, :mod:`.fmi3` - in-process backends over FMPy's loaders, one per FMI
  version; :mod:`.declare` - the loaders' ctypes declarations of the FMI API, read
  once per loader class.
- :mod:`.logs` - routing of each instance's log messages to its own bounded log.

The component adapter (:mod:`wmr_cosim.hosting.fmu_component`) turns a backend into a
co-simulation component; it never calls FMI functions itself.
"""
