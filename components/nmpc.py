"""Nonlinear model predictive controller of Sinaeefar & Farrokhi, section 2.2.

At every sample ``k`` (time ``t``), with the measured state ``s_k`` and the decision
variables ``z`` = the first ``Nc`` voltage pairs (V), the controller minimises cost (13)::

    J(z) = sum_{j=1..Np} e_j' Q e_j + sum_{j=0..Nc-1} (u_j - u_ref_j)' R (u_j - u_ref_j)

where ``e_j`` is the predicted pose at ``k + j`` minus the reference pose at ``t + j T``
(heading error wrapped to ``(-pi, pi]``), ``u_ref_j`` the feed-forward voltages of the
reference at ``t + j T`` computed with the controller's model, and after ``Nc`` moves the
last voltage is held (move blocking), subject to bounds (14) ``u_min <= u <= u_max``.

The minimisation is Gauss-Newton / SQP: the predictor's trajectory is linearised along
the current plan, the quadratic model of ``J`` is minimised under the bounds as a QP
(:mod:`wmr_components.qp`), and the step is accepted when it lowers the true nonlinear cost
(otherwise halved a few times). The iterations start from the previous plan shifted by
one sample, which is only the first linearisation point: every QP is solved from
scratch by its solver (no primal or dual warm start). They stop when the step is smaller
than ``tolerance``.

When the QP solver fails or reports a non-optimal status, the controller applies the
best feasible plan it has (the shifted plan or the last accepted iterate, clipped to the
bounds), records a ``solver_fallback`` event and carries on.

Beyond the paper (every default keeps the paper's controller, bit for bit):

- ``Qv`` adds the predicted velocity errors to the cost and ``terminal_weight`` weighs
  the last predicted sample more (a terminal cost);
- ``multistart`` also starts Gauss-Newton from the best of a few candidate plans
  (spins, full forward or reverse, the reference input) and keeps the plan of lowest
  cost: with a horizon of a few seconds this leaves the local minimum of driving the
  reference backwards (``scenarios/robust_case1.toml``);
- ``delay`` (a whole number of samples) is a known loop delay: the state is predicted
  over the voltages already sent, the new ones are optimised for the time they take
  effect, and the predictor learns from the voltages that were in effect
  (``scenarios/delay_case1.toml``);
- :meth:`NMPCController.set_parameters` changes weights, bounds and the learning rate
  during a run (scenario events).
"""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from wmr_components import checks
from wmr_components.base import StateFeedbackController
from wmr_components.kinematics import wrap_angle_float
from wmr_components.predictors import make_predictor
from wmr_components.qp import QPSolver
from wmr_components.references import (
    OperatingPointMemo,
    Trajectory,
    feedforward_float,
    trajectory_parameter,
)
from wmr_components.robot_model import RobotParameters, steady_state_voltages_float

__all__ = ["NMPCConfig", "NMPCController"]

#: Where the reference input ``u_ref`` of the cost comes from (see ``reference_input``).
REFERENCE_INPUTS = ("predictor", "model")


@dataclass(frozen=True, eq=False)
class NMPCConfig:
    """The validated parameters of an :class:`NMPCController`.

    Build it with :meth:`from_parameters` (the scenario's keyword parameters, with the
    meanings and units of :class:`NMPCController`); the fields hold the checked values.
    The predictor's parameters (``predictor``, ``alpha``, ``fuzzy``, ``oracle``,
    ``oracle_model``, ``observer``) are kept as given:
    :func:`wmr_components.predictors.make_predictor`,
    the one place that knows the predictor kinds, checks them when the controller
    builds its predictor.

    Attributes
    ----------
    trajectory : Trajectory
        The reference.
    model : RobotParameters
        The controller's approximate model.
    Np, Nc : int
        Prediction and control horizons (samples), ``Np >= Nc >= 1``.
    Q : ndarray, shape (3,)
        Weights of the ``x``, ``y`` (1/m^2) and heading (1/rad^2) errors, ``>= 0``.
    R : ndarray, shape (2,)
        Weights of the voltage deviations (1/V^2), ``>= 0``.
    u_min, u_max : ndarray, shape (2,)
        Voltage bounds ``[right, left]`` (V), ``u_min < u_max``.
    T : float
        Sample time (s), > 0.
    max_iterations : int
        Largest number of Gauss-Newton iterations per sample, >= 1.
    tolerance : float
        Largest voltage step (V) that ends the iterations, > 0.
    line_search : bool
        Halve a step that raises the nonlinear cost.
    feedforward : bool
        Penalise ``u - u_ref`` (True) or ``u``.
    reference_input : str
        One of :data:`REFERENCE_INPUTS`.
    solver_options : dict or None
        A copy of the table given.
    solver, fast_path
        As given: :class:`wmr_components.qp.QPSolver` checks them (with
        ``solver_options``) when the controller is built, and its messages start with
        ``"solver: "``.
    Qv : ndarray, shape (2,)
        Weights of the velocity errors (s^2/m^2, s^2/rad^2), ``>= 0``.
    terminal_weight : float
        Factor on the last predicted sample's weights, ``>= 0``.
    multistart : int
        Further Gauss-Newton starts per sample, in ``[0, 7]``.
    delay : float
        Known loop delay (s), a whole number of samples ``n_delay``.
    n_delay : int
        ``delay / T``.
    predictor, alpha, fuzzy, oracle, oracle_model, observer
        As given (see above).
    """

    trajectory: Trajectory
    model: RobotParameters
    predictor: Any
    oracle_model: Any
    oracle: Any
    fuzzy: Any
    alpha: Any
    Np: int
    Nc: int
    Q: np.ndarray
    R: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    T: float
    solver: Any
    solver_options: dict | None
    fast_path: Any
    max_iterations: int
    tolerance: float
    line_search: bool
    feedforward: bool
    reference_input: str
    Qv: np.ndarray
    terminal_weight: float
    multistart: int
    delay: float
    n_delay: int
    observer: Any

    #: The scenario parameters and their defaults (those of :class:`NMPCController`).
    DEFAULTS: ClassVar[Mapping[str, Any]] = MappingProxyType({
        "trajectory": None, "model": None, "predictor": "fuzzy", "oracle_model": None,
        "oracle": None, "Np": 5, "Nc": 1, "Q": (50.0, 30.0, 1.0), "R": (0.005, 0.005),
        "u_min": -12.0, "u_max": 12.0, "T": 0.1, "solver": "clarabel",
        "solver_options": None, "max_iterations": 3, "tolerance": 1e-3,
        "line_search": True, "feedforward": True, "alpha": 0.92, "fuzzy": None,
        "fast_path": True, "reference_input": "predictor", "Qv": (0.0, 0.0),
        "terminal_weight": 1.0, "multistart": 0, "delay": 0.0, "observer": None,
    })

    @classmethod
    def from_parameters(cls, **parameters) -> NMPCConfig:
        """Check the scenario parameters of the NMPC.

        Parameters
        ----------
        **parameters
            Any of :attr:`DEFAULTS` (missing ones take their defaults), with the
            meanings and units of :class:`NMPCController`.

        Returns
        -------
        NMPCConfig

        Raises
        ------
        ValueError
            For the first bad parameter, in the order of :attr:`DEFAULTS`' checks:
            the message starts with the parameter's name (``"Nc must be an integer in
            [1, 5], got 6"``, ``"trajectory: ..."``) and says what is expected; also for
            a name that is not a parameter.
        """
        unknown = sorted(set(parameters) - set(cls.DEFAULTS))
        if unknown:
            raise ValueError(f"NMPCController: unknown parameter(s) {unknown}; expected "
                             f"some of {sorted(cls.DEFAULTS)}")
        p = {**cls.DEFAULTS, **parameters}
        trajectory = trajectory_parameter(p["trajectory"])
        model = checks.robot_model("model", p["model"])
        Np = checks.integer("Np", p["Np"], 1)
        Nc = checks.integer("Nc", p["Nc"], 1, Np)
        Q = checks.vector("Q", p["Q"], 3, nonneg=True)
        R = checks.vector("R", p["R"], 2, nonneg=True)
        u_min, u_max = checks.voltage_bounds(p["u_min"], p["u_max"])
        T = checks.finite("T", p["T"], positive=True)
        max_iterations = checks.integer("max_iterations", p["max_iterations"], 1)
        tolerance = checks.finite("tolerance", p["tolerance"], positive=True)
        line_search = checks.boolean("line_search", p["line_search"])
        feedforward = checks.boolean("feedforward", p["feedforward"])
        reference_input = p["reference_input"]
        if reference_input not in REFERENCE_INPUTS:
            raise ValueError("reference_input must be \"predictor\" or \"model\", "
                             f"got {reference_input!r}")
        solver_options = checks.table("solver_options", p["solver_options"])
        Qv = checks.vector("Qv", p["Qv"], 2, nonneg=True)
        terminal_weight = checks.finite("terminal_weight", p["terminal_weight"], nonneg=True)
        multistart = checks.integer("multistart", p["multistart"], 0, len(_START_KINDS))
        delay, n_delay = checks.delay_samples("delay", p["delay"], T)
        return cls(trajectory=trajectory, model=model, predictor=p["predictor"],
                   oracle_model=p["oracle_model"], oracle=p["oracle"], fuzzy=p["fuzzy"],
                   alpha=p["alpha"], Np=Np, Nc=Nc, Q=Q, R=R, u_min=u_min, u_max=u_max, T=T,
                   solver=p["solver"], solver_options=solver_options,
                   fast_path=p["fast_path"], max_iterations=max_iterations,
                   tolerance=tolerance, line_search=line_search, feedforward=feedforward,
                   reference_input=reference_input, Qv=Qv, terminal_weight=terminal_weight,
                   multistart=multistart, delay=delay, n_delay=n_delay,
                   observer=p["observer"])


def _inertial(r: Mapping[str, float], model: RobotParameters) -> tuple[float, float]:
    """The part of the feed-forward voltages (V) that accelerates ``model`` along the
    reference values ``r``: the feed-forward minus the steady-state voltages."""
    u_r, u_l = feedforward_float(r, model)
    s_r, s_l = steady_state_voltages_float(model, r["v"], r["omega"])
    return u_r - s_r, u_l - s_l


def _model_voltages(r: Mapping[str, float],
                    model: RobotParameters) -> tuple[float, float, float, float]:
    """The model's feed-forward ``(u_r, u_l)`` and steady-state ``(m_r, m_l)`` voltages
    (V) at the reference values ``r``."""
    return (*feedforward_float(r, model),
            *steady_state_voltages_float(model, r["v"], r["omega"]))


def _all_finite(a: np.ndarray) -> bool:
    """Whether every entry of ``a`` is finite."""
    # A sum is finite only if every term is (an overflow of finite terms falls through to
    # the exact test): one reduction instead of a test and a reduction, mostly.
    return math.isfinite(a.sum()) or bool(np.isfinite(a).all())


#: Candidate first linearisation points of the multi-start (see ``multistart``), in the
#: order they are tried when their costs tie.
_START_KINDS = ("reference", "spin_left", "spin_right", "spin_left_long", "spin_right_long",
                "forward", "reverse")

#: Parameters that :meth:`NMPCController.set_parameters` may change during a run.
RUNTIME_PARAMETERS = ("trajectory", "Q", "R", "Qv", "terminal_weight", "u_min", "u_max",
                      "alpha", "max_iterations", "tolerance", "line_search", "feedforward",
                      "reference_input", "multistart")


class NMPCController(StateFeedbackController):
    """NMPC co-simulation component (sampled at ``T``).

    Inputs ``x``, ``y`` (m), ``theta`` (rad), ``v`` (m/s), ``omega`` (rad/s): the plant's
    measured state; outputs ``u_r``, ``u_l`` (V), held over the sample.

    Parameters
    ----------
    trajectory : dict
        Reference spec for :func:`wmr_components.references.make_trajectory` (default: the
        paper's circle).
    model : dict
        :class:`RobotParameters` fields of the controller's approximate model (defaults
        for missing fields); it gives the feed-forward voltages and initialises the
        fuzzy predictor.
    predictor : str
        ``"fuzzy"`` (adaptive), ``"fuzzy-fixed"``, ``"oracle"`` (exact model with
        ``oracle_model``) or ``"offset-free"`` (the approximate model with a disturbance
        observer); a predictor object is also accepted.
        See :func:`wmr_components.predictors.make_predictor`.
    oracle_model : dict, optional
        The true parameters for the oracle (default: ``model``); oracle only.
    oracle : dict, optional
        Oracle options ``h_max``, ``jac_h_max`` (s), ``tau_d`` (``[N, N m]``); oracle
        only.
    observer : dict, optional
        Disturbance-observer options (``gain``, ``tau_max``, ``h_max``, ``jac_h_max``;
        :class:`~wmr_components.predictors.DisturbanceObserverPredictor`); offset-free only.
    Np, Nc : int
        Prediction and control horizons, ``Np >= Nc >= 1`` (paper: 5 and 1).
    Q : list of 3 float
        Weights of the ``x``, ``y`` (1/m^2) and heading (1/rad^2) errors (paper: 50, 30, 1).
    R : list of 2 float
        Weights of the voltage deviations (1/V^2) (paper: 0.005, 0.005).
    Qv : list of 2 float
        Weights of the predicted velocity errors ``v - v_r`` (s^2/m^2) and
        ``omega - omega_r`` (s^2/rad^2) (default 0, the paper's cost (13)). Driving the
        reference backwards has a small pose error but a velocity error of ``2 v_r``:
        this term is what makes the long-horizon configuration turn round.
    terminal_weight : float
        Factor on the weights of the last predicted sample (a terminal cost, >= 0;
        default 1: every sample weighs the same, as in (13)).
    u_min, u_max : float or list of 2 float
        Voltage bounds (V) (paper: -12, 12).
    T : float
        Sample time (s) (paper: 0.1); must equal the component's step.
    delay : float
        Known delay (s) between the controller's output and the plant's input (or the
        measurement's age), a whole number ``d`` of samples (default 0). The controller
        remembers the ``d`` voltages already sent that the plant has not applied yet,
        predicts the state over them from the measurement, and optimises the voltages
        that take effect ``d`` samples later against the reference of that time; the
        predictor learns from the voltages that were in effect.
    multistart : int
        Number of further first linearisation points tried each sample besides the
        shifted previous plan (0, the paper: none). The candidates (in this order):
        the reference input, spinning left or right at full voltage for the first
        moves then the reference input (short and long spins), full forward, full
        reverse. The ``multistart`` of lowest predicted cost each start a Gauss-Newton
        run, and the plan of lowest final cost wins. With ``Nc > 1`` and a horizon of a
        few seconds this escapes the local minimum of driving the reference backwards.
    solver : str
        QP solver: any ``qpsolvers`` name (default ``"clarabel"``) or
        ``"clarabel-persistent"`` (in-place updated Clarabel only, unchecked).
    reference_input : str
        Where the reference input ``u_ref`` of the cost comes from: ``"predictor"``
        (default) shifts the model's feed-forward by the difference between the
        predictor's static map (the adapted fuzzy model's fixed point, the oracle's exact
        steady state) and the model's, so that at steady state ``u_ref`` is exactly what
        the predictor says holds the reference; ``"model"``: the approximate model's
        feed-forward alone.
    fast_path : bool
        With ``solver = "clarabel"``: use a persistent, in-place updated Clarabel
        instance while it agrees with ``qpsolvers`` (checked at the first solves and
        periodically; see :class:`wmr_components.qp.QPSolver`). False: every QP goes
        through ``qpsolvers``.
    solver_options : dict, optional
        Passed to the QP solver (e.g. ``{"max_iter": 50}``).
    max_iterations : int
        Largest number of Gauss-Newton iterations (QPs) per sample.
    tolerance : float
        Stop when the largest voltage step is below this (V).
    line_search : bool
        Check each step on the nonlinear cost and halve it when the cost rises.
    feedforward : bool
        Penalise ``u - u_ref`` (True, paper) or ``u`` itself (False).
    alpha : float
        Learning rate of the fuzzy predictors (paper: 0.92), in ``[0, 2)`` (checked by
        ``FuzzyPredictor``; ignored by the model-based kinds).
    fuzzy : dict, optional
        Further ``FuzzyPredictor`` options (``init``, ``seed``, ``adaptation``, ...);
        fuzzy kinds only.

    Raises
    ------
    ValueError
        For a bad parameter, naming it (:meth:`NMPCConfig.from_parameters`,
        :func:`~wmr_components.predictors.make_predictor`, ``"solver: ..."`` for the QP
        solver's).

    Attributes
    ----------
    config : NMPCConfig
        The checked parameters (also copied to attributes of the same names).
    predictor : object
        The predictor built from them.
    """

    def __init__(self, trajectory: dict | None = None, model: dict | None = None,
                 predictor="fuzzy", oracle_model: dict | None = None,
                 oracle: dict | None = None, Np: int = 5, Nc: int = 1,
                 Q=(50.0, 30.0, 1.0), R=(0.005, 0.005), u_min=-12.0, u_max=12.0,
                 T: float = 0.1, solver: str = "clarabel", solver_options: dict | None = None,
                 max_iterations: int = 3, tolerance: float = 1e-3, line_search: bool = True,
                 feedforward: bool = True, alpha: float = 0.92,
                 fuzzy: dict | None = None, fast_path: bool = True,
                 reference_input: str = "predictor", Qv=(0.0, 0.0),
                 terminal_weight: float = 1.0, multistart: int = 0,
                 delay: float = 0.0, observer: dict | None = None) -> None:
        self._configure(NMPCConfig.from_parameters(
            trajectory=trajectory, model=model, predictor=predictor,
            oracle_model=oracle_model, oracle=oracle, Np=Np, Nc=Nc, Q=Q, R=R, u_min=u_min,
            u_max=u_max, T=T, solver=solver, solver_options=solver_options,
            max_iterations=max_iterations, tolerance=tolerance, line_search=line_search,
            feedforward=feedforward, alpha=alpha, fuzzy=fuzzy, fast_path=fast_path,
            reference_input=reference_input, Qv=Qv, terminal_weight=terminal_weight,
            multistart=multistart, delay=delay, observer=observer))

    @classmethod
    def from_config(cls, config: NMPCConfig) -> NMPCController:
        """A controller from checked parameters.

        Parameters
        ----------
        config : NMPCConfig

        Returns
        -------
        NMPCController
        """
        controller = cls.__new__(cls)
        controller._configure(config)
        return controller

    def _configure(self, cfg: NMPCConfig) -> None:
        self._apply(cfg)
        try:
            self.qp = QPSolver(2 * self.Nc, cfg.solver, options=cfg.solver_options,
                               fast_path=cfg.fast_path)
        except ValueError as exc:
            raise ValueError(f"solver: {exc}") from None
        self.solver = self.qp.name
        self.predictor = make_predictor(cfg.predictor, cfg.model, cfg.T, alpha=cfg.alpha,
                                        fuzzy=cfg.fuzzy, oracle=cfg.oracle,
                                        oracle_model=cfg.oracle_model, observer=cfg.observer)
        self._rollout = getattr(self.predictor, "rollout", None)
        self._horizon_tables()
        self.events: list[dict] = []
        self.step_times: list[float] = []
        self.iterations: list[int] = []
        self._state = np.zeros(5)
        self._plan = np.zeros(2 * self.Nc)
        self._u = np.zeros(2)
        self._reset_pipeline()
        self._started = False
        self._cache: dict | None = None

    def _apply(self, cfg: NMPCConfig) -> None:
        """Copy the settings of ``cfg`` to the attributes the optimisation reads."""
        self.config = cfg
        self.trajectory, self.model = cfg.trajectory, cfg.model
        self.Np, self.Nc, self.Q, self.R = cfg.Np, cfg.Nc, cfg.Q, cfg.R
        self.Qv, self.terminal_weight = cfg.Qv, cfg.terminal_weight
        self.u_min, self.u_max, self.T = cfg.u_min, cfg.u_max, cfg.T
        self.max_iterations, self.tolerance = cfg.max_iterations, cfg.tolerance
        self.line_search, self.feedforward = cfg.line_search, cfg.feedforward
        self.reference_input = cfg.reference_input
        self.multistart = cfg.multistart
        self.delay, self.n_delay = cfg.delay, cfg.n_delay

    def _reset_pipeline(self) -> None:
        # Voltages sent but not yet applied (oldest first; zeros: what a delay line holds
        # before the first command arrives), and the voltages in effect over the last
        # sample (what the predictor learns from).
        self._pending = [np.zeros(2) for _ in range(self.n_delay)]
        self._applied = np.zeros(2)

    def _horizon_tables(self) -> None:
        """Constant tables of the horizons, weights and reference input, built when the
        settings are (construction, :meth:`set_parameters`)."""
        Np_, Nc_ = self.Np, self.Nc
        # Move blocking: u_seq (2 Np) = M z (2 Nc); moves after Nc repeat the last one.
        M = np.zeros((2 * Np_, 2 * Nc_))
        for i in range(Np_):
            j = min(i, Nc_ - 1)
            M[2 * i, 2 * j] = M[2 * i + 1, 2 * j + 1] = 1.0
        self._M = M
        # The same as indices into z, shape (Np, 2): one fancy index gives u_seq.
        block = np.minimum(np.arange(Np_), Nc_ - 1)
        self._useq_index = 2 * block[:, None] + np.arange(2)
        # The plan shifted by one sample, its last move repeated.
        self._shift_index = np.concatenate([np.arange(2, 2 * Nc_), [2 * Nc_ - 2, 2 * Nc_ - 1]])
        # Errors per predicted sample: the pose (cost (13)), and the velocities when they
        # are weighted.
        self._nerr = 5 if np.any(self.Qv > 0) else 3
        weights = self.Q if self._nerr == 3 else np.concatenate([self.Q, self.Qv])
        self._qw = np.tile(weights, Np_)
        if self.terminal_weight != 1.0:
            self._qw[-self._nerr:] *= self.terminal_weight
        self._rw = np.tile(self.R, Nc_)
        # The factor 2 of the QP's P and q folded into the weights: scaling by a power
        # of two is exact, so the QP data are those of 2 (G'QG + R) and 2 (...) bit for
        # bit, with fewer numpy calls per iteration.
        self._qw2_col = (2.0 * self._qw)[:, None]
        self._rw2 = 2.0 * self._rw
        self._Rdiag2 = np.diag(self._rw2)
        # Work arrays of the QP data, filled in place (``_qp_data``), with the views of
        # them it reads, made once.
        self._G3 = np.empty((Np_, self._nerr, 2 * Nc_))
        self._G = self._G3.reshape(self._nerr * Np_, 2 * Nc_)
        self._QG = np.empty_like(self._G)
        self._GT, self._QGT = self._G.T, self._QG.T
        self._P = np.empty((2 * Nc_, 2 * Nc_))
        self._q = np.empty(2 * Nc_)
        self._res = np.empty(self._nerr * Np_)
        self._lb = np.tile(self.u_min, Nc_)
        self._ub = np.tile(self.u_max, Nc_)
        # Offsets (s) of the predicted and the controlled samples from the sample instant.
        self._t_pred = [self.T * k for k in range(1, Np_ + 1)]
        self._t_ctrl = [self.T * k for k in range(Nc_)]
        names = ("x", "y", "theta") if self._nerr == 3 else ("x", "y", "theta", "v", "omega")
        self._ref_values = operator.itemgetter(*names)
        # The reference rows of the last sample by time (see _ref_pose_now).
        self._ref_rows: dict[float, tuple] = {}
        self._reference_sources()

    def _reference_sources(self) -> None:
        """What the reference input comes from (see ``reference_input``), looked up once
        instead of at every sample."""
        model = self.model
        steady = (getattr(self.predictor, "steady_voltages", None)
                  if self.reference_input == "predictor" else None)
        # A predictor with a physical model of its own (the oracle's true one, the
        # offset-free's nominal one with its disturbance) also knows the inertial part of
        # the feed-forward (m dv/dt, I domega/dt); the fuzzy model knows its static map
        # only, and the approximate model supplies the rest.
        own = getattr(self.predictor, "model", None) if steady is not None else None
        if not isinstance(own, RobotParameters) or own is model or own == model:
            own = None
        self._steady, self._own = steady, own
        # The controller model's feed-forward (u_r, u_l) and steady-state (m_r, m_l)
        # voltages (V) at a reference point.
        self._model_voltages_at = OperatingPointMemo(_model_voltages)

    # -- run-time changes ------------------------------------------------------------
    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Change settings during a run (scenario events), with the constructor's checks.

        Parameters
        ----------
        values : mapping
            Some of :data:`RUNTIME_PARAMETERS`: the weights, bounds, Gauss-Newton
            settings, ``multistart``, ``alpha`` (the fuzzy predictor's learning rate) and
            ``trajectory`` (change the reference component's in the same event). The
            horizons, the sample time, the delay, the model and the predictor's kind are
            fixed for a run (they size the problem or are what the predictor has learnt).

        Raises
        ------
        ValueError
            Naming the parameter; nothing changes then.
        """
        unknown = sorted(set(values) - set(RUNTIME_PARAMETERS))
        if unknown:
            raise ValueError(f"NMPCController: cannot set {unknown} during a run; expected "
                             f"some of {list(RUNTIME_PARAMETERS)} (horizons, T, delay, model "
                             f"and predictor are fixed for a run)")
        cfg = self.config
        current = {name: getattr(cfg, name) for name in NMPCConfig.DEFAULTS}
        current["trajectory"] = cfg.trajectory.spec()
        new = NMPCConfig.from_parameters(**{**current, **dict(values)})
        if "alpha" in values:
            set_rate = getattr(self.predictor, "set_alpha", None)
            if not callable(set_rate):
                raise ValueError(f"alpha: predictor {type(self.predictor).__name__} has no "
                                 f"learning rate to change")
            set_rate(new.alpha)
        self._apply(new)
        self._horizon_tables()

    # -- component interface -------------------------------------------------------
    def initialize(self, t0: float, step: float) -> None:
        """Reset for a run from ``t0`` (s); ``step`` (s) must equal ``T``.

        Clears the events, timings, plan and the voltages in flight, and resets the
        predictor when it has a ``reset()`` (the fuzzy predictor forgets its adaptation
        and previous sample).
        """
        self._check_step(step)
        reset = getattr(self.predictor, "reset", None)
        if callable(reset):
            reset()
        self.events.clear()
        self.step_times.clear()
        self.iterations.clear()
        self._plan = np.clip(self._uref(float(t0) + self.delay), self._lb, self._ub)
        self._u = self._plan[:2].copy()
        self._reset_pipeline()
        self._started = False

    def do_step(self, t: float, h: float) -> None:
        """Compute the voltages for ``[t, t + h)`` from the state measured at ``t``.

        With a ``delay`` of ``d`` samples they take effect over
        ``[t + d T, t + (d + 1) T)``.
        """
        start = time.perf_counter()
        state = self._state.copy()
        # The voltages in effect over [t - T, t): those of the previous sample, or of d
        # samples before it with a delay (zeros before the first one).
        self.predictor.observe(state, self._applied.copy())
        pending = getattr(self.predictor, "events", None)
        if pending:
            # The predictor does not know the time; report its notes as ours, then drop them.
            for note in pending:
                self._event(t, "predictor", str(note))
            pending.clear()
        if self._started:
            self._plan = self._shifted(self._plan)
        self._started = True
        t_eff, s_eff = float(t), state
        if self.n_delay:
            # Where the voltages already sent take the robot: the new ones start there.
            s_eff = self._rollout_seq(state, np.array(self._pending))[-1].copy()
            t_eff = float(t) + self.n_delay * self.T
            if not np.all(np.isfinite(s_eff)):
                self._event(t, "prediction_fallback", "prediction over the delay is not "
                            "finite; planned from the measured state")
                s_eff = state
        # Within one sample the references and the reference input do not change (the
        # predictor has observed): every Gauss-Newton run of the sample shares them.
        self._cache = {}
        try:
            if self.multistart:
                z, iters = self._solve_multistart(s_eff, t_eff, self._plan)
            else:
                z, iters = self.solve(s_eff, t_eff, self._plan)
        finally:
            self._cache = None
        self._plan = z
        self._u = z[:2].copy()
        if self.n_delay:
            self._applied = self._pending.pop(0)
            self._pending.append(self._u.copy())
        else:
            self._applied = self._u.copy()
        self.iterations.append(iters)
        self.step_times.append(time.perf_counter() - start)

    # -- optimisation --------------------------------------------------------------
    def _uref(self, t: float) -> np.ndarray:
        cache = self._cache
        if cache is not None:
            key = ("uref", t)
            if key not in cache:
                cache[key] = self._uref_now(t)
            return cache[key]
        return self._uref_now(t)

    def _uref_now(self, t: float) -> np.ndarray:
        if not self.feedforward:
            return np.zeros(2 * self.Nc)
        # Float arithmetic per instant: for a handful of instants numpy's per-call cost
        # on tiny arrays is far above the arithmetic.
        at, steady, own, model = self.trajectory.at_float, self._steady, self._own, self.model
        out = []
        for dt in self._t_ctrl:
            r = at(t + dt)
            u_r, u_l, m_r, m_l = self._model_voltages_at(r, model)
            if steady is not None:
                # Shift the model's feed-forward by the predictor's own static map, so
                # that the R term pulls towards what holds the reference *in the model
                # the NMPC predicts with*; otherwise the optimum sits off the reference
                # by the mismatch of the two maps (a steady offset on the circle).
                held = steady(r["v"], r["omega"])
                if held is not None and math.isfinite(held[0]) and math.isfinite(held[1]):
                    u_r += held[0] - m_r
                    u_l += held[1] - m_l
                    if own is not None:
                        # The inertial parts (exactly zero where dv = domega = 0).
                        p_r, p_l = _inertial(r, own)
                        q_r, q_l = _inertial(r, model)
                        u_r += p_r - q_r
                        u_l += p_l - q_l
            out.extend((u_r, u_l))
        return np.array(out)

    def _ref_pose(self, t: float) -> np.ndarray:
        """References at ``t + T .. t + Np T``: shape (Np, 3) (the pose), or (Np, 5)
        (the pose and the velocities) when the velocities are weighted."""
        cache = self._cache
        if cache is not None:
            key = ("ref", t)
            if key not in cache:
                cache[key] = self._ref_pose_now(t)
            return cache[key]
        return self._ref_pose_now(t)

    def _ref_pose_now(self, t: float) -> np.ndarray:
        # The horizons of consecutive samples overlap: most instants were evaluated at
        # the previous sample (when the two sums of times round alike), and are reused.
        at, values, last = self.trajectory.at_float, self._ref_values, self._ref_rows
        rows, by_time = [], {}
        for dt in self._t_pred:
            ti = t + dt
            row = last.get(ti)
            if row is None:
                row = values(at(ti))
            rows.append(row)
            by_time[ti] = row
        self._ref_rows = by_time
        return np.array(rows)

    def _shifted(self, z: np.ndarray) -> np.ndarray:
        return z[self._shift_index]

    def _errors(self, traj: np.ndarray, ref_pose: np.ndarray) -> np.ndarray:
        e = traj[:, :self._nerr] - ref_pose
        e[:, 2] = [wrap_angle_float(a) for a in e[:, 2].tolist()]
        return e.ravel()

    def _cost(self, e: np.ndarray, z: np.ndarray, uref: np.ndarray) -> float:
        du = z - uref
        return float(self._qw.dot(e * e) + self._rw.dot(du * du))

    def _useq(self, z: np.ndarray) -> np.ndarray:
        return z[self._useq_index]

    def _rollout_seq(self, state, u_seq) -> np.ndarray:
        if self._rollout is not None:
            return self._rollout(state, u_seq)
        return self.predictor.predict(state, u_seq)[0]

    def _predict_traj(self, state, z):
        return self._rollout_seq(state, self._useq(z))

    def linearise(self, state, t: float, z) -> dict:
        """The QP of one Gauss-Newton iteration about the plan ``z``.

        Parameters
        ----------
        state : array_like, shape (5,)
            Measured state at ``t``.
        t : float
            Sample time instant (s).
        z : array_like, shape (2 Nc,)
            Plan ``[u_r(k), u_l(k), ..., u_l(k+Nc-1)]`` (V) to linearise about.

        Returns
        -------
        dict
            ``P`` (2Nc, 2Nc) and ``q`` (2Nc,) of ``min 1/2 z'Pz + q'z``, bounds ``lb``,
            ``ub``; and the pieces of the linearised cost
            ``sum qw (e0 + G (z - z0))^2 + sum rw (z - uref)^2``: ``G`` (n Np, 2Nc),
            ``e0`` (n Np,), ``z0``, ``uref``, ``qw``, ``rw``; ``traj`` (Np, 5) and
            ``cost`` (``n`` = 3 errors per sample, the pose; 5 with the velocities when
            ``Qv`` weighs them).
        """
        state = np.asarray(state, dtype=float)
        z = np.asarray(z, dtype=float)
        ref_pose = self._ref_pose(t)
        uref = self._uref(t)
        traj, jac = self.predictor.predict(state, self._useq(z))
        e0 = self._errors(traj, ref_pose)
        P, q, G = (a.copy() for a in self._qp_data(jac, e0, z, uref))
        return {"P": P, "q": q, "lb": self._lb.copy(), "ub": self._ub.copy(), "G": G,
                "e0": e0, "z0": z.copy(), "uref": uref, "qw": self._qw.copy(),
                "rw": self._rw.copy(), "traj": traj, "cost": self._cost(e0, z, uref)}

    def _qp_data(self, jac, e0: np.ndarray, z: np.ndarray,
                 uref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``P = 2 (G'QG + R)``, ``q = 2 (G'Q (e0 - G z) - R uref)`` and ``G`` (errors per
        V) of the QP about ``z``, in work arrays that the next call overwrites."""
        Np_, n = self.Np, self._nerr
        # ndarray.dot, not matmul: on these few numbers matmul's dispatch costs several
        # times the arithmetic. The rows of the weighted states are a view, (Np, n, 2 Np),
        # times M per sample.
        rows = np.asarray(jac)[:, :n].reshape(Np_, n, 2 * Np_)
        rows.dot(self._M, out=self._G3)
        G, QG = self._G, self._QG
        np.multiply(self._qw2_col, G, out=QG)
        P = self._GT.dot(QG, out=self._P)
        P += self._Rdiag2
        res = G.dot(z, out=self._res)
        np.subtract(e0, res, out=res)
        q = self._QGT.dot(res, out=self._q)
        q -= self._rw2 * uref
        return P, q, G

    def start_candidates(self, t: float) -> list[tuple[str, np.ndarray]]:
        """The candidate first linearisation points of the multi-start, by name.

        Parameters
        ----------
        t : float
            Time (s) the plan starts at.

        Returns
        -------
        list of (str, ndarray of shape (2 Nc,))
            In the order of the kinds: ``reference`` (the reference input),
            ``spin_left``/``spin_right`` (full voltage of opposite signs on the first
            ``ceil(Nc / 3)`` moves, then the reference input), ``spin_left_long``/
            ``spin_right_long`` (the same over ``ceil(2 Nc / 3)`` moves), ``forward``
            and ``reverse`` (full voltage on both wheels throughout); within the bounds.
        """
        uref = np.clip(self._uref(t), self._lb, self._ub)
        Nc_ = self.Nc
        hi, lo = self.u_max, self.u_min
        out = [("reference", uref)]
        for name, moves in (("", -(-Nc_ // 3)), ("_long", -(-2 * Nc_ // 3))):
            # Turning left (omega > 0) takes the right wheel forward, the left back.
            for side, pair in (("left", (hi[0], lo[1])), ("right", (lo[0], hi[1]))):
                z = uref.copy()
                z.reshape(Nc_, 2)[:moves] = np.clip(pair, lo, hi)
                out.append((f"spin_{side}{name}", z))
        out.append(("forward", np.tile(hi, Nc_)))
        out.append(("reverse", np.tile(lo, Nc_)))
        return out

    def _solve_multistart(self, state, t: float, z0) -> tuple[np.ndarray, int]:
        """Gauss-Newton from the shifted plan and from the best candidates; the plan of
        lowest predicted cost wins.

        A candidate is tried only when its cost before any iteration is below twice the
        cost the shifted plan reached: near the reference no candidate comes close and
        the sample costs one Gauss-Newton run, as without the multi-start.
        """
        ref_pose = self._ref_pose(t)
        uref = self._uref(t)

        def cost_of(z):
            z = np.clip(z, self._lb, self._ub)
            e = self._errors(self._predict_traj(state, z), ref_pose)
            c = self._cost(e, z, uref)
            return c if math.isfinite(c) else math.inf

        best, iters = self.solve(state, t, z0)
        best_cost = cost_of(best)
        scored = sorted(((cost_of(z), i, z) for i, (_, z) in
                         enumerate(self.start_candidates(t))), key=lambda c: (c[0], c[1]))
        for c0, _, z in scored[:self.multistart]:
            if not c0 < 2.0 * best_cost:
                break
            cand, k = self.solve(state, t, z)
            iters += k
            c = cost_of(cand)
            if c < best_cost:
                best, best_cost = cand, c
        return best, iters

    def solve(self, state, t: float, z0) -> tuple[np.ndarray, int]:
        """Run the Gauss-Newton iterations of one sample from the plan ``z0``.

        Parameters
        ----------
        state : array_like, shape (5,)
            Measured ``[x (m), y (m), theta (rad), v (m/s), omega (rad/s)]`` at ``t``.
        t : float
            Sample instant (s).
        z0 : array_like, shape (2 Nc,)
            First linearisation point ``[u_r(k), u_l(k), ..., u_l(k+Nc-1)]`` (V), e.g.
            the previous plan shifted by one sample; clipped to the bounds.

        Returns
        -------
        z : ndarray, shape (2 Nc,)
            The new plan (V), within ``[u_min, u_max]``.
        iterations : int
            Number of QPs solved (0 when the prediction at ``z0`` is not finite).

        Notes
        -----
        A QP failure or a non-finite prediction ends the iterations with the best plan
        so far and appends a ``solver_fallback`` or ``prediction_fallback`` event to
        ``events``.
        """
        lb, ub = self._lb, self._ub
        # ndarray methods: np.clip's and np.all's Python wrappers cost more than the work
        # on these few numbers.
        z = np.asarray(z0, dtype=float).clip(lb, ub)
        ref_pose = self._ref_pose(t)
        uref = self._uref(t)
        traj, jac = self.predictor.predict(state, self._useq(z))
        e = self._errors(traj, ref_pose)
        cost = self._cost(e, z, uref)
        # A finite cost has finite errors (its weights are >= 0): e is tested only when
        # the cost is not.
        if (not math.isfinite(cost) and not np.isfinite(e).all()) or not _all_finite(jac):
            self._event(t, "prediction_fallback",
                        "predictor returned non-finite values; applied the shifted plan")
            return z, 0
        iters = 0
        for it in range(self.max_iterations):
            P, q, _ = self._qp_data(jac, e, z, uref)
            res = self.qp.solve(P, q, lb, ub)
            iters += 1
            for ev in self.qp.events:
                self._event(t, ev["kind"], ev["message"])
            self.qp.events.clear()
            if not res.success:
                self._event(t, "solver_fallback",
                            f"QP solver {self.solver!r} failed at Gauss-Newton iteration "
                            f"{it + 1} with status {res.status!r}; applied the best feasible "
                            f"plan (shifted previous plan or last accepted iterate, clipped "
                            f"to the bounds)")
                break
            z_new = res.x.clip(lb, ub)
            dz = z_new - z
            # max |dz| < tolerance (false for a NaN, as numpy's), on Python floats.
            tol = self.tolerance
            if all(abs(d) < tol for d in dz.tolist()):
                z = z_new
                break
            last = it == self.max_iterations - 1
            if not self.line_search:
                z = z_new
                if last:
                    break
                traj, jac = self.predictor.predict(state, self._useq(z))
                e = self._errors(traj, ref_pose)
                continue
            # Damped Gauss-Newton: far from the reference the residuals are large, the
            # Gauss-Newton Hessian misses their curvature and full steps can oscillate,
            # so each step must lower the true cost, halving it up to three times. The
            # Jacobian is only needed when another iteration follows.
            accepted = False
            for frac in (1.0, 0.5, 0.25, 0.125):
                z_try = z_new if frac == 1.0 else z + frac * dz
                if last:
                    jac_try = None
                    e_try = self._errors(self._predict_traj(state, z_try), ref_pose)
                else:
                    traj_try, jac_try = self.predictor.predict(state, self._useq(z_try))
                    e_try = self._errors(traj_try, ref_pose)
                c_try = self._cost(e_try, z_try, uref)
                if c_try < cost or (frac == 1.0 and c_try == cost):
                    z, e, cost, jac = z_try, e_try, c_try, jac_try
                    accepted = True
                    break
            if not accepted or last:
                break
        return z.clip(lb, ub), iters

    def _event(self, t: float, kind: str, message: str) -> None:
        self.events.append({"time": float(t), "component": self.name, "kind": kind,
                            "message": message})
