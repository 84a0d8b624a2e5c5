"""The variables of an exported component's FMU: its inputs and outputs, and a parameter
for every scalar leaf of its parameters (``Np``, ``model.m_c``, ``trajectory.center[1]``,
``Q[2]``) and every scalar default of its constructor; one named like an input or output
is ``parameters.<name>``. Units come from the plant's table and the names below.
"""

from __future__ import annotations

import inspect
import math
import re

from wmr_cosim.errors import ScenarioError
from wmr_fmus.plant_table import table

__all__ = ["variables"]

_FMI_TYPES = {"real": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"}
_ZERO = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}
#: Units of parameters by their leaf name (the plant table gives those of ``model.*``).
_PARAMETER_UNITS = {"T": "s", "u_min": "V", "u_max": "V", "t_on": "s", "tau_d_v": "N",
                    "tau_d_w": "N.m", "times": "s", "h_max": "s", "jac_h_max": "s"}
_TRAJECTORY_UNITS = {"center": "m", "start": "m", "radius": "m", "amplitude": "m",
                     "omega": "rad/s", "phase": "rad", "heading": "rad", "speed": "m/s"}


def variables(sc, component, cls, params, inputs, outputs, kinds, sampled):
    """The FMU's variables (parameters, inputs, outputs) and the exposed parameters, as
    ``export.json`` lists them (``variables``, ``exposed``)."""
    plant = {v.name: v for v in table().variables}
    found, exposed = [], []
    names = set(inputs) | set(outputs)
    for name, path, value, given in _leaves(cls, params):
        if name in names:
            # A parameter named like an input or output (StepDisturbance's tau_d_v).
            name = f"parameters.{name}"
        if name in names or any(v["name"] == name for v in found):
            raise ScenarioError(sc.source, f"components.{component}.parameters.{path[0]}",
                                f"parameter {name!r} clashes with another variable of the "
                                "FMU")
        ftype = _fmi_type(value)
        origin = "scenario value" if given else "the class's default"
        found.append({"name": name, "type": ftype, "causality": "parameter",
                          "variability": "fixed", "start": value,
                          "unit": _parameter_unit(path, plant) if ftype == "Real" else "",
                          "description": f"parameter {name} of {cls.__name__} ({origin}; "
                                         "as exported)"})
        exposed.append({"name": name, "path": path, "start": value})
    for causality, group in (("input", inputs), ("output", outputs)):
        for name in group:
            kind = kinds.get(name, "real")
            ftype = _FMI_TYPES.get(kind)
            if ftype is None:
                raise ScenarioError(sc.source, f"components.{component}.type",
                                    f"{name!r} is of kind {kind!r}; an FMU variable is "
                                    "real, integer, boolean or string")
            p = plant.get(name)
            what = p.description if p is not None and p.description else name
            if causality == "output":
                held = "held between samples" if sampled else "at the step's end"
                desc = f"{what} ({held})"
            else:
                desc = f"{what} (measured)" if sampled else what
            found.append({
                "name": name, "type": ftype, "causality": causality,
                "variability": "discrete" if (causality == "output" and sampled
                                              or ftype != "Real") else "continuous",
                "start": _ZERO[ftype], "unit": p.unit if p is not None and ftype == "Real"
                else "", "description": desc})
    return found, exposed


def _leaves(cls, params):
    """``(FMU name, path, value, given)`` of every scalar parameter: the leaves of the
    given (nested) values and the scalar defaults of the constructor not given."""
    def walk(value, name, path):
        if isinstance(value, dict):
            for k, v in value.items():
                if isinstance(k, str) and re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", k):
                    yield from walk(v, f"{name}.{k}" if name else k, [*path, k])
        elif isinstance(value, list):
            for i, v in enumerate(value):
                if isinstance(v, list):
                    for j, w in enumerate(v):
                        if _scalar(w):
                            yield f"{name}[{i + 1},{j + 1}]", [*path, i, j], w
                elif _scalar(v):
                    yield f"{name}[{i + 1}]", [*path, i], v
        elif _scalar(value):
            yield name, path, value

    out = []
    for k, v in params.items():
        out += [(n, p, x, True) for n, p, x in walk(v, k, [k])]
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        sig = None
    if sig is not None:
        for p in sig.parameters.values():
            if p.name in params or p.default is inspect.Parameter.empty:
                continue
            if _scalar(p.default) and p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                                 inspect.Parameter.KEYWORD_ONLY):
                out.append((p.name, [p.name], p.default, False))
    return out


def _scalar(v) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, bool) or isinstance(v, str):
        return True
    return isinstance(v, int) and -2**31 <= v < 2**31


def _fmi_type(v) -> str:
    if isinstance(v, bool):
        return "Boolean"
    if isinstance(v, int):
        return "Integer"
    if isinstance(v, float):
        return "Real"
    return "String"


def _parameter_unit(path: list, plant: dict) -> str:
    if not isinstance(path[-1], str) and len(path) >= 2:
        leaf = path[-2] if isinstance(path[-2], str) else ""
    else:
        leaf = path[-1]
    if path[0] in ("model", "oracle_model") and leaf in plant:
        return plant[leaf].unit
    if path[0] == "trajectory":
        return _TRAJECTORY_UNITS.get(leaf, "")
    return _PARAMETER_UNITS.get(leaf, "")
