"""Linear, non-adaptive baseline: discrete LQR on the linearised tracking error.

The tracking error is taken in the robot frame (Kanayama et al.)::

    e_x     =  cos(theta) (x_r - x) + sin(theta) (y_r - y)
    e_y     = -sin(theta) (x_r - x) + cos(theta) (y_r - y)
    e_theta =  theta_r - theta                      (wrapped to (-pi, pi])

with the unicycle error dynamics ``de_x = omega e_y - v + v_r cos e_theta``,
``de_y = -omega e_x + v_r sin e_theta``, ``de_theta = omega_r - omega``. Linearised about
``e = 0``, ``v = v_r``, ``omega = omega_r`` and extended by the velocity dynamics of
eq. (10) (first order in ``v``, ``omega`` driven by the voltages, with the controller's
nominal model), the state ``s = [e_x, e_y, e_theta, v - v_r, omega - omega_r]`` obeys
``ds/dt = A s + B (u - u_ref)``. The model is built with :func:`control.ss`, sampled at
``T`` by :func:`control.sample_system` (zero-order hold) and the gain comes from
:func:`control.dlqr`; the law is ``u = clip(u_ref - K s, u_min, u_max)``.

The design point is the reference's ``(v_r, omega_r)`` at ``t = 0`` (constant on the
circle and the line); for the figure-eight a fixed gain is only an approximation.
"""

from __future__ import annotations

import math
import time

import control
import numpy as np

from components import checks
from components.base import StateFeedbackController
from components.kinematics import wrap_angle
from components.references import feedforward_float, trajectory_parameter
from components.robot_model import derivatives, steady_state_voltages

__all__ = ["LQRBaseline", "error_model"]


def error_model(model, v_r: float, omega_r: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time linear tracking-error model ``ds/dt = A s + B du``.

    Parameters
    ----------
    model : RobotParameters
        Nominal model (``L_a`` is ignored: currents at their algebraic values).
    v_r, omega_r : float
        Design point (m/s, rad/s).

    Returns
    -------
    A : ndarray, shape (5, 5)
        For ``s = [e_x (m), e_y (m), e_theta (rad), dv (m/s), domega (rad/s)]``.
    B : ndarray, shape (5, 2)
        For ``du = u - u_ref`` (V).
    """
    p = model.with_(L_a=0.0)
    u0 = steady_state_voltages(p, v_r, omega_r)
    x0 = np.array([0.0, 0.0, 0.0, v_r, omega_r])
    # Central differences of the plant's own equations (robot_model.derivatives) keep the
    # velocity rows consistent with the plant model (Coriolis terms, viscous and smoothed
    # Coulomb friction) without re-deriving them.
    eps = 1e-6
    J = np.zeros((2, 4))
    for i in range(4):
        dx = np.zeros(5)
        du = np.zeros(2)
        if i < 2:
            dx[3 + i] = eps
        else:
            du[i - 2] = eps
        fp = derivatives(p, x0 + dx, u0 + du)[3:5]
        fm = derivatives(p, x0 - dx, u0 - du)[3:5]
        J[:, i] = (fp - fm) / (2 * eps)
    A = np.zeros((5, 5))
    A[0, 1] = omega_r
    A[0, 3] = -1.0
    A[1, 0] = -omega_r
    A[1, 2] = v_r
    A[2, 4] = -1.0
    A[3:5, 3:5] = J[:, :2]
    B = np.zeros((5, 2))
    B[3:5, :] = J[:, 2:]
    return A, B


class LQRBaseline(StateFeedbackController):
    """Discrete LQR tracking controller (sampled at ``T``); see the module docstring.

    Inputs ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s); outputs
    ``u_r``, ``u_l`` (V).

    Parameters
    ----------
    trajectory : dict
        Reference spec (default: the paper's circle).
    model : dict, optional
        Controller's nominal :class:`RobotParameters` fields.
    T : float
        Sample time (s).
    Q : list of 5 float
        Weights of ``e_x, e_y`` (1/m^2), ``e_theta`` (1/rad^2), ``v - v_r``
        (s^2/m^2) and ``omega - omega_r`` (s^2/rad^2).
    R : list of 2 float
        Weights of the voltage deviations (1/V^2).
    u_min, u_max : float or list of 2 float
        Voltage bounds (V).
    design_point : list of 2 float, optional
        ``[v_r (m/s), omega_r (rad/s)]`` to linearise about (default: the reference at
        ``t = 0``).
    """

    _sample_time_name = "design sample time"

    def __init__(self, trajectory: dict | None = None, model: dict | None = None,
                 T: float = 0.1, Q=(10.0, 10.0, 10.0, 1.0, 1.0), R=(0.05, 0.05),
                 u_min=-12.0, u_max=12.0, design_point=None) -> None:
        self.trajectory = trajectory_parameter(trajectory)
        self.model = checks.robot_model("model", model)
        self.T = checks.finite("T", T, positive=True)
        self.Q = checks.vector("Q", Q, 5, nonneg=True)
        self.R = checks.vector("R", R, 2, nonneg=True)
        if np.any(self.R <= 0):
            raise ValueError(f"R must be two numbers > 0 (1/V^2) for LQR, got {self.R.tolist()}")
        self.u_min, self.u_max = checks.voltage_bounds(u_min, u_max)
        if design_point is None:
            r0 = self.trajectory.at(0.0)
            design_point = [float(r0["v"]), float(r0["omega"])]
        v_r, w_r = checks.vector("design_point", design_point, 2)
        A, B = error_model(self.model, v_r, w_r)
        sys_c = control.ss(A, B, np.eye(5), np.zeros((5, 2)))
        self.sys_d = control.sample_system(sys_c, self.T, method="zoh")
        try:
            K, _, _ = control.dlqr(self.sys_d, np.diag(self.Q), np.diag(self.R))
        except Exception as exc:  # python-control raises several types for bad designs
            raise ValueError(f"design_point: LQR design failed at v_r={v_r}, "
                             f"omega_r={w_r} ({exc}); the error model is not stabilisable "
                             f"there (v_r must be non-zero)") from None
        self.K = np.asarray(K, dtype=float)
        self.design_point = (float(v_r), float(w_r))
        self.events: list[dict] = []
        self.step_times: list[float] = []
        self._state = np.zeros(5)
        self._u = np.zeros(2)

    def initialize(self, t0: float, step: float) -> None:
        """Reset for a run; ``step`` (s) must equal ``T``."""
        self._check_step(step)
        self.events.clear()
        self.step_times.clear()
        self._u = np.zeros(2)

    def error(self, state, t: float) -> np.ndarray:
        """Error state ``[e_x, e_y, e_theta, v - v_r, omega - omega_r]`` at ``t`` (s)."""
        state = np.asarray(state, dtype=float)
        return np.array(self._error(state, self.trajectory.at_float(float(t))))

    def _error(self, state, r) -> list[float]:
        """:meth:`error` for the reference values ``r`` (from ``at_float``), in floats."""
        x, y, th, v, w = (float(c) for c in state[:5])
        dx, dy = r["x"] - x, r["y"] - y
        c, s = math.cos(th), math.sin(th)
        return [c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(r["theta"] - th)),
                v - r["v"], w - r["omega"]]

    def do_step(self, t: float, h: float) -> None:
        """Voltages for ``[t, t + h)`` from the state at ``t``."""
        start = time.perf_counter()
        # Float arithmetic for one instant (numpy's per-call cost dominates on 0-d data).
        r = self.trajectory.at_float(float(t))
        e = np.array(self._error(self._state, r))
        u_ref = np.array(feedforward_float(r, self.model))
        self._u = np.clip(u_ref - self.K @ e, self.u_min, self.u_max)
        self.step_times.append(time.perf_counter() - start)
