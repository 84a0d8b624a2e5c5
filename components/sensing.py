"""What the controller measures: sensor noise, transport delays and wheel odometry.

Three sampled components sit between the plant and the controller (or between the
controller and the plant) and change what passes:

:class:`SensorNoise`
    Passes named signals with additive Gaussian noise (per-signal ``sigma``), an optional
    constant ``bias`` and an optional quantisation step ``quantum``; the noise is drawn
    from its own seeded generator (``seed``), so a run is reproducible and
    ``--set components.sensor.parameters.seed=N`` draws another one.
:class:`Delay`
    Passes named signals delayed by a whole number of its own steps (an actuation delay
    between the controller and the plant, a measurement delay the other way round).
:class:`WheelOdometry`
    What a robot with wheel encoders measures: it integrates the plant's wheel speeds
    ``w_r``, ``w_l`` (rad/s) into wheel angles, quantises them to encoder counts and
    computes ``v``, ``omega`` from the count increments of each step and the pose
    ``x``, ``y``, ``theta`` by dead reckoning (the exact arc of each increment).

Each one names its inputs and outputs after the signals it passes (input ``x`` ->
output ``x``), so a scenario reroutes a connection through it::

    connections = [["plant.x", "sensor.x"], ["sensor.x", "controller.x"], ...]

    [components.sensor]
    type = "components.sensing:SensorNoise"
    step = 0.1
    parameters = { signals = ["x", "v"], sigma = { x = 0.001, v = 0.01 }, seed = 1 }

and lists it in ``simulation.order`` where it must run: a sensor before the controller
that reads it, an actuation delay after the controller that feeds it (at each instant the
sampled components run in that order, each reading the newest values).

Every component has ``set_parameters(dict)`` for scenario events (``[[events]]`` with
``set = {"sensor.sigma" = {...}}``), with the constructor's checks.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence

import numpy as np
from wmr_components import checks

__all__ = ["Delay", "SensorNoise", "WheelOdometry"]


# ---------------------------------------------------------------------- helpers
def _signal_names(owner: str, value, default: Sequence[str]) -> tuple[str, ...]:
    """A list of distinct signal names (identifiers)."""
    if value is None:
        return tuple(default)
    if isinstance(value, str) or not isinstance(value, Sequence) or not value:
        raise ValueError(f"{owner}: signals must be a non-empty list of names, got {value!r}")
    names = []
    for v in value:
        if not isinstance(v, str) or not v.isidentifier():
            raise ValueError(f"{owner}: signals must be names such as \"x\", got {v!r}")
        if v in names:
            raise ValueError(f"{owner}: signals names {v!r} twice")
        names.append(v)
    return tuple(names)


def _per_signal(owner: str, key: str, value, signals: tuple[str, ...], default: float,
                nonneg: bool = False) -> dict[str, float]:
    """A number per signal from one number, a list aligned with ``signals`` or a table.

    A table may leave signals out (they take ``default``) but not name other ones.
    """
    name = f"{owner}: {key}"
    if value is None:
        return dict.fromkeys(signals, default)
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(signals))
        if unknown:
            raise ValueError(f"{name} names signal(s) {unknown} that are not passed; "
                             f"signals are {list(signals)}")
        return {s: (checks.finite(f"{name}.{s}", value[s], nonneg=nonneg) if s in value
                    else default) for s in signals}
    arr = checks.vector(name, value, len(signals), nonneg=nonneg)
    return dict(zip(signals, arr.tolist(), strict=True))


class _PassThrough:
    """Inputs and outputs named after the signals; holds the last inputs."""

    sampled = True
    signals: tuple[str, ...]
    _PARAMETERS: tuple[str, ...] = ()

    def _set_signals(self, signals: tuple[str, ...]) -> None:
        self.signals = signals
        self.inputs = signals
        self.outputs = signals
        self._in = dict.fromkeys(signals, 0.0)
        self._out = dict.fromkeys(signals, 0.0)

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set the signals' current values by name.

        Raises
        ------
        KeyError
            For a name that is not one of the signals.
        """
        for key, value in values.items():
            if key not in self._in:
                raise KeyError(f"{type(self).__name__} has no input {key!r}; inputs are "
                               f"{list(self.signals)}")
            self._in[key] = float(value)

    def get_outputs(self) -> dict[str, float]:
        """The signals as passed on (SI units of the signals)."""
        return dict(self._out)

    def terminate(self) -> None:
        """Nothing to release."""

    def _check_parameter_names(self, values: Mapping) -> None:
        unknown = sorted(set(values) - set(self._PARAMETERS))
        if unknown:
            raise ValueError(f"{type(self).__name__}: cannot set {unknown} during a run; "
                             f"expected some of {list(self._PARAMETERS)}")


# ---------------------------------------------------------------------- noise
class SensorNoise(_PassThrough):
    """Gaussian measurement noise on named signals (sampled component).

    Each step, every signal ``s`` is passed as
    ``quantum_s * round((value + bias_s + sigma_s * n) / quantum_s)`` with ``n`` a
    standard normal draw (no rounding where ``quantum_s = 0``). The draws come from a
    :func:`numpy.random.default_rng` generator seeded with ``seed`` at ``initialize``,
    one draw per signal per step in the order of ``signals``, so two runs with one seed
    see the same noise.

    Parameters
    ----------
    signals : list of str
        The signals passed (inputs and outputs of the same names); default
        ``["x", "y", "theta", "v", "omega"]``.
    sigma : float, list or table
        Standard deviation per signal, in the signal's unit (m, rad, m/s, rad/s), >= 0:
        one number for all, a list aligned with ``signals`` or a table by name (missing
        names: 0). Default 0.
    bias : float, list or table, optional
        Constant offset per signal (the signal's unit); default 0.
    quantum : float, list or table, optional
        Quantisation step per signal (the signal's unit), >= 0 (0: none); default 0.
    seed : int
        Seed of the generator, >= 0.

    Raises
    ------
    ValueError
        Naming the parameter (``"SensorNoise: sigma.v must be >= 0, got -1"``).
    """

    _PARAMETERS = ("sigma", "bias", "quantum", "seed")

    def __init__(self, signals: list[str] | None = None, sigma=0.0, bias=None, quantum=None,
                 seed: int = 0) -> None:
        owner = "SensorNoise"
        self._set_signals(_signal_names(owner, signals, ("x", "y", "theta", "v", "omega")))
        self._configure(sigma, bias, quantum, seed)
        self._rng = np.random.default_rng(self.seed)

    def _configure(self, sigma, bias, quantum, seed) -> None:
        owner, s = "SensorNoise", self.signals
        sig = _per_signal(owner, "sigma", sigma, s, 0.0, nonneg=True)
        bia = _per_signal(owner, "bias", bias, s, 0.0)
        qua = _per_signal(owner, "quantum", quantum, s, 0.0, nonneg=True)
        seed = checks.integer(f"{owner}: seed", seed, 0)
        self.sigma, self.bias, self.quantum, self.seed = sig, bia, qua, seed
        self._sigma = np.array([sig[n] for n in s])

    def set_parameters(self, values: Mapping) -> None:
        """Change ``sigma``, ``bias``, ``quantum`` or ``seed`` during a run.

        A new ``seed`` restarts the generator from it; checks as in the constructor.
        """
        self._check_parameter_names(values)
        p = {"sigma": self.sigma, "bias": self.bias, "quantum": self.quantum,
             "seed": self.seed, **values}
        self._configure(p["sigma"], p["bias"], p["quantum"], p["seed"])
        if "seed" in values:
            self._rng = np.random.default_rng(self.seed)

    def initialize(self, t0: float, step: float) -> None:
        """Restart the generator from ``seed`` and pass the inputs as they stand."""
        self._rng = np.random.default_rng(self.seed)
        self.do_step(t0, step)

    def do_step(self, t: float, h: float) -> None:
        """Draw the noise of this step and pass the signals."""
        noise = self._rng.standard_normal(len(self.signals)) * self._sigma
        for name, n in zip(self.signals, noise.tolist(), strict=True):
            value = self._in[name] + self.bias[name] + n
            q = self.quantum[name]
            if q > 0:
                value = q * round(value / q)
            self._out[name] = value


# ---------------------------------------------------------------------- delay
class Delay(_PassThrough):
    """Named signals delayed by ``steps`` of the component's own step (sampled).

    At each step the outputs are the inputs of ``steps`` steps before (``initial``
    until the buffer has filled); ``steps = 0`` passes them on. As the sampled
    components of one instant run in the scenario's order, a delay that runs *after*
    the component feeding it delays by exactly ``steps * step`` seconds.

    Parameters
    ----------
    signals : list of str
        The signals delayed; default ``["u_r", "u_l"]`` (an actuation delay).
    steps : int, optional
        Delay in the component's steps, >= 0.
    delay : float, optional
        Delay in seconds instead, >= 0; it must be a whole number of the step the
        scenario gives (checked at ``initialize``). Give ``steps`` or ``delay``, not both
        (neither: no delay).
    initial : float, list or table
        Outputs before the first delayed input arrives (the signals' units); default 0.

    Attributes
    ----------
    n_steps : int
        The delay in steps (known after ``initialize`` when ``delay`` was given).
    """

    _PARAMETERS = ()

    def __init__(self, signals: list[str] | None = None, steps: int | None = None,
                 delay: float | None = None, initial=None) -> None:
        owner = "Delay"
        self._set_signals(_signal_names(owner, signals, ("u_r", "u_l")))
        if steps is not None and delay is not None:
            raise ValueError("Delay: give steps or delay (s), not both")
        self.steps = None if steps is None else checks.integer(f"{owner}: steps", steps, 0)
        self.delay = None if delay is None else checks.finite(f"{owner}: delay", delay,
                                                              nonneg=True)
        self.initial = _per_signal(owner, "initial", initial, self.signals, 0.0)
        self.n_steps = self.steps if self.steps is not None else (0 if delay is None
                                                                 else None)
        self._buffer: deque = deque()

    def initialize(self, t0: float, step: float) -> None:
        """Fill the buffer with ``initial`` and work out the delay in steps.

        Raises
        ------
        ValueError
            When ``delay`` is not a whole number of ``step``.
        """
        if self.delay is not None:
            n = self.delay / step
            if abs(n - round(n)) > 1e-9 * max(1.0, n):
                raise ValueError(f"Delay: delay {self.delay} s is not a whole number of the "
                                 f"component step {step} s; choose a step that divides it")
            self.n_steps = int(round(n))
        row = tuple(self.initial[s] for s in self.signals)
        self._buffer = deque([row] * self.n_steps)
        self._out = dict(zip(self.signals, row, strict=True))

    def do_step(self, t: float, h: float) -> None:
        """Take this step's inputs and pass those of ``n_steps`` steps before."""
        self._buffer.append(tuple(self._in[s] for s in self.signals))
        row = self._buffer.popleft()
        for name, value in zip(self.signals, row, strict=True):
            self._out[name] = value

    def set_parameters(self, values: Mapping) -> None:
        """A delay cannot change during a run (the buffer's length is the delay)."""
        raise ValueError("Delay: its parameters cannot change during a run (the delay is "
                         "the length of its buffer); use another scenario")


# ---------------------------------------------------------------------- odometry
class WheelOdometry:
    """Wheel-encoder odometry: pose and velocities from quantised wheel angles (sampled).

    Inputs ``w_r``, ``w_l``: the plant's wheel speeds (rad/s). Each step the wheel
    angles are advanced by the trapezoidal rule over the step (the mean of the speeds at
    its two ends times ``h``: exact for speeds linear over the step), and each encoder
    reads ``floor(angle / (2 pi) * counts_per_rev)`` counts. The count increments of the
    step give the wheels' travel ``r * 2 pi * dn / counts_per_rev`` (m), from which

    - ``v = (d_r + d_l) / (2 h)`` (m/s), ``omega = (d_r - d_l) / (2 b h)`` (rad/s): the
      mean velocities over the last step (backward differences, as a real robot's
      firmware computes them, half a step behind);
    - ``x``, ``y``, ``theta``: dead reckoning along the exact arc of each increment
      (:mod:`wmr_components.kinematics`), from the pose ``x0, y0, theta0``.

    Run it at the plant's step (0.02 s) so that the angles follow the wheels closely; the
    controller samples its outputs at its own step.

    Parameters
    ----------
    counts_per_rev : int
        Encoder counts per wheel revolution, >= 1 (e.g. 2048; 4x that with quadrature).
    model : dict, optional
        :class:`RobotParameters` fields; the odometry uses the wheel radius ``r`` and
        half axle ``b`` (m) (the scenario's ``[shared] model`` when it states them;
        otherwise Table 3's 0.15 m and 0.75 m).
    x0, y0 : float
        Start position (m): odometry knows where the robot starts.
    theta0 : float
        Start heading (rad).

    Raises
    ------
    ValueError
        Naming the parameter.
    """

    inputs: tuple[str, ...] = ("w_r", "w_l")
    outputs: tuple[str, ...] = ("x", "y", "theta", "v", "omega", "counts_r", "counts_l")
    sampled = True
    _PARAMETERS = ("counts_per_rev",)

    def __init__(self, counts_per_rev: int = 2048, model: dict | None = None,
                 x0: float = 0.0, y0: float = 0.0, theta0: float = 0.0) -> None:
        owner = "WheelOdometry"
        self.counts_per_rev = checks.integer(f"{owner}: counts_per_rev", counts_per_rev, 1)
        robot = checks.robot_model(f"{owner}: model", model)
        self.model = robot
        self.r, self.b = robot.r, robot.b
        self.pose0 = tuple(checks.finite(f"{owner}: {k}", v) for k, v in
                           (("x0", x0), ("y0", y0), ("theta0", theta0)))
        self._w = [0.0, 0.0]
        self._reset()

    def _reset(self) -> None:
        self._angle = [0.0, 0.0]
        self._counts = [0, 0]
        self._w_prev: list[float] | None = None
        self._pose = list(self.pose0)
        self._vel = [0.0, 0.0]

    def set_parameters(self, values: Mapping) -> None:
        """Change ``counts_per_rev`` during a run (the counts are re-read at once)."""
        unknown = sorted(set(values) - set(self._PARAMETERS))
        if unknown:
            raise ValueError(f"WheelOdometry: cannot set {unknown} during a run; expected "
                             f"some of {list(self._PARAMETERS)}")
        if "counts_per_rev" in values:
            self.counts_per_rev = checks.integer("WheelOdometry: counts_per_rev",
                                                 values["counts_per_rev"], 1)
            self._counts = [self._count(a) for a in self._angle]

    def initialize(self, t0: float, step: float) -> None:
        """Start from the pose ``(x0, y0, theta0)`` with the wheel angles at zero."""
        self._reset()

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set ``w_r``, ``w_l`` (rad/s).

        Raises
        ------
        KeyError
            For another name.
        """
        for key, value in values.items():
            if key == "w_r":
                self._w[0] = float(value)
            elif key == "w_l":
                self._w[1] = float(value)
            else:
                raise KeyError(f"WheelOdometry has no input {key!r}; inputs are "
                               f"['w_r', 'w_l']")

    def _count(self, angle: float) -> int:
        return math.floor(angle / (2.0 * math.pi) * self.counts_per_rev)

    def do_step(self, t: float, h: float) -> None:
        """Advance the encoders to ``t`` and update the pose and velocities."""
        w = list(self._w)
        if self._w_prev is None:  # the first instant: the angles start here
            self._w_prev = w
            return
        new = []
        for i in range(2):
            self._angle[i] += 0.5 * (self._w_prev[i] + w[i]) * h
            new.append(self._count(self._angle[i]))
        self._w_prev = w
        per_count = 2.0 * math.pi * self.r / self.counts_per_rev
        d_r = (new[0] - self._counts[0]) * per_count
        d_l = (new[1] - self._counts[1]) * per_count
        self._counts = new
        ds, dth = 0.5 * (d_r + d_l), (d_r - d_l) / (2.0 * self.b)
        x, y, th = self._pose
        a = 0.5 * dth
        sinc = 1.0 - a * a / 6.0 if abs(a) < 1e-4 else math.sin(a) / a
        x += ds * sinc * math.cos(th + a)
        y += ds * sinc * math.sin(th + a)
        self._pose = [x, y, th + dth]
        self._vel = [ds / h, dth / h] if h > 0 else [0.0, 0.0]

    def get_outputs(self) -> dict[str, float]:
        """Pose (m, m, rad), velocities (m/s, rad/s) and the encoder counts."""
        x, y, th = self._pose
        return {"x": x, "y": y, "theta": th, "v": self._vel[0], "omega": self._vel[1],
                "counts_r": float(self._counts[0]), "counts_l": float(self._counts[1])}

    def terminate(self) -> None:
        """Nothing to release."""

