"""External disturbances ``tau_d`` of eq. (10) as sampled components."""

from __future__ import annotations

from collections.abc import Mapping

from wmr_components import checks

__all__ = ["StepDisturbance"]


class StepDisturbance:
    """Step disturbance switched on at ``t_on`` (case 2 of the paper).

    Outputs ``tau_d_v`` (N) and ``tau_d_w`` (N m): zero for ``t < t_on``, the given
    amplitudes from ``t_on`` on, held over each step.

    Parameters
    ----------
    t_on : float
        Switch-on time (s).
    tau_d_v : float
        Force opposing the linear motion (N).
    tau_d_w : float
        Torque opposing the rotation (N m).
    """

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ("tau_d_v", "tau_d_w")
    sampled = True

    def __init__(self, t_on: float = 5.0, tau_d_v: float = 40.0, tau_d_w: float = 8.0) -> None:
        self.t_on = checks.finite("StepDisturbance: t_on", t_on)
        self.amplitude = (checks.finite("StepDisturbance: tau_d_v", tau_d_v),
                          checks.finite("StepDisturbance: tau_d_w", tau_d_w))
        self._out = (0.0, 0.0)

    def set_parameters(self, values: Mapping) -> None:
        """Change ``t_on``, ``tau_d_v`` or ``tau_d_w`` during a run (scenario events),
        with the constructor's checks; a refused change changes nothing."""
        unknown = sorted(set(values) - {"t_on", "tau_d_v", "tau_d_w"})
        if unknown:
            raise ValueError(f"StepDisturbance: cannot set {unknown}; expected some of "
                             f"['t_on', 'tau_d_v', 'tau_d_w']")
        p = {"t_on": self.t_on, "tau_d_v": self.amplitude[0], "tau_d_w": self.amplitude[1],
             **dict(values)}
        new = StepDisturbance(**p)
        self.t_on, self.amplitude = new.t_on, new.amplitude

    def value(self, t: float) -> tuple[float, float]:
        """``(tau_d_v, tau_d_w)`` at time ``t`` (s)."""
        # A tolerance keeps a step that lands on t_on up to rounding switched on.
        return self.amplitude if t >= self.t_on - 1e-9 else (0.0, 0.0)

    def initialize(self, t0: float, step: float) -> None:
        """Publish the value at ``t0`` (s)."""
        self._out = self.value(float(t0))

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """No inputs; refuses any name."""
        if values:
            raise KeyError(f"StepDisturbance has no inputs, got {sorted(values)}")

    def do_step(self, t: float, h: float) -> None:
        """Set the value held over ``[t, t + h)``."""
        self._out = self.value(float(t))

    def get_outputs(self) -> dict[str, float]:
        """``tau_d_v`` (N), ``tau_d_w`` (N m)."""
        return {"tau_d_v": self._out[0], "tau_d_w": self._out[1]}

    def terminate(self) -> None:
        """Nothing to release."""
