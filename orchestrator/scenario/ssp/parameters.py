"""Parameter values of an SSP: the values of a parameter set (SSV), the renaming and
transformations of a parameter mapping (SSM), and the value as the FMU variable takes
it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from wmr_cosim.scenario.ssp.schema import NS, element_path, local_name

__all__ = ["mapping", "typed", "values", "variable"]


def values(pset, where_file: str) -> list[tuple[str, Any, str]]:
    """``(name, value, where)`` of each parameter of the (validated) ``ssv:ParameterSet``
    ``pset``; ``where`` names ``where_file`` and the parameter's element."""
    out = []
    params = pset.find("ssv:Parameters", NS)
    for p in [] if params is None else params.findall("ssv:Parameter", NS):
        name = p.get("name")
        for v in p:
            if not isinstance(v.tag, str):
                continue
            tag = local_name(v.tag)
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


def mapping(root) -> Callable[[str, Any], tuple[str, Any]]:
    """The (validated) ``ssm:ParameterMapping`` ``root`` as ``apply(name, value) ->
    (name, value)``: renamed and transformed where an entry says so."""
    entries = {}
    for e in root.findall("ssm:MappingEntry", NS):
        tr = None
        for t in e:
            if not isinstance(t.tag, str):
                continue
            tag = local_name(t.tag)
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


def variable(info, name: str):
    """The variable ``name`` of the FMU ``info`` (an FMI 3.0 array's element names its
    array), or None."""
    v = info.variables.get(name)
    if v is not None:
        return v
    for var in info.variables.values():
        if name in var.elements:
            return var
    return None


def typed(value, var):
    """``value`` as variable ``var`` takes it (a Real from an integer, and so on)."""
    if var.kind == "real" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if var.kind == "integer" and isinstance(value, float) and value.is_integer():
        return int(value)
    if var.kind == "boolean" and isinstance(value, (int, float)) and not isinstance(value,
                                                                                     bool):
        return bool(value)
    return value
