"""The differential-drive robot with DC motors, as numpy functions.

These are the equations of the plant FMU ``WMR`` (eqs. (9)-(11) and (26) of Sinaeefar &
Farrokhi; ``docs/equations.md``) written once in Python for the controller side: the
exact-model oracle predictor, the sampling of the nominal model that initialises the
fuzzy model, and the linear baseline all use them. Their parameters' defaults and bounds
are the plant's variable table (:mod:`wmr_fmus.plant_table`), the same the FMU is built from.

State vector (SI units), shape ``(..., 5)`` without armature inductance::

    [x (m), y (m), theta (rad), v (m/s), omega (rad/s)]

and shape ``(..., 7)`` with ``L_a > 0``, the two motor currents appended::

    [..., i_r (A), i_l (A)]

Inputs are the motor voltages ``u = [u_r, u_l]`` (V) and the disturbances
``tau_d = [tau_d_v (N), tau_d_w (N m)]``. Every function broadcasts over leading axes,
so a batch of states is evaluated in one call.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np
from wmr_fmus.plant_table import table

_TABLE = table()
#: Start values of the plant's physical parameters (SI units), from the variable table.
_DEFAULT = _TABLE.defaults("physical")

__all__ = [
    "RobotParameters",
    "derivatives",
    "integrate",
    "steady_state_voltages",
    "steady_state_voltages_float",
    "wheel_speeds",
]


@dataclass(frozen=True)
class RobotParameters:
    """Physical parameters of the robot and its motors (Table 3 of the paper).

    Attributes
    ----------
    r, b, d : float
        Wheel radius, half the axle length, and distance from the axle to the centre of
        mass (m).
    m_c, m_w : float
        Platform mass and mass of one wheel with its rotor (kg).
    I_c, I_m : float
        Platform inertia about the vertical axis and wheel inertia about a diameter
        (kg m^2).
    K1, K2 : float
        Motor constants of eq. (6): ``tau = K1 u - K2 w_wheel`` (N m / V, N m s / rad).
    R_a, L_a : float
        Armature resistance (ohm) and inductance (H); ``L_a = 0`` gives eq. (6).
    F_v_lin, F_c_lin : float
        Viscous (N s/m) and Coulomb (N) friction on the linear velocity.
    F_v_ang, F_c_ang : float
        Viscous (N m s/rad) and Coulomb (N m) friction on the angular velocity.
    eps_sgn : float
        Smoothing of ``sgn(s)`` as ``tanh(s / eps_sgn)`` (same unit as s).
    """

    r: float = _DEFAULT["r"]
    b: float = _DEFAULT["b"]
    d: float = _DEFAULT["d"]
    m_c: float = _DEFAULT["m_c"]
    m_w: float = _DEFAULT["m_w"]
    I_c: float = _DEFAULT["I_c"]
    I_m: float = _DEFAULT["I_m"]
    K1: float = _DEFAULT["K1"]
    K2: float = _DEFAULT["K2"]
    R_a: float = _DEFAULT["R_a"]
    L_a: float = _DEFAULT["L_a"]
    F_v_lin: float = _DEFAULT["F_v_lin"]
    F_c_lin: float = _DEFAULT["F_c_lin"]
    F_v_ang: float = _DEFAULT["F_v_ang"]
    F_c_ang: float = _DEFAULT["F_c_ang"]
    eps_sgn: float = _DEFAULT["eps_sgn"]

    def __post_init__(self) -> None:
        # The bounds of the variable table, which the C model checks too.
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"robot parameter {f.name!r} must be a finite number, "
                                 f"got {value!r}")
            bound = _TABLE.parameter(f.name).bound
            if _TABLE.check(f.name, float(value)) is not None:
                raise ValueError(f"robot parameter {f.name!r} must be {bound}, "
                                 f"got {value!r}")

    @classmethod
    def from_dict(cls, values: dict | None) -> RobotParameters:
        """Build parameters from a mapping, refusing names that are not parameters.

        Keys of the FMU that are not physical (``x0``, ``h_max``, ...) are ignored so that
        a plant's parameter table can be passed as it is.
        """
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        ignored = set(_TABLE.names()) - known
        unknown = sorted(set(values) - known - ignored)
        if unknown:
            raise ValueError(
                f"unknown robot parameter(s) {unknown}; expected some of {sorted(known)}"
            )
        return cls(**{k: float(v) for k, v in values.items() if k in known})

    def with_(self, **changes: float) -> RobotParameters:
        """Return a copy with some parameters changed."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain ``{name: value}`` dict."""
        return asdict(self)

    @property
    def mass(self) -> float:
        """Total mass ``m = m_c + 2 m_w`` (kg)."""
        return self.m_c + 2.0 * self.m_w

    @property
    def inertia(self) -> float:
        """Total inertia ``I = I_c + 2 I_m + m_c d^2 + 2 m_w b^2`` (kg m^2)."""
        return self.I_c + 2.0 * self.I_m + self.m_c * self.d**2 + 2.0 * self.m_w * self.b**2


def wheel_speeds(p: RobotParameters, v, omega):
    """Wheel speeds of eq. (7), ``(w_r, w_l)`` (rad/s), from ``v`` (m/s) and ``omega`` (rad/s)."""
    return (v + p.b * omega) / p.r, (v - p.b * omega) / p.r


def derivatives(p: RobotParameters, state, u, tau_d=(0.0, 0.0)) -> np.ndarray:
    """Time derivative of the state.

    Parameters
    ----------
    p : RobotParameters
    state : array_like, shape (..., 5) or (..., 7)
        ``[x, y, theta, v, omega]`` plus ``[i_r, i_l]`` when ``p.L_a > 0``.
    u : array_like, shape (..., 2)
        Motor voltages ``[u_r, u_l]`` (V).
    tau_d : array_like, shape (..., 2)
        Disturbances ``[tau_d_v (N), tau_d_w (N m)]`` of eq. (10).

    Returns
    -------
    ndarray, same shape as ``state``
    """
    s = np.asarray(state, dtype=float)
    u = np.asarray(u, dtype=float)
    tau_d = np.asarray(tau_d, dtype=float)
    theta, v, w = s[..., 2], s[..., 3], s[..., 4]
    u_r, u_l = u[..., 0], u[..., 1]
    w_r, w_l = wheel_speeds(p, v, w)
    if p.L_a > 0:
        i_r, i_l = s[..., 5], s[..., 6]
        tau_r = p.K1 * p.R_a * i_r
        tau_l = p.K1 * p.R_a * i_l
    else:
        tau_r = p.K1 * u_r - p.K2 * w_r
        tau_l = p.K1 * u_l - p.K2 * w_l
    fric_v = p.F_v_lin * v + p.F_c_lin * np.tanh(v / p.eps_sgn)
    fric_w = p.F_v_ang * w + p.F_c_ang * np.tanh(w / p.eps_sgn)
    dv = ((tau_r + tau_l) / p.r - p.m_c * p.d * w * w - fric_v - tau_d[..., 0]) / p.mass
    dw = (p.b * (tau_r - tau_l) / p.r + p.m_c * p.d * w * v - fric_w - tau_d[..., 1]) / p.inertia
    parts = [v * np.cos(theta), v * np.sin(theta), w, dv, dw]
    if p.L_a > 0:
        ratio = p.K2 / p.K1 if p.K1 > 0 else 0.0
        parts.append((u_r - p.R_a * i_r - ratio * w_r) / p.L_a)
        parts.append((u_l - p.R_a * i_l - ratio * w_l) / p.L_a)
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def integrate(p: RobotParameters, state, u, T: float, h_max: float = 0.001,
              tau_d=(0.0, 0.0)) -> np.ndarray:
    """Integrate the state over ``T`` seconds with inputs held, by fixed-step RK4.

    The step is ``T / n`` with the smallest ``n`` such that it is no longer than
    ``h_max``, which is exactly how the FMU integrates one ``doStep``.

    Parameters
    ----------
    p : RobotParameters
    state : array_like, shape (..., 5) or (..., 7)
    u : array_like, shape (..., 2)
        Voltages held over the interval (V).
    T : float
        Interval length (s), > 0.
    h_max : float
        Largest RK4 step (s), > 0.
    tau_d : array_like, shape (..., 2)
        Disturbances held over the interval.

    Returns
    -------
    ndarray
        The state at the end of the interval, same shape as ``state``.
    """
    if not (T > 0 and h_max > 0):
        raise ValueError(f"integrate needs T > 0 and h_max > 0, got T={T!r}, h_max={h_max!r}")
    n = max(1, math.ceil(T / h_max - 1e-9))
    h = T / n
    s = np.array(state, dtype=float)
    for _ in range(n):
        k1 = derivatives(p, s, u, tau_d)
        k2 = derivatives(p, s + 0.5 * h * k1, u, tau_d)
        k3 = derivatives(p, s + 0.5 * h * k2, u, tau_d)
        k4 = derivatives(p, s + h * k3, u, tau_d)
        s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return s


def steady_state_voltages(p: RobotParameters, v, omega, tau_d=(0.0, 0.0)) -> np.ndarray:
    """Voltages ``[u_r, u_l]`` (V) that hold the velocities ``v`` (m/s), ``omega`` (rad/s).

    Solves ``dv/dt = domega/dt = 0`` of eq. (10) with friction and disturbances (the
    motor currents are then at their algebraic values, so ``L_a`` does not matter).
    Broadcasts over ``v`` and ``omega``; returns shape ``(..., 2)``.
    """
    v = np.asarray(v, dtype=float)
    w = np.asarray(omega, dtype=float)
    tau_d = np.asarray(tau_d, dtype=float)
    fric_v = p.F_v_lin * v + p.F_c_lin * np.tanh(v / p.eps_sgn)
    fric_w = p.F_v_ang * w + p.F_c_ang * np.tanh(w / p.eps_sgn)
    # Sum and difference of the wheel torques that balance the right-hand side of (10).
    t_sum = p.r * (p.m_c * p.d * w * w + fric_v + tau_d[..., 0])
    t_diff = p.r * (-p.m_c * p.d * w * v + fric_w + tau_d[..., 1]) / p.b
    w_r, w_l = wheel_speeds(p, v, w)
    tau_r = 0.5 * (t_sum + t_diff)
    tau_l = 0.5 * (t_sum - t_diff)
    u_r = (tau_r + p.K2 * w_r) / p.K1
    u_l = (tau_l + p.K2 * w_l) / p.K1
    return np.stack(np.broadcast_arrays(u_r, u_l), axis=-1)


def steady_state_voltages_float(p: RobotParameters, v: float, omega: float,
                                tau_v: float = 0.0, tau_w: float = 0.0) -> tuple[float, float]:
    """:func:`steady_state_voltages` for one operating point, in float arithmetic.

    The same formulas for scalars: numpy's per-call cost on 0-d arrays is a hundred times
    the arithmetic, and the reference and the controller evaluate this at every sample.

    Parameters
    ----------
    p : RobotParameters
    v, omega : float
        Velocities to hold (m/s, rad/s).
    tau_v, tau_w : float
        Disturbances (N, N m).

    Returns
    -------
    (float, float)
        ``(u_r, u_l)`` (V).
    """
    fric_v = p.F_v_lin * v + p.F_c_lin * math.tanh(v / p.eps_sgn)
    fric_w = p.F_v_ang * omega + p.F_c_ang * math.tanh(omega / p.eps_sgn)
    t_sum = p.r * (p.m_c * p.d * omega * omega + fric_v + tau_v)
    t_diff = p.r * (-p.m_c * p.d * omega * v + fric_w + tau_w) / p.b
    w_r, w_l = (v + p.b * omega) / p.r, (v - p.b * omega) / p.r
    tau_r = 0.5 * (t_sum + t_diff)
    tau_l = 0.5 * (t_sum - t_diff)
    return (tau_r + p.K2 * w_r) / p.K1, (tau_l + p.K2 * w_l) / p.K1
