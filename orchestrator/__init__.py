"""The co-simulation master: scenarios, component adapters, scheduling, recording, CLI.

Typical use from Python::

    from wmr_cosim import Simulation
    sim = Simulation.from_file("scenarios/paper_case1.toml")
    results = sim.run()
    results["plant.x"]

The names below are imported on first use, so that a process that needs one part (the
isolation host's child, the command line's help) does not load the rest.
"""

from __future__ import annotations

import importlib

__all__ = [
    "ComponentError",
    "Results",
    "Scenario",
    "ScenarioError",
    "Simulation",
    "load_scenario",
    "run_scenario",
]

_HOME = {"ComponentError": "errors", "ScenarioError": "errors", "Scenario": "scenario.schema",
         "load_scenario": "scenario.schema", "Results": "simulation", "Simulation": "simulation",
         "run_scenario": "simulation"}


def __getattr__(name: str):
    if name in _HOME:
        return getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    raise AttributeError(f"module 'wmr_cosim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
