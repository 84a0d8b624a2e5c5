"""Offset-free NMPC: the nominal model plus a disturbance observer, in the same NMPC.

:class:`OffsetFreeNMPC` is :class:`wmr_components.nmpc.NMPCController` with its predictor
fixed to :class:`wmr_components.predictors.DisturbanceObserverPredictor`: the controller's
approximate model (no fuzzy system, nothing learnt but a constant force and torque)
with an integrating disturbance estimated from the one-step velocity errors. The cost,
the Gauss-Newton iterations, the QP layer, the reference input, the known delay and the
multi-start are the NMPC's, so it differs from the adaptive fuzzy NMPC in the model
alone. The same controller is ``NMPCController(predictor = "offset-free", observer =
{...})``; this class names it for scenarios and refuses the fuzzy and oracle options.
"""

from __future__ import annotations

from wmr_components.nmpc import NMPCController

__all__ = ["OffsetFreeNMPC"]


class OffsetFreeNMPC(NMPCController):
    """The NMPC predicting with the nominal model and a disturbance observer.

    Parameters
    ----------
    observer : dict, optional
        Options of :class:`~wmr_components.predictors.DisturbanceObserverPredictor`:
        ``gain`` (in ``(0, 1]``, default 0.5) or the sensor's ``noise`` (the Kalman
        correction, with ``drift`` and ``prior``), ``tau_max`` (``[N, N m]``), ``h_max``,
        ``jac_h_max`` (s).
    trajectory, model, Np, Nc, Q, R, Qv, terminal_weight, u_min, u_max, T, delay,
    multistart, solver, solver_options, fast_path, max_iterations, tolerance,
    line_search, feedforward, reference_input
        As :class:`~wmr_components.nmpc.NMPCController` (the same defaults: the paper's
        horizons and weights).
    """

    def __init__(self, trajectory: dict | None = None, model: dict | None = None,
                 observer: dict | None = None, Np: int = 5, Nc: int = 1,
                 Q=(50.0, 30.0, 1.0), R=(0.005, 0.005), u_min=-12.0, u_max=12.0,
                 T: float = 0.1, solver: str = "clarabel", solver_options: dict | None = None,
                 max_iterations: int = 3, tolerance: float = 1e-3, line_search: bool = True,
                 feedforward: bool = True, fast_path: bool = True,
                 reference_input: str = "predictor", Qv=(0.0, 0.0),
                 terminal_weight: float = 1.0, multistart: int = 0,
                 delay: float = 0.0) -> None:
        super().__init__(trajectory=trajectory, model=model, predictor="offset-free",
                         observer=observer, Np=Np, Nc=Nc, Q=Q, R=R, u_min=u_min,
                         u_max=u_max, T=T, solver=solver, solver_options=solver_options,
                         max_iterations=max_iterations, tolerance=tolerance,
                         line_search=line_search, feedforward=feedforward,
                         fast_path=fast_path, reference_input=reference_input, Qv=Qv,
                         terminal_weight=terminal_weight, multistart=multistart,
                         delay=delay)
