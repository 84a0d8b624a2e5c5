"""What the sampled state-feedback controllers (the NMPC and the LQR baseline) share.

Both read the measured plant state and write two wheel voltages once per sample ``T``;
:class:`StateFeedbackController` holds that component interface (inputs, outputs, the
check of the master's step against ``T``) so that the two controllers differ only in how
they compute the voltages.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from wmr_components.checks import check_step

__all__ = ["STATE_NAMES", "StateFeedbackController"]

#: Measured-state inputs of the controllers: ``x``, ``y`` (m), ``theta`` (rad),
#: ``v`` (m/s), ``omega`` (rad/s), in the order of the state vector, shape (5,).
STATE_NAMES = ("x", "y", "theta", "v", "omega")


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
    #: Attributes every component of a scenario that has them must agree on (the engine
    #: refuses two that differ): a controller tracks the reference the scenario states.
    shared_facts = ("trajectory",)
    #: How the step-check message calls ``T``.
    _sample_time_name = "sample time"

    T: float
    _state: np.ndarray
    _u: np.ndarray

    def _check_step(self, step: float) -> None:
        """Refuse a component step ``step`` (s) other than ``T`` (s)."""
        check_step(type(self).__name__, step, self.T, self._sample_time_name)

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set measured states by name.

        Parameters
        ----------
        values : mapping of str to float
            Any of ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s).

        Raises
        ------
        KeyError
            For a name that is not an input.
        """
        for key, value in values.items():
            try:
                i = STATE_NAMES.index(key)
            except ValueError:
                raise KeyError(f"{type(self).__name__} has no input {key!r}; "
                               f"inputs are {list(STATE_NAMES)}") from None
            self._state[i] = value

    def get_outputs(self) -> dict[str, float]:
        """The voltages of the current sample.

        Returns
        -------
        dict of str to float
            ``u_r``, ``u_l`` (V).
        """
        return {"u_r": float(self._u[0]), "u_l": float(self._u[1])}

    def terminate(self) -> None:
        """Nothing to release."""
