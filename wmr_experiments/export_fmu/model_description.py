"""Finishing the model description PythonFMU (or PythonFMU3) writes for an export.

So that the FMU passes ``fmpy.validation.validate_fmu`` and tells an importer what it
needs: the FMU's description, author and generation tool; units (``UnitDefinitions``
and a ``unit`` on every variable whose unit is known, from the plant's table); start
values written with all 17 digits (PythonFMU writes 16, which does not give the same
double back); a ``ModelStructure`` that lists every output with ``dependencies=""``
(an output changes only in ``doStep``, never when an input is set, so it closes no
algebraic loop), also as an ``InitialUnknown``; for FMI 2.0 a ``VendorAnnotations``
entry naming the scenario, the component and its sample step; and
``documentation/index.html`` with these facts in short.
"""

from __future__ import annotations

import html
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

from wmr_fmus.plant_table import table

from .runtime import EXPORT_DIR

__all__ = ["finish"]


def finish(fmu: Path, export: dict, description: str, fmi_version: int) -> None:
    """Finish the model description PythonFMU(3) wrote in the FMU ``fmu`` (module
    docstring) and add ``documentation/index.html``, in place."""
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
    units = table().units
    used = []
    for v in export["variables"]:
        u = v.get("unit")
        if u and u in units and u not in used:
            used.append(u)
    return used


def _unit_elements(parent, export: dict, fmi3: bool) -> None:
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
    tool = ET.Element("Tool", name="wmr-cosim")
    ET.SubElement(tool, "Export", {
        "type": export["type"], "component": export["component"],
        "scenario": export["scenario"], "sampleStep": repr(export["sample_step"]),
        "sampled": "true" if export["sampled"] else "false",
        "timing": ("samples at t0 + k*sampleStep; outputs after the doStep that holds a "
                   "sample instant (inputs) or computed ahead (no inputs)")})
    return tool


def _finish_fmi2(root, export: dict, description: str) -> None:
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
