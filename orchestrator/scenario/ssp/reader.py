"""Reading an SSP: the archive's system structure, walked and checked, as an
:class:`~wmr_cosim.scenario.ssp.model.SspSystem` (what the package docstring lists).

The walk collects components, connectors, connections and parameter bindings; then the
connections are resolved through the connectors of nested systems (which only relay),
composing the LinearTransformations on the way, and the bindings are applied by SSP's
precedence. Every problem is a :class:`ScenarioError` naming ``SSP:member`` and the
element.
"""

from __future__ import annotations

import json
import re
import urllib.parse
import warnings
from pathlib import Path
from typing import Any

from wmr_cosim.errors import ScenarioError
from wmr_cosim.hosting.fmi.archive import scratch_folder
from wmr_cosim.scenario.checks import number_text
from wmr_cosim.scenario.ssp.archive import SspArchive
from wmr_cosim.scenario.ssp.model import SspComponent, SspConnection, SspSystem, SspWarning
from wmr_cosim.scenario.ssp.parameters import mapping, typed, values, variable
from wmr_cosim.scenario.ssp.schema import (
    FMU_TYPE,
    NS,
    OSP_ANNOTATION,
    OSP_NS,
    PARAMETER_SET_TYPE,
    SSD_NAME,
    WMR_ANNOTATION,
    WMR_NS,
    annotations,
    detached,
    element_path,
    local_name,
    validate,
)

__all__ = ["parse_ssp"]

_CAUSALITY_OF_KIND = {"input": ("input",), "output": ("output",),
                      "parameter": ("parameter", "structuralParameter", "input"),
                      "calculatedParameter": ("calculatedParameter",)}
_SETTABLE = ("parameter", "input", "structuralParameter")


def parse_ssp(path: str | Path, extract_to: str | Path | None = None) -> SspSystem:
    """Read, validate and check an SSP: an :class:`SspSystem` (FMUs extracted)."""
    arc = SspArchive(Path(path))
    if not arc.has(SSD_NAME):
        held = sorted(arc.names)[:8]
        raise ScenarioError(arc.where(SSD_NAME), "", "missing from the archive; an SSP "
                            f"holds its system in {SSD_NAME} at its root (it holds: "
                            f"{', '.join(held) or 'nothing'})")
    root = arc.parse(SSD_NAME, "ssd")
    src = arc.where(SSD_NAME)
    if extract_to is None:
        # In this process's folder of extractions: removed with it at exit, and by a
        # supervisor whose worker process was killed.
        folder = scratch_folder(f"ssp-{_safe(Path(path).stem)}-")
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
        for ann in annotations(de, WMR_ANNOTATION):
            for el in ann.findall(f"{{{WMR_NS}}}Simulation"):
                where = element_path(el)
                if el.get("baseStep") is not None:
                    sys_.base_step = _double(el.get("baseStep"), src, where, "baseStep")
                if el.get("settleTime") is not None:
                    sys_.settle_time = _double(el.get("settleTime"), src, where, "settleTime")
                if el.get("algorithm") is not None:
                    sys_.algorithm = el.get("algorithm")
        for ann in annotations(de, OSP_ANNOTATION):
            for el in ann.iter(f"{{{OSP_NS}}}FixedStepAlgorithm"):
                v = _double(el.get("baseStepSize"), src, element_path(el), "baseStepSize")
                sys_.osp_base_step = v
    for ann in annotations(system_el, WMR_ANNOTATION):
        sys_.tables.update(_tables(ann, src))
    if sys_.base_step is None:
        sys_.base_step = sys_.osp_base_step
    for w in sys_.warnings:
        warnings.warn(w, SspWarning, stacklevel=3)
    return sys_


def _tables(ann, source: str) -> dict[str, Any]:
    """The analysis tables of a system's annotation: ``<wmr:Table name="metrics">`` with
    the table as JSON; an older ``<wmr:Metrics a="b" ...>`` element is the table
    ``metrics`` of its attributes."""
    out: dict[str, Any] = {}
    for el in ann.findall(f"{{{WMR_NS}}}Metrics"):
        out["metrics"] = dict(el.attrib)
    for el in ann.findall(f"{{{WMR_NS}}}Table"):
        name = el.get("name") or ""
        where = element_path(el)
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", name):
            raise ScenarioError(source, where, f"name = {name!r}: expected a table name "
                                "(letters, digits, _ and -)")
        try:
            table = json.loads(el.text or "")
        except ValueError as exc:
            raise ScenarioError(source, where, f"the table {name!r} is not JSON ({exc})") \
                from None
        if not isinstance(table, dict):
            raise ScenarioError(source, where, f"the table {name!r} is a "
                                f"{type(table).__name__}; expected a JSON object")
        out[name] = table
    return out


def _double(text: str | None, source: str, where: str, attr: str) -> float:
    """A finite number from an attribute (:func:`wmr_cosim.scenario.checks.number_text`)."""
    return number_text(source, where, text, attr)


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

    def __init__(self, arc: SspArchive, source: str, folder: Path) -> None:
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
                tag = local_name(child.tag)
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
                tag = local_name(t.tag)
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
        from wmr_cosim.hosting.fmi.description import FmuFileError, read_fmu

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
            typ = next((local_name(t.tag) for t in c if isinstance(t.tag, str)
                        and local_name(t.tag) in ("Real", "Integer", "Boolean", "String",
                                              "Enumeration", "Binary")), None)
            comp.types[cname] = typ
        for ann in annotations(el, WMR_ANNOTATION):
            for s in ann.findall(f"{{{WMR_NS}}}Component"):
                if s.get("step") is not None:
                    comp.step = _double(s.get("step"), self.src, element_path(s), "step")
        if comp.step is None:
            for ann in annotations(el, OSP_ANNOTATION):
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
            btype = b.get("type", PARAMETER_SET_TYPE)
            if btype != PARAMETER_SET_TYPE:
                raise ScenarioError(self.src, where, f"type {btype!r} is not supported; "
                                    f"expected {PARAMETER_SET_TYPE}")
            if b.get("sourceBase", "SSD") != "SSD":
                raise ScenarioError(self.src, where, "sourceBase 'component' (a parameter "
                                    "file inside the FMU) is not supported")
            source = b.get("source")
            if source:
                member = self._member(source, where, "parameter values (SSV)")
                pset = self.arc.parse(member, "ssv")
                found = values(pset, self.arc.where(member))
            else:
                pv = b.find("ssd:ParameterValues", NS)
                sets = [] if pv is None else [c for c in pv if isinstance(c.tag, str)]
                if not sets:
                    continue
                pset = sets[0]
                if pset.tag != f"{{{NS['ssv']}}}ParameterSet":
                    raise ScenarioError(self.src, element_path(pset), "expected an "
                                        "ssv:ParameterSet inside ParameterValues")
                validate(detached(pset), "ssv", self.src)
                found = values(pset, self.src)
            mapping = self._mapping(b, where)
            prefix = b.get("prefix", "") or ""
            for name, value, vwhere in found:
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
            validate(detached(root), "ssm", self.src)
        return mapping(root)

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
        sv = variable(src.info, conn.source[1])
        dv = variable(dst.info, conn.target[1])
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
                v = variable(comp.info, var)
                if v.causality not in _SETTABLE:
                    self.warnings.append(f"{vwhere}: {var!r} of {comp.path} is {v.causality} "
                                         "and cannot be set; ignored")
                    continue
                comp.parameters[var] = typed(value, v)

    def _target(self, full: str, paths: list[str]) -> list[tuple[SspComponent, str]] | None:
        """The (component, variable) pairs that the hierarchical name ``full`` means: a
        component's variable, or what a system connector feeds (through further system
        connectors); None when nothing matches."""
        for p in paths:
            if full.startswith(p + "."):
                comp = self.by_path[p]
                var = full[len(p) + 1:]
                if variable(comp.info, var) is not None:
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
