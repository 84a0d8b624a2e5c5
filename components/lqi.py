"""Linear baseline with integral action: discrete LQI on the linearised tracking error.

The error model of :mod:`wmr_components.baseline` (the robot-frame tracking error and the
velocity errors, ``s = [e_x, e_y, e_theta, v - v_r, omega - omega_r]``, sampled at ``T``
from the nominal model) is augmented with two integrators of the position errors,
``z(k+1) = z(k) + T [e_x(k), e_y(k)]`` (m s), and the gain of the augmented system comes
from :func:`control.dlqr` with its ``integral_action`` argument (python-control). The law
is ``u = clip(u_ref - K_s s - K_z z, u_min, u_max)``.

Why these two: with two voltages two errors can be driven to zero at steady state, and
on the reference ``e_x = e_y = 0`` forces the rest of the error to vanish (the error
kinematics give ``v_r sin e_theta = 0`` and ``v = v_r``); the integrators remove the
steady offset that a wrong nominal model (feed-forward and gain) leaves with the LQR.

Anti-windup by conditional integration (Astrom & Hagglund, *Advanced PID Control*,
2006, sec. 3.5): the integrators hold while a voltage is at its bound, so the start
(1.8 m off, saturated for about a second) does not wind them up. With a known ``delay``
the proportional part acts on the state predicted over it, as the LQR's, while the
integrators integrate the measured error (a prediction by the nominal model would carry
its bias into the integral).
"""

from __future__ import annotations

import time

import control
import numpy as np
from wmr_components import checks
from wmr_components.baseline import RUNTIME_PARAMETERS as LQR_RUNTIME
from wmr_components.baseline import LQRBaseline
from wmr_components.references import feedforward_float

__all__ = ["LQIBaseline"]


class LQIBaseline(LQRBaseline):
    """Discrete LQI tracking controller (sampled at ``T``); see the module docstring.

    Inputs ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s); outputs
    ``u_r``, ``u_l`` (V).

    Parameters
    ----------
    trajectory, model, T, Q, R, u_min, u_max, design_point, delay
        As :class:`~wmr_components.baseline.LQRBaseline`.
    Qi : list of 2 float
        Weights of the integrals of ``e_x`` and ``e_y`` (1/(m^2 s^2)), > 0 (default 20:
        the integrators settle within a few seconds on the paper's circle, and of the
        values tried under the noisy case's sensor, 2 to 200, it is the best).

    Attributes
    ----------
    K : ndarray, shape (2, 7)
        ``[K_s, K_z]``: the gains of the error state and of the integrators.
    integral : ndarray, shape (2,)
        The integrators ``z`` (m s).
    """

    RUNTIME_PARAMETERS = (*LQR_RUNTIME, "Qi")
    #: The error-state components the integrators integrate (``e_x``, ``e_y``).
    INTEGRATED = (0, 1)

    def __init__(self, trajectory: dict | None = None, model: dict | None = None,
                 T: float = 0.1, Q=(10.0, 10.0, 10.0, 1.0, 1.0), R=(0.05, 0.05),
                 u_min=-12.0, u_max=12.0, design_point=None, delay: float = 0.0,
                 Qi=(20.0, 20.0)) -> None:
        self._Qi = self._check_qi(Qi)
        super().__init__(trajectory=trajectory, model=model, T=T, Q=Q, R=R, u_min=u_min,
                         u_max=u_max, design_point=design_point, delay=delay)
        self.integral = np.zeros(2)

    @staticmethod
    def _check_qi(Qi) -> np.ndarray:
        Qi = checks.vector("Qi", Qi, 2, nonneg=True)
        if np.any(Qi <= 0):
            raise ValueError(f"Qi must be two numbers > 0 (1/(m^2 s^2)), got {Qi.tolist()}")
        return Qi

    @property
    def Qi(self) -> np.ndarray:
        """Weights of the integrals (1/(m^2 s^2))."""
        return self._Qi

    def _gain(self, sys_d, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
        C = np.zeros((2, 5))
        for row, col in enumerate(self.INTEGRATED):
            C[row, col] = self.T
        Q_aug = np.diag(np.concatenate([Q, self._Qi]))
        K, _, _ = control.dlqr(sys_d, Q_aug, np.diag(R), integral_action=C)
        return K

    def _set_runtime(self, p: dict) -> None:
        old = self._Qi
        if "Qi" in p:
            self._Qi = self._check_qi(p["Qi"])
        try:
            super()._set_runtime(p)
        except ValueError:
            self._Qi = old
            raise

    def initialize(self, t0: float, step: float) -> None:
        """Reset for a run (integrators at zero); ``step`` (s) must equal ``T``."""
        super().initialize(t0, step)
        self.integral = np.zeros(2)

    def do_step(self, t: float, h: float) -> None:
        """Voltages for ``[t, t + h)``; then integrate the measured error unless a
        voltage is at its bound."""
        start = time.perf_counter()
        state, t_eff = self._ahead(t)
        r = self.trajectory.at_float(t_eff)
        e = np.array(self._error(state, r))
        u_ref = np.array(feedforward_float(r, self.model))
        raw = u_ref - self.K[:, :5] @ e - self.K[:, 5:] @ self.integral
        u = np.clip(raw, self.u_min, self.u_max)
        self._sent(u)
        if np.all(u == raw):
            measured = self._error(self._state, self.trajectory.at_float(float(t)))
            self.integral += self.T * np.array([measured[i] for i in self.INTEGRATED])
        self.step_times.append(time.perf_counter() - start)
