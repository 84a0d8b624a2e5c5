"""SSP 1.0 archives (``.ssp``) as scenarios: ``wmr-cosim run SYSTEM.ssp``.

:func:`read_ssp` turns an SSP into the scenario data that
:func:`orchestrator.scenario.parse_scenario` checks (``load_scenario`` calls it for a
``.ssp`` file, then applies ``--set`` overrides to that data as for a TOML scenario).
Everything is checked before anything runs; a bad SSP raises a :class:`ScenarioError`
whose source is ``SYSTEM.ssp:<file inside the archive>`` and whose key is the XML
element (``/SystemStructureDescription/System[@name='loop']/Connections/Connection[3]``),
so the command line exits 2 with one line naming both.

What is read
------------
- ``SystemStructure.ssd``, validated against the normative SSP 1.0 XML schemas (XSD 1.0)
  that FMPy ships in ``fmpy/ssp/schema`` (FMPy is a dependency of the engine already);
  every ``.ssv`` and ``.ssm`` it uses, validated against theirs. lxml (FMPy's XML
  library) parses and validates, with entity expansion and network access off. Why not
  ``pyssp-standard``: it is an alpha (0.9, "Development Status 3"), adds ``pint`` and
  ``xmlschema`` for what lxml already does, and ships the same XSDs; lxml with the
  official schemas is the smaller and better-kept dependency.
- ``Component`` elements with FMU sources (``application/x-fmu-sharedlibrary``): the
  FMUs are extracted from the archive (to ``extract_to`` or a temporary folder removed
  when the process exits) and become FMU components. Relative sources resolve against
  the archive's root; ``file:`` URIs and paths outside the archive against the SSP's
  folder. Nested ``System`` elements are flattened: a component ``C`` inside system
  ``S`` is called ``S_C`` (names that are not identifiers are made so).
- ``Connectors`` (each must name a variable of the FMU, of the matching causality) and
  ``Connections``, also through the connectors of nested systems, which only relay.
  A ``LinearTransformation`` (``factor``, ``offset``; composed along a chain) becomes a
  small gain FMU ``y = factor * u + offset`` (PythonFMU, built into the extraction
  folder, direct feedthrough from ``u`` to ``y``) placed on the connection and ordered
  right after its source: with Gauss-Seidel the destination gets the transformed value
  at the same communication point, like libcosim's transformation function; with
  Jacobi (every component reads what the values were when the tick began) one step
  later. The engine has no transformation on connections of its own.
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
"""

from __future__ import annotations

import atexit
import math
import posixpath
import re
import shutil
import tempfile
import urllib.parse
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ScenarioError

__all__ = ["NS", "OSP_ANNOTATION", "OSP_NS", "SspComponent", "SspConnection", "SspSystem",
           "SspWarning", "WMR_ANNOTATION", "WMR_NS", "element_path", "parse_ssp",
           "read_ssp", "scenario_data", "schema", "validate"]

SSD_NAME = "SystemStructure.ssd"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
#: Annotation type and namespace of this project's annotations.
WMR_ANNOTATION = "org.wmr-cosim"
WMR_NS = "urn:wmr-cosim:ssp:1"
#: libcosim's (Open Simulation Platform's) annotation type and namespace.
OSP_ANNOTATION = "com.opensimulationplatform"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
FMU_TYPE = "application/x-fmu-sharedlibrary"
#: Schema files (in FMPy's ``ssp/schema`` folder) by document kind.
SCHEMAS = {"ssd": "SystemStructureDescription.xsd",
           "ssv": "SystemStructureParameterValues.xsd",
           "ssm": "SystemStructureParameterMapping.xsd"}
#: Largest total uncompressed size of what is extracted from an archive.
MAX_EXTRACT_BYTES = 4 * 2**30

_CAUSALITY_OF_KIND = {"input": ("input",), "output": ("output",),
                      "parameter": ("parameter", "structuralParameter", "input"),
                      "calculatedParameter": ("calculatedParameter",)}
_SETTABLE = ("parameter", "input", "structuralParameter")


class SspWarning(UserWarning):
    """Something in an SSP that SSP says to ignore (an unmatched parameter name)."""


@dataclass
class SspComponent:
    """One FMU component of the (flattened) system.

    Attributes
    ----------
    path : str
        Hierarchical SSP name (``Vehicle.Robot``).
    name : str
        Its name as a scenario component (an identifier).
    source : str
        The ``source`` attribute as written.
    fmu : Path
        The extracted FMU file.
    element : str
        The element's path, for messages.
    connectors : dict of str to str
        Connector name -> kind.
    types : dict of str to str or None
        Connector name -> the SSP type element (``Real``, ...) or None when not given.
    step : float or None
        Step size from an annotation (ours, else OSP's ``StepSizeHint``).
    parameters : dict
        Parameter (and input start) values after every binding, by variable name.
    info : orchestrator.fmi.description.FmuInfo
    """

    path: str
    name: str
    source: str
    fmu: Path
    element: str
    connectors: dict[str, str] = field(default_factory=dict)
    types: dict[str, str | None] = field(default_factory=dict)
    step: float | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    info: Any = None


@dataclass
class SspConnection:
    """A resolved connection from a component output to a component input."""

    source: tuple[str, str]
    target: tuple[str, str]
    factor: float = 1.0
    offset: float = 0.0
    element: str = ""

    @property
    def transformed(self) -> bool:
        """True when the value is changed on the way."""
        return self.factor != 1.0 or self.offset != 0.0


@dataclass
class SspSystem:
    """An SSP read and checked: what :func:`scenario_data` turns into a scenario.

    Attributes
    ----------
    path : Path
        The archive.
    name : str
        The SSD's ``name`` (made a safe folder name).
    components : list of SspComponent
        In document order.
    connections : list of SspConnection
    start_time, stop_time, base_step, settle_time : float or None
    algorithm : str or None
    metrics : dict of str to str
        Metric roles -> SSP component paths.
    folder : Path
        Where the FMUs were extracted.
    nested : bool
        The SSD has nested systems.
    system_bindings : bool
        Some parameter binding sits on a system (not a component).
    osp_base_step : float or None
        libcosim's ``FixedStepAlgorithm baseStepSize``, if given.
    warnings : list of str
    """

    path: Path
    name: str
    description: str | None
    components: list[SspComponent]
    connections: list[SspConnection]
    folder: Path
    start_time: float | None = None
    stop_time: float | None = None
    base_step: float | None = None
    settle_time: float | None = None
    algorithm: str | None = None
    metrics: dict[str, str] = field(default_factory=dict)
    nested: bool = False
    system_bindings: bool = False
    osp_base_step: float | None = None
    warnings: list[str] = field(default_factory=list)

    def component(self, path: str) -> SspComponent:
        """The component of SSP path ``path``."""
        for c in self.components:
            if c.path == path:
                return c
        raise KeyError(path)


# -- schemas ---------------------------------------------------------------------------
_SCHEMAS: dict[str, Any] = {}


def schema_folder() -> Path:
    """FMPy's folder of the SSP 1.0 XSDs."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "ssp" / "schema"


def schema(kind: str):
    """The lxml ``XMLSchema`` of ``kind`` (``ssd``, ``ssv``, ``ssm``), loaded once."""
    from lxml import etree

    if kind not in _SCHEMAS:
        _SCHEMAS[kind] = etree.XMLSchema(file=str(schema_folder() / SCHEMAS[kind]))
    return _SCHEMAS[kind]


def _parser():
    from lxml import etree

    return etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False,
                           remove_blank_text=False)


def validate(root, kind: str, source: str) -> None:
    """Validate ``root`` against the SSP 1.0 schema of ``kind``; raise a ScenarioError
    naming ``source``, the element and the schema's complaint."""
    s = schema(kind)
    if s.validate(root):
        return
    entry = s.error_log[0]
    where = entry.path or ""
    try:
        found = root.getroottree().xpath(where, namespaces={k: v for k, v in
                                                           (root.nsmap or {}).items() if k})
        if found:
            where = element_path(found[0])
    except Exception:  # noqa: BLE001 - the raw XPath is still a good enough key
        pass
    raise ScenarioError(source, where, f"line {entry.line}: {entry.message} (against the "
                        f"SSP 1.0 schema {SCHEMAS[kind]})")


def element_path(el) -> str:
    """``/SystemStructureDescription/System[@name='x']/Elements/Component[@name='y']``:
    the element's path with local names, ``[@name=...]`` where it has a name, else its
    1-based position among siblings of its kind where there are several."""
    parts = []
    while el is not None:
        tag = _local(el.tag)
        name = el.get("name")
        parent = el.getparent()
        if name is not None:
            parts.append(f"{tag}[@name={_quote(name)}]")
        elif parent is not None:
            same = [c for c in parent if c.tag == el.tag]
            parts.append(f"{tag}[{same.index(el) + 1}]" if len(same) > 1 else tag)
        else:
            parts.append(tag)
        el = parent
    return "/" + "/".join(reversed(parts))


def _quote(text: str) -> str:
    return "'" + text.replace("'", "\\'").replace("\n", " ") + "'"


def _local(tag) -> str:
    return tag.split("}", 1)[1] if isinstance(tag, str) and "}" in tag else str(tag)


# -- reading -----------------------------------------------------------------------------
class _Archive:
    """The members of the SSP and where they came from, for messages."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.label = str(path)
        if path.is_dir():
            raise ScenarioError(self.label, "", "is a folder; expected an SSP archive "
                                "(a .ssp zip file holding SystemStructure.ssd)")
        if not path.is_file():
            raise ScenarioError(self.label, "", "no such SSP file")
        try:
            self.zip = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise ScenarioError(self.label, "", f"is not an SSP archive: not a zip file "
                                f"({exc}); expected a .ssp zip holding {SSD_NAME}") from None
        self.names = {self._norm(i.filename): i for i in self.zip.infolist()
                      if not i.is_dir()}
        self.extracted = 0

    @staticmethod
    def _norm(name: str) -> str:
        return posixpath.normpath(name.replace("\\", "/")).lstrip("/")

    def where(self, member: str) -> str:
        return f"{self.label}:{member}"

    def has(self, member: str) -> bool:
        return self._norm(member) in self.names

    def read(self, member: str) -> bytes:
        info = self.names[self._norm(member)]
        self._account(info)
        return self.zip.read(info)

    def _account(self, info) -> None:
        self.extracted += info.file_size
        if self.extracted > MAX_EXTRACT_BYTES:
            raise ScenarioError(self.label, "", f"unpacks to more than "
                                f"{MAX_EXTRACT_BYTES // 2**20} MB; refused")

    def extract(self, member: str, folder: Path) -> Path:
        rel = self._norm(member)
        target = (folder / rel).resolve()
        if not target.is_relative_to(folder.resolve()):
            raise ScenarioError(self.label, "", f"member {member!r} would unpack outside "
                                "the extraction folder")
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            info = self.names[rel]
            self._account(info)
            with self.zip.open(info) as src, open(target, "wb") as dst:
                shutil.copyfileobj(src, dst)
        return target

    def parse(self, member: str, kind: str):
        from lxml import etree

        where = self.where(member)
        try:
            root = etree.fromstring(self.read(member), _parser())
        except etree.XMLSyntaxError as exc:
            raise ScenarioError(where, "", f"is not well-formed XML ({exc})") from None
        validate(root, kind, where)
        return root


def read_ssp(path: str | Path, extract_to: str | Path | None = None) -> dict[str, Any]:
    """The scenario data of an SSP archive (module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` file.
    extract_to : str or Path, optional
        Folder for the FMUs in it (default: a temporary folder removed at exit).

    Returns
    -------
    dict
        Scenario data for :func:`orchestrator.scenario.parse_scenario`.

    Raises
    ------
    ScenarioError
        Naming ``SSP:member`` and the element.
    """
    return scenario_data(parse_ssp(path, extract_to))


def parse_ssp(path: str | Path, extract_to: str | Path | None = None) -> SspSystem:
    """Read, validate and check an SSP: an :class:`SspSystem` (FMUs extracted)."""
    arc = _Archive(Path(path))
    if not arc.has(SSD_NAME):
        held = sorted(arc.names)[:8]
        raise ScenarioError(arc.where(SSD_NAME), "", "missing from the archive; an SSP "
                            f"holds its system in {SSD_NAME} at its root (it holds: "
                            f"{', '.join(held) or 'nothing'})")
    root = arc.parse(SSD_NAME, "ssd")
    src = arc.where(SSD_NAME)
    if extract_to is None:
        folder = Path(tempfile.mkdtemp(prefix=f"wmr-ssp-{_safe(Path(path).stem)}-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
    else:
        folder = Path(extract_to)
        folder.mkdir(parents=True, exist_ok=True)
    reader = _Reader(arc, src, folder)
    system_el = root.find("ssd:System", NS)
    reader.system(system_el, "", None)
    reader.resolve()
    reader.bind()
    sys_ = SspSystem(path=Path(path), name=_safe(root.get("name") or Path(path).stem),
                     description=system_el.get("description"),
                     components=reader.components, connections=reader.resolved,
                     folder=folder, nested=reader.nested,
                     system_bindings=reader.system_bindings, warnings=reader.warnings)
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        for attr, key in (("startTime", "start_time"), ("stopTime", "stop_time")):
            if de.get(attr) is not None:
                setattr(sys_, key, _double(de.get(attr), src, element_path(de), attr))
        for ann in _annotations(de, WMR_ANNOTATION):
            for el in ann.findall(f"{{{WMR_NS}}}Simulation"):
                where = element_path(el)
                if el.get("baseStep") is not None:
                    sys_.base_step = _double(el.get("baseStep"), src, where, "baseStep")
                if el.get("settleTime") is not None:
                    sys_.settle_time = _double(el.get("settleTime"), src, where, "settleTime")
                if el.get("algorithm") is not None:
                    sys_.algorithm = el.get("algorithm")
        for ann in _annotations(de, OSP_ANNOTATION):
            for el in ann.iter(f"{{{OSP_NS}}}FixedStepAlgorithm"):
                v = _double(el.get("baseStepSize"), src, element_path(el), "baseStepSize")
                sys_.osp_base_step = v
    for ann in _annotations(system_el, WMR_ANNOTATION):
        for el in ann.findall(f"{{{WMR_NS}}}Metrics"):
            for role in ("plant", "reference", "controller"):
                if el.get(role):
                    sys_.metrics[role] = el.get(role)
    if sys_.base_step is None:
        sys_.base_step = sys_.osp_base_step
    for w in sys_.warnings:
        warnings.warn(w, SspWarning, stacklevel=3)
    return sys_


def _annotations(el, kind: str) -> list:
    """The ``ssc:Annotation`` children of ``el``'s ``Annotations`` with ``type`` ``kind``."""
    anns = el.find("ssd:Annotations", NS)
    if anns is None:
        return []
    return [a for a in anns.findall("ssc:Annotation", NS) if a.get("type") == kind]


def _double(text: str | None, source: str, where: str, attr: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ScenarioError(source, where, f"{attr} = {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ScenarioError(source, where, f"{attr} = {text!r} is not finite")
    return v


def _safe(name: str) -> str:
    out = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "ssp"
    return out[:80]


def _identifier(name: str) -> str:
    out = re.sub(r"\W", "_", name)
    if not out or not out.isidentifier():
        out = "c_" + out
    return out


class _Reader:
    """Walks the SSD (recursively), collecting components, connectors, connections and
    bindings; then resolves connections through system connectors and applies the
    bindings."""

    def __init__(self, arc: _Archive, source: str, folder: Path) -> None:
        self.arc = arc
        self.src = source
        self.folder = folder
        self.components: list[SspComponent] = []
        self.by_path: dict[str, SspComponent] = {}
        self.sys_connectors: dict[str, dict[str, tuple[str, Any]]] = {}
        self.edges: list[tuple[tuple, tuple, float, float, str]] = []
        self.bindings: list[tuple[int, int, str, Any, str]] = []  # depth, order, prefix
        self.resolved: list[SspConnection] = []
        self.nested = False
        self.system_bindings = False
        self.warnings: list[str] = []
        self._names: set[str] = set()
        self._fmus: dict[str, tuple[Path, Any]] = {}
        self._order = 0

    # -- walking ---------------------------------------------------------------------
    def system(self, el, path: str, depth_parent: int | None) -> None:
        depth = 0 if depth_parent is None else depth_parent + 1
        if depth:
            self.nested = True
        conns = {}
        for c in self._connectors(el):
            kind = c.get("kind")
            if kind == "inout":
                raise ScenarioError(self.src, element_path(c), "kind 'inout' is for "
                                    "signal dictionaries, which this reader does not support")
            conns[c.get("name")] = (kind, c)
        self.sys_connectors[path] = conns
        self._bindings(el, path, depth, is_system=True)
        elements = el.find("ssd:Elements", NS)
        children: dict[str, str] = {}
        if elements is not None:
            for child in elements:
                if not isinstance(child.tag, str):
                    continue
                tag = _local(child.tag)
                name = child.get("name")
                cpath = f"{path}.{name}" if path else name
                if name in children:
                    raise ScenarioError(self.src, element_path(child), f"a second element "
                                        f"named {name!r} in this system")
                if tag == "Component":
                    children[name] = "component"
                    self.component(child, cpath, depth + 1)
                elif tag == "System":
                    children[name] = "system"
                    self.system(child, cpath, depth)
                else:
                    raise ScenarioError(self.src, element_path(child), f"{tag} elements "
                                        "are not supported; expected Component or System")
        connections = el.find("ssd:Connections", NS)
        if connections is None:
            return
        for c in connections.findall("ssd:Connection", NS):
            where = element_path(c)
            ends = []
            for side in ("start", "end"):
                elem, conn = c.get(f"{side}Element"), c.get(f"{side}Connector")
                if elem is None:
                    if conn not in conns:
                        raise ScenarioError(self.src, where, f"{side}Connector {conn!r} is "
                                            f"not a connector of the system {path or '/'} "
                                            f"(its connectors: {sorted(conns) or 'none'})")
                    ends.append(("S", path, conn))
                    continue
                if elem not in children:
                    raise ScenarioError(self.src, where, f"{side}Element {elem!r} names no "
                                        f"element of the system {el.get('name')!r} (its "
                                        f"elements: {sorted(children) or 'none'})")
                epath = f"{path}.{elem}" if path else elem
                if children[elem] == "component":
                    comp = self.by_path[epath]
                    if conn not in comp.connectors:
                        raise ScenarioError(self.src, where, f"{side}Connector {conn!r} is "
                                            f"not a connector of component {elem!r} (its "
                                            f"connectors: {sorted(comp.connectors)})")
                    ends.append(("C", epath, conn))
                else:
                    if conn not in self.sys_connectors[epath]:
                        raise ScenarioError(self.src, where, f"{side}Connector {conn!r} is "
                                            f"not a connector of system {elem!r}")
                    ends.append(("S", epath, conn))
            factor, offset = 1.0, 0.0
            for t in c:
                if not isinstance(t.tag, str):
                    continue
                tag = _local(t.tag)
                if tag == "LinearTransformation":
                    factor = _double(t.get("factor", "1.0"), self.src, element_path(t),
                                     "factor")
                    offset = _double(t.get("offset", "0.0"), self.src, element_path(t),
                                     "offset")
                elif tag.endswith("MappingTransformation"):
                    raise ScenarioError(self.src, element_path(t), f"{tag} on a connection "
                                        "is not supported; only LinearTransformation")
            self._check_direction(ends, path, where)
            self.edges.append((ends[0], ends[1], factor, offset, where))

    def _check_direction(self, ends, path, where) -> None:
        """A connection runs from a value's producer to its consumer."""
        (sk, sp, sc), (ek, ep, ec) = ends

        def kind(k, p, c):
            if k == "C":
                return self.by_path[p].connectors[c]
            return self.sys_connectors[p][c][0]

        sk_kind, ek_kind = kind(sk, sp, sc), kind(ek, ep, ec)
        # Inside its own system, a system connector of kind input is a producer.
        start_ok = (sk_kind in ("output", "calculatedParameter") if (sk == "C" or sp != path)
                    else sk_kind in ("input", "parameter"))
        end_ok = (ek_kind in ("input", "parameter") if (ek == "C" or ep != path)
                  else ek_kind in ("output", "calculatedParameter"))
        if not start_ok:
            raise ScenarioError(self.src, where, f"starts at {sc!r} of kind {sk_kind}, which "
                                "produces no value here; a connection runs from an output")
        if not end_ok:
            raise ScenarioError(self.src, where, f"ends at {ec!r} of kind {ek_kind}, which "
                                "takes no value here; a connection runs to an input")

    @staticmethod
    def _connectors(el) -> list:
        cs = el.find("ssd:Connectors", NS)
        return [] if cs is None else cs.findall("ssd:Connector", NS)

    def component(self, el, path: str, depth: int) -> None:
        from .fmi.description import FmuFileError, read_fmu

        where = element_path(el)
        ctype = el.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            raise ScenarioError(self.src, where, f"type {ctype!r} is not supported; expected "
                                f"an FMU ({FMU_TYPE})")
        if el.get("implementation", "any") == "ModelExchange":
            raise ScenarioError(self.src, where, "implementation 'ModelExchange' is not "
                                "supported by this master; expected CoSimulation or any")
        source = el.get("source")
        fmu = self._fmu_file(source, where)
        if str(fmu) not in self._fmus:
            try:
                self._fmus[str(fmu)] = (fmu, read_fmu(fmu))
            except FmuFileError as exc:
                raise ScenarioError(self.src, where, f"source {source!r}: {exc}") from None
        info = self._fmus[str(fmu)][1]
        name = _identifier(path.replace(".", "_"))
        base, n = name, 2
        while name in self._names:
            name = f"{base}_{n}"
            n += 1
        self._names.add(name)
        comp = SspComponent(path=path, name=name, source=source, fmu=fmu, element=where,
                            info=info)
        for c in self._connectors(el):
            cname, kind = c.get("name"), c.get("kind")
            cwhere = element_path(c)
            var = info.variables.get(cname)
            if var is None:
                elems = {e: v for v in info.variables.values() for e in v.elements}
                var = elems.get(cname)
            if var is None:
                raise ScenarioError(self.src, cwhere, f"names no variable of {source!r} "
                                    f"(an SSP connector of a component has the FMU "
                                    f"variable's name)")
            if kind == "inout" or var.causality not in _CAUSALITY_OF_KIND.get(kind, ()):
                raise ScenarioError(self.src, cwhere, f"kind {kind!r}, but {cname!r} is "
                                    f"{var.causality} in {source!r}")
            comp.connectors[cname] = kind
            typ = next((_local(t.tag) for t in c if isinstance(t.tag, str)
                        and _local(t.tag) in ("Real", "Integer", "Boolean", "String",
                                              "Enumeration", "Binary")), None)
            comp.types[cname] = typ
        for ann in _annotations(el, WMR_ANNOTATION):
            for s in ann.findall(f"{{{WMR_NS}}}Component"):
                if s.get("step") is not None:
                    comp.step = _double(s.get("step"), self.src, element_path(s), "step")
        if comp.step is None:
            for ann in _annotations(el, OSP_ANNOTATION):
                for s in ann.findall(f"{{{OSP_NS}}}StepSizeHint"):
                    comp.step = _double(s.get("value"), self.src, element_path(s), "value")
        self.components.append(comp)
        self.by_path[path] = comp
        self._bindings(el, path, depth, is_system=False)

    def _fmu_file(self, source: str | None, where: str) -> Path:
        if not source:
            raise ScenarioError(self.src, where, "has no source; expected the FMU's path "
                                "in the archive, e.g. resources/Plant.fmu")
        parsed = urllib.parse.urlparse(source)
        if parsed.fragment:
            raise ScenarioError(self.src, where, f"source {source!r} names a part of a file "
                                "(#...), which is for nested SSPs; not supported")
        if parsed.scheme in ("", "file") or len(parsed.scheme) == 1:
            rel = urllib.parse.unquote(parsed.path if parsed.scheme == "file" else source)
            if parsed.scheme != "file" and not Path(rel).is_absolute() \
                    and self.arc.has(rel):
                return self.arc.extract(rel, self.folder / "fmus")
            outside = Path(rel)
            if not outside.is_absolute():
                outside = self.arc.path.resolve().parent / rel
            if outside.is_file():
                return outside
            raise ScenarioError(self.src, where, f"source {source!r} is not in the archive "
                                f"nor at {outside}")
        raise ScenarioError(self.src, where, f"source {source!r}: only files in the archive "
                            "or file: URIs are supported")

    # -- parameter bindings ----------------------------------------------------------
    def _bindings(self, el, path: str, depth: int, is_system: bool) -> None:
        pbs = el.find("ssd:ParameterBindings", NS)
        if pbs is None:
            return
        for b in pbs.findall("ssd:ParameterBinding", NS):
            where = element_path(b)
            btype = b.get("type", "application/x-ssp-parameter-set")
            if btype != "application/x-ssp-parameter-set":
                raise ScenarioError(self.src, where, f"type {btype!r} is not supported; "
                                    "expected application/x-ssp-parameter-set")
            if b.get("sourceBase", "SSD") != "SSD":
                raise ScenarioError(self.src, where, "sourceBase 'component' (a parameter "
                                    "file inside the FMU) is not supported")
            source = b.get("source")
            if source:
                member = self._member(source, where, "parameter values (SSV)")
                pset = self.arc.parse(member, "ssv")
                values = self._values(pset, self.arc.where(member))
            else:
                pv = b.find("ssd:ParameterValues", NS)
                sets = [] if pv is None else [c for c in pv if isinstance(c.tag, str)]
                if not sets:
                    continue
                pset = sets[0]
                if pset.tag != f"{{{NS['ssv']}}}ParameterSet":
                    raise ScenarioError(self.src, element_path(pset), "expected an "
                                        "ssv:ParameterSet inside ParameterValues")
                validate(_detached(pset), "ssv", self.src)
                values = self._values(pset, self.src)
            mapping = self._mapping(b, where)
            prefix = b.get("prefix", "") or ""
            for name, value, vwhere in values:
                name = prefix + name
                if mapping is not None:
                    name, value = mapping(name, value)
                self._order += 1
                self.bindings.append((depth, self._order, path, name, value, vwhere))
            if is_system:
                self.system_bindings = True

    def _member(self, source: str, where: str, what: str) -> str:
        parsed = urllib.parse.urlparse(source)
        if parsed.scheme or Path(source).is_absolute():
            raise ScenarioError(self.src, where, f"source {source!r}: only {what} files in "
                                "the archive are supported")
        if not self.arc.has(source):
            raise ScenarioError(self.src, where, f"source {source!r} ({what}) is not in the "
                                "archive")
        return source

    def _values(self, pset, where_file: str) -> list[tuple[str, Any, str]]:
        out = []
        params = pset.find("ssv:Parameters", NS)
        for p in [] if params is None else params.findall("ssv:Parameter", NS):
            name = p.get("name")
            for v in p:
                if not isinstance(v.tag, str):
                    continue
                tag = _local(v.tag)
                text = v.get("value")
                vwhere = f"{where_file} {element_path(p)}"
                if tag == "Real":
                    out.append((name, float(text), vwhere))
                elif tag == "Integer":
                    out.append((name, int(text), vwhere))
                elif tag == "Boolean":
                    out.append((name, text in ("true", "1"), vwhere))
                elif tag in ("String", "Enumeration"):
                    out.append((name, text, vwhere))
                elif tag == "Binary":
                    out.append((name, list(bytes.fromhex(text)), vwhere))
                else:
                    continue
                break
        return out

    def _mapping(self, binding, where: str):
        m = binding.find("ssd:ParameterMapping", NS)
        if m is None:
            return None
        source = m.get("source")
        if source:
            member = self._member(source, where, "parameter mapping (SSM)")
            root = self.arc.parse(member, "ssm")
        else:
            inner = [c for c in m if isinstance(c.tag, str)]
            if not inner:
                return None
            root = inner[0]
            validate(_detached(root), "ssm", self.src)
        entries = {}
        for e in root.findall("ssm:MappingEntry", NS):
            tr = None
            for t in e:
                if not isinstance(t.tag, str):
                    continue
                tag = _local(t.tag)
                if tag == "LinearTransformation":
                    tr = _linear(float(t.get("factor", "1.0")), float(t.get("offset", "0.0")))
                elif tag.endswith("MappingTransformation"):
                    tr = _table_map({me.get("source"): me.get("target")
                                     for me in t.findall("ssc:MapEntry", NS)})
            entries[e.get("source")] = (e.get("target"), tr)

        def apply(name, value):
            if name not in entries:
                return name, value
            target, tr = entries[name]
            return target, (tr(value) if tr is not None else value)

        return apply

    # -- resolution ------------------------------------------------------------------
    def resolve(self) -> None:
        """Component-to-component connections through system connectors."""
        incoming: dict[tuple, tuple] = {}
        for start, end, f, o, where in self.edges:
            if end in incoming:
                raise ScenarioError(self.src, where, f"{end[2]!r} of {end[1] or 'the system'} "
                                    f"is already connected by {incoming[end][4]}; an input "
                                    "takes one source")
            incoming[end] = (start, end, f, o, where)
        for end in incoming:
            if end[0] != "C":
                continue
            kind = self.by_path[end[1]].connectors[end[2]]
            node, factor, offset, where = end, 1.0, 0.0, incoming[end][4]
            seen = set()
            while node in incoming:
                if node in seen:
                    raise ScenarioError(self.src, where, "connections through system "
                                        "connectors form a cycle")
                seen.add(node)
                start, _, f, o, w = incoming[node]
                factor, offset = factor * f, factor * o + offset
                node = start
            if node[0] != "C":
                self.warnings.append(f"{self.arc.label}: {where}: {end[2]!r} of {end[1]} "
                                     f"comes from connector {node[2]!r} of system "
                                     f"{node[1] or '/'}, which nothing feeds; it keeps its "
                                     "start value")
                continue
            if kind == "parameter":
                continue  # a value from a calculated parameter: not exchanged at run time
            conn = SspConnection(source=(node[1], node[2]), target=(end[1], end[2]),
                                 factor=factor, offset=offset, element=where)
            self._check_types(conn)
            self.resolved.append(conn)

    def _check_types(self, conn: SspConnection) -> None:
        src, dst = self.by_path[conn.source[0]], self.by_path[conn.target[0]]
        sv = _var(src.info, conn.source[1])
        dv = _var(dst.info, conn.target[1])
        if not (sv.kind == dv.kind or (sv.kind == "integer" and dv.kind == "real")):
            raise ScenarioError(self.src, conn.element, f"{conn.source[0]}.{conn.source[1]} "
                                f"({sv.fmi_type}) -> {conn.target[0]}.{conn.target[1]} "
                                f"({dv.fmi_type}): the types do not match")
        if conn.transformed and dv.kind != "real":
            raise ScenarioError(self.src, conn.element, "a LinearTransformation needs a Real "
                                f"input; {conn.target[1]!r} is {dv.fmi_type}")

    def bind(self) -> None:
        """Apply the parameter bindings by SSP's precedence (module docstring)."""
        # Lower levels first, then higher ones (which override); in document order.
        order = sorted(self.bindings, key=lambda b: (-b[0], b[1]))
        paths = sorted(self.by_path, key=len, reverse=True)
        for _depth, _order, at, name, value, vwhere in order:
            full = f"{at}.{name}" if at else name
            target = self._target(full, paths)
            if target is None:
                self.warnings.append(f"{vwhere}: parameter {name!r} matches no variable "
                                     f"below {at or 'the system'}; ignored")
                continue
            for comp, var in target:
                v = _var(comp.info, var)
                if v.causality not in _SETTABLE:
                    self.warnings.append(f"{vwhere}: {var!r} of {comp.path} is {v.causality} "
                                         "and cannot be set; ignored")
                    continue
                comp.parameters[var] = _typed(value, v)

    def _target(self, full: str, paths: list[str]) -> list[tuple[SspComponent, str]] | None:
        """The (component, variable) pairs that the hierarchical name ``full`` means: a
        component's variable, or what a system connector feeds (through further system
        connectors); None when nothing matches."""
        for p in paths:
            if full.startswith(p + "."):
                comp = self.by_path[p]
                var = full[len(p) + 1:]
                if _var(comp.info, var) is not None:
                    return [(comp, var)]
        sys_path, _, conn = full.rpartition(".")
        if conn not in self.sys_connectors.get(sys_path, {}):
            return None
        out, todo, seen = [], [("S", sys_path, conn)], set()
        while todo:
            node = todo.pop()
            if node in seen:
                continue
            seen.add(node)
            for start, end, _f, _o, _w in self.edges:
                if start == node:
                    if end[0] == "C":
                        out.append((self.by_path[end[1]], end[2]))
                    else:
                        todo.append(end)
        return out or None


def _linear(factor: float, offset: float):
    """A parameter mapping's LinearTransformation: ``value -> factor * value + offset``."""
    return lambda value: factor * value + offset


def _table_map(table: dict):
    """A parameter mapping's Boolean/Integer/Enumeration mapping table."""
    return lambda value: _mapped(table, value)


def _mapped(table: dict, value):
    key = str(value).lower() if isinstance(value, bool) else str(value)
    if key not in table:
        return value
    out = table[key]
    if isinstance(value, bool):
        return out in ("true", "1")
    if isinstance(value, int):
        return int(out)
    return out


def _var(info, name: str):
    v = info.variables.get(name)
    if v is not None:
        return v
    for var in info.variables.values():
        if name in var.elements:
            return var
    return None


def _typed(value, var):
    if var.kind == "real" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if var.kind == "integer" and isinstance(value, float) and value.is_integer():
        return int(value)
    if var.kind == "boolean" and isinstance(value, (int, float)) and not isinstance(value,
                                                                                     bool):
        return bool(value)
    return value


def _detached(el):
    """A copy of ``el`` as a document of its own (for validating inline content)."""
    from lxml import etree

    return etree.fromstring(etree.tostring(el), _parser())


# -- the scenario --------------------------------------------------------------------------
def scenario_data(system: SspSystem) -> dict[str, Any]:
    """The scenario data of a read SSP (module docstring): FMU components by their
    flattened names, connections, ``[simulation]`` from the DefaultExperiment and the
    annotations, gains for transformed connections, metric roles."""
    from .scenario import COMPONENT_KEYS

    sim: dict[str, Any] = {}
    if system.start_time is not None:
        sim["start_time"] = system.start_time
    if system.stop_time is not None:
        sim["stop_time"] = system.stop_time
    if system.base_step is not None:
        sim["base_step"] = system.base_step
    else:
        steps = [c.step for c in system.components if c.step is not None]
        if steps and len(steps) == len(system.components):
            base = min(steps)
            if all(abs(s / base - round(s / base)) < 1e-9 * max(1.0, s / base)
                   for s in steps):
                sim["base_step"] = base
    if system.algorithm is not None:
        sim["algorithm"] = system.algorithm
    if system.settle_time is not None:
        sim["settle_time"] = system.settle_time
    names = {c.path: c.name for c in system.components}
    components: dict[str, Any] = {}
    order: list[str] = []
    for c in system.components:
        entry: dict[str, Any] = {"fmu": str(c.fmu)}
        if c.step is not None:
            entry["step"] = c.step
        if c.parameters:
            entry["parameters"] = dict(c.parameters)
        components[c.name] = entry
        order.append(c.name)
    connections = []
    gains = [conn for conn in system.connections if conn.transformed]
    gain_fmu = _gain_fmu(system.folder) if gains else None
    after: dict[str, list[str]] = {}
    for i, conn in enumerate(system.connections):
        src = f"{names[conn.source[0]]}.{conn.source[1]}"
        dst = f"{names[conn.target[0]]}.{conn.target[1]}"
        if not conn.transformed:
            connections.append([src, dst])
            continue
        g = f"ssp_gain_{i + 1}"
        while g in components:
            g += "_"
        gentry: dict[str, Any] = {"fmu": str(gain_fmu),
                                  "parameters": {"factor": conn.factor, "offset": conn.offset}}
        if "isolation" in COMPONENT_KEYS:
            gentry["isolation"] = "none"  # our own small FMU: no child process needed
        components[g] = gentry
        after.setdefault(names[conn.source[0]], []).append(g)
        connections += [[src, f"{g}.u"], [f"{g}.y", dst]]
    if after:
        order = [n for name in order for n in (name, *after.get(name, ()))]
    sim["order"] = order
    data: dict[str, Any] = {"name": system.name, "simulation": sim, "components": components,
                            "connections": connections}
    if system.description:
        data["description"] = system.description
    metrics = {role: names[p] for role, p in system.metrics.items() if p in names}
    if metrics:
        data["metrics"] = metrics
    return data


_GAIN_SCRIPT = '''\
"""An SSP LinearTransformation as an FMU: y = factor * u + offset (wmr-cosim's reader)."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class ssp_gain(Fmi2Slave):
    author = "wmr-cosim"
    description = "y = factor * u + offset: an SSP LinearTransformation on a connection"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.factor, self.offset, self.u = 1.0, 0.0, 0.0
        for name, text in (("factor", "gain"), ("offset", "offset")):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed, description=text))
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous,
                                    description="the connection's source value"))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    description="factor * u + offset",
                                    getter=lambda: self.factor * self.u + self.offset))

    def do_step(self, current_time, step_size):
        return True
'''


def _gain_fmu(folder: Path) -> Path:
    """``folder/ssp_gain.fmu``, built with PythonFMU (once per folder)."""
    import sys
    import xml.etree.ElementTree as ET

    target = folder / "ssp_gain.fmu"
    if target.exists():
        return target
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError as exc:
        raise ScenarioError(str(folder), "", f"a LinearTransformation becomes a gain FMU "
                            f"built with PythonFMU, which is not installed ({exc}); pip "
                            "install 'wmr-cosim[interop]'") from None
    work = Path(tempfile.mkdtemp(prefix="wmr-ssp-gain-"))
    try:
        script = work / "ssp_gain.py"
        script.write_text(_GAIN_SCRIPT, encoding="utf-8")
        saved_path = list(sys.path)
        saved = sys.modules.pop("ssp_gain", None)
        try:
            built = Path(FmuBuilder.build_FMU(script, dest=work / "out"))
        finally:
            sys.path[:] = saved_path
            sys.modules.pop("ssp_gain", None)
            if saved is not None:
                sys.modules["ssp_gain"] = saved
        with zipfile.ZipFile(built) as zf:
            members = [(i, zf.read(i)) for i in zf.infolist()]
        out = []
        for info, data in members:
            if info.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                names = [sv.get("name") for sv in root.iter("ScalarVariable")]
                ms = root.find("ModelStructure")
                for child in list(ms):
                    ms.remove(child)
                u, y = str(names.index("u") + 1), str(names.index("y") + 1)
                ET.SubElement(ET.SubElement(ms, "Outputs"), "Unknown", index=y,
                              dependencies=u, dependenciesKind="fixed")
                ET.SubElement(ET.SubElement(ms, "InitialUnknowns"), "Unknown", index=y,
                              dependencies=u)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            out.append((info, data))
        tmp = target.with_suffix(".tmp")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for info, data in out:
                zf.writestr(info, data)
        tmp.replace(target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return target
