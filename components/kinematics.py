"""Discrete pose kinematics of the differential-drive robot (eq. (9) over one sample).

Over one sample of length ``T`` the velocities go from ``(v0, w0)`` to ``(v1, w1)``; they
are replaced by their means ``vm = (v0 + v1) / 2``, ``wm = (w0 + w1) / 2`` and eq. (9)
``x' = v cos(theta), y' = v sin(theta), theta' = omega`` is integrated exactly for
constant ``(vm, wm)`` (a circular arc)::

    theta+ = theta + T wm
    x+     = x + T vm cos(theta + T wm / 2) sinc(T wm / 2)
    y+     = y + T vm sin(theta + T wm / 2) sinc(T wm / 2)

with ``sinc(a) = sin(a) / a`` (``sinc(0) = 1``). On a circle at steady state
(``v``, ``omega`` constant) this is exact, which the tracking targets rely on.

:func:`wrap_angle` maps heading differences to ``(-pi, pi]``: headings are kept
continuous everywhere (references and plant integrate them without wrapping), so every
comparison of two headings goes through it.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pose_step", "sinc", "wrap_angle", "wrap_angle_float"]

_TWO_PI = 2.0 * math.pi

# Below this |a| the series of sinc and its derivative are used: their truncation error
# (a^6/5040, a^5/840) is far below double precision there, and they avoid 0/0.
_SMALL = 1e-3


def sinc(a: float) -> tuple[float, float]:
    """Unnormalised ``sinc(a) = sin(a)/a`` and its derivative, smooth through ``a = 0``.

    Parameters
    ----------
    a : float
        Angle (rad).

    Returns
    -------
    (float, float)
        ``sin(a)/a`` and ``d/da sin(a)/a``.
    """
    if abs(a) < _SMALL:
        a2 = a * a
        return 1.0 - a2 / 6.0 + a2 * a2 / 120.0, a * (-1.0 / 3.0 + a2 / 30.0)
    s, c = math.sin(a), math.cos(a)
    return s / a, (a * c - s) / (a * a)


def pose_step(pose, v0: float, w0: float, v1: float, w1: float, T: float,
              derivatives: bool = True):
    """Advance the pose over one sample with velocities varying from (v0, w0) to (v1, w1).

    Parameters
    ----------
    pose : array_like, shape (3,)
        ``[x (m), y (m), theta (rad)]`` at the start of the sample.
    v0, w0 : float
        Linear (m/s) and angular (rad/s) velocity at the start of the sample.
    v1, w1 : float
        Linear (m/s) and angular (rad/s) velocity at the end of the sample.
    T : float
        Sample length (s).
    derivatives : bool
        Also return the derivatives.

    Returns
    -------
    new_pose : ndarray, shape (3,)
        ``[x, y, theta]`` at the end of the sample.
    d_pose : ndarray, shape (3, 3)
        ``d new_pose / d pose``.
    d_vel : ndarray, shape (3, 4)
        ``d new_pose / d [v0, w0, v1, w1]``.
        Only with ``derivatives=True``.
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    vm = 0.5 * (v0 + v1)
    wm = 0.5 * (w0 + w1)
    a = 0.5 * T * wm
    S, dS = sinc(a)
    c, s = math.cos(th + a), math.sin(th + a)
    Tv = T * vm
    new_pose = np.array([x + Tv * c * S, y + Tv * s * S, th + T * wm])
    if not derivatives:
        return new_pose
    d_pose = np.array([[1.0, 0.0, -Tv * s * S],
                       [0.0, 1.0, Tv * c * S],
                       [0.0, 0.0, 1.0]])
    # d/dvm and d/dwm (through a = T wm / 2); each mean is half of each end value.
    dx_dvm, dy_dvm = T * c * S, T * s * S
    dx_dwm = Tv * (-s * S + c * dS) * 0.5 * T
    dy_dwm = Tv * (c * S + s * dS) * 0.5 * T
    half = np.array([[dx_dvm, dx_dwm], [dy_dvm, dy_dwm], [0.0, T]]) * 0.5
    d_vel = np.hstack([half, half])
    return new_pose, d_pose, d_vel


def wrap_angle(a):
    """Wrap angles to ``(-pi, pi]``.

    Parameters
    ----------
    a : float or array_like, any shape
        Angle(s) (rad), any magnitude.

    Returns
    -------
    ndarray, shape of ``a``
        ``a`` shifted by whole turns into ``(-pi, pi]`` (rad); 0-d for a scalar
        (``float()`` of it is the wrapped angle).
    """
    return math.pi - np.mod(math.pi - np.asarray(a, dtype=float), 2.0 * math.pi)


def wrap_angle_float(a: float) -> float:
    """:func:`wrap_angle` of one Python float (rad), the same bits: Python's float ``%``
    is numpy's ``mod``, and for a handful of angles a ufunc call costs more than the
    arithmetic."""
    return math.pi - (math.pi - a) % _TWO_PI
