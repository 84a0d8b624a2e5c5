"""Scenario files for tests: one writer, and the open-loop scenario most tests start from.

:func:`write_scenario` writes TOML text or a dict (as :func:`tomllib.loads` would return
it) to ``<folder>/<name>.toml``, adding the scenario's ``name`` and a ``[simulation]``
table when the body has none, and on request an ``isolation`` for every FMU component
that names none (``isolation="none"`` runs FMUs given by path in the test's process,
where the engine would otherwise start a process for each). :func:`open_loop` is a
voltage schedule driving one plant.
"""

from __future__ import annotations

import copy
import re
import sys
from pathlib import Path
from typing import Any

from toml_writer import dumps

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

__all__ = ["open_loop", "schedule", "write_scenario"]

_TABLE = re.compile(r"^\[", re.M)  # a table header (continued arrays are indented)
_NAME = re.compile(r"^\s*name\s*=", re.M)


def write_scenario(folder: Path, body: str | dict[str, Any], *, name: str = "s",
                   sim: str | dict[str, Any] | None = None,
                   isolation: str | None = None) -> Path:
    """Write a scenario file and return its path, ``folder/<name>.toml``.

    Parameters
    ----------
    folder : Path
        Where to write it.
    body : str or dict
        The scenario: TOML text (top-level keys first, then tables) or a dict.
    name : str
        The file's stem, and the scenario's ``name`` unless ``body`` has one.
    sim : str or dict, optional
        The ``[simulation]`` table (TOML lines or a dict), added when given and ``body``
        has none.
    isolation : {"none", "process"}, optional
        Set on every FMU component (``fmu = ...``) that names no isolation; the text is
        then read and written again as TOML.
    """
    if isinstance(body, str):
        split = m.start() if (m := _TABLE.search(body)) else len(body)
        head, tables = body[:split], body[split:]
        if not _NAME.search(head):
            head = f'name = "{name}"\n' + head
        if sim is not None and "[simulation]" not in body:
            sim_text = sim if isinstance(sim, str) else dumps(sim)
            head = head.rstrip("\n") + "\n[simulation]\n" + sim_text.strip("\n") + "\n"
        text = head + tables
        if isolation is not None:
            text = dumps(_isolated(tomllib.loads(text), isolation))
    else:
        data = copy.deepcopy(body)
        data.setdefault("name", name)
        if sim is not None:
            data.setdefault("simulation", tomllib.loads(sim) if isinstance(sim, str) else sim)
        text = dumps(_isolated(data, isolation) if isolation is not None else data)
    path = Path(folder) / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _isolated(data: dict[str, Any], isolation: str) -> dict[str, Any]:
    for comp in data.get("components", {}).values():
        if isinstance(comp, dict) and "fmu" in comp:
            comp.setdefault("isolation", isolation)
    return data


def schedule(times=(0.0,), step: float = 0.1, **outputs) -> dict[str, Any]:
    """A ``components.sources:Schedule`` component: each output (a list as long as
    ``times``) held from its time (s) on, sampled every ``step`` (s)."""
    return {"type": "components.sources:Schedule", "step": step,
            "parameters": {"times": list(times), **{k: list(v) for k, v in outputs.items()}}}


def open_loop(plant: dict[str, Any] | None = None, *, driver: dict[str, Any] | None = None,
              stop_time: float = 1.0, base_step: float = 0.02,
              name: str = "open") -> dict[str, Any]:
    """A scenario dict: the component ``driver`` feeds ``u_r``, ``u_l`` to ``plant``.

    Parameters
    ----------
    plant : dict, optional
        The plant's component table (default: the Python robot plant at 0.02 s with
        ``h_max = 0.01`` s).
    driver : dict, optional
        The driver's component table (default: 1 V on both wheels, sampled every 0.1 s).
    stop_time, base_step : float
        The ``[simulation]`` table (s).
    name : str
        The scenario's name.
    """
    if plant is None:
        plant = {"type": "components.plants:PythonRobotPlant", "step": 0.02,
                 "parameters": {"h_max": 0.01}}
    return {
        "name": name,
        "connections": [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]],
        "simulation": {"stop_time": stop_time, "base_step": base_step},
        "components": {"driver": driver if driver is not None
                       else schedule(u_r=[1.0], u_l=[1.0]),
                       "plant": plant},
    }
