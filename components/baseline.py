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

With a known loop ``delay`` (a whole number ``d`` of samples) the controller predicts
the state ``d`` samples ahead with its nominal model (:func:`predict_over_delay`, the
voltages already sent but not yet applied) and computes the voltages for that time, as
the NMPC does (a Smith-predictor-like compensation). :mod:`wmr_components.lqi` adds
integral action to this design.
"""

from __future__ import annotations

import math
import time

import control
import numpy as np
from wmr_components import checks
from wmr_components.base import StateFeedbackController
from wmr_components.kinematics import wrap_angle
from wmr_components.references import feedforward_float, trajectory_parameter
from wmr_components.robot_model import (
    RobotParameters,
    derivatives,
    integrate,
    steady_state_voltages,
)

__all__ = ["LQRBaseline", "error_model", "predict_over_delay"]

#: Parameters that :meth:`LQRBaseline.set_parameters` may change during a run.
RUNTIME_PARAMETERS = ("trajectory", "Q", "R", "u_min", "u_max", "design_point")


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


def predict_over_delay(model: RobotParameters, state, pending, T: float,
                       h_max: float = 0.01) -> np.ndarray:
    """The state after the voltages already sent, by the nominal model.

    Parameters
    ----------
    model : RobotParameters
        The controller's model (``L_a`` ignored).
    state : array_like, shape (5,)
        Measured ``[x, y, theta, v, omega]`` now.
    pending : sequence of array_like, shape (2,)
        Voltages (V) that the plant applies over the next samples, oldest first.
    T : float
        Sample time (s).
    h_max : float
        Largest RK4 step (s).

    Returns
    -------
    ndarray, shape (5,)
        The predicted state ``len(pending)`` samples ahead.
    """
    p = model.with_(L_a=0.0)
    s = np.asarray(state, dtype=float)[:5].copy()
    for u in pending:
        s = integrate(p, s, np.asarray(u, dtype=float), T, h_max=h_max)
    return s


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
    delay : float
        Known delay (s) between the controller's output and the plant's input, a whole
        number of samples (default 0); see the module docstring.
    """

    _sample_time_name = "design sample time"

    def __init__(self, trajectory: dict | None = None, model: dict | None = None,
                 T: float = 0.1, Q=(10.0, 10.0, 10.0, 1.0, 1.0), R=(0.05, 0.05),
                 u_min=-12.0, u_max=12.0, design_point=None, delay: float = 0.0) -> None:
        self.trajectory = trajectory_parameter(trajectory)
        self.model = checks.robot_model("model", model)
        self.T = checks.finite("T", T, positive=True)
        self.delay, self.n_delay = checks.delay_samples("delay", delay, self.T)
        self._set_design(Q, R, u_min, u_max, design_point)
        self.events: list[dict] = []
        self.step_times: list[float] = []
        self._state = np.zeros(5)
        self._u = np.zeros(2)
        self._reset_pipeline()

    # -- design ----------------------------------------------------------------------
    def _set_design(self, Q, R, u_min, u_max, design_point) -> None:
        """Check the weights and bounds and compute the gain (all or nothing)."""
        Q = checks.vector("Q", Q, 5, nonneg=True)
        R = checks.vector("R", R, 2, nonneg=True)
        if np.any(R <= 0):
            raise ValueError(f"R must be two numbers > 0 (1/V^2) for LQR, got {R.tolist()}")
        u_min, u_max = checks.voltage_bounds(u_min, u_max)
        if design_point is None:
            r0 = self.trajectory.at(0.0)
            design_point = [float(r0["v"]), float(r0["omega"])]
        v_r, w_r = checks.vector("design_point", design_point, 2)
        A, B = error_model(self.model, v_r, w_r)
        sys_c = control.ss(A, B, np.eye(5), np.zeros((5, 2)))
        sys_d = control.sample_system(sys_c, self.T, method="zoh")
        try:
            K = self._gain(sys_d, Q, R)
        except Exception as exc:  # python-control raises several types for bad designs
            raise ValueError(f"design_point: LQR design failed at v_r={v_r}, "
                             f"omega_r={w_r} ({exc}); the error model is not stabilisable "
                             f"there (v_r must be non-zero)") from None
        self.Q, self.R, self.u_min, self.u_max = Q, R, u_min, u_max
        self.sys_d = sys_d
        self.K = np.asarray(K, dtype=float)
        self.design_point = (float(v_r), float(w_r))

    def _gain(self, sys_d, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The state-feedback gain of the sampled error model, shape (2, 5)."""
        K, _, _ = control.dlqr(sys_d, np.diag(Q), np.diag(R))
        return K

    def set_parameters(self, values) -> None:
        """Change settings during a run (scenario events): the gain is designed anew.

        Parameters
        ----------
        values : mapping
            Some of ``trajectory`` (change the reference component's in the same event),
            ``Q``, ``R``, ``u_min``, ``u_max``, ``design_point``.

        Raises
        ------
        ValueError
            Naming the parameter; nothing changes then.
        """
        names = getattr(self, "RUNTIME_PARAMETERS", RUNTIME_PARAMETERS)
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"{type(self).__name__}: cannot set {unknown} during a run; "
                             f"expected some of {list(names)}")
        old = (self.trajectory, self.Q, self.R, self.u_min, self.u_max, self.design_point)
        p = {"Q": self.Q, "R": self.R, "u_min": self.u_min, "u_max": self.u_max,
             "design_point": self.design_point, **dict(values)}
        if "trajectory" in values:
            self.trajectory = trajectory_parameter(values["trajectory"])
        try:
            self._set_runtime(p)
        except ValueError:
            self.trajectory = old[0]
            raise

    def _set_runtime(self, p: dict) -> None:
        self._set_design(p["Q"], p["R"], p["u_min"], p["u_max"], p["design_point"])

    # -- run -------------------------------------------------------------------------
    def _reset_pipeline(self) -> None:
        self._pending = [np.zeros(2) for _ in range(self.n_delay)]

    def initialize(self, t0: float, step: float) -> None:
        """Reset for a run; ``step`` (s) must equal ``T``."""
        self._check_step(step)
        self.events.clear()
        self.step_times.clear()
        self._u = np.zeros(2)
        self._reset_pipeline()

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

    def _ahead(self, t: float) -> tuple[np.ndarray, float]:
        """The state and the time the voltages computed now take effect at."""
        if not self.n_delay:
            return self._state, float(t)
        return (predict_over_delay(self.model, self._state, self._pending, self.T),
                float(t) + self.n_delay * self.T)

    def _sent(self, u: np.ndarray) -> None:
        self._u = u
        if self.n_delay:
            self._pending.pop(0)
            self._pending.append(u.copy())

    def do_step(self, t: float, h: float) -> None:
        """Voltages for ``[t, t + h)`` from the state at ``t`` (with a delay: for the
        state predicted ``d`` samples ahead)."""
        start = time.perf_counter()
        state, t_eff = self._ahead(t)
        # Float arithmetic for one instant (numpy's per-call cost dominates on 0-d data).
        r = self.trajectory.at_float(t_eff)
        e = np.array(self._error(state, r))
        u_ref = np.array(feedforward_float(r, self.model))
        self._sent(np.clip(u_ref - self.K @ e, self.u_min, self.u_max))
        self.step_times.append(time.perf_counter() - start)
