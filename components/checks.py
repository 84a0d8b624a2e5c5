"""Validation of component parameters, shared by every component in :mod:`components`.

Scenario files hand components plain TOML values, so each constructor checks what it is
given and refuses it with a :class:`ValueError` that names the parameter and says what
is expected. The helpers here are those checks, written once:

- :func:`finite` - a finite real number, optionally ``> 0``, ``>= 0`` or non-zero;
- :func:`integer` - an integer in a range (integral floats such as ``5.0`` accepted);
- :func:`vector` - ``n`` finite numbers (a single number is repeated ``n`` times);
- :func:`point` - a list of two finite numbers ``[x, y]`` (m);
- :func:`voltage_bounds` - ``u_min < u_max`` (V) for both wheels;
- :func:`robot_model` - a :class:`~components.robot_model.RobotParameters` from a table;
- :func:`trajectory` - a trajectory from its spec (default: the paper's circle);
- :func:`check_step` - a sampled component's step equals its sample time.

:class:`StateFeedbackController` holds what the sampled state-feedback controllers (the
NMPC and the LQR baseline) have in common: the measured-state inputs, the voltage
outputs and the check of the component step against ``T``.

``name`` in every helper is the text that starts the message (e.g. ``"T"``,
``"u_min[1]"``, ``"StepDisturbance: t_on"``); callers that need context prefix it there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from components.robot_model import RobotParameters

__all__ = [
    "STATE_NAMES",
    "StateFeedbackController",
    "check_step",
    "finite",
    "integer",
    "is_real",
    "point",
    "robot_model",
    "trajectory",
    "vector",
    "voltage_bounds",
]

#: Measured-state inputs of the controllers: ``x``, ``y`` (m), ``theta`` (rad),
#: ``v`` (m/s), ``omega`` (rad/s).
STATE_NAMES = ("x", "y", "theta", "v", "omega")

_REAL_TYPES = (int, float, np.integer, np.floating)


def is_real(value) -> bool:
    """True for a finite real number (Python or numpy int or float; not a bool)."""
    return (not isinstance(value, bool) and isinstance(value, _REAL_TYPES)
            and math.isfinite(value))


def finite(name: str, value, positive: bool = False, nonneg: bool = False,
           nonzero: bool = False, what: str = "a finite number") -> float:
    """``value`` as a float after checking it is a finite real number.

    Parameters
    ----------
    name : str
        Start of the error message (the parameter's name, with any context).
    value : object
        The value to check.
    positive, nonneg, nonzero : bool
        Also require ``value > 0``, ``value >= 0`` or ``value != 0``.
    what : str
        How the message describes a number (e.g. ``"a finite real number"``).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``"<name> must be <what>, got <value>"`` (or ``must be > 0``, ``>= 0``,
        ``non-zero``).
    """
    if not is_real(value):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    if nonzero and value == 0:
        raise ValueError(f"{name} must be non-zero, got {value!r}")
    return float(value)


def integer(name: str, value, low: int, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]`` (``high=None``: no upper limit).

    Integral floats (``5.0``, as TOML may give) are accepted; bools are not.

    Raises
    ------
    ValueError
        ``"<name> must be an integer ..."`` naming the range.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if value < low or (high is not None and value > high):
        rng = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be an integer {rng}, got {value}")
    return value


def vector(name: str, value, n: int, nonneg: bool = False) -> np.ndarray:
    """``n`` finite numbers as an array of shape ``(n,)``; one number is repeated ``n`` times.

    Raises
    ------
    ValueError
        ``"<name> must be a list of <n> numbers"``, or the :func:`finite` message of the
        first bad element (named ``<name>[i]``).
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * n
    if not isinstance(value, (Sequence, np.ndarray)) or isinstance(value, str) \
            or len(value) != n:
        raise ValueError(f"{name} must be a list of {n} numbers, got {value!r}")
    return np.array([finite(f"{name}[{i}]", v, nonneg=nonneg) for i, v in enumerate(value)])


def point(name: str, value) -> tuple[float, float]:
    """A list or tuple of two finite numbers ``[x, y]`` (m) as a pair of floats.

    Raises
    ------
    ValueError
        ``"<name> must be a list of two finite numbers [x, y] (m)"``.
    """
    if not isinstance(value, (list, tuple)) or len(value) != 2 \
            or not all(is_real(c) for c in value):
        raise ValueError(f"{name} must be a list of two finite numbers [x, y] (m), "
                         f"got {value!r}")
    return float(value[0]), float(value[1])


def voltage_bounds(u_min, u_max) -> tuple[np.ndarray, np.ndarray]:
    """Voltage bounds ``(u_min, u_max)`` (V) as two arrays of shape (2,), ``u_min < u_max``.

    Each may be one number (both wheels) or a list of two.
    """
    lo = vector("u_min", u_min, 2)
    hi = vector("u_max", u_max, 2)
    if np.any(lo >= hi):
        raise ValueError(f"u_min must be below u_max (V) for both wheels, "
                         f"got u_min={lo.tolist()}, u_max={hi.tolist()}")
    return lo, hi


def robot_model(name: str, value) -> RobotParameters:
    """Robot parameters from a table of :class:`RobotParameters` fields (None: defaults).

    A :class:`RobotParameters` is returned as it is; errors are prefixed ``"<name>: "``.
    """
    if isinstance(value, RobotParameters):
        return value
    if value is not None and not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a table of robot parameters, got {value!r}")
    try:
        return RobotParameters.from_dict(value)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def trajectory(value):
    """A :class:`~components.references.Trajectory` from its spec (None: the paper's circle).

    Errors of :func:`~components.references.make_trajectory` are prefixed
    ``"trajectory: "``.
    """
    # Imported here: components.references uses this module's validators.
    from components.references import make_trajectory

    try:
        return make_trajectory(value if value is not None else {"kind": "circle"})
    except ValueError as exc:
        raise ValueError(f"trajectory: {exc}") from None


def check_step(owner: str, step, T: float, what: str = "sample time") -> None:
    """Refuse a component step (s) that differs from the sample time ``T`` (s).

    Parameters
    ----------
    owner : str
        The component's class name, which starts the message.
    step : float
        The component step the master runs it with (s).
    T : float
        The sample time the component was designed for (s).
    what : str
        How the message calls ``T``.
    """
    if abs(float(step) - T) > 1e-9 * max(1.0, T):
        raise ValueError(f"{owner}: component step {step} s differs from its {what} "
                         f"T = {T} s; set both to the same value")


class StateFeedbackController:
    """Mixin of the sampled controllers that read the measured state and output voltages.

    Inputs ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s), stored in
    ``self._state`` (shape (5,)); outputs ``u_r``, ``u_l`` (V) from ``self._u`` (shape
    (2,)). A subclass sets ``T`` (s), ``_state`` and ``_u``, and calls
    :meth:`_check_step` from its ``initialize``.
    """

    inputs: tuple[str, ...] = STATE_NAMES
    outputs: tuple[str, ...] = ("u_r", "u_l")
    sampled = True
    name = "controller"
    #: How the step-check message calls ``T``.
    _sample_time_name = "sample time"

    T: float
    _state: np.ndarray
    _u: np.ndarray

    def _check_step(self, step: float) -> None:
        """Refuse a component step (s) other than ``T``."""
        check_step(type(self).__name__, step, self.T, self._sample_time_name)

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set measured states by name (``x``, ``y``, ``theta``, ``v``, ``omega``)."""
        for key, value in values.items():
            try:
                i = STATE_NAMES.index(key)
            except ValueError:
                raise KeyError(f"{type(self).__name__} has no input {key!r}; "
                               f"inputs are {list(STATE_NAMES)}") from None
            self._state[i] = value

    def get_outputs(self) -> dict[str, float]:
        """``u_r``, ``u_l`` (V) for the current sample."""
        return {"u_r": float(self._u[0]), "u_l": float(self._u[1])}

    def terminate(self) -> None:
        """Nothing to release."""
