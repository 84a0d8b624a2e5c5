"""The CPUs this process may use: the one place the master (how many isolated components
step at once), the FMU host (how long a child spins) and the study engine (how many
workers) ask."""

from __future__ import annotations

import os

__all__ = ["usable_cores"]


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask; the machine's count where the
    platform has no affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)
