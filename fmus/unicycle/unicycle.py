"""PythonFMU slave ``Unicycle``: a kinematic unicycle with first-order velocity lags.

A second plant for the co-simulation, built by a different toolchain (PythonFMU) than
the C plant ``WMR`` but with the same variable names, so that a scenario swaps one for
the other by changing its ``fmu = ...`` line.

Model (SI units)::

    v_ss     = K1 r (u_r + u_l) / (2 K2)     - r^2 tau_d_v / (2 K2)
    omega_ss = K1 r (u_r - u_l) / (2 b K2)   - r^2 tau_d_w / (2 b^2 K2)

    dv/dt     = (v_ss - v) / tau_v
    domega/dt = (omega_ss - omega) / tau_w
    dx/dt = v cos(theta),  dy/dt = v sin(theta),  dtheta/dt = omega      (eq. (9))

Without disturbances, ``v_ss`` and ``omega_ss`` are the static map of the WMR's eq. (10)
without the Coriolis terms and without friction. The disturbance terms are exactly the
WMR's: ``tau_d_v`` (N) acts like lowering both voltages by ``r tau_d_v / (2 K1)`` (V) and
``tau_d_w`` (N m) like lowering ``u_r`` and raising ``u_l`` by ``r tau_d_w / (2 b K1)``
(V); both reduce the steady-state velocities, and with ``tau_v = m r^2 / (2 K2)``,
``tau_w = I r^2 / (2 b^2 K2)`` the velocity dynamics equal the WMR's with ``d = 0``.

Outputs besides the pose and velocities: wheel speeds of eq. (7),
``w_r = (v + b omega) / r``, ``w_l = (v - b omega) / r`` (rad/s), and the static motor
currents of eq. (3) with ``L_a = 0``, ``i = (u - (K2/K1) w_wheel) / R_a`` (A).

Each ``doStep`` integrates exactly from ``t`` to ``t + h`` with inputs held, in ``n``
equal fixed RK4 substeps, ``n`` the smallest integer with ``h / n <= h_max``. The module
uses only the standard library (``math``) so it runs in any Python that hosts the FMU.

This file is a PythonFMU script: ``fmus/unicycle/build.py`` packs it into
``Unicycle.fmu``. It must not import anything from the ``wmr-cosim`` packages.
"""

from __future__ import annotations

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

_M_DEFAULT = 36.0 + 2.0 * 1.0  # m = m_c + 2 m_w of the WMR (kg)
_I_DEFAULT = 15.625 + 2 * 0.0025 + 36.0 * 0.3**2 + 2 * 1.0 * 0.75**2  # = 19.995 (kg m^2)

#: Parameters with defaults and descriptions (units in brackets).
PARAMETERS: dict[str, tuple[float, str]] = {
    "r": (0.15, "wheel radius [m]"),
    "b": (0.75, "half the axle length [m]"),
    "K1": (7.2, "motor constant of eq. (6), tau = K1 u - K2 w [N m/V]"),
    "K2": (2.592, "motor constant of eq. (6) [N m s/rad]"),
    "R_a": (1.0, "armature resistance, for the static currents [ohm]"),
    "tau_v": (_M_DEFAULT * 0.15**2 / (2.0 * 2.592), "time constant of v, m r^2/(2 K2) [s]"),
    "tau_w": (
        _I_DEFAULT * 0.15**2 / (2.0 * 0.75**2 * 2.592),
        "time constant of omega, I r^2/(2 b^2 K2) [s]",
    ),
    "x0": (0.0, "initial x [m]"),
    "y0": (0.0, "initial y [m]"),
    "theta0": (0.0, "initial heading [rad]"),
    "v0": (0.0, "initial linear velocity [m/s]"),
    "omega0": (0.0, "initial angular velocity [rad/s]"),
    "h_max": (0.001, "largest internal RK4 step [s]"),
}

INPUTS: dict[str, str] = {
    "u_r": "right motor voltage [V]",
    "u_l": "left motor voltage [V]",
    "tau_d_v": "disturbance force on the linear motion, as in eq. (10) [N]",
    "tau_d_w": "disturbance torque on the rotation, as in eq. (10) [N m]",
}

OUTPUTS: dict[str, str] = {
    "x": "position x [m]",
    "y": "position y [m]",
    "theta": "heading [rad]",
    "v": "linear velocity [m/s]",
    "omega": "angular velocity [rad/s]",
    "i_r": "right motor current, static (u_r - (K2/K1) w_r)/R_a [A]",
    "i_l": "left motor current, static (u_l - (K2/K1) w_l)/R_a [A]",
    "w_r": "right wheel speed (v + b omega)/r [rad/s]",
    "w_l": "left wheel speed (v - b omega)/r [rad/s]",
}

#: Parameters that must be strictly positive.
_POSITIVE = ("r", "b", "K2", "R_a", "tau_v", "tau_w", "h_max")


class Unicycle(Fmi2Slave):
    """Kinematic unicycle whose velocities follow the voltages with first-order lags.

    Variables (see the module docstring for the equations):

    - inputs ``u_r``, ``u_l`` (V), ``tau_d_v`` (N), ``tau_d_w`` (N m);
    - outputs ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s),
      ``i_r``, ``i_l`` (A), ``w_r``, ``w_l`` (rad/s);
    - fixed parameters ``r``, ``b`` (m), ``K1`` (N m/V), ``K2`` (N m s/rad), ``R_a`` (ohm),
      ``tau_v``, ``tau_w`` (s), ``x0``, ``y0`` (m), ``theta0`` (rad), ``v0`` (m/s),
      ``omega0`` (rad/s), ``h_max`` (s).
    """

    author = "wmr-cosim"
    description = (
        "Kinematic unicycle with first-order velocity lags driven by motor voltages "
        "(same variable names as the WMR plant)"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, (value, _) in PARAMETERS.items():
            setattr(self, name, float(value))
        for name in INPUTS:
            setattr(self, name, 0.0)
        self._reset_state()

        for name, (_, text) in PARAMETERS.items():
            self.register_variable(
                Real(name, causality=Fmi2Causality.parameter,
                     variability=Fmi2Variability.fixed, description=text)
            )
        for name, text in INPUTS.items():
            self.register_variable(
                Real(name, causality=Fmi2Causality.input,
                     variability=Fmi2Variability.continuous, description=text)
            )
        # x, y, theta, v, omega are attributes (the state); the algebraic outputs are
        # computed when read, so they follow the inputs set since the last step.
        algebraic = {"i_r": self._i_r, "i_l": self._i_l, "w_r": self._w_r, "w_l": self._w_l}
        for name, text in OUTPUTS.items():
            self.register_variable(
                Real(name, causality=Fmi2Causality.output,
                     variability=Fmi2Variability.continuous, description=text,
                     getter=algebraic.get(name))
            )

    # -- FMI callbacks -------------------------------------------------------------------

    def exit_initialization_mode(self):
        """Check the parameters and set the state to the initial values."""
        bad = self._parameter_problems()
        if bad:
            message = "Unicycle: invalid parameter(s): " + "; ".join(bad)
            self.log(message, Fmi2Status.error)
            raise ValueError(message)
        self._reset_state()

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Integrate from ``current_time`` to ``current_time + step_size`` (s)."""
        if not step_size > 0.0:
            return step_size == 0.0
        n = max(1, math.ceil(step_size / self.h_max - 1e-9))
        self._rk4(step_size / n, n)
        return True

    # -- model ---------------------------------------------------------------------------

    def _parameter_problems(self) -> list[str]:
        problems = []
        for name in PARAMETERS:
            value = getattr(self, name)
            if not math.isfinite(value):
                problems.append(f"{name} must be a finite number, got {value!r}")
            elif name in _POSITIVE and value <= 0.0:
                problems.append(f"{name} must be > 0, got {value!r}")
        return problems

    def _reset_state(self) -> None:
        self.x, self.y, self.theta = self.x0, self.y0, self.theta0
        self.v, self.omega = self.v0, self.omega0

    def _steady_state(self) -> tuple[float, float]:
        """``(v_ss (m/s), omega_ss (rad/s))`` for the current inputs."""
        r, b, k1, k2 = self.r, self.b, self.K1, self.K2
        v_ss = (k1 * r * (self.u_r + self.u_l) - r * r * self.tau_d_v) / (2.0 * k2)
        w_ss = (k1 * r * (self.u_r - self.u_l) - r * r * self.tau_d_w / b) / (2.0 * b * k2)
        return v_ss, w_ss

    def _rk4(self, h: float, n: int) -> None:
        """``n`` RK4 steps of length ``h`` (s) with the inputs held (pure ``math``)."""
        v_ss, w_ss = self._steady_state()
        a_v, a_w = 1.0 / self.tau_v, 1.0 / self.tau_w
        cos, sin = math.cos, math.sin
        x, y, th, v, w = self.x, self.y, self.theta, self.v, self.omega
        h2, h6 = 0.5 * h, h / 6.0
        for _ in range(n):
            c1, s1 = cos(th), sin(th)
            dv1, dw1 = (v_ss - v) * a_v, (w_ss - w) * a_w
            v2, w2, th2 = v + h2 * dv1, w + h2 * dw1, th + h2 * w
            c2, s2 = cos(th2), sin(th2)
            dv2, dw2 = (v_ss - v2) * a_v, (w_ss - w2) * a_w
            v3, w3, th3 = v + h2 * dv2, w + h2 * dw2, th + h2 * w2
            c3, s3 = cos(th3), sin(th3)
            dv3, dw3 = (v_ss - v3) * a_v, (w_ss - w3) * a_w
            v4, w4, th4 = v + h * dv3, w + h * dw3, th + h * w3
            c4, s4 = cos(th4), sin(th4)
            dv4, dw4 = (v_ss - v4) * a_v, (w_ss - w4) * a_w
            x += h6 * (v * c1 + 2.0 * v2 * c2 + 2.0 * v3 * c3 + v4 * c4)
            y += h6 * (v * s1 + 2.0 * v2 * s2 + 2.0 * v3 * s3 + v4 * s4)
            th += h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
            v += h6 * (dv1 + 2.0 * dv2 + 2.0 * dv3 + dv4)
            w += h6 * (dw1 + 2.0 * dw2 + 2.0 * dw3 + dw4)
        self.x, self.y, self.theta, self.v, self.omega = x, y, th, v, w

    def _w_r(self) -> float:
        """Right wheel speed of eq. (7) (rad/s)."""
        return (self.v + self.b * self.omega) / self.r

    def _w_l(self) -> float:
        """Left wheel speed of eq. (7) (rad/s)."""
        return (self.v - self.b * self.omega) / self.r

    def _i_r(self) -> float:
        """Static right motor current (A)."""
        ratio = self.K2 / self.K1 if self.K1 != 0.0 else 0.0
        return (self.u_r - ratio * self._w_r()) / self.R_a

    def _i_l(self) -> float:
        """Static left motor current (A)."""
        ratio = self.K2 / self.K1 if self.K1 != 0.0 else 0.0
        return (self.u_l - ratio * self._w_l()) / self.R_a
