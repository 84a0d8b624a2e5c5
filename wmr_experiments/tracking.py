"""The robot's tracking metrics and plots: the analysis behind a scenario's ``[metrics]``.

Registered with the engine under the entry-point group ``wmr_cosim.observers`` as
``metrics`` (:func:`tracking_analysis`), so a scenario with a ``[metrics]`` table gets
them and any other scenario loads none of this.

Tracking errors are sampled at the controller instants (ticks that are multiples of the
controller's step) with ``t >= settle_time`` (the metric window)::

    mse_position = mean((x - x_r)^2 + (y - y_r)^2)              (m^2)
    mse_velocity = mean((v - v_r)^2 + (omega - omega_r)^2)      ((m/s)^2 + (rad/s)^2)
    mse_heading  = mean(wrap(theta - theta_r)^2)                (rad^2)
    max_position_error, p95_position_error                      (m), of |(x, y) - (x_r, y_r)|
    iae_position = sum |e| T                                    (m s), T the controller step
    control_effort = sum (u_r^2 + u_l^2) T                      (V^2 s)
    saturation_fraction = share of samples with |u_r| or |u_l| >= u_limit (1 - 1e-9)
    reverse_fraction = share of samples with v * v_r < 0 (driving against the reference)

``x, y, theta, v, omega`` are the plant's outputs, ``x_r ... omega_r`` the reference's,
``u_r, u_l`` the controller's; the scenario's ``[metrics]`` table names the three
components (default ``plant``, ``reference``, ``controller``) and ``u_limit`` (V)::

    [metrics]
    plant = "plant"                   # the component whose x, y, theta, v, omega count
    reference = "reference"           # the one with x, y, theta, v, omega of the path
    controller = "controller"         # the one with the voltages u_r, u_l
    u_limit = 12.0                    # V, for the saturation metric
    windows = { onset = 5.0 }         # further windows: name = start time (s)
Further windows (``[metrics] windows = { onset = 5.0 }``) repeat the tracking metrics
from their own start time, with the window's name as a suffix (``mse_position_onset``).
``max_abs_u`` is the largest |voltage| over every row, ``controller_step_ms_median``
and ``controller_step_ms_p99`` the controller's step times (ms). A metric whose signals
are missing is None.

The metrics read the whole signal bus, so a ``record`` list that leaves a signal out of
``signals.csv`` never starves them.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from wmr_cosim.errors import ScenarioError
from wmr_cosim.output.analyses import AnalysisContext, RunFacts
from wmr_cosim.output.observers import picker
from wmr_cosim.scenario.checks import bare_name, dotted, number, table

__all__ = ["ROLES", "SUMMARY", "TRACKING_KEYS", "TrackingAnalysis", "TrackingMetrics",
           "tracking_analysis"]

#: Keys of one window's tracking metrics.
TRACKING_KEYS = ("mse_position", "mse_velocity", "mse_heading", "max_position_error",
                 "p95_position_error", "iae_position", "control_effort",
                 "saturation_fraction", "reverse_fraction", "n_samples")

#: The components the metrics compare, by role.
ROLES = ("plant", "reference", "controller")

#: The keys of the ``[metrics]`` table.
TABLE_KEYS = (*ROLES, "u_limit", "windows")

#: What the command line prints after a run, in order.
SUMMARY = ("mse_position", "mse_velocity", "max_abs_u", "wall_time_s",
           "controller_step_ms_median", "controller_step_ms_p99")

_TWO_PI = 2.0 * math.pi


class _Window:
    """The samples of one metric window.

    Squared errors are kept per sample (one float per controller instant) and averaged
    by numpy at the end: the same numbers, to the last bit, as the mean over the recorded
    arrays, and bounded by the run's length, which is checked before the run.
    """

    __slots__ = ("start", "n", "pos2", "vel2", "head2", "effort", "saturated", "reverse",
                 "u_n")

    def __init__(self, start: float) -> None:
        self.start = start
        self.n = self.u_n = 0
        self.pos2: list[float] = []
        self.vel2: list[float] = []
        self.head2: list[float] = []
        self.effort = 0.0
        self.saturated = self.reverse = 0


class TrackingMetrics:
    """Observer that accumulates the tracking metrics of the module docstring.

    Parameters
    ----------
    plant, reference, controller : str
        Component names whose signals are compared.
    sample_ticks : int
        The controller step in base steps: only ticks that are multiples count.
    sample_step : float
        The controller step (s), the ``T`` of the integrals.
    settle_time : float
        Start of the main window (s).
    windows : mapping of str to float, optional
        Further windows: name -> start time (s).
    u_limit : float, optional
        Voltage bound (V) for ``saturation_fraction``; None: not computed.
    """

    def __init__(self, plant: str = "plant", reference: str = "reference",
                 controller: str = "controller", sample_ticks: int = 1,
                 sample_step: float = 1.0, settle_time: float = 0.0,
                 windows: Mapping[str, float] | None = None,
                 u_limit: float | None = None) -> None:
        self.roles = (plant, reference, controller)
        self.k = max(1, int(sample_ticks))
        self.T = float(sample_step)
        self.u_limit = None if u_limit is None else float(u_limit) * (1.0 - 1e-9)
        self.windows: dict[str, _Window] = {"": _Window(float(settle_time))}
        for name, start in (windows or {}).items():
            self.windows[f"_{name}"] = _Window(float(start))
        self.max_abs_u: float | None = None
        self._idx: dict[str, int | None] = {}

    def start(self, signals: Sequence[str], kinds: Sequence[str], t0: float) -> None:
        """Find the compared signals on the bus (missing ones give None metrics)."""
        index = {s: i for i, s in enumerate(signals) if kinds[i] in ("real", "integer")}
        plant, ref, ctrl = self.roles
        for var in ("x", "y", "theta", "v", "omega"):
            self._idx[var] = index.get(f"{plant}.{var}")
            self._idx[f"{var}_r"] = index.get(f"{ref}.{var}")
        self._idx["u_r"] = index.get(f"{ctrl}.u_r")
        self._idx["u_l"] = index.get(f"{ctrl}.u_l")
        i = self._idx
        self._has_pos = None not in (i["x"], i["y"], i["x_r"], i["y_r"])
        self._has_vel = None not in (i["v"], i["omega"], i["v_r"], i["omega_r"])
        self._has_head = None not in (i["theta"], i["theta_r"])
        self._u = [j for j in (i["u_r"], i["u_l"]) if j is not None]
        # Each row is read through these: the columns picked in C, once per row, instead
        # of a dict lookup and an index per value.
        self._take_u = picker(self._u)
        self._take_pos = picker([i["x"], i["x_r"], i["y"], i["y_r"]] if self._has_pos else [])
        self._take_vel = picker([i["v"], i["v_r"], i["omega"], i["omega_r"]]
                                if self._has_vel else [])
        self._take_head = picker([i["theta"], i["theta_r"]] if self._has_head else [])

    def record(self, n: int, t: float, values: Sequence[Any]) -> None:
        """Accumulate the row (the tracking sums only on the controller's grid)."""
        u = self._take_u(values)
        if u:
            m = max(map(abs, u))
            if self.max_abs_u is None or m > self.max_abs_u:
                self.max_abs_u = float(m)
        if n % self.k:
            return
        e2 = v2 = h2 = None
        if self._has_pos:
            x, x_r, y, y_r = self._take_pos(values)
            dx, dy = x - x_r, y - y_r
            e2 = dx * dx + dy * dy
        if self._has_vel:
            v, v_r, omega, omega_r = self._take_vel(values)
            dv, dw = v - v_r, omega - omega_r
            v2 = dv * dv + dw * dw
            reverse = v * v_r < 0
        if self._has_head:
            theta, theta_r = self._take_head(values)
            d = theta - theta_r
            d = math.pi - (math.pi - d) % _TWO_PI  # wrapped to (-pi, pi]
            h2 = d * d
        if u:
            # The same for every window: computed once. The bus holds finite numbers
            # only (the master refuses others), so "some |u| >= limit" is "max |u| >=
            # limit".
            effort = sum(map(operator.mul, u, u)) * self.T
            saturated = self.u_limit is not None and m >= self.u_limit
        for w in self.windows.values():
            if t < w.start - 1e-12:
                continue
            w.n += 1
            if e2 is not None:
                w.pos2.append(e2)
            if v2 is not None:
                w.vel2.append(v2)
                w.reverse += reverse
            if h2 is not None:
                w.head2.append(h2)
            if u:
                w.effort += effort
                w.u_n += 1
                if saturated:
                    w.saturated += 1

    def close(self) -> None:
        """Nothing to release."""

    def result(self) -> dict[str, Any]:
        """The metrics so far: every window's :data:`TRACKING_KEYS` and ``max_abs_u``."""
        out: dict[str, Any] = {}
        for suffix, w in self.windows.items():
            errs = np.sqrt(np.asarray(w.pos2))
            vals = {
                "mse_position": float(np.mean(w.pos2)) if w.pos2 else None,
                "mse_velocity": float(np.mean(w.vel2)) if w.vel2 else None,
                "mse_heading": float(np.mean(w.head2)) if w.head2 else None,
                "max_position_error": float(errs.max()) if len(errs) else None,
                "p95_position_error": float(np.percentile(errs, 95)) if len(errs) else None,
                "iae_position": float(errs.sum() * self.T) if len(errs) else None,
                "control_effort": w.effort if w.u_n else None,
                "saturation_fraction": (w.saturated / w.u_n
                                        if w.u_n and self.u_limit is not None else None),
                "reverse_fraction": w.reverse / len(w.vel2) if w.vel2 else None,
                "n_samples": w.n,
            }
            for k in TRACKING_KEYS:
                out[f"{k}{suffix}"] = vals[k]
            if suffix:
                out[f"window_start{suffix}"] = w.start
        out["max_abs_u"] = self.max_abs_u
        return out


class TrackingAnalysis:
    """The ``[metrics]`` analysis of one run: :class:`TrackingMetrics` as its observer,
    the controller's step times, and the robot plots (:mod:`wmr_experiments.robot_plots`).

    Parameters
    ----------
    roles : mapping of str to str
        Component name of each of :data:`ROLES`.
    metrics : TrackingMetrics
        The observer that accumulates the metrics.
    u_limit : float or None
        Voltage bound (V) drawn in the voltage plot; None: none drawn.
    """

    summary = SUMMARY

    def __init__(self, roles: Mapping[str, str], metrics: TrackingMetrics,
                 u_limit: float | None) -> None:
        self.roles = dict(roles)
        self.metrics = metrics
        self.u_limit = u_limit
        from .robot_plots import plot_columns

        self.plot_signals = plot_columns(**self.roles)

    def start(self, signals: Sequence[str], kinds: Sequence[str], t0: float) -> None:
        self.metrics.start(signals, kinds, t0)

    def record(self, n: int, t: float, values: Sequence[Any]) -> None:
        self.metrics.record(n, t, values)

    def close(self) -> None:
        self.metrics.close()

    def result(self, facts: RunFacts | None) -> dict[str, Any]:
        """The tracking metrics, ``max_abs_u`` and the controller's step times (ms)."""
        out = self.metrics.result()
        if facts is not None:
            st = facts.step_times(self.roles["controller"])
            out["controller_step_ms_median"] = float(np.median(st) * 1e3) if st.size \
                else None
            out["controller_step_ms_p99"] = float(np.percentile(st, 99) * 1e3) \
                if st.size else None
        return out

    def plot(self, time: np.ndarray, signals: Mapping[str, np.ndarray], out_dir: Path,
             title: str) -> list[Path]:
        """``trajectory.png``, ``velocities.png`` and ``voltages.png``."""
        from .robot_plots import plot_run

        bounds = None if self.u_limit is None else (-self.u_limit, self.u_limit)
        return plot_run(time, dict(signals), out_dir, **self.roles, u_bounds=bounds,
                        title=title)


def tracking_analysis(raw: Any, context: AnalysisContext) -> TrackingAnalysis:
    """The analysis of a scenario's ``[metrics]`` table (the entry point ``metrics``).

    Parameters
    ----------
    raw : dict
        The table: ``plant``, ``reference``, ``controller`` (component names; default the
        role's own name), ``u_limit`` (V, > 0), ``windows`` (name -> start time, s).
    context : AnalysisContext

    Returns
    -------
    TrackingAnalysis

    Raises
    ------
    ScenarioError
        A key that is unknown, a role naming no component, a bad number or window name.
    """
    src, name = context.source, context.table
    values = table(src, name, raw)
    context.unknown_keys(values, TABLE_KEYS)
    roles = {role: role for role in ROLES}
    for role in ROLES:
        if role not in values:
            continue
        cname = values[role]
        if not isinstance(cname, str) or cname not in context.steps:
            raise ScenarioError(src, f"{name}.{role}", f"names no component; expected one "
                                f"of {list(context.components)}, got {cname!r}")
        roles[role] = cname
    u_limit = None
    if "u_limit" in values:
        u_limit = number(src, f"{name}.u_limit", values["u_limit"], positive=True)
    windows = {}
    for wname, wstart in table(src, f"{name}.windows", values.get("windows", {})).items():
        key = dotted(f"{name}.windows", wname)
        bare_name(src, key, wname, "a window name", "a suffix of the metric names")
        windows[wname] = number(src, key, wstart, nonnegative=True)
    ticks, step = context.steps.get(roles["controller"], (1, context.base_step))
    metrics = TrackingMetrics(roles["plant"], roles["reference"], roles["controller"],
                              sample_ticks=ticks, sample_step=step,
                              settle_time=context.settle_time, windows=windows,
                              u_limit=u_limit)
    return TrackingAnalysis(roles, metrics, u_limit)


def roles_of(scenario: Any) -> dict[str, str]:
    """The components a scenario's ``[metrics]`` names for each of :data:`ROLES` (the
    role's own name where the table is silent); for writers of scenarios and SSPs."""
    table_ = scenario.analyses.get("metrics", {}) if hasattr(scenario, "analyses") else {}
    return {role: str(table_.get(role, role)) for role in ROLES}
