"""The limits that guard a run against its own input, and who may raise them.

Some inputs are dangerous by their size alone: an FMU archive that expands to
gigabytes, a run that would write terabytes of ``signals.csv`` or keep more results in
memory than the machine has. Each such limit has a ceiling that the user sets, in the
environment, and a scenario's ``[limits]`` table (or its ``--set limits.KEY=...``) may
only lower it: a scenario is the very input these limits protect against, so it cannot
lift them.

================ ============================ ========= ===================================
``[limits]`` key environment variable         default   bounds
================ ============================ ========= ===================================
fmu_extract_mb   ``WMR_COSIM_MAX_FMU_MB``     1024 MB   an FMU archive's uncompressed size
max_csv_mb       ``WMR_COSIM_MAX_CSV_MB``     10240 MB  the estimated ``signals.csv``
max_memory_mb    ``WMR_COSIM_MAX_MEMORY_MB``  4096 MB   the estimated results kept in memory
================ ============================ ========= ===================================

A value above the ceiling is refused (exit 2) naming the key, the value, the ceiling
and the variable that raises it, e.g. ``WMR_COSIM_MAX_CSV_MB=20000 wmr-cosim run ...``.
Every process of a run (the supervised worker, an isolated FMU's host process, a
study's workers on this machine) inherits the environment, so they all apply the same
ceilings, and a scenario's lower value only makes the parent refuse sooner.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from wmr_cosim.errors import ScenarioError
from wmr_cosim.safe_zip import DEFAULT_EXTRACT_LIMIT_MB, LIMIT_ENV
from wmr_cosim.scenario.checks import number, unknown_keys

__all__ = ["LIMITS", "Limit", "ceiling_mb", "effective_mb", "scenario_limits"]


@dataclass(frozen=True)
class Limit:
    """One limit: its ``[limits]`` key, the environment variable of its ceiling, the
    default ceiling (MB) and what it bounds."""

    key: str
    env: str
    default_mb: float
    bounds: str


#: The limits a scenario may lower, by ``[limits]`` key.
LIMITS = {limit.key: limit for limit in (
    # The archives' own (wmr_cosim.safe_zip): an FMU read outside any scenario (an
    # isolated FMU's host process, validate) is held to the same ceiling.
    Limit("fmu_extract_mb", LIMIT_ENV, DEFAULT_EXTRACT_LIMIT_MB,
          "the uncompressed size of an FMU archive"),
    Limit("max_csv_mb", "WMR_COSIM_MAX_CSV_MB", 10_240.0, "the estimated signals.csv"),
    Limit("max_memory_mb", "WMR_COSIM_MAX_MEMORY_MB", 4_096.0,
          "the estimated results kept in memory"),
)}


def ceiling_mb(key: str) -> float:
    """The ceiling of limit ``key`` (MB): its environment variable, else its default.

    Raises
    ------
    ScenarioError
        Naming the variable, when it is not a finite number > 0.
    """
    limit = LIMITS[key]
    raw = os.environ.get(limit.env)
    if raw is None:
        return limit.default_mb
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ScenarioError(limit.env, "", f"expected a number of megabytes > 0 (the "
                            f"ceiling of {limit.bounds}), got {raw!r}")
    return value


def effective_mb(key: str, given: Mapping[str, float]) -> float:
    """The limit a run is held to (MB): the scenario's value ``given[key]`` where it is
    lower than the ceiling, else the ceiling."""
    return min(given.get(key, math.inf), ceiling_mb(key))


def scenario_limits(source: str, table: Mapping[str, Any]) -> dict[str, float]:
    """Check a scenario's ``[limits]`` table: known keys, numbers > 0, none above its
    ceiling; the values (MB) by key.

    Raises
    ------
    ScenarioError
        Naming ``limits.KEY``; a value above the ceiling is named with the ceiling and
        the environment variable that raises it.
    """
    unknown_keys(source, "limits", dict(table), LIMITS)
    out = {}
    for key, raw in table.items():
        value = number(source, f"limits.{key}", raw, positive=True)
        top = ceiling_mb(key)
        if value > top:
            limit = LIMITS[key]
            origin = (f"set by {limit.env}" if limit.env in os.environ
                      else f"the default; {limit.env} is not set")
            raise ScenarioError(source, f"limits.{key}", f"{value:g} MB is above the "
                                f"ceiling of {top:g} MB ({origin}); a scenario may lower "
                                "this limit, never raise it: raise the ceiling with the "
                                f"environment variable {limit.env}, e.g. "
                                f"{limit.env}={value:g}, if you trust this input")
        out[key] = value
    return out
