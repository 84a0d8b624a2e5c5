"""The SSP 1.0 XML vocabulary and its checks, shared by the reader and the writer.

Namespaces, the annotation types of this project and of libcosim (Open Simulation
Platform), the normative SSP 1.0 XML schemas (XSD 1.0) that FMPy ships in
``fmpy/ssp/schema`` (FMPy is a dependency of the engine already), and one way to parse
an SSP document: lxml with entity expansion, network access and huge trees off; XML that
is not well-formed, and a document type declaration (whose entities would change what
is read), are a :class:`ScenarioError` naming the file. Why not ``pyssp-standard``: it
is an alpha (0.9, "Development Status 3"), adds ``pint`` and ``xmlschema`` for what lxml
already does, and ships the same XSDs; lxml with the official schemas is the smaller and
better-kept dependency.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from lxml import etree
from wmr_cosim.errors import ScenarioError

__all__ = ["FMU_TYPE", "NS", "OSP_ANNOTATION", "OSP_NS", "PARAMETER_SET_TYPE", "SCHEMAS",
           "SSD_NAME", "WMR_ANNOTATION", "WMR_NS", "annotations", "detached",
           "element_path", "local_name", "parse_xml", "parser", "schema", "schema_folder",
           "validate"]

#: The system structure's member name at the archive's root.
SSD_NAME = "SystemStructure.ssd"
#: Namespaces of SSP 1.0 by their usual prefixes.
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
#: A component's ``type`` for an FMU.
FMU_TYPE = "application/x-fmu-sharedlibrary"
#: A parameter binding's ``type`` for a parameter set (SSV).
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
#: Schema files (in FMPy's ``ssp/schema`` folder) by document kind.
SCHEMAS = {"ssd": "SystemStructureDescription.xsd",
           "ssv": "SystemStructureParameterValues.xsd",
           "ssm": "SystemStructureParameterMapping.xsd"}

_SCHEMAS: dict[str, Any] = {}


def schema_folder() -> Path:
    """FMPy's folder of the SSP 1.0 XSDs."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "ssp" / "schema"


def schema(kind: str) -> etree.XMLSchema:
    """The lxml ``XMLSchema`` of ``kind`` (``ssd``, ``ssv``, ``ssm``), loaded once."""
    if kind not in _SCHEMAS:
        _SCHEMAS[kind] = etree.XMLSchema(file=str(schema_folder() / SCHEMAS[kind]))
    return _SCHEMAS[kind]


def parser() -> etree.XMLParser:
    """The parser for SSP documents: no entity expansion, no network, no huge trees."""
    return etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False,
                           remove_blank_text=False)


def parse_xml(data: bytes, source: str) -> etree._Element:
    """The root element of the XML document ``data`` from ``source`` (for messages).

    Raises
    ------
    ScenarioError
        When it is not well-formed XML (an undefined entity, say) or declares a document
        type, naming ``source``.
    """
    try:
        root = etree.fromstring(data, parser())
    except etree.XMLSyntaxError as exc:
        raise ScenarioError(source, "", f"is not well-formed XML ({exc})") from None
    if root.getroottree().docinfo.doctype:
        # SSP documents are defined by XML schemas; a document type only brings entity
        # declarations, which are not expanded here and would change what is read.
        raise ScenarioError(source, "", "declares a document type (<!DOCTYPE ...>), which "
                            "an SSP document has none of; remove it")
    return root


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


def detached(el) -> etree._Element:
    """A copy of ``el`` as the root of a document of its own (to validate inline content
    such as a ``ParameterSet`` inside an SSD), made without parsing text again."""
    return copy.deepcopy(el)


def element_path(el) -> str:
    """``/SystemStructureDescription/System[@name='x']/Elements/Component[@name='y']``:
    the element's path with local names, ``[@name=...]`` where it has a name, else its
    1-based position among siblings of its kind where there are several."""
    parts = []
    while el is not None:
        tag = local_name(el.tag)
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


def local_name(tag) -> str:
    """An element's tag without its namespace (``{ns}Component`` -> ``Component``)."""
    return tag.split("}", 1)[1] if isinstance(tag, str) and "}" in tag else str(tag)


def annotations(el, kind: str) -> list:
    """The ``ssc:Annotation`` children of ``el``'s ``Annotations`` with ``type`` ``kind``."""
    anns = el.find("ssd:Annotations", NS)
    if anns is None:
        return []
    return [a for a in anns.findall("ssc:Annotation", NS) if a.get("type") == kind]
