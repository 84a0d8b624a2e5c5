"""Open-loop signal sources: piecewise-constant schedules of any named outputs.

A :class:`Schedule` drives a plant without a controller, e.g. the voltage steps of an
interoperability test::

    [components.driver]
    type = "components.sources:Schedule"
    step = 0.02
    parameters = { times = [0.0, 1.0, 2.5], u_r = [3.0, -4.0, 12.0], u_l = [3.0, 5.0, 0.0] }
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping

import numpy as np

__all__ = ["Schedule"]


class Schedule:
    """Outputs that step to new values at given times and hold them (zero-order hold).

    Parameters
    ----------
    times : list of float
        Strictly increasing switching times (s); the first value applies before
        ``times[0]`` too.
    **values : list of float
        One list per output name, as long as ``times`` (SI units).
    """

    inputs: tuple[str, ...] = ()
    sampled = True

    def __init__(self, times: list[float], **values: list[float]) -> None:
        t = np.asarray(times, dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise ValueError("Schedule: 'times' must be a non-empty list of numbers (s)")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("Schedule: 'times' must be finite and strictly increasing")
        if not values:
            raise ValueError("Schedule: give at least one output, e.g. u_r = [...]")
        self.times = t
        self.values = {}
        for name, v in values.items():
            arr = np.asarray(v, dtype=float)
            if arr.shape != t.shape:
                raise ValueError(f"Schedule: {name!r} has {arr.size} values, expected "
                                 f"{t.size} (one per entry of 'times')")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Schedule: {name!r} must hold finite numbers")
            self.values[name] = arr
        self.outputs = tuple(self.values)
        self._times = t.tolist()
        self._rows = [{n: float(a[i]) for n, a in self.values.items()} for i in range(t.size)]
        self._current = self._rows[0]

    def initialize(self, t0: float, step: float) -> None:
        """Start at ``t0`` (s)."""
        self.do_step(t0, step)

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """A schedule has no inputs."""

    def do_step(self, t: float, h: float) -> None:
        """Take the values that hold at ``t`` (s)."""
        # bisect on a list: np.searchsorted on a 0-d query costs microseconds per step.
        i = max(0, bisect.bisect_right(self._times, t + 1e-12 * max(1.0, math.fabs(t))) - 1)
        self._current = self._rows[i]

    def get_outputs(self) -> dict[str, float]:
        """Current values by name."""
        return dict(self._current)

    def terminate(self) -> None:
        """Nothing to release."""
