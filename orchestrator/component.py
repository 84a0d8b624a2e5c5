"""The component interface every co-simulation participant offers the master.

A component is any object with the attributes and methods of :class:`Component`; it need
not inherit from anything (``components/`` never imports this package). The master calls,
in this order::

    initialize(t0, step)              once, before the first step
    set_inputs({name: value}) -> do_step(t, h) -> get_outputs()   at each of its steps
    terminate()                       once, also after a failure

Two kinds of timing exist, told by the boolean attribute ``sampled``:

- ``sampled = True`` (controllers, references, disturbances): ``do_step(t, h)`` reads the
  inputs at time ``t`` and sets outputs that hold over ``[t, t + h)``; they are visible to
  the other components at time ``t`` already.
- ``sampled = False`` (plants, every FMU): ``do_step(t, h)`` integrates from ``t`` to
  ``t + h`` with the inputs held; the outputs then describe time ``t + h`` and the master
  publishes them when its clock reaches ``t + h``.

Optional attributes the master reads when present:

- ``events``: a list of dicts ``{"time": s, "component": name, "kind": str, "message": str}``
  that the component appends to (solver fallbacks, warnings); they end up in
  ``metrics.json``.
- ``step_times``: a list of the wall-clock seconds each ``do_step`` took (controllers), for
  ``controller_step_ms_median`` and ``controller_step_ms_p99``.
- ``get_output_values()``: the outputs as a sequence in the order of ``outputs``, and
  ``input_setter(names)``: a function that takes input values in the order of ``names``.
  Fast paths that spare building a dict per exchange (the FMU adapter has both); without
  them the master uses ``get_outputs`` and ``set_inputs``, with the same effect.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable


@runtime_checkable
class Component(Protocol):
    """Structural type of a co-simulation component (see the module docstring)."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    sampled: bool

    def initialize(self, t0: float, step: float) -> None:
        """Prepare for a run starting at ``t0`` (s) with communication step ``step`` (s)."""

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set input values by name (SI units); called before every ``do_step``."""

    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h`` (s)."""

    def get_outputs(self) -> dict[str, float]:
        """Current output values by name (SI units)."""

    def terminate(self) -> None:
        """Release resources; called once at the end, also after a failure."""
