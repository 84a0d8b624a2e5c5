"""``wmr-cosim export-ssp``: a scenario as an SSP 1.0 archive that other tools run.

The archive holds ``SystemStructure.ssd`` and, under ``resources/``, every component
as an FMU (the plant FMU(s) copied, each Python component exported as in
:mod:`wmr_experiments.export_fmu`) and one parameter file ``<component>.ssv`` per
component, bound to it by an external ``ParameterBinding``; every SSV's ``ParameterSet``
has the scenario's name (one named set over all components: ecos applies one named set,
libcosim a component's first one)::

    SystemStructure.ssd   System: Components (source, Connectors with type and unit,
                          ParameterBindings, step annotations), Connections; Units;
                          DefaultExperiment (start, stop; base step, algorithm, settle
                          time); the metric roles on the System
    resources/plant.fmu  resources/controller.fmu  resources/reference.fmu ...
    resources/plant.ssv  resources/controller.ssv  resources/reference.ssv ...

Connectors: every output of each FMU (so that every tool records them), its connected
inputs and its bound parameters; an input nothing feeds gets no connector (FMPy's SSP
simulation sets every input connector to 0.0 at every step, and would overwrite its
start value). Parameters: the scenario's values of the FMU components (by the FMU's own
names, through ``map``), and the exposed parameters of an exported component at their
baked values. Start values of the connected inputs: the values the connected outputs
have when the system is initialised in our master (FMPy's SSP simulation exchanges
nothing during initialisation; with these, the exported controller's first sample
reads the same values there as in libcosim and our master).

Step sizes, twice: this project's annotation (``type="org.wmr-cosim"``,
``<wmr:Component step=...>`` on each component, ``<wmr:Simulation baseStep=...
algorithm=... settleTime=...>`` on the DefaultExperiment, ``<wmr:Metrics ...>`` on the
System) and libcosim's OSP form, which its SSP loader reads: ``osp:StepSizeHint`` on each
component and ``osp:Algorithm/osp:FixedStepAlgorithm baseStepSize`` on the
DefaultExperiment. ``rates="single"`` gives every component the base step (what a
single-rate master such as FMPy's SSP simulation does anyway); the exported components
still sample on their own grids.

The archive is written as :class:`~wmr_experiments.output_file.OutputFile` says (whole
or not at all, never over an input) and names no path of the machine that wrote it.
The SSD and SSVs are validated against the SSP 1.0 schemas before the archive is
written (:func:`wmr_cosim.scenario.ssp.schema.validate`, the schemas the reader uses).
"""

from __future__ import annotations

import copy
import datetime
import json
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any

__all__ = ["RATES", "describe_ssp", "export_ssp"]

#: How component steps are written: the scenario's, or every one at the base step.
RATES = ("scenario", "single")

_SSP_TYPES = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer",
              "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer", "UInt16": "Integer",
              "Int32": "Integer", "UInt32": "Integer", "Int64": "Integer",
              "UInt64": "Integer", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Enumeration"}


def export_ssp(scenario, out: str | Path, overrides=(), rates: str = "scenario",
               algorithm: str | None = None, allow_modules=(),
               initial_inputs: bool = True) -> Path:
    """Write ``scenario`` as an SSP archive ``out`` (module docstring).

    Parameters
    ----------
    scenario : str, Path or Scenario
        A scenario file or name, or a loaded scenario.
    out : str or Path
        The ``.ssp`` file to write.
    overrides : sequence of str
        ``--set`` values for the scenario file.
    rates : str
        ``"scenario"`` (each component at its step) or ``"single"`` (every one at the base
        step).
    algorithm : str, optional
        The algorithm to annotate (default: the scenario's).
    allow_modules : iterable of path
        As ``run --allow-module``.
    initial_inputs : bool
        Give the connected inputs start values from an initialisation in our master.

    Returns
    -------
    Path
    """
    from wmr_cosim.errors import ScenarioError
    from wmr_cosim.scenario.schema import ALGORITHMS, Scenario, load_scenario
    from wmr_cosim.scenario.ssp.schema import validate

    from .export_fmu import builder, export_fmu
    from .output_file import OutputFile

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, list(overrides))
    if any(spec.kind == "python" for spec in sc.components.values()):
        builder(2, "export-ssp of a scenario with Python components")  # they become FMUs
    if rates not in RATES:
        raise ScenarioError("--rates", "", f"expected one of {list(RATES)}, got {rates!r}")
    algorithm = algorithm or sc.algorithm
    if algorithm not in ALGORITHMS:
        raise ScenarioError("--algorithm", "", f"expected one of {list(ALGORITHMS)}")
    out = Path(out)
    with OutputFile(out, inputs=_inputs(sc)) as target, \
            tempfile.TemporaryDirectory(prefix="wmr-ssp-") as tmp:
        res = Path(tmp) / "resources"
        res.mkdir()
        parts = _components(sc, res, export_fmu, allow_modules, rates)
        if initial_inputs:
            _initial_inputs(sc, parts)
        ssd = _ssd(sc, parts, algorithm)
        validate(ssd, "ssd", f"{out}:SystemStructure.ssd")
        files = {"SystemStructure.ssd": _xml(ssd)}
        for p in parts.values():
            ssv = _ssv(p, sc.name)
            validate(ssv, "ssv", f"{out}:resources/{p['ssv']}")
            files[f"resources/{p['ssv']}"] = _xml(ssv)
        with zipfile.ZipFile(target.file, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in files.items():
                zf.writestr(name, data)
            for f in sorted(res.glob("*.fmu")):
                zf.write(f, f"resources/{f.name}")
        return target.commit()


def _inputs(sc) -> list[Path | str]:
    """The files an export of ``sc`` reads: the scenario, its FMUs, the code its Python
    components bundle."""
    from wmr_cosim.hosting.fmi.builtins import resolve_fmu
    from wmr_cosim.hosting.python_component import real_module

    from .export_fmu.bundle import bundle_files, source_file

    out: list[Path | str] = [sc.source]
    for spec in sc.components.values():
        if spec.kind == "python":
            module = real_module(spec.target.split(":")[0])
            out += [source_file(p) for p in bundle_files(module)]
        else:
            out.append(resolve_fmu(spec.target, sc.base_dir))
    return out


def _components(sc, res: Path, export_fmu, allow_modules, rates: str) -> dict[str, dict]:
    """Each component's FMU in ``res`` and what the SSD and SSV say of it."""
    from wmr_cosim.errors import ScenarioError
    from wmr_cosim.hosting.fmi.builtins import resolve_fmu
    from wmr_cosim.hosting.fmi.description import read_fmu

    parts: dict[str, dict] = {}
    used: dict[str, str] = {}
    for name in sc.order:
        spec = sc.components[name]
        step = sc.base_step if rates == "single" else spec.step
        info: dict[str, Any] = {"name": name, "step": step, "own_step": spec.step,
                                "ssv": f"{name}.ssv", "map": dict(spec.map)}
        if spec.kind == "python":
            fmu = res / f"{name}.fmu"
            if fmu.name in used:
                raise ScenarioError(sc.source, f"components.{name}", "two components would "
                                    f"share the file name {fmu.name}")
            export_fmu(sc, name, fmu, allow_modules=allow_modules)
            info.update(kind="python", type=spec.target, parameters={})
        else:
            src = resolve_fmu(spec.target, sc.base_dir)
            key = str(src.resolve())
            if key in used:
                fmu = res / used[key]
            else:
                fname = src.name
                n = 2
                while (res / fname).exists():
                    fname = f"{src.stem}_{n}{src.suffix}"
                    n += 1
                fmu = res / fname
                shutil.copyfile(src, fmu)
                used[key] = fname
            params = {}
            for k, v in spec.parameters.items():
                if isinstance(v, list):
                    raise ScenarioError(sc.source, f"components.{name}.parameters.{k}",
                                        "an array value has no SSP 1.0 form (parameter "
                                        "values are scalars)")
                params[spec.map.get(k, k)] = v
            # The FMU's name, not where it was on this machine.
            info.update(kind="fmu", type=Path(spec.target).name, parameters=params)
        used.setdefault(fmu.name, fmu.name)
        fi = read_fmu(fmu)
        info["fmu"] = fmu
        info["info"] = fi
        info["md"] = fi.md
        if spec.kind == "python":
            import json

            with zipfile.ZipFile(fmu) as zf:
                export = json.loads(zf.read("resources/wmr_export/export.json"))
            info["parameters"] = {p["name"]: p["start"] for p in export["exposed"]}
            info["sample_step"] = export["sample_step"]
        parts[name] = info
    for fc, fv, tc, tv in sc.connections:
        src, dst = parts[fc], parts[tc]
        src.setdefault("connected_out", set()).add(src["map"].get(fv, fv))
        dst.setdefault("connected_in", set()).add(dst["map"].get(tv, tv))
    return parts


def _initial_inputs(sc, parts: dict[str, dict]) -> None:
    """Start values of the connected inputs: the all-FMU system initialised in our
    master, the connected outputs read."""
    from wmr_cosim.scenario.schema import parse_scenario
    from wmr_cosim.simulation import Simulation

    data = _all_fmu_data(sc, parts)
    scenario = parse_scenario(data, f"{sc.source} (as FMUs)")
    sim = Simulation(scenario, keep_in_memory=False, plots=False)
    try:
        sim.initialize()
        for fc, fv, tc, tv in sc.connections:
            value = sim.get(f"{fc}.{parts[fc]['map'].get(fv, fv)}")
            parts[tc].setdefault("inputs", {})[parts[tc]["map"].get(tv, tv)] = value
    finally:
        sim.close()


def _all_fmu_data(sc, parts: dict[str, dict]) -> dict[str, Any]:
    """The scenario with every component as its FMU in the archive folder."""
    comps = {}
    for name in sc.order:
        p = parts[name]
        entry: dict[str, Any] = {"fmu": str(p["fmu"]), "step": p["step"]}
        if p["kind"] == "fmu" and p["parameters"]:
            entry["parameters"] = dict(p["parameters"])
        entry["isolation"] = "none"
        comps[name] = entry
    conns = [[f"{fc}.{parts[fc]['map'].get(fv, fv)}", f"{tc}.{parts[tc]['map'].get(tv, tv)}"]
             for fc, fv, tc, tv in sc.connections]
    return {"name": sc.name, "simulation": {
        "start_time": sc.start_time, "stop_time": sc.stop_time, "base_step": sc.base_step,
        "algorithm": sc.algorithm, "settle_time": sc.settle_time, "order": list(sc.order)},
        "components": comps, "connections": conns, **copy.deepcopy(sc.analyses)}


def _var_unit(md, var_name: str) -> str | None:
    for v in md.modelVariables:
        if v.name == var_name:
            if getattr(v, "unit", None):
                return v.unit
            dt = getattr(v, "declaredType", None)
            return getattr(dt, "unit", None) if dt is not None else None
    return None


def _unit_table(parts: dict[str, dict]) -> dict[str, dict[str, float]]:
    """Unit name -> base-unit exponents, from the FMUs' unit definitions."""
    out: dict[str, dict[str, float]] = {}
    for p in parts.values():
        for u in getattr(p["md"], "unitDefinitions", None) or []:
            bu = getattr(u, "baseUnit", None)
            if bu is None or u.name in out:
                continue
            out[u.name] = {k: getattr(bu, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd",
                                                       "rad", "factor", "offset")
                           if getattr(bu, k, None) not in (None, 0, 0.0)
                           or (k == "factor" and getattr(bu, k, 1.0) != 1.0)}
    return out


def _ssd(sc, parts: dict[str, dict], algorithm: str):
    from lxml import etree
    from wmr_cosim.scenario.ssp.schema import NS, OSP_ANNOTATION, OSP_NS, WMR_ANNOTATION, WMR_NS

    nsmap = {"ssd": NS["ssd"], "ssc": NS["ssc"], "ssv": NS["ssv"], "osp": OSP_NS,
             "wmr": WMR_NS}
    ssd, ssc = f"{{{NS['ssd']}}}", f"{{{NS['ssc']}}}"
    osp, wmr = f"{{{OSP_NS}}}", f"{{{WMR_NS}}}"
    now = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()
    root = etree.Element(f"{ssd}SystemStructureDescription", nsmap=nsmap, version="1.0",
                         name=sc.name, generationTool="wmr-cosim export-ssp",
                         generationDateAndTime=now)
    system = etree.SubElement(root, f"{ssd}System", name=sc.name)
    desc = sc.data.get("description")
    if isinstance(desc, str) and desc:
        system.set("description", desc)
    elements = etree.SubElement(system, f"{ssd}Elements")
    units = _unit_table(parts)
    used_units: set[str] = set()
    for name in sc.order:
        p = parts[name]
        fi = p["info"]
        comp = etree.SubElement(elements, f"{ssd}Component", name=name,
                                source=f"resources/{p['fmu'].name}",
                                type="application/x-fmu-sharedlibrary",
                                implementation="CoSimulation")
        conns = etree.SubElement(comp, f"{ssd}Connectors")
        wanted = []
        for v in fi.variables.values():
            if v.causality == "output" and v.kind in ("real", "integer", "boolean", "string"):
                wanted.append((v, "output"))
            elif v.causality == "input" and v.name in p.get("connected_in", ()):
                wanted.append((v, "input"))
            elif v.causality in ("parameter", "structuralParameter") \
                    and v.name in p["parameters"]:
                wanted.append((v, "parameter"))
        for v, kind in wanted:
            if v.shape:
                continue  # arrays (FMI 3.0) have no SSP 1.0 connector
            c = etree.SubElement(conns, f"{ssd}Connector", name=v.name, kind=kind)
            if v.description:
                c.set("description", v.description)
            typ = _SSP_TYPES.get(v.fmi_type, "Real")
            t = etree.SubElement(c, f"{ssc}{typ}")
            if typ == "Enumeration":
                t.set("name", v.fmi_type)
            unit = _var_unit(p["md"], v.name) if typ == "Real" else None
            if unit and unit in units:
                t.set("unit", unit)
                used_units.add(unit)
        pbs = etree.SubElement(comp, f"{ssd}ParameterBindings")
        etree.SubElement(pbs, f"{ssd}ParameterBinding", source=f"resources/{p['ssv']}",
                         type="application/x-ssp-parameter-set")
        anns = etree.SubElement(comp, f"{ssd}Annotations")
        a = etree.SubElement(anns, f"{ssc}Annotation", type=WMR_ANNOTATION)
        attrs = {"step": repr(float(p["step"])), "type": p["type"],
                 "kind": "exported" if p["kind"] == "python" else "fmu"}
        if "sample_step" in p:
            attrs["sampleStep"] = repr(float(p["sample_step"]))
        etree.SubElement(a, f"{wmr}Component", attrs)
        a = etree.SubElement(anns, f"{ssc}Annotation", type=OSP_ANNOTATION)
        etree.SubElement(a, f"{osp}StepSizeHint", value=repr(float(p["step"])))
    if sc.connections:
        cs = etree.SubElement(system, f"{ssd}Connections")
        for fc, fv, tc, tv in sc.connections:
            etree.SubElement(cs, f"{ssd}Connection", startElement=fc,
                             startConnector=parts[fc]["map"].get(fv, fv), endElement=tc,
                             endConnector=parts[tc]["map"].get(tv, tv))
    if sc.analyses:
        anns = etree.SubElement(system, f"{ssd}Annotations")
        a = etree.SubElement(anns, f"{ssc}Annotation", type=WMR_ANNOTATION)
        for name, table in sc.analyses.items():  # component names are element names
            etree.SubElement(a, f"{wmr}Table", name=name).text = json.dumps(table)
    if used_units:
        us = etree.SubElement(root, f"{ssd}Units")
        for u in sorted(used_units):
            unit = etree.SubElement(us, f"{ssc}Unit", name=u)
            etree.SubElement(unit, f"{ssc}BaseUnit", {k: _num(v) for k, v in units[u].items()})
    de = etree.SubElement(root, f"{ssd}DefaultExperiment", startTime=repr(sc.start_time),
                          stopTime=repr(sc.stop_time))
    anns = etree.SubElement(de, f"{ssd}Annotations")
    a = etree.SubElement(anns, f"{ssc}Annotation", type=WMR_ANNOTATION)
    etree.SubElement(a, f"{wmr}Simulation", baseStep=repr(sc.base_step), algorithm=algorithm,
                     settleTime=repr(sc.settle_time))
    a = etree.SubElement(anns, f"{ssc}Annotation", type=OSP_ANNOTATION)
    alg = etree.SubElement(a, f"{osp}Algorithm")
    etree.SubElement(alg, f"{osp}FixedStepAlgorithm", baseStepSize=repr(sc.base_step))
    return root


def _num(v) -> str:
    if isinstance(v, float) and v.is_integer() and abs(v) < 2**31:
        return str(int(v))
    return repr(v) if isinstance(v, float) else str(v)


def _ssv(p: dict, set_name: str):
    from lxml import etree
    from wmr_cosim.scenario.ssp.schema import NS

    ssv, ssc = f"{{{NS['ssv']}}}", f"{{{NS['ssc']}}}"
    root = etree.Element(f"{ssv}ParameterSet", nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]},
                         version="1.0", name=set_name)
    params = etree.SubElement(root, f"{ssv}Parameters")
    fi = p["info"]
    values = list(p["parameters"].items())
    inputs = p.get("inputs", {})
    for name, value in values + list(inputs.items()):
        var = fi.variables.get(name)
        if var is None:
            continue
        el = etree.SubElement(params, f"{ssv}Parameter", name=name)
        if name in inputs and name not in p["parameters"]:
            el.set("description", "start value of a connected input: the connected "
                   "output's value after initialisation")
        typ = _SSP_TYPES.get(var.fmi_type, "Real")
        if typ == "Real":
            etree.SubElement(el, f"{ssv}Real", value=repr(float(value)))
        elif typ == "Integer":
            etree.SubElement(el, f"{ssv}Integer", value=str(int(value)))
        elif typ == "Boolean":
            etree.SubElement(el, f"{ssv}Boolean", value="true" if value else "false")
        elif typ == "Enumeration":
            etree.SubElement(el, f"{ssv}Enumeration", value=str(value))
        else:
            etree.SubElement(el, f"{ssv}String", value=str(value))
    del ssc
    return root


def _xml(root) -> bytes:
    from lxml import etree

    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def describe_ssp(path: str | Path) -> dict[str, Any]:
    """What this project's annotations in an SSP say: ``components`` (name -> ``step``,
    ``sample_step``, ``type``, ``kind``), ``tables`` (the analyses'), ``base_step``,
    ``algorithm``, ``settle_time``; empty entries for an SSP from another tool."""
    from wmr_cosim.scenario.ssp.schema import NS, SSD_NAME, WMR_ANNOTATION, WMR_NS, parse_xml

    with zipfile.ZipFile(path) as zf:
        root = parse_xml(zf.read(SSD_NAME), f"{path}:{SSD_NAME}")
    out: dict[str, Any] = {"components": {}, "tables": {}}
    q = f"ssc:Annotation[@type='{WMR_ANNOTATION}']"
    for comp in root.iterfind(".//ssd:Component", NS):
        for el in comp.iterfind(f"ssd:Annotations/{q}/wmr:Component",
                                {**NS, "wmr": WMR_NS}):
            entry = {"type": el.get("type"), "kind": el.get("kind")}
            for attr, key in (("step", "step"), ("sampleStep", "sample_step")):
                if el.get(attr) is not None:
                    entry[key] = float(el.get(attr))
            out["components"][comp.get("name")] = entry
    for el in root.iterfind(f"ssd:System/ssd:Annotations/{q}/wmr:Table",
                            {**NS, "wmr": WMR_NS}):
        out["tables"][el.get("name")] = json.loads(el.text or "{}")
    for el in root.iterfind(f"ssd:DefaultExperiment/ssd:Annotations/{q}/wmr:Simulation",
                            {**NS, "wmr": WMR_NS}):
        for attr, key in (("baseStep", "base_step"), ("settleTime", "settle_time")):
            if el.get(attr) is not None:
                out[key] = float(el.get(attr))
        out["algorithm"] = el.get("algorithm")
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        for attr, key in (("startTime", "start_time"), ("stopTime", "stop_time")):
            if de.get(attr) is not None:
                out[key] = float(de.get(attr))
    return copy.deepcopy(out)
