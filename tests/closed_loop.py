"""Test helper: run a controller component against the plant, without the master.

The plant is the plant FMU (``WMR.fmu``, the conftest fixture ``wmr_fmu``) stepped at
``plant_step`` (0.02 s) with ``h_max = 0.001`` through FMPy: the RK4 scheme of
:func:`wmr_components.robot_model.integrate` compiled (tests/test_fmu_wmr.py checks that the
two agree), which spares these long closed loops numpy's cost per RK4 stage. The
controller is stepped every ``T`` (0.1 s), sees the plant state at exactly the sample
instant and its voltages are held over the next ``T``. A disturbance component (outputs
``tau_d_v``, ``tau_d_w``) is sampled at every plant step. The metrics are those of the
orchestrator, so that these tests and the scenario runs measure the same thing: means
over the controller instants with ``t >= settle_time``.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy_driver import FMUDriver, extract
from wmr_components.references import make_trajectory
from wmr_components.robot_model import RobotParameters

Q0 = (19.0, 24.0, np.pi / 2)  # the paper's initial pose, at rest


@dataclass
class ClosedLoopResult:
    """Signals at the controller instants ``t`` (shape (n,)).

    ``states`` (n, 5) plant state at ``t``; ``u`` (n, 2) voltages applied over
    ``[t, t + T)`` (NaN at the final instant); ``ref`` dict of (n,) reference values.
    """

    t: np.ndarray
    states: np.ndarray
    u: np.ndarray
    ref: dict
    mse_position: float
    mse_velocity: float
    settle_time: float
    events: list = field(default_factory=list)
    step_times: list = field(default_factory=list)

    @property
    def position_error(self) -> np.ndarray:
        """Euclidean position error (m) at each instant."""
        return np.hypot(self.states[:, 0] - self.ref["x"], self.states[:, 1] - self.ref["y"])


_STATE = ("x", "y", "theta", "v", "omega")
_EXTRACTED: dict[Path, Path] = {}


def _extracted(fmu: Path) -> Path:
    """The FMU extracted once per process (removed when the process ends)."""
    fmu = Path(fmu)
    if fmu not in _EXTRACTED:
        folder = Path(tempfile.mkdtemp(prefix="closed-loop-"))
        atexit.register(shutil.rmtree, folder, True)
        _EXTRACTED[fmu] = extract(fmu, folder)
    return _EXTRACTED[fmu]


def run_closed_loop(controller, plant: RobotParameters | dict | None = None, x0=Q0,
                    stop_time: float = 30.0, T: float = 0.1, plant_step: float = 0.02,
                    h_max: float = 0.001, settle_time: float = 10.0, trajectory=None,
                    disturbance=None, *, fmu: Path) -> ClosedLoopResult:
    """Simulate ``controller`` with the plant FMU.

    Parameters
    ----------
    controller : component
        Sampled component with inputs ``x, y, theta, v, omega`` and outputs ``u_r, u_l``.
    plant : RobotParameters or dict, optional
        True plant parameters (default nominal).
    x0 : sequence of 3 or 5 float
        Initial ``[x, y, theta]`` (at rest) or full state.
    stop_time, T, plant_step, h_max, settle_time : float
        Seconds.
    trajectory : dict or Trajectory, optional
        Reference for the metrics (default: ``controller.trajectory``).
    disturbance : component, optional
        Sampled component with outputs ``tau_d_v``, ``tau_d_w``.
    fmu : Path
        ``WMR.fmu`` (the fixture ``wmr_fmu``).
    """
    p = plant if isinstance(plant, RobotParameters) else RobotParameters.from_dict(plant)
    traj = make_trajectory(trajectory) if trajectory is not None else controller.trajectory
    start = np.zeros(5)
    start[:len(x0)] = x0
    initial = dict(zip(("x0", "y0", "theta0", "v0", "omega0"), start.tolist(), strict=True))
    n_ctrl = int(round(stop_time / T))
    n_sub = int(round(T / plant_step))
    plant_fmu = FMUDriver(fmu, _extracted(fmu), {**p.as_dict(), **initial, "h_max": h_max})
    try:
        controller.initialize(0.0, T)
        if disturbance is not None:
            disturbance.initialize(0.0, plant_step)
        ts = np.arange(n_ctrl + 1) * T
        states = np.empty((n_ctrl + 1, 5))
        us = np.full((n_ctrl + 1, 2), np.nan)
        state = plant_fmu.get(_STATE)
        for k in range(n_ctrl):
            t = ts[k]
            states[k] = [state[n] for n in _STATE]
            controller.set_inputs(state)
            controller.do_step(t, T)
            out = controller.get_outputs()
            us[k] = (out["u_r"], out["u_l"])
            plant_fmu.set({"u_r": out["u_r"], "u_l": out["u_l"]})
            for i in range(n_sub):
                if disturbance is not None:
                    disturbance.do_step(t + i * plant_step, plant_step)
                    d = disturbance.get_outputs()
                    plant_fmu.set({"tau_d_v": d["tau_d_v"], "tau_d_w": d["tau_d_w"]})
                plant_fmu.step(plant_step)
            state = plant_fmu.get(_STATE)
        states[n_ctrl] = [state[n] for n in _STATE]
        controller.terminate()
    finally:
        plant_fmu.close()
    ref = traj.at(ts)
    mask = ts >= settle_time - 1e-9
    pos = (states[:, 0] - ref["x"]) ** 2 + (states[:, 1] - ref["y"]) ** 2
    vel = (states[:, 3] - ref["v"]) ** 2 + (states[:, 4] - ref["omega"]) ** 2

    def mean(a):
        return float(a[mask].mean()) if mask.any() else float("nan")

    return ClosedLoopResult(ts, states, us, ref, mean(pos), mean(vel), settle_time,
                            list(getattr(controller, "events", [])),
                            list(getattr(controller, "step_times", [])))
