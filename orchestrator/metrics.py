"""Metrics of a run, as the contract (``DESIGN.md``) defines them.

Tracking errors are sampled at the controller instants (the ticks that are multiples of
the controller's step) with ``t >= settle_time``::

    mse_position = mean((x - x_r)^2 + (y - y_r)^2)              (m^2)
    mse_velocity = mean((v - v_r)^2 + (omega - omega_r)^2)      ((m/s)^2 + (rad/s)^2)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["compute_metrics", "tracking_errors"]


def tracking_errors(time: np.ndarray, signals: dict[str, np.ndarray], plant: str,
                    reference: str, sample_step: float, settle_time: float,
                    start_time: float = 0.0) -> dict[str, float | None]:
    """``mse_position`` and ``mse_velocity`` of a recorded run.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Seconds.
    signals : dict of str to ndarray, shape (n,)
        Recorded columns, ``component.variable``.
    plant, reference : str
        Component names whose ``x, y, v, omega`` are compared.
    sample_step : float
        Controller step (s): only rows on this grid count.
    settle_time : float
        Rows before this time (s) do not count.
    start_time : float
        Start of the run (s): the sampling grid is counted from here.

    Returns
    -------
    dict
        ``mse_position``, ``mse_velocity`` (None where a signal or a sample is missing)
        and ``n_samples``.
    """
    k = np.round((time - start_time) / sample_step)
    on_grid = np.abs((time - start_time) - k * sample_step) <= 1e-9 * np.maximum(1.0, time)
    mask = on_grid & (time >= settle_time - 1e-12)
    out: dict[str, float | None] = {"mse_position": None, "mse_velocity": None,
                                    "n_samples": int(mask.sum())}
    if not mask.any():
        return out

    def col(c: str, v: str):
        return signals.get(f"{c}.{v}")

    pos = [col(plant, "x"), col(plant, "y"), col(reference, "x"), col(reference, "y")]
    if all(p is not None for p in pos):
        x, y, xr, yr = (p[mask] for p in pos)
        out["mse_position"] = float(np.mean((x - xr) ** 2 + (y - yr) ** 2))
    vel = [col(plant, "v"), col(plant, "omega"), col(reference, "v"), col(reference, "omega")]
    if all(p is not None for p in vel):
        v, w, vr, wr = (p[mask] for p in vel)
        out["mse_velocity"] = float(np.mean((v - vr) ** 2 + (w - wr) ** 2))
    return out


def compute_metrics(time: np.ndarray, signals: dict[str, np.ndarray], *, plant: str,
                    reference: str, controller: str, controller_step: float | None,
                    settle_time: float, start_time: float, wall_time_s: float,
                    step_times_s: np.ndarray, events: list[dict[str, Any]]) -> dict[str, Any]:
    """All metrics of ``metrics.json``.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Recorded times (s).
    signals : dict of str to ndarray, shape (n,)
        Recorded columns ``component.variable``.
    plant, reference, controller : str
        Names of the components in these roles.
    controller_step : float or None
        The controller's step (s): tracking errors are sampled on its grid. None (no
        controller in the scenario): every recorded row counts.
    settle_time, start_time : float
        Seconds; rows before ``settle_time`` do not count.
    wall_time_s : float
        Wall-clock duration of the run (s).
    step_times_s : ndarray
        Wall seconds of each controller step.
    events : list of dict

    Returns
    -------
    dict
        ``mse_position`` (m^2), ``mse_velocity``, ``settle_time`` (s), ``max_abs_u`` (V),
        ``wall_time_s``, ``simulated_time_s``, ``real_time_factor`` (simulated seconds
        per wall second), ``controller_step_ms_median``, ``controller_step_ms_p99``,
        ``n_samples``, ``events``. A value that cannot be computed (a signal missing,
        no controller step times) is None.
    """
    step = controller_step if controller_step else (time[1] - time[0] if len(time) > 1 else 1.0)
    m: dict[str, Any] = tracking_errors(time, signals, plant, reference, step, settle_time,
                                        start_time)
    m["settle_time"] = settle_time
    us = [signals[c] for c in (f"{controller}.u_r", f"{controller}.u_l") if c in signals]
    m["max_abs_u"] = float(max(np.max(np.abs(u)) for u in us)) if us and len(time) else None
    m["wall_time_s"] = wall_time_s
    simulated = float(time[-1] - time[0]) if len(time) > 1 else 0.0
    m["simulated_time_s"] = simulated
    m["real_time_factor"] = simulated / wall_time_s if wall_time_s > 0 else None
    st = np.asarray(step_times_s, dtype=float)
    m["controller_step_ms_median"] = float(np.median(st) * 1e3) if st.size else None
    m["controller_step_ms_p99"] = float(np.percentile(st, 99) * 1e3) if st.size else None
    m["events"] = [_jsonable(e) for e in events]
    return {k: _jsonable(v) for k, v in m.items()}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else str(f)
    if isinstance(value, np.integer):
        return int(value)
    return value
