"""Reference trajectories for the robot and the reference component.

A trajectory gives the desired pose and velocities as functions of time, vectorised over
``t``; the feed-forward voltages that would hold the robot on it follow from the motor and
body model of :mod:`wmr_components.robot_model`.

Three kinds are provided:

- ``circle`` (eq. (27) of the paper with its defaults): centre ``[10, 25]`` m, radius 7.5 m,
  angular rate 0.2 rad/s, so ``v_r = 1.5`` m/s and ``omega_r = 0.2`` rad/s;
- ``figure_eight``: a lemniscate of Gerono ``x = cx + a sin(w t)``,
  ``y = cy + (a / 2) sin(2 w t)``;
- ``line``: a straight line at constant speed.

Headings are continuous (not wrapped), so a reference can be compared with a plant whose
heading is integrated without wrapping; compare angles through a wrapped difference
(:func:`wmr_components.kinematics.wrap_angle`).

A trajectory is a value: two trajectories are equal when they are of the same kind with
the same parameters, and :meth:`Trajectory.spec` gives back the TOML-style table that
:func:`make_trajectory` builds it from, so ``make_trajectory(t.spec()) == t``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping

import numpy as np
from wmr_components import checks
from wmr_components.robot_model import (
    RobotParameters,
    steady_state_voltages,
    steady_state_voltages_float,
)

__all__ = [
    "Circle",
    "FigureEight",
    "Line",
    "ReferenceComponent",
    "Trajectory",
    "feedforward_voltages",
    "feedforward_float",
    "make_trajectory",
    "trajectory_parameter",
]

KEYS = ("x", "y", "theta", "v", "omega", "dv", "domega")


class Trajectory:
    """Base class: a reference trajectory evaluated by :meth:`at`.

    Subclasses implement :meth:`at` and :meth:`spec`. Equality compares the kind (the
    class) and the parameters of :meth:`spec`, exactly (no tolerance: two specs that
    differ in the last bit are two references); a subclass without :meth:`spec` is
    equal only to itself.
    """

    kind = "trajectory"

    # A trajectory keeps its parameters in plain attributes, so it is a mutable value:
    # with a hash, one changed after being put in a set or a dict would sit there under
    # its old hash. Hash ``tuple`` of the spec's items if a key is needed.
    __hash__ = None  # type: ignore[assignment]

    def spec(self) -> dict:
        """The table :func:`make_trajectory` builds this trajectory from.

        Returns
        -------
        dict
            ``kind`` and every parameter of the kind, as TOML values (floats in SI units,
            points as lists ``[x, y]`` in m); a new dict on every call.
        """
        raise NotImplementedError

    def __eq__(self, other) -> bool:
        if not isinstance(other, Trajectory):
            return NotImplemented
        if type(self).spec is Trajectory.spec:
            return self is other
        return type(self) is type(other) and self.spec() == other.spec()

    def at(self, t) -> dict[str, np.ndarray]:
        """Reference values at time(s) ``t``.

        Parameters
        ----------
        t : float or array_like, shape (n,)
            Time (s).

        Returns
        -------
        dict of ndarray, each of the shape of ``t``
            ``x``, ``y`` (m), ``theta`` (rad, continuous), ``v`` (m/s), ``omega`` (rad/s),
            ``dv`` (m/s^2) and ``domega`` (rad/s^2).
        """
        raise NotImplementedError

    def at_float(self, t: float) -> dict[str, float]:
        """:meth:`at` for one time ``t`` (s), as Python floats.

        Subclasses override it with float arithmetic where :meth:`at` would spend its
        time in numpy's per-call overhead on 0-d arrays.
        """
        return {k: float(v) for k, v in self.at(float(t)).items()}

    def pose(self, t) -> np.ndarray:
        """Reference pose ``[x, y, theta]`` at ``t``, shape ``t.shape + (3,)``."""
        r = self.at(t)
        return np.stack([r["x"], r["y"], r["theta"]], axis=-1)

    def voltages(self, t, model: RobotParameters | None = None) -> np.ndarray:
        """Feed-forward voltages ``[u_r, u_l]`` (V) at ``t``, shape ``t.shape + (2,)``.

        See :func:`feedforward_voltages`.
        """
        return feedforward_voltages(self.at(t), model)

    def __repr__(self) -> str:
        if type(self).spec is Trajectory.spec:
            return object.__repr__(self)
        return f"{type(self).__name__}({self.spec()!r})"


def feedforward_voltages(ref: Mapping[str, np.ndarray], model: RobotParameters | None = None,
                         tau_d=(0.0, 0.0)) -> np.ndarray:
    """Voltages that make the model follow the reference velocities exactly.

    The accelerations ``dv``, ``domega`` of the reference enter as the inertial forces
    ``m dv`` and ``I domega``: eq. (10) with ``dv/dt = a`` is the steady-state balance
    with the disturbance increased by ``m a``, so :func:`steady_state_voltages` gives the
    answer (exact for ``L_a = 0``; with inductance the currents lag slightly).

    Parameters
    ----------
    ref : mapping
        ``v`` (m/s), ``omega`` (rad/s) and optionally ``dv`` (m/s^2), ``domega``
        (rad/s^2), arrays of one shape ``S``.
    model : RobotParameters, optional
        The model the voltages are computed for (defaults to ``RobotParameters()``).
    tau_d : array_like, shape (2,) or S + (2,)
        Known disturbances ``[tau_d_v (N), tau_d_w (N m)]``.

    Returns
    -------
    ndarray, shape S + (2,)
        ``[u_r, u_l]`` (V).
    """
    p = model if model is not None else RobotParameters()
    v = np.asarray(ref["v"], dtype=float)
    w = np.asarray(ref["omega"], dtype=float)
    dv = np.asarray(ref.get("dv", 0.0), dtype=float)
    dw = np.asarray(ref.get("domega", 0.0), dtype=float)
    tau = np.asarray(tau_d, dtype=float)
    eff = np.stack(np.broadcast_arrays(tau[..., 0] + p.mass * dv, tau[..., 1] + p.inertia * dw),
                   axis=-1)
    return steady_state_voltages(p, v, w, eff)


def feedforward_float(ref: Mapping[str, float], model: RobotParameters | None = None,
                      tau_v: float = 0.0, tau_w: float = 0.0) -> tuple[float, float]:
    """:func:`feedforward_voltages` at one instant, in float arithmetic.

    Parameters
    ----------
    ref : mapping of str to float
        ``v`` (m/s), ``omega`` (rad/s), optionally ``dv`` (m/s^2), ``domega`` (rad/s^2),
        e.g. from :meth:`Trajectory.at_float`.
    model : RobotParameters, optional
    tau_v, tau_w : float
        Known disturbances (N, N m).

    Returns
    -------
    (float, float)
        ``(u_r, u_l)`` (V).
    """
    p = model if model is not None else RobotParameters()
    return steady_state_voltages_float(p, ref["v"], ref["omega"],
                                       tau_v + p.mass * ref.get("dv", 0.0),
                                       tau_w + p.inertia * ref.get("domega", 0.0))


def _number(spec: Mapping, key: str, default: float, where: str, positive: bool = False,
            nonzero: bool = False) -> float:
    return checks.finite(f"{where}: {key!r}", spec.get(key, default), positive=positive,
                         nonzero=nonzero)


def _point(spec: Mapping, key: str, default, where: str) -> tuple[float, float]:
    return checks.point(f"{where}: {key!r}", spec.get(key, default))


class Circle(Trajectory):
    """Circle ``x = cx + R cos(w t + phase)``, ``y = cy + R sin(w t + phase)``.

    Parameters
    ----------
    center : (float, float)
        Centre (m); paper: ``(10, 25)``.
    radius : float
        Radius ``R`` (m), > 0; paper: 7.5.
    omega : float
        Angular rate ``w`` (rad/s), non-zero; negative runs clockwise. Paper: 0.2.
    phase : float
        Angle on the circle at ``t = 0`` (rad).
    """

    kind = "circle"

    def __init__(self, center=(10.0, 25.0), radius: float = 7.5, omega: float = 0.2,
                 phase: float = 0.0) -> None:
        self.cx, self.cy = float(center[0]), float(center[1])
        self.radius = float(radius)
        self.omega = float(omega)
        self.phase = float(phase)
        # Tangent direction leads the radius by +pi/2 counter-clockwise, -pi/2 clockwise.
        self._heading0 = self.phase + math.copysign(0.5 * math.pi, self.omega)

    def spec(self) -> dict:
        """``{"kind": "circle", "center": [cx, cy], "radius", "omega", "phase"}``."""
        return {"kind": "circle", "center": [self.cx, self.cy], "radius": self.radius,
                "omega": self.omega, "phase": self.phase}

    def at(self, t) -> dict[str, np.ndarray]:
        t = np.asarray(t, dtype=float)
        a = self.omega * t + self.phase
        zeros = np.zeros_like(t)
        return {
            "x": self.cx + self.radius * np.cos(a),
            "y": self.cy + self.radius * np.sin(a),
            "theta": self.omega * t + self._heading0,
            "v": zeros + self.radius * abs(self.omega),
            "omega": zeros + self.omega,
            "dv": zeros,
            "domega": zeros.copy(),
        }

    def at_float(self, t: float) -> dict[str, float]:
        # The controller evaluates this at every prediction step and the reference at
        # every tick: ``w t`` is computed once for the angle and the heading (the same
        # operations in the same order as :meth:`at`, so the same bits).
        omega, radius = self.omega, self.radius
        wt = omega * t
        a = wt + self.phase
        return {"x": self.cx + radius * math.cos(a),
                "y": self.cy + radius * math.sin(a),
                "theta": wt + self._heading0,
                "v": radius * abs(omega), "omega": omega,
                "dv": 0.0, "domega": 0.0}


class FigureEight(Trajectory):
    """Lemniscate of Gerono ``x = cx + a sin(w t)``, ``y = cy + (a / 2) sin(2 w t)``.

    The heading starts at ``pi/4``, turns clockwise by ``3 pi / 2`` on the first lobe and
    back on the second, so it stays in ``[-5 pi / 4, pi / 4]`` and is continuous without
    unwrapping. The speed never vanishes.

    Parameters
    ----------
    center : (float, float)
        Crossing point (m).
    amplitude : float
        Half-width ``a`` (m), > 0.
    omega : float
        Rate ``w`` (rad/s), > 0; one figure takes ``2 pi / w`` seconds.
    """

    kind = "figure_eight"

    def __init__(self, center=(0.0, 0.0), amplitude: float = 5.0, omega: float = 0.1) -> None:
        self.cx, self.cy = float(center[0]), float(center[1])
        self.a = float(amplitude)
        self.w = float(omega)

    def spec(self) -> dict:
        """``{"kind": "figure_eight", "center": [cx, cy], "amplitude", "omega"}``."""
        return {"kind": "figure_eight", "center": [self.cx, self.cy], "amplitude": self.a,
                "omega": self.w}

    def at(self, t) -> dict[str, np.ndarray]:
        t = np.asarray(t, dtype=float)
        a, w = self.a, self.w
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        xd, yd = a * w * c1, a * w * c2
        xdd, ydd = -a * w * w * s1, -2.0 * a * w * w * s2
        xddd, yddd = -a * w**3 * c1, -4.0 * a * w**3 * c2
        v2 = xd * xd + yd * yd
        v = np.sqrt(v2)
        num = xd * ydd - yd * xdd
        dnum = xd * yddd - yd * xddd
        dv2 = 2.0 * (xd * xdd + yd * ydd)
        theta = np.arctan2(yd, xd)
        # atan2 wraps the part of [-5pi/4, -pi) to (3pi/4, pi]; the heading never lies in
        # (pi/4, 3pi/4), so everything above pi/2 is shifted back by one turn.
        theta = np.where(theta > 0.5 * math.pi, theta - 2.0 * math.pi, theta)
        return {
            "x": self.cx + a * s1,
            "y": self.cy + 0.5 * a * s2,
            "theta": theta,
            "v": v,
            "omega": num / v2,
            "dv": 0.5 * dv2 / v,
            "domega": (dnum * v2 - num * dv2) / (v2 * v2),
        }


class Line(Trajectory):
    """Straight line ``p(t) = start + speed * t * [cos(heading), sin(heading)]``.

    Parameters
    ----------
    start : (float, float)
        Position at ``t = 0`` (m).
    heading : float
        Direction (rad).
    speed : float
        Speed (m/s), > 0.
    """

    kind = "line"

    def __init__(self, start=(0.0, 0.0), heading: float = 0.0, speed: float = 1.0) -> None:
        self.x0, self.y0 = float(start[0]), float(start[1])
        self.heading = float(heading)
        self.speed = float(speed)

    def spec(self) -> dict:
        """``{"kind": "line", "start": [x0, y0], "heading", "speed"}``."""
        return {"kind": "line", "start": [self.x0, self.y0], "heading": self.heading,
                "speed": self.speed}

    def at(self, t) -> dict[str, np.ndarray]:
        t = np.asarray(t, dtype=float)
        zeros = np.zeros_like(t)
        s = self.speed * t
        return {
            "x": self.x0 + s * math.cos(self.heading),
            "y": self.y0 + s * math.sin(self.heading),
            "theta": zeros + self.heading,
            "v": zeros + self.speed,
            "omega": zeros.copy(),
            "dv": zeros.copy(),
            "domega": zeros.copy(),
        }


_KINDS = {
    "circle": ("center", "radius", "omega", "phase"),
    "figure_eight": ("center", "amplitude", "omega"),
    "line": ("start", "heading", "speed"),
}
_ALIASES = {"figure-eight": "figure_eight", "figure8": "figure_eight", "eight": "figure_eight",
            "straight": "line"}


def make_trajectory(spec) -> Trajectory:
    """Build a trajectory from a TOML-style spec.

    Parameters
    ----------
    spec : dict or Trajectory
        ``{"kind": "circle", "center": [10, 25], "radius": 7.5, "omega": 0.2, "phase": 0}``,
        ``{"kind": "figure_eight", "center": [0, 0], "amplitude": 5, "omega": 0.1}`` or
        ``{"kind": "line", "start": [0, 0], "heading": 0, "speed": 1}``; omitted keys take
        the defaults of the classes (the circle's are those of the paper). A
        :class:`Trajectory` is returned as it is.

    Returns
    -------
    Trajectory

    Raises
    ------
    ValueError
        On an unknown kind, an unknown key, or a value of the wrong type or range.
    """
    if isinstance(spec, Trajectory):
        return spec
    if not isinstance(spec, Mapping):
        raise ValueError(f"trajectory must be a table like {{kind = \"circle\", ...}}, "
                         f"got {spec!r}")
    kind = spec.get("kind")
    if not isinstance(kind, str):
        raise ValueError(f"trajectory: 'kind' must be one of {sorted(_KINDS)}, got {kind!r}")
    kind = _ALIASES.get(kind.lower(), kind.lower())
    if kind not in _KINDS:
        raise ValueError(f"trajectory: unknown kind {spec['kind']!r}; "
                         f"expected one of {sorted(_KINDS)}")
    allowed = _KINDS[kind]
    unknown = sorted(set(spec) - set(allowed) - {"kind"})
    if unknown:
        raise ValueError(f"trajectory {kind!r}: unknown key(s) {unknown}; "
                         f"expected some of {list(allowed)}")
    where = f"trajectory {kind!r}"
    if kind == "circle":
        return Circle(center=_point(spec, "center", (10.0, 25.0), where),
                      radius=_number(spec, "radius", 7.5, where, positive=True),
                      omega=_number(spec, "omega", 0.2, where, nonzero=True),
                      phase=_number(spec, "phase", 0.0, where))
    if kind == "figure_eight":
        return FigureEight(center=_point(spec, "center", (0.0, 0.0), where),
                           amplitude=_number(spec, "amplitude", 5.0, where, positive=True),
                           omega=_number(spec, "omega", 0.1, where, positive=True))
    return Line(start=_point(spec, "start", (0.0, 0.0), where),
                heading=_number(spec, "heading", 0.0, where),
                speed=_number(spec, "speed", 1.0, where, positive=True))


def trajectory_parameter(value) -> Trajectory:
    """The trajectory of a component's ``trajectory`` parameter.

    Parameters
    ----------
    value : dict, Trajectory or None
        A spec for :func:`make_trajectory`; None: the paper's circle (eq. (27)).

    Returns
    -------
    Trajectory

    Raises
    ------
    ValueError
        The message of :func:`make_trajectory` prefixed ``"trajectory: "``, so that it
        names the component parameter.
    """
    try:
        return make_trajectory(value if value is not None else {"kind": "circle"})
    except ValueError as exc:
        raise ValueError(f"trajectory: {exc}") from None


#: Packs the rates the feed-forward depends on, (v, omega, dv, domega), into bytes.
_RATES = struct.Struct("4d")


class OperatingPointMemo:
    """``compute(ref, model)`` remembered for the last operating point.

    Voltages that depend on the reference's ``v``, ``omega``, ``dv``, ``domega`` and on
    the model only stay the same over a circle or a line: they are computed again only
    when one of the rates or the model (by identity) changes. The rates are compared as
    their bytes, so a value that differs in any bit (0.0 and -0.0 included, which ``==``
    would not tell apart) counts as a change, and the result is always the one computed
    from these very floats.

    Parameters
    ----------
    compute : callable
        ``compute(ref, model)``, e.g. :func:`feedforward_float`.
    """

    def __init__(self, compute) -> None:
        self._compute = compute
        self._key = b""
        self._model: RobotParameters | None = None
        self._value = None

    def __call__(self, ref: Mapping[str, float], model: RobotParameters):
        """``compute(ref, model)``, from memory when the operating point is the last."""
        key = _RATES.pack(ref["v"], ref["omega"], ref.get("dv", 0.0), ref.get("domega", 0.0))
        if key != self._key or model is not self._model:
            self._value = self._compute(ref, model)
            self._key, self._model = key, model
        return self._value


class ReferenceComponent:
    """Sampled co-simulation component publishing a reference and its feed-forward.

    Parameters
    ----------
    trajectory : dict
        Spec for :func:`make_trajectory`.
    model : dict, optional
        :class:`RobotParameters` fields for the feed-forward voltages (defaults to the
        nominal parameters).

    Outputs ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s), ``u_r``,
    ``u_l`` (V), all at the step's start time and held over the step.
    """

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ("x", "y", "theta", "v", "omega", "u_r", "u_l")
    sampled = True
    #: Attributes every component of a scenario that has them must agree on (the engine
    #: refuses two that differ): the reference the controllers track.
    shared_facts = ("trajectory",)

    def __init__(self, trajectory: dict | None = None, model: dict | None = None) -> None:
        self.trajectory = make_trajectory(trajectory if trajectory is not None
                                          else {"kind": "circle"})
        self.model = RobotParameters.from_dict(model)
        #: Current outputs in the order of ``outputs`` (a tuple: handed out as it is).
        self._values: tuple[float, ...] = (0.0,) * len(self.outputs)
        self._feedforward = OperatingPointMemo(feedforward_float)

    def initialize(self, t0: float, step: float) -> None:
        """Publish the values at ``t0`` (s)."""
        self.do_step(t0, step)

    #: Parameters :meth:`set_parameters` may change during a run.
    RUNTIME_PARAMETERS = ("trajectory", "model")

    def set_parameters(self, values: Mapping) -> None:
        """Change the reference or the feed-forward model during a run (scenario events).

        Parameters
        ----------
        values : mapping
            ``trajectory`` (a spec for :func:`make_trajectory`) and/or ``model``
            (:class:`RobotParameters` fields). A new trajectory is evaluated at the
            absolute time from the next step on; give the controllers the same one in the
            same event (``"controller.trajectory"``), or they track the old one.

        Raises
        ------
        ValueError
            Naming the parameter; nothing changes then.
        """
        unknown = sorted(set(values) - set(self.RUNTIME_PARAMETERS))
        if unknown:
            raise ValueError(f"ReferenceComponent: cannot set {unknown} during a run; "
                             f"expected some of {list(self.RUNTIME_PARAMETERS)}")
        trajectory, model = self.trajectory, self.model
        if "trajectory" in values:
            trajectory = trajectory_parameter(values["trajectory"])
        if "model" in values:
            model = checks.robot_model("model", values["model"])
        self.trajectory, self.model = trajectory, model

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """No inputs; refuses any name."""
        if values:
            raise KeyError(f"ReferenceComponent has no inputs, got {sorted(values)}")

    def do_step(self, t: float, h: float) -> None:
        """Evaluate the reference at ``t`` (s)."""
        r = self.trajectory.at_float(float(t))
        u_r, u_l = self._feedforward(r, self.model)
        self._values = (r["x"], r["y"], r["theta"], r["v"], r["omega"], u_r, u_l)

    def get_output_values(self) -> tuple[float, ...]:
        """Current outputs in the order of :attr:`outputs` (the master's fast path)."""
        return self._values

    def get_outputs(self) -> dict[str, float]:
        """Current outputs by name."""
        return dict(zip(self.outputs, self._values))

    def terminate(self) -> None:
        """Nothing to release."""
