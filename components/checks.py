"""Validation of component parameters, shared by every component in :mod:`components`.

Scenario files hand components plain TOML values, so each constructor checks what it is
given and refuses it with a :class:`ValueError` that names the parameter and says what
is expected. The helpers here are those checks, written once:

- :func:`finite` - a finite real number, optionally ``> 0``, ``>= 0`` or non-zero;
- :func:`integer` - an integer in a range (integral floats such as ``5.0`` accepted);
- :func:`vector` - ``n`` finite numbers (a single number is repeated ``n`` times);
- :func:`point` - a list of two finite numbers ``[x, y]`` (m);
- :func:`voltage_bounds` - ``u_min < u_max`` (V) for both wheels;
- :func:`robot_model` - a :class:`~wmr_components.robot_model.RobotParameters` from a table;
- :func:`boolean` - ``true`` or ``false`` (not a number that looks like one);
- :func:`table` - a TOML table (mapping) or nothing;
- :func:`check_step` - a sampled component's step equals its sample time;
- :func:`delay_samples` - a known loop delay (s) that is a whole number of samples.

Only validators live here, and they depend on nothing above
:mod:`wmr_components.robot_model`, so that every component can use them without an import
cycle (the factory of trajectories from their spec is
:func:`wmr_components.references.trajectory_parameter`).

``name`` in every helper is the text that starts the message (e.g. ``"T"``,
``"u_min[1]"``, ``"StepDisturbance: t_on"``); callers that need context prefix it there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from wmr_components.robot_model import RobotParameters

__all__ = [
    "boolean",
    "check_step",
    "delay_samples",
    "finite",
    "integer",
    "is_real",
    "point",
    "robot_model",
    "table",
    "vector",
    "voltage_bounds",
]

_REAL_TYPES = (int, float, np.integer, np.floating)


def is_real(value) -> bool:
    """Whether ``value`` is a finite real number.

    Parameters
    ----------
    value : object
        Anything.

    Returns
    -------
    bool
        True for a finite Python or numpy int or float; False for a bool (TOML's
        ``true`` is not a number), a string, nan or inf.
    """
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
    """``value`` as an int in ``[low, high]``.

    Parameters
    ----------
    name : str
        Start of the error message.
    value : object
        The value to check. Integral floats (``5.0``, as TOML may give) are accepted;
        bools are not.
    low : int
        Smallest value allowed.
    high : int or None
        Largest value allowed (None: no upper limit).

    Returns
    -------
    int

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
    """``n`` finite numbers as an array.

    Parameters
    ----------
    name : str
        Start of the error message; element ``i`` is named ``<name>[i]``.
    value : float or sequence of n floats
        One number (repeated ``n`` times) or ``n`` numbers, in the caller's unit.
    n : int
        Number of elements.
    nonneg : bool
        Also require every element ``>= 0``.

    Returns
    -------
    ndarray, shape (n,)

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
    """A point ``[x, y]`` (m) as a pair of floats.

    Parameters
    ----------
    name : str
        Start of the error message.
    value : list or tuple of 2 floats
        ``[x, y]`` (m).

    Returns
    -------
    (float, float)
        ``(x, y)`` (m).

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
    """Voltage bounds of both wheels, checked ``u_min < u_max``.

    Parameters
    ----------
    u_min, u_max : float or sequence of 2 floats
        Lower and upper bounds (V): one number for both wheels or ``[right, left]``.

    Returns
    -------
    u_min, u_max : ndarray, shape (2,)
        ``[right, left]`` (V).

    Raises
    ------
    ValueError
        Naming ``u_min``/``u_max`` (or an element ``u_min[i]``) and what is expected.
    """
    lo = vector("u_min", u_min, 2)
    hi = vector("u_max", u_max, 2)
    if np.any(lo >= hi):
        raise ValueError(f"u_min must be below u_max (V) for both wheels, "
                         f"got u_min={lo.tolist()}, u_max={hi.tolist()}")
    return lo, hi


def robot_model(name: str, value) -> RobotParameters:
    """Robot parameters from a table of :class:`RobotParameters` fields.

    Parameters
    ----------
    name : str
        The parameter's name; it starts every error message (``"<name>: ..."``).
    value : mapping, RobotParameters or None
        Fields in SI units (missing fields take their defaults; None: all defaults). A
        :class:`RobotParameters` is returned as it is.

    Returns
    -------
    RobotParameters

    Raises
    ------
    ValueError
        For a value that is not a table, an unknown field or a bad value.
    """
    if isinstance(value, RobotParameters):
        return value
    if value is not None and not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a table of robot parameters, got {value!r}")
    try:
        return RobotParameters.from_dict(value)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def boolean(name: str, value) -> bool:
    """``value`` after checking it is a bool.

    Parameters
    ----------
    name : str
        Start of the error message.
    value : object
        The value to check; ``0``/``1`` are refused, since a number where a switch is
        expected is more likely a misplaced value than a choice.

    Returns
    -------
    bool

    Raises
    ------
    ValueError
        ``"<name> must be true or false, got <value>"``.
    """
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return value


def table(name: str, value, what: str = "a table") -> dict | None:
    """A TOML table (any mapping) as a new dict, or None for None.

    Parameters
    ----------
    name : str
        Start of the error message.
    value : mapping or None
        The value to check.
    what : str
        How the message describes a table (e.g. ``"a table of options"``).

    Returns
    -------
    dict or None
        A shallow copy, so the caller's table is never changed.

    Raises
    ------
    ValueError
        ``"<name> must be <what>, got <value>"``.
    """
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return dict(value)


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

    Raises
    ------
    ValueError
        ``"<owner>: component step <step> s differs from its <what> T = <T> s; ..."``.
    """
    # Relative slack: a step written as 0.1 in TOML and a T computed as 5 * 0.02 differ
    # by round-off only.
    if abs(float(step) - T) > 1e-9 * max(1.0, T):
        raise ValueError(f"{owner}: component step {step} s differs from its {what} "
                         f"T = {T} s; set both to the same value")


def delay_samples(name: str, value, T: float) -> tuple[float, int]:
    """A known loop delay (s) that is a whole number of samples ``T`` (s).

    Parameters
    ----------
    name : str
        Start of the error message.
    value : object
        The delay (s), a finite number >= 0.
    T : float
        The sample time (s), > 0.

    Returns
    -------
    delay : float
        The delay (s).
    n : int
        The delay in samples, ``round(delay / T)``.

    Raises
    ------
    ValueError
        ``"<name> must be >= 0 ..."`` or ``"<name> ... is not a whole number of samples"``.
    """
    delay = finite(name, value, nonneg=True)
    n = delay / T
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise ValueError(f"{name} {delay} s is not a whole number of samples T = {T} s; the "
                         f"controller predicts over whole samples of its delay")
    return delay, int(round(n))
