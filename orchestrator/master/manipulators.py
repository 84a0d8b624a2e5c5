"""Manipulators: what changes a running system from outside its components.

As libcosim's scenario manager does, a manipulator acts at the start of a tick, before
any component is called, and says what it did in the run's events.
:class:`ScenarioEvents` applies a scenario's ``[[events]]`` tables.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from wmr_cosim.errors import ComponentError, StopRequested

__all__ = ["ScenarioEvents"]


class ScenarioEvents:
    """The scenario's ``[[events]]``: values set at given ticks.

    Parameters
    ----------
    events : sequence of wmr_cosim.scenario.schema.ScenarioEvent
        Each with ``tick``, ``index`` (its position in the file) and ``values``
        (``{"component.name": value}``).
    setters : mapping of str to callable
        Per component, what sets its values during a run (``set_values`` or
        ``set_parameters``); every component an event names has one (the system checks
        that before the run).
    """

    def __init__(self, events: Sequence[Any],
                 setters: Mapping[str, Callable[[dict[str, Any]], None] | None]) -> None:
        #: tick -> [(component, setter, {name: value}, index of the event)]
        self._due: dict[int, list[tuple[str, Callable, dict[str, Any], int]]] = {}
        for ev in events:
            per: dict[str, dict[str, Any]] = {}
            for target, value in ev.values.items():
                cname, _, var = target.partition(".")
                per.setdefault(cname, {})[var] = value
            for cname, vals in per.items():
                self._due.setdefault(ev.tick, []).append((cname, setters[cname], vals,
                                                          ev.index))

    def apply(self, n: int, t: float, log: list[dict[str, Any]]) -> None:
        """Set the values due at tick ``n`` (time ``t``, s) and note each in ``log``.

        Raises
        ------
        ComponentError
            When a component refuses a value (naming it, with what it raised).
        """
        for cname, setter, vals, index in self._due.get(n, ()):
            try:
                setter(dict(vals))
            except (ComponentError, StopRequested, KeyboardInterrupt):
                raise
            except (Exception, SystemExit) as exc:
                raise ComponentError(cname, t, f"{type(exc).__name__}: {exc}") from exc
            log.append({"time": t, "component": cname, "kind": "scenario_event",
                        "message": f"events[{index}] set "
                        + ", ".join(f"{k} = {v!r}" for k, v in vals.items())})
