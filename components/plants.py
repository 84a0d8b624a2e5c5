"""In-process Python plants, interchangeable with the plant FMUs.

:class:`PythonRobotPlant` is the WMR (eqs. (9)-(11), (26)) integrated by
:func:`wmr_components.robot_model.integrate`, with exactly the variable names, parameters,
defaults and bounds of the C plant FMU ``WMR``: all read from the plant's variable table
(:mod:`wmr_fmus.plant_table`). A scenario uses it with
``type = "components.plants:PythonRobotPlant"`` instead of ``fmu = "wmr"``; it needs no
build and is handy for debugging and for checking the FMU against the Python model.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from wmr_components import checks
from wmr_components.robot_model import RobotParameters, integrate, wheel_speeds
from wmr_fmus.plant_table import table

__all__ = ["PythonRobotPlant", "WMR_DEFAULTS"]

_TABLE = table()
#: Parameters of the plant FMU ``WMR`` with their defaults (SI units), from its table.
WMR_DEFAULTS: dict[str, float] = _TABLE.defaults()

_INPUTS = tuple(v.name for v in _TABLE.inputs)
_OUTPUTS = tuple(v.name for v in _TABLE.outputs)
_INITIAL = _TABLE.names("initial")


class PythonRobotPlant:
    """The WMR plant as an in-process component (``sampled = False``).

    Parameters
    ----------
    **parameters : float
        Any of the ``WMR`` FMU's parameters (``WMR_DEFAULTS``): ``r``, ``b``, ``d`` (m);
        ``m_c``, ``m_w`` (kg); ``I_c``, ``I_m`` (kg m^2); ``K1`` (N m/V), ``K2``
        (N m s/rad); ``R_a`` (ohm), ``L_a`` (H); ``F_v_lin`` (N s/m), ``F_c_lin`` (N),
        ``F_v_ang`` (N m s/rad), ``F_c_ang`` (N m); ``eps_sgn``; initial state ``x0``,
        ``y0`` (m), ``theta0`` (rad), ``v0`` (m/s), ``omega0`` (rad/s); ``h_max`` (s), the
        largest RK4 substep. Missing ones take the defaults.

    Raises
    ------
    ValueError
        For an unknown parameter name, a value that is not a finite real number, or a
        value out of range (e.g. ``r <= 0``, ``h_max <= 0``); the message names the
        parameter and what is expected.

    Notes
    -----
    Inputs ``u_r``, ``u_l`` (V), ``tau_d_v`` (N), ``tau_d_w`` (N m), all 0 until set.
    Outputs ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s), ``i_r``,
    ``i_l`` (A), ``w_r``, ``w_l`` (rad/s). ``do_step(t, h)`` integrates from ``t`` to
    ``t + h`` with the inputs held, in equal RK4 substeps no longer than ``h_max``, like the
    FMU. With ``L_a > 0`` the currents are states starting at 0; with ``L_a = 0`` they are
    the algebraic ``(u - (K2/K1) w_wheel) / R_a`` for the current inputs.
    """

    inputs: tuple[str, ...] = _INPUTS
    outputs: tuple[str, ...] = _OUTPUTS
    sampled: bool = False
    #: Outputs that depend directly on inputs (the table's, as the FMU declares them): the
    #: currents follow the voltages at once when ``L_a = 0``.
    feedthrough: dict[str, tuple[str, ...]] = {v.name: v.depends for v in _TABLE.outputs
                                                if v.depends}

    def __init__(self, **parameters: float) -> None:
        values = dict(WMR_DEFAULTS)
        for name, value in parameters.items():
            if name not in WMR_DEFAULTS:
                raise ValueError(
                    f"PythonRobotPlant: unknown parameter {name!r}; expected one of "
                    f"{sorted(WMR_DEFAULTS)}"
                )
            values[name] = _as_finite_float(name, value)
            problem = _TABLE.check(name, values[name])
            if problem is not None:
                raise ValueError(f"PythonRobotPlant: {problem}")
        try:
            self.robot = RobotParameters.from_dict(
                {k: v for k, v in values.items() if k in _TABLE.names("physical")}
            )
        except ValueError as exc:
            raise ValueError(f"PythonRobotPlant: {exc}") from None
        #: All parameters in effect, ``{name: value}`` (SI units).
        self.parameters: dict[str, float] = values
        self.h_max: float = values["h_max"]
        self.events: list[dict] = []
        self._u = np.zeros(2)
        self._tau_d = np.zeros(2)
        self._time = 0.0
        self._state = self._initial_state()

    # -- component interface ---------------------------------------------------------

    def initialize(self, t0: float, step: float) -> None:
        """Reset to the initial state at time ``t0`` (s); ``step`` (s) must be > 0."""
        t0 = _as_finite_float("t0", t0)
        step = _as_finite_float("step", step)
        if not step > 0.0:
            raise ValueError(f"PythonRobotPlant: step must be > 0 (s), got {step!r}")
        self._time = t0
        self._u[:] = 0.0
        self._tau_d[:] = 0.0
        self._state = self._initial_state()

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set some of ``u_r``, ``u_l`` (V), ``tau_d_v`` (N), ``tau_d_w`` (N m)."""
        for name, value in values.items():
            if name not in _INPUTS:
                raise ValueError(
                    f"PythonRobotPlant: unknown input {name!r}; expected one of {list(_INPUTS)}"
                )
            value = _as_finite_float(name, value)
            if name == "u_r":
                self._u[0] = value
            elif name == "u_l":
                self._u[1] = value
            elif name == "tau_d_v":
                self._tau_d[0] = value
            else:
                self._tau_d[1] = value

    def do_step(self, t: float, h: float) -> None:
        """Integrate from ``t`` to ``t + h`` (s) with the inputs held.

        ``h = 0`` does nothing; ``h < 0`` raises ``ValueError``.
        """
        if h == 0.0:
            return
        if not h > 0.0:
            raise ValueError(f"PythonRobotPlant: step h must be >= 0 (s), got {h!r}")
        self._state = integrate(self.robot, self._state, self._u, h, self.h_max, self._tau_d)
        self._time = t + h

    def get_outputs(self) -> dict[str, float]:
        """Pose, velocities, motor currents and wheel speeds now (SI units)."""
        p = self.robot
        x, y, theta, v, omega = (float(s) for s in self._state[:5])
        w_r, w_l = wheel_speeds(p, v, omega)
        if p.L_a > 0:
            i_r, i_l = float(self._state[5]), float(self._state[6])
        else:
            ratio = p.K2 / p.K1 if p.K1 > 0 else 0.0
            i_r = (float(self._u[0]) - ratio * w_r) / p.R_a
            i_l = (float(self._u[1]) - ratio * w_l) / p.R_a
        return {
            "x": x, "y": y, "theta": theta, "v": v, "omega": omega,
            "i_r": i_r, "i_l": i_l, "w_r": w_r, "w_l": w_l,
        }

    def terminate(self) -> None:
        """Nothing to release."""

    # -- extras (rollback, inspection) -------------------------------------------------

    @property
    def time(self) -> float:
        """Time (s) the state describes."""
        return self._time

    def get_state(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """A copy of ``(time, state, u, tau_d)`` for :meth:`set_state` (rollback)."""
        return self._time, self._state.copy(), self._u.copy(), self._tau_d.copy()

    def set_state(self, saved: tuple[float, np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Restore what :meth:`get_state` returned."""
        t, state, u, tau_d = saved
        self._time = float(t)
        self._state = np.array(state, dtype=float)
        self._u = np.array(u, dtype=float)
        self._tau_d = np.array(tau_d, dtype=float)

    def _initial_state(self) -> np.ndarray:
        values = [self.parameters[name] for name in _INITIAL]
        if self.robot.L_a > 0:
            values += [0.0, 0.0]
        return np.array(values, dtype=float)

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.parameters.items() if v != WMR_DEFAULTS[k]}
        return f"PythonRobotPlant({', '.join(f'{k}={v!r}' for k, v in changed.items())})"


def _as_finite_float(name: str, value: object) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` if it is not a finite real."""
    return checks.finite(f"PythonRobotPlant: {name!r}", value, what="a finite real number")
