"""What an SSP says once it is read and checked: the (flattened) system, its FMU
components and their resolved connections (:func:`wmr_cosim.scenario.ssp.parse_ssp` makes
it, :func:`wmr_cosim.scenario.ssp.scenario_data` turns it into a scenario)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["SspComponent", "SspConnection", "SspSystem", "SspWarning"]


class SspWarning(UserWarning):
    """Something in an SSP that SSP says to ignore (an unmatched parameter name)."""


@dataclass
class SspComponent:
    """One FMU component of the (flattened) system.

    Attributes
    ----------
    path : str
        Hierarchical SSP name (``Vehicle.Robot``).
    name : str
        Its name as a scenario component (an identifier).
    source : str
        The ``source`` attribute as written.
    fmu : Path
        The extracted FMU file.
    element : str
        The element's path, for messages.
    connectors : dict of str to str
        Connector name -> kind.
    types : dict of str to str or None
        Connector name -> the SSP type element (``Real``, ...) or None when not given.
    step : float or None
        Step size from an annotation (ours, else OSP's ``StepSizeHint``).
    parameters : dict
        Parameter (and input start) values after every binding, by variable name.
    info : wmr_cosim.hosting.fmi.description.FmuInfo
    """

    path: str
    name: str
    source: str
    fmu: Path
    element: str
    connectors: dict[str, str] = field(default_factory=dict)
    types: dict[str, str | None] = field(default_factory=dict)
    step: float | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    info: Any = None


@dataclass
class SspConnection:
    """A resolved connection from a component output to a component input."""

    source: tuple[str, str]
    target: tuple[str, str]
    factor: float = 1.0
    offset: float = 0.0
    element: str = ""

    @property
    def transformed(self) -> bool:
        """True when the value is changed on the way."""
        return self.factor != 1.0 or self.offset != 0.0


@dataclass
class SspSystem:
    """An SSP read and checked: what :func:`scenario_data` turns into a scenario.

    Attributes
    ----------
    path : Path
        The archive.
    name : str
        The SSD's ``name`` (made a safe folder name).
    components : list of SspComponent
        In document order.
    connections : list of SspConnection
    start_time, stop_time, base_step, settle_time : float or None
    algorithm : str or None
    tables : dict of str to dict
        Tables for installed analyses (the scenario's ``[metrics]``...), as this
        project's annotation gives them; a string in them that is an SSP component's
        path names that component.
    folder : Path
        Where the FMUs were extracted.
    nested : bool
        The SSD has nested systems.
    system_bindings : bool
        Some parameter binding sits on a system (not a component).
    osp_base_step : float or None
        libcosim's ``FixedStepAlgorithm baseStepSize``, if given.
    warnings : list of str
    """

    path: Path
    name: str
    description: str | None
    components: list[SspComponent]
    connections: list[SspConnection]
    folder: Path
    start_time: float | None = None
    stop_time: float | None = None
    base_step: float | None = None
    settle_time: float | None = None
    algorithm: str | None = None
    tables: dict[str, Any] = field(default_factory=dict)
    nested: bool = False
    system_bindings: bool = False
    osp_base_step: float | None = None
    warnings: list[str] = field(default_factory=list)

    def component(self, path: str) -> SspComponent:
        """The component of SSP path ``path``."""
        for c in self.components:
            if c.path == path:
                return c
        raise KeyError(path)
