"""What to run: scenario files and SSP archives, read and checked before anything runs.

- :mod:`.schema` - scenario files (TOML): parsing, ``--set`` overrides, the schema check,
  shipped scenarios found by name;
- :mod:`.checks` - the value checks every reader shares (scenarios, studies, SSP);
- :mod:`.limits` - the resource limits a scenario may lower, never raise;
- :mod:`.ssp` - SSP 1.0 archives read as scenarios.
"""

from .schema import (
    ComponentSpec,
    LoopSettings,
    Scenario,
    ScenarioEvent,
    StepControl,
    apply_overrides,
    find_scenario,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)

__all__ = ["ComponentSpec", "LoopSettings", "Scenario", "ScenarioEvent", "StepControl",
           "apply_overrides", "find_scenario", "load_scenario", "parse_scenario",
           "shipped_scenarios"]
