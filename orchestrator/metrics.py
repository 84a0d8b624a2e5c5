"""Tracking metrics, accumulated while the run goes (an observer of the master).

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
components (default ``plant``, ``reference``, ``controller``) and ``u_limit`` (V).
Further windows (``[metrics] windows = { onset = 5.0 }``) repeat the tracking metrics
from their own start time, with the window's name as a suffix (``mse_position_onset``).
``max_abs_u`` is the largest |voltage| over every row. A metric whose signals are
missing is None.

The metrics read the whole signal bus, so a ``record`` list that leaves a signal out of
``signals.csv`` never starves them.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .observers import picker

__all__ = ["TRACKING_KEYS", "TrackingMetrics", "jsonable"]

#: Keys of one window's tracking metrics.
TRACKING_KEYS = ("mse_position", "mse_velocity", "mse_heading", "max_position_error",
                 "p95_position_error", "iae_position", "control_effort",
                 "saturation_fraction", "reverse_fraction", "n_samples")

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


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers and non-finite floats as strings
    (``"inf"``, ``"nan"``), so that ``json.dumps`` writes standard JSON."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else str(f)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
