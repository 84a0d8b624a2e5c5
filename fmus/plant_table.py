"""The plant's variable table (``fmus/wmr/variables.toml``) as Python data.

One table states every variable of the plant FMU ``WMR`` (and its FMI 3.0 build
``WMR3``): name, value reference, start value, unit, bound and description, and for model
exchange the continuous states, their derivatives and what each may depend on. The model
descriptions and the C header ``config.h`` are generated from it at build time
(:mod:`wmr_fmus.generate`), and the Python robot model (:mod:`wmr_components.robot_model`,
:mod:`wmr_components.plants`) reads its defaults and bounds here, so that no second copy of
these facts exists.

This module needs only the standard library (and ``tomli`` on Python 3.10), so that the
controller side can import it without FMPy.

Example
-------
>>> from wmr_fmus.plant_table import table
>>> t = table()
>>> t.parameter("m_c").start, t.parameter("m_c").unit
(36.0, 'kg')
>>> t.check("K1", 0.0)
'parameter K1 = 0 must be > 0'
>>> [v.name for v in t.continuous_states]
['x', 'y', 'theta', 'v', 'omega', 'i_r_state', 'i_l_state']
>>> t.derivative_of("v").name, t.time_vr
('der(v)', 35)
"""

from __future__ import annotations

import functools
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

__all__ = ["PlantTable", "TABLE_PATH", "Variable", "table"]

#: The table file, next to the C sources it describes (package data when installed).
TABLE_PATH = Path(__file__).resolve().parent / "wmr" / "variables.toml"

#: Bound rules a parameter may carry, and the test each stands for.
BOUNDS = {"> 0": lambda x: x > 0, ">= 0": lambda x: x >= 0}


@dataclass(frozen=True)
class Variable:
    """One row of the table.

    Attributes
    ----------
    name : str
        The FMU variable's name.
    vr : int
        Value reference (the same in the FMI 2.0 and 3.0 builds).
    causality : str
        ``"parameter"``, ``"input"``, ``"output"`` or ``"local"`` (the continuous states
        that are not outputs, and the state derivatives).
    start : float or None
        Start value in SI units (parameters and inputs).
    unit : str
        Unit name as the model descriptions declare it (``""``: dimensionless).
    description : str
    group : str
        Parameters only: ``"physical"`` (the robot and its motors), ``"initial"`` (the
        initial state) or ``"numerics"``.
    bound : str or None
        Parameters only: ``"> 0"``, ``">= 0"`` or None (any finite value).
    tunable : bool
        Parameters only: may change after initialisation (from the next step on).
    depends : tuple of str
        Outputs and derivatives: the inputs and continuous states they may depend on (for
        either value of ``L_a``); the inputs among them are the direct feedthrough.
    state : str or None
        Derivatives only: the name of the continuous state it is the derivative of.
    """

    name: str
    vr: int
    causality: str
    start: float | None = None
    unit: str = ""
    description: str = ""
    group: str = ""
    bound: str | None = None
    tunable: bool = False
    depends: tuple[str, ...] = ()
    state: str | None = None

    @property
    def min(self) -> float | None:
        """The lower bound's value (0.0 for both rules) or None."""
        return 0.0 if self.bound is not None else None


@dataclass(frozen=True)
class PlantTable:
    """The whole table: variables in value-reference order, and the model's metadata.

    Attributes
    ----------
    parameters, inputs, outputs : tuple of Variable
    states : tuple of Variable
        The continuous states that are not outputs (local variables: the motor currents).
    derivatives : tuple of Variable
        One per continuous state, in the order of the state vector.
    model : dict
        ``name``, ``description``, ``fmi2`` (``model_identifier``, ``guid``), ``fmi3``
        (``model_identifier``, ``instantiation_token``), ``default_experiment``
        (``start``, ``stop``, ``step`` in s).
    units : dict of str to dict of str to int
        Unit name -> SI base-unit exponents.
    """

    parameters: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    states: tuple[Variable, ...] = ()
    derivatives: tuple[Variable, ...] = ()
    model: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)

    @property
    def variables(self) -> tuple[Variable, ...]:
        """Every variable, in value-reference order (:attr:`time_vr`, FMI 3's ``time``,
        is not one of them)."""
        return self.parameters + self.inputs + self.outputs + self.states + self.derivatives

    @property
    def time_vr(self) -> int:
        """Value reference of the independent variable ``time`` of the FMI 3.0 build: the
        one after the last output (FMI 2.0 has no variable of this reference)."""
        return self.outputs[-1].vr + 1

    @property
    def continuous_states(self) -> tuple[Variable, ...]:
        """The continuous states in the order of the state vector (that of the
        derivatives): outputs (``x`` ... ``omega``) and :attr:`states`."""
        return tuple(self.variable(d.state) for d in self.derivatives)

    def variable(self, name: str) -> Variable:
        """The variable ``name``; KeyError otherwise."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(f"the plant has no variable {name!r}")

    def derivative_of(self, state: str) -> Variable:
        """The derivative variable of the continuous state ``state``; KeyError otherwise."""
        for d in self.derivatives:
            if d.state == state:
                return d
        raise KeyError(f"{state!r} is not a continuous state of the plant")

    def parameter(self, name: str) -> Variable:
        """The parameter ``name``; KeyError naming the known ones otherwise."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(f"the plant has no parameter {name!r}; expected one of "
                       f"{[p.name for p in self.parameters]}")

    def names(self, group: str | None = None) -> tuple[str, ...]:
        """Parameter names, all or of one ``group`` (``physical``, ``initial``, ``numerics``)."""
        return tuple(p.name for p in self.parameters if group is None or p.group == group)

    def defaults(self, group: str | None = None) -> dict[str, float]:
        """``{name: start value}`` of the parameters, all or of one ``group``."""
        return {p.name: float(p.start) for p in self.parameters
                if group is None or p.group == group}

    def check(self, name: str, value: float) -> str | None:
        """Why ``value`` is not allowed for parameter ``name``, or None when it is.

        The message is the C model's (``wmr_check_params``), word for word:
        ``"parameter K1 = 0 must be > 0"``.
        """
        p = self.parameter(name)
        if not math.isfinite(value):
            return f"parameter {name} = {_c_g(value)} is not finite"
        if p.bound is not None and not BOUNDS[p.bound](value):
            return f"parameter {name} = {_c_g(value)} must be {p.bound}"
        return None


def _c_g(x: float) -> str:
    """``x`` formatted as C's ``%g`` does."""
    if math.isnan(x):
        return "nan" if math.copysign(1.0, x) > 0 else "-nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:g}"


def _variable(row: dict, causality: str) -> Variable:
    known = {"name", "vr", "start", "unit", "description", "group", "bound", "tunable",
             "depends", "state"}
    unknown = set(row) - known
    if unknown:
        raise ValueError(f"{TABLE_PATH}: variable {row.get('name')!r} has unknown "
                         f"column(s) {sorted(unknown)}; expected some of {sorted(known)}")
    bound = row.get("bound")
    if bound is not None and bound not in BOUNDS:
        raise ValueError(f"{TABLE_PATH}: {row['name']}: bound {bound!r} is not one of "
                         f"{list(BOUNDS)}")
    start = row.get("start")
    return Variable(name=row["name"], vr=int(row["vr"]), causality=causality,
                    start=float(start) if start is not None else None,
                    unit=row.get("unit", ""), description=row.get("description", ""),
                    group=row.get("group", ""), bound=bound,
                    tunable=bool(row.get("tunable", False)),
                    depends=tuple(row.get("depends", ())), state=row.get("state"))


@functools.cache
def table(path: Path | None = None) -> PlantTable:
    """Read (once) and check the table.

    Parameters
    ----------
    path : Path, optional
        Another table file (tests); default :data:`TABLE_PATH`.

    Returns
    -------
    PlantTable

    Raises
    ------
    ValueError
        When value references are not 0, 1, 2, ... in the order parameters, inputs,
        outputs, then (after the one reserved for FMI 3's ``time``) states, derivatives
        (the C struct layout and config.h rely on it); a name repeats; a column is
        unknown; a dependency is not an input or a continuous state; or the derivatives
        do not cover each continuous state once (every state that is not an output has
        one; an output with one is a state).
    """
    path = Path(path) if path is not None else TABLE_PATH
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    t = PlantTable(
        parameters=tuple(_variable(r, "parameter") for r in data["parameters"]),
        inputs=tuple(_variable(r, "input") for r in data["inputs"]),
        outputs=tuple(_variable(r, "output") for r in data["outputs"]),
        states=tuple(_variable(r, "local") for r in data.get("states", [])),
        derivatives=tuple(_variable(r, "local") for r in data.get("derivatives", [])),
        model=dict(data["model"]), units=dict(data.get("units", {})))
    cs = t.parameters + t.inputs + t.outputs
    me = t.states + t.derivatives
    vrs = [v.vr for v in t.variables]
    expected = list(range(len(cs))) + list(range(len(cs) + 1, len(cs) + 1 + len(me)))
    if vrs != expected:
        raise ValueError(f"{path}: value references must be 0..{len(cs) - 1} in table "
                         f"order (parameters, inputs, outputs), then {len(cs)} is FMI 3's "
                         f"time, then {len(cs) + 1}.. states and derivatives; got {vrs}")
    names = [v.name for v in t.variables]
    if len(set(names)) != len(names) or "time" in names:
        raise ValueError(f"{path}: a variable name repeats (or is time): {sorted(names)}")
    states_of = [d.state for d in t.derivatives]
    outputs = {v.name for v in t.outputs}
    if len(set(states_of)) != len(states_of) or not set(states_of) <= outputs | \
            {v.name for v in t.states} or not {v.name for v in t.states} <= set(states_of):
        raise ValueError(f"{path}: the derivatives must name each continuous state once "
                         f"(an output or a row of states, each state with a derivative); "
                         f"got {states_of}")
    knowns = {v.name for v in t.inputs} | set(states_of)
    for v in t.outputs + t.derivatives:
        if not set(v.depends) <= knowns:
            raise ValueError(f"{path}: {v.name} depends on {list(v.depends)}, which are "
                             f"not all inputs or continuous states")
    for v in t.variables:
        if v.unit and v.unit not in t.units:
            raise ValueError(f"{path}: {v.name} has unit {v.unit!r}, not in [units]")
    return t
