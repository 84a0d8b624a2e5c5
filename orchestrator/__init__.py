"""The co-simulation master: scenarios, component adapters, scheduling, recording, CLI.

Typical use from Python::

    from orchestrator import Simulation
    sim = Simulation.from_file("scenarios/paper_case1.toml")
    results = sim.run()
    results["plant.x"]
"""

from .errors import ComponentError, ScenarioError
from .scenario import Scenario, load_scenario
from .simulation import Results, Simulation, run_scenario

__all__ = [
    "ComponentError",
    "Results",
    "Scenario",
    "ScenarioError",
    "Simulation",
    "load_scenario",
    "run_scenario",
]
