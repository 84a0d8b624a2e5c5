"""Analyses: the metrics and plots that installed packages add to a run.

The engine's own results are generic: wall time, steps, real-time factor, events, the
step times of each component, and a plot of every recorded output. What a run means in
a domain (a robot's tracking errors, its trajectory) comes from an installed package,
through the entry-point group :data:`GROUP`:

- the entry point's **name** is the top-level scenario table that switches it on: the
  entry ``metrics`` serves a ``[metrics]`` table, so a scenario without that table loads
  none of the package's code;
- its **value** names a factory ``factory(table, context) -> Analysis``: ``table`` is the
  scenario's table as read (plain TOML data), ``context`` an :class:`AnalysisContext`.
  The factory checks the table and raises :class:`~wmr_cosim.errors.ScenarioError`
  naming the key and what is expected. It is called when the scenario is loaded (so
  that a bad table is refused before anything runs) and again for each run.

An *Analysis* (:class:`Analysis`) is an observer of the rows
(:class:`wmr_cosim.output.observers.Observer`) that also gives metrics, plots and the lines
the command line prints.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from wmr_cosim.errors import ScenarioError

__all__ = ["GROUP", "Analysis", "AnalysisContext", "RunFacts", "check_tables",
           "context_of", "make_analyses", "table_names"]

#: Entry-point group of the analyses.
GROUP = "wmr_cosim.observers"


@dataclass(frozen=True)
class AnalysisContext:
    """What an analysis may know of its scenario before the run.

    Attributes
    ----------
    source : str
        The scenario file (for messages).
    table : str
        The name of the table being read (``"metrics"``), for messages.
    steps : mapping of str to (int, float)
        Each component's step: ``(ticks, seconds)``, ticks in base steps.
    base_step, start_time, stop_time, settle_time : float
        Seconds.
    """

    source: str
    table: str
    steps: Mapping[str, tuple[int, float]]
    base_step: float
    start_time: float
    stop_time: float
    settle_time: float = 0.0
    top_keys: frozenset[str] = frozenset()

    @property
    def components(self) -> tuple[str, ...]:
        """The scenario's component names, in scenario order."""
        return tuple(self.steps)

    def unknown_keys(self, values: Mapping[str, Any], allowed: Sequence[str]) -> None:
        """Refuse the first key of the table ``values`` not in ``allowed``, naming it; a
        top-level key met there (TOML puts a key written after ``[table]`` into that
        table) is said to be one."""
        for k in values:
            if k not in allowed:
                more = (f" ({k!r} is a top-level key: in TOML it must stand before the "
                        f"first [table], or be written as [[{k}]] tables)"
                        if k in self.top_keys else "")
                raise ScenarioError(self.source, f"{self.table}.{k}", "unknown key; "
                                    f"expected one of {sorted(allowed)}{more}")


class RunFacts(Protocol):
    """What the engine tells an analysis after the run."""

    def step_times(self, component: str) -> np.ndarray:
        """Wall seconds of each step of ``component`` (empty when not measured)."""


class Analysis(Protocol):
    """An analysis of one run; see the module docstring.

    Attributes
    ----------
    plot_signals : sequence of str
        Signals (``component.variable``) its plots draw; the engine keeps a thinned copy
        of them for :meth:`plot`.
    summary : sequence of str
        Metric keys the command line prints after a run, in order.
    """

    plot_signals: Sequence[str]
    summary: Sequence[str]

    def start(self, signals: Sequence[str], kinds: Sequence[str], t0: float) -> None:
        """Called once before the first row with every signal's name and kind."""

    def record(self, n: int, t: float, values: Sequence[Any]) -> None:
        """Row of tick ``n`` at time ``t`` (s): one value per signal, in bus order."""

    def close(self) -> None:
        """Called once after the last row."""

    def result(self, facts: RunFacts | None) -> dict[str, Any]:
        """Metrics for ``metrics.json`` (``facts`` None: the run's process is gone and
        the rows were read back from ``signals.csv``)."""

    def plot(self, time: np.ndarray, signals: Mapping[str, np.ndarray], out_dir: Path,
             title: str) -> list[Path]:
        """Write its plots into ``out_dir``; return the files written."""


@dataclass
class _Registry:
    points: dict[str, metadata.EntryPoint] = field(default_factory=dict)
    loaded: dict[str, Callable[..., Analysis]] = field(default_factory=dict)


@lru_cache(maxsize=1)
def _registry() -> _Registry:
    return _Registry({ep.name: ep for ep in metadata.entry_points(group=GROUP)})


def table_names() -> frozenset[str]:
    """The top-level scenario tables that installed analyses serve (no code is loaded)."""
    return frozenset(_registry().points)


def _factory(name: str, source: str) -> Callable[..., Analysis]:
    reg = _registry()
    if name not in reg.loaded:
        ep = reg.points[name]
        try:
            reg.loaded[name] = ep.load()
        except Exception as exc:
            raise ScenarioError(source, name, f"the analysis that serves [{name}] "
                                f"({ep.value}) cannot be loaded: {type(exc).__name__}: "
                                f"{exc}") from exc
    return reg.loaded[name]


def make_analyses(tables: Mapping[str, Any], context: AnalysisContext
                  ) -> dict[str, Analysis]:
    """One analysis per table, each checked by its factory.

    Parameters
    ----------
    tables : mapping of str to dict
        The scenario's tables that analyses serve (see :func:`table_names`).
    context : AnalysisContext
        Its ``table`` field is replaced by each table's name.

    Returns
    -------
    dict of str to Analysis

    Raises
    ------
    ScenarioError
        A table its analysis refuses, or an analysis that cannot be loaded.
    """
    out = {}
    for name, table in tables.items():
        ctx = replace(context, table=name)
        out[name] = _factory(name, context.source)(table, ctx)
    return out


def context_of(scenario: Any, top_keys: frozenset[str] = frozenset()) -> AnalysisContext:
    """The :class:`AnalysisContext` of a checked scenario (an
    :class:`wmr_cosim.scenario.schema.Scenario`); ``top_keys`` are its top-level keys, named
    in messages about a key misplaced into a table."""
    steps = {name: (spec.ticks, spec.step) for name, spec in scenario.components.items()}
    return AnalysisContext(str(scenario.source), "", steps, scenario.base_step,
                           scenario.start_time, scenario.stop_time, scenario.settle_time,
                           frozenset(top_keys))


def check_tables(tables: Mapping[str, Any], context: AnalysisContext) -> None:
    """Refuse (ScenarioError) a table its analysis would refuse, before anything runs."""
    make_analyses(tables, context)
