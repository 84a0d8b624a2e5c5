"""An SSP ``LinearTransformation`` on a connection, as a component of the engine.

The engine has no transformation on connections of its own: the reader places a
:class:`LinearTransformation` on a transformed connection (``source -> u``, ``y ->
destination``) and orders it right after the source. It is a continuous component
(``sampled = False``) whose output depends directly on its input (``feedthrough``), so
the master reads ``y`` again as soon as ``u`` changes: with Gauss-Seidel the destination
gets the transformed value at the same communication point, like libcosim's
transformation function; with Jacobi (every component reads what the values were when
the tick began) one step later. It needs nothing beyond this module.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["LinearTransformation", "TYPE"]


class LinearTransformation:
    """``y = factor * u + offset`` (the component interface of
    :mod:`wmr_cosim.master.component`).

    Parameters
    ----------
    factor : float
        The gain (output units per input unit).
    offset : float
        Added after the gain (output units).

    Raises
    ------
    ValueError
        When ``factor`` or ``offset`` is not a finite number.
    """

    inputs = ("u",)
    outputs = ("y",)
    sampled = False
    feedthrough = {"y": ("u",)}

    def __init__(self, factor: float = 1.0, offset: float = 0.0) -> None:
        for name, value in (("factor", factor), ("offset", offset)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"{name} = {value!r}: expected a finite number")
        self.factor = float(factor)
        self.offset = float(offset)
        self.u = 0.0

    def initialize(self, t0: float, step: float) -> None:
        """Start with ``u = 0`` (the connection's value arrives before the first step)."""
        self.u = 0.0

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Take the connection's source value ``u``."""
        if "u" in values:
            self.u = float(values["u"])

    def do_step(self, t: float, h: float) -> None:
        """Nothing to integrate: the output follows the input at once."""

    def get_outputs(self) -> dict[str, float]:
        """``{"y": factor * u + offset}``."""
        return {"y": self.factor * self.u + self.offset}

    def terminate(self) -> None:
        """Nothing to release."""


#: The scenario ``type`` that names :class:`LinearTransformation`.
TYPE = f"{LinearTransformation.__module__}:{LinearTransformation.__qualname__}"
