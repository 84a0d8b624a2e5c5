"""SSP 1.0 archives (``.ssp``) as scenarios: ``wmr-cosim run SYSTEM.ssp``.

:func:`read_ssp` turns an SSP into the scenario data that
:func:`wmr_cosim.scenario.schema.parse_scenario` checks (``load_scenario`` calls it for a
``.ssp`` file, then applies ``--set`` overrides to that data as for a TOML scenario).
Everything is checked before anything runs; a bad SSP raises a :class:`ScenarioError`
whose source is ``SYSTEM.ssp:<file inside the archive>`` and whose key is the XML
element (``/SystemStructureDescription/System[@name='loop']/Connections/Connection[3]``),
so the command line exits 2 with one line naming both.

What is read
------------
- The archive, checked as an FMU is (:mod:`wmr_cosim.safe_zip`: member names,
  symbolic links, the number of members and their total size, one set of limits).
- ``SystemStructure.ssd``, validated against the normative SSP 1.0 XML schemas (XSD 1.0)
  (:mod:`.schema`); every ``.ssv`` and ``.ssm`` it uses, validated against theirs.
  lxml parses and validates, with entity expansion and network access off; XML that is
  not well-formed is bad input like any other.
- ``Component`` elements with FMU sources (``application/x-fmu-sharedlibrary``): the
  FMUs are extracted from the archive (to ``extract_to`` or a folder inside this
  process's folder of extractions, :func:`wmr_cosim.hosting.fmi.archive.scratch_folder`,
  removed when the process ends) and become FMU components. Relative sources resolve against
  the archive's root; ``file:`` URIs and paths outside the archive against the SSP's
  folder. Nested ``System`` elements are flattened: a component ``C`` inside system
  ``S`` is called ``S_C`` (names that are not identifiers are made so).
- ``Connectors`` (each must name a variable of the FMU, of the matching causality) and
  ``Connections``, also through the connectors of nested systems, which only relay.
  A ``LinearTransformation`` (``factor``, ``offset``; composed along a chain) becomes a
  component of the engine, ``y = factor * u + offset``
  (:class:`~wmr_cosim.scenario.ssp.transform.LinearTransformation`, direct feedthrough from
  ``u`` to ``y``), placed on the connection and ordered right after its source: with
  Gauss-Seidel the destination gets the transformed value at the same communication
  point, like libcosim's transformation function; with Jacobi (every component reads
  what the values were when the tick began) one step later. It steps at the base step.
- ``ParameterBindings`` on components and systems, inline (``ParameterValues``) or in
  external ``.ssv`` files of the archive, with the optional ``prefix`` and
  ``ParameterMapping`` (inline or ``.ssm``; renaming, ``LinearTransformation`` and the
  mapping tables). SSP's precedence holds: bindings of a higher level override lower
  ones, later bindings at one level earlier ones. Names are hierarchical below the
  binding's element (``Robot.m_c`` on a system holding ``Robot``); a name that matches
  no variable is ignored (as SSP says) with a warning, and so is a value for a variable
  that cannot be set (an output). Values for inputs are start values. Units are not
  converted.
- ``DefaultExperiment`` ``startTime``/``stopTime``. Step sizes: this project's
  annotation (``type="org.wmr-cosim"``: the base step, the algorithm, the settle time
  and the metric roles on ``DefaultExperiment``/``System``, each component's step on the
  component), else libcosim's OSP annotations (``com.opensimulationplatform``:
  ``osp:FixedStepAlgorithm baseStepSize`` on the DefaultExperiment, ``osp:StepSizeHint``
  on each component), else the FMUs' own ``DefaultExperiment`` (the engine's default).

Not supported (refused with the element named): components that are not FMUs (nested
SSPs/SSDs), ``SignalDictionary`` references, connections of kind ``inout``, Boolean/
Integer/Enumeration mapping transformations on connections.

The package's modules: :mod:`.schema` (namespaces, annotation types, the XSDs, parsing
and validation; shared with the SSP writer), :mod:`.model` (what a read SSP is),
:mod:`.archive` (the archive's members), :mod:`.reader` (the walk and its checks),
:mod:`.parameters` (parameter sets and mappings), :mod:`.to_scenario` (scenario data)
and :mod:`.transform` (the LinearTransformation component).
"""

from wmr_cosim.scenario.ssp.model import SspComponent, SspConnection, SspSystem, SspWarning
from wmr_cosim.scenario.ssp.parameters import variable
from wmr_cosim.scenario.ssp.reader import parse_ssp
from wmr_cosim.scenario.ssp.schema import (
    NS,
    OSP_ANNOTATION,
    OSP_NS,
    WMR_ANNOTATION,
    WMR_NS,
    element_path,
    parse_xml,
    parser,
    schema,
    validate,
)
from wmr_cosim.scenario.ssp.to_scenario import read_ssp, scenario_data

__all__ = ["NS", "OSP_ANNOTATION", "OSP_NS", "SspComponent", "SspConnection", "SspSystem",
           "SspWarning", "WMR_ANNOTATION", "WMR_NS", "element_path", "parse_ssp",
           "parse_xml", "parser", "read_ssp", "scenario_data", "schema", "validate",
           "variable"]
