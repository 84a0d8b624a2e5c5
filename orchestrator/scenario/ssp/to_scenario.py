"""A read SSP as scenario data: what :func:`wmr_cosim.scenario.schema.parse_scenario` checks.

FMU components by their flattened names, the connections, ``[simulation]`` from the
DefaultExperiment and the annotations, the metric roles, and a
:class:`~wmr_cosim.scenario.ssp.transform.LinearTransformation` component (``ssp_gain_N``)
on each transformed connection, ordered right after its source. This module knows the
scenario's keys as data only; it imports nothing of :mod:`wmr_cosim.scenario.schema`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from wmr_cosim.scenario.ssp.model import SspSystem
from wmr_cosim.scenario.ssp.reader import parse_ssp
from wmr_cosim.scenario.ssp.transform import TYPE as TRANSFORM_TYPE

__all__ = ["read_ssp", "scenario_data"]


def read_ssp(path: str | Path, extract_to: str | Path | None = None) -> dict[str, Any]:
    """The scenario data of an SSP archive (the package docstring says what is read).

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` file.
    extract_to : str or Path, optional
        Folder for the FMUs in it (default: a folder in this process's folder of
        extractions, removed when the process ends).

    Returns
    -------
    dict
        Scenario data for :func:`wmr_cosim.scenario.schema.parse_scenario`.

    Raises
    ------
    ScenarioError
        Naming ``SSP:member`` and the element.
    """
    return scenario_data(parse_ssp(path, extract_to))


def scenario_data(system: SspSystem) -> dict[str, Any]:
    """The scenario data of a read SSP (module docstring)."""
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
    gain_step = _base_step(system, sim)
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
        gain: dict[str, Any] = {"type": TRANSFORM_TYPE, "isolation": "none",
                                "parameters": {"factor": conn.factor, "offset": conn.offset}}
        if gain_step is not None:
            gain["step"] = gain_step  # every base step: it passes each new value on
        components[g] = gain
        after.setdefault(names[conn.source[0]], []).append(g)
        connections += [[src, f"{g}.u"], [f"{g}.y", dst]]
    if after:
        order = [n for name in order for n in (name, *after.get(name, ()))]
    sim["order"] = order
    data: dict[str, Any] = {"name": system.name, "simulation": sim, "components": components,
                            "connections": connections}
    if system.description:
        data["description"] = system.description
    for table, values in system.tables.items():
        data[table] = _renamed(values, names)
    return data


def _renamed(value: Any, names: dict[str, str]) -> Any:
    """``value`` with every string that is an SSP component's path replaced by that
    component's name in the scenario."""
    if isinstance(value, dict):
        return {k: _renamed(v, names) for k, v in value.items()}
    if isinstance(value, list):
        return [_renamed(v, names) for v in value]
    if isinstance(value, str):
        return names.get(value, value)
    return value


def _base_step(system: SspSystem, sim: dict[str, Any]) -> float | None:
    """The base step the scenario will have (s): the SSP's, else the first FMU's
    DefaultExperiment step size (the scenario's own default); None when neither gives
    one (the scenario then says that the base step is missing)."""
    if "base_step" in sim:
        return sim["base_step"]
    for c in system.components:
        try:
            step = c.info.default_experiment().get("step")
        except ValueError:  # a DefaultExperiment that is no number: the scenario says so
            continue
        if step is not None and step > 0:
            return step
    return None
