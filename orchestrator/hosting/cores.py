"""The CPUs this process may use: the one place the master (how many isolated components
step at once), the FMU host (how long a child spins) and the study engine (how many
workers) ask."""

from __future__ import annotations

import os

__all__ = ["ENV", "usable_cores"]

#: Environment variable that caps the cores a process counts as its own: set by the
#: study engine for its workers, which share the machine (a whole number >= 1; anything
#: else is ignored).
ENV = "WMR_COSIM_CORES"


def usable_cores() -> int:
    """Cores this process may run on: its affinity mask (the machine's count where the
    platform has none), capped by :data:`ENV` when that is set; at least 1."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    share = os.environ.get(ENV, "")
    if share.isdigit() and int(share) >= 1:
        n = min(n, int(share))
    return max(1, n)
