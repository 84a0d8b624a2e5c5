"""Adaptive fuzzy model of the robot's velocity dynamics, actuators included (Section 3).

:class:`FuzzyPredictor` is the pair of parallel fuzzy systems of Fig. 2 (45 rules each,
:class:`~wmr_components.fuzzy.system.GaussianFuzzySystem`, rule bases of Tables 1 and 2 in
:mod:`wmr_components.fuzzy.rules`) as a one-sample (``T``) model of ``v`` and ``omega``,
adapted online from measurements, and a multi-step predictor of the full state with the
pose from the exact-arc kinematics of :mod:`wmr_components.kinematics` and the Jacobian of
the predicted trajectory w.r.t. the voltage sequence (for the NMPC). Its fast paths
are the fused kernels of :mod:`wmr_components.fuzzy.kernels`.

Normalisation (why and how)
---------------------------
Every fuzzy system works in normalised coordinates: velocities are divided by the
largest speed the controller's model reaches at the voltage bound (``v_scale``,
``w_scale``, see :func:`reachable_scales`: about 7.5 m/s and 10 rad/s for case 1's
approximate controller model, 5 m/s and 6.7 rad/s for ``RobotParameters()``, Table 3's
plant without friction, so the plant lies inside), voltage sums/differences by
``2 u_max`` (24 V).
Inputs and outputs are then within about ``[-1, 1]``, so one learning rate (the paper's
``alpha = 0.92``) means the same for both systems and every parameter kind, and the
widths have a natural floor.

Initialisation
--------------
The membership functions are those of :func:`wmr_components.fuzzy.rules.paper_layout`. With
``init="data"`` the widths are scaled per input by the best of a small grid of factors
(offline, by the least-squares residual) and the consequents are fitted by linear least
squares to one-step samples of the controller's model; ``init="rules"`` takes the
centres of the output sets that Tables 1 and 2 name.

Online adaptation
-----------------
Two laws, chosen by the option ``adaptation``:

``"gradient"`` (default, the paper's eqs. (23)-(25))
    After each sample both systems take one step of the normalised gradient law of
    :meth:`GaussianFuzzySystem.adapt` (it contracts for any ``alpha < 2``). The widths
    are kept within ``[sigma_min_ratio, sigma_max_ratio]`` times their initial values (a
    width never collapses), centres within ``+/- xbar_limit`` and consequents within
    ``+/- ybar_limit`` (normalised), a single step of a centre or width is limited to
    ``max_premise_step``, and a sample whose data or result is not finite is skipped
    (recorded in ``events``). At a steady operating point repeated samples drive the
    one-step error to zero geometrically, which is what lets the closed loop absorb
    parameter errors, friction and constant disturbances.

``"kalman"`` (noise-robust, :class:`ConsequentKalman`)
    With ``alpha = 0.92`` the gradient law is nearly a one-shot fit: every sample moves
    the model onto the newest measurement, noise included, and the NMPC then acts on
    that noise. The Kalman law estimates the consequents only (the premises stay where
    the initialisation put them, so the model stays linear in what it learns) by the
    Kalman filter of a random-walk parameter model, i.e. recursive least squares with a
    bounded, noise-weighted gain (Ljung, *System Identification: Theory for the User*,
    2nd ed., 1999, ch. 11, recursive least squares and its Kalman-filter
    interpretation; Ljung & Soderstrom, *Theory and Practice of Recursive
    Identification*, MIT Press, 1983; Astrom & Wittenmark, *Adaptive Control*, 2nd ed.,
    1995, ch. 2). The sensor's noise ``noise = [sigma_v, sigma_omega]``
    (m/s, rad/s) sets the weight of a sample, ``drift`` (normalised std per sample)
    how fast the consequents may wander, and the prior ``prior`` (normalised std of the
    consequents) makes the first samples nearly one-shot, as the gradient law is. A
    repeated operating point is then learnt with a gain of about ``drift / sqrt(r)``,
    ``r = 2 (sigma / scale)^2`` the normalised variance of a sample's error: about
    0.026 for 1 cm/s of noise at the default ``drift = 5e-5`` (a time constant of
    about 4 s), so white noise is averaged over some 40 samples, and nearly 1 (a
    one-shot fit, like the paper's) for a noise-free sensor (``noise = [0, 0]``). The
    covariance grows only linearly (by the random walk) in directions the data do not
    excite and never winds up exponentially, as it does with a forgetting factor.
"""

from __future__ import annotations

import math

import numpy as np
from wmr_components import checks
from wmr_components.fuzzy import native as fuzzy_native
from wmr_components.fuzzy import rules as fuzzy_rules
from wmr_components.fuzzy.kernels import PairKernel, predict_horizon
from wmr_components.fuzzy.native import NativePair
from wmr_components.fuzzy.system import GaussianFuzzySystem
from wmr_components.robot_model import RobotParameters, integrate

__all__ = ["ADAPTATION_LAWS", "ConsequentKalman", "FuzzyPredictor", "reachable_scales"]

#: The online adaptation laws of :class:`FuzzyPredictor` (option ``adaptation``).
ADAPTATION_LAWS = ("gradient", "kalman")
# Smallest variance of a sample's error in the Kalman law (normalised units^2): a
# noise-free sensor is then still a well-defined, nearly one-shot fit.
_R_FLOOR = 1e-20


# ---------------------------------------------------------------------- model set-up
def reachable_scales(model: RobotParameters, u_max: float = 12.0) -> tuple[float, float]:
    """Largest steady speeds of ``model`` at the voltage bound.

    ``v`` with both wheels at ``+u_max`` (then ``omega = 0``), ``omega`` with
    ``+u_max / -u_max`` (then ``v = 0``); friction included, disturbances not. The fuzzy
    predictor normalises the velocities by them.

    Parameters
    ----------
    model : RobotParameters
        The robot (the controller's approximate model, for the fuzzy predictor).
    u_max : float
        Voltage bound (V), > 0, the same for both wheels.

    Returns
    -------
    v_scale : float
        Steady linear speed at ``u_r = u_l = u_max`` (m/s).
    w_scale : float
        Steady angular speed at ``u_r = -u_l = u_max`` (rad/s).

    Raises
    ------
    ValueError
        When the model cannot move at ``u_max`` (friction above the motor torque).

    Examples
    --------
    ``RobotParameters()`` (Table 3 without friction) reaches 5 m/s and 6.67 rad/s at
    12 V.
    """
    p = model
    v = (p.K1 * 2 * u_max / p.r - p.F_c_lin) / (2 * p.K2 / p.r**2 + p.F_v_lin)
    w = (p.K1 * p.b * 2 * u_max / p.r - p.F_c_ang) / (2 * p.b**2 * p.K2 / p.r**2 + p.F_v_ang)
    if not (v > 0 and w > 0):
        raise ValueError(f"model cannot move at u_max={u_max} V (check K1, K2, friction)")
    return float(v), float(w)


def _sample_model(model: RobotParameters, T: float, v_scale: float, w_scale: float,
                  u_max: float, n: int, rng: np.random.Generator, h_max: float = 0.002):
    """One-step transitions of ``model`` over its operating range.

    States are drawn uniformly from the reachable diamond ``|v|/v_s + |w|/w_s <= 1.05``
    (where a robot driven by bounded voltages actually is), voltages uniformly from the
    box with a fifth of the samples on its edges (saturated controllers sit there).

    Parameters
    ----------
    model : RobotParameters
        The model sampled.
    T : float
        Sample time (s).
    v_scale, w_scale : float
        Speeds (m/s, rad/s) at the corners of the diamond.
    u_max : float
        Voltage bound (V).
    n : int
        Number of samples.
    rng : numpy.random.Generator
    h_max : float
        Largest integrator step (s); the step used is ``min(h_max, T)``.

    Returns
    -------
    vw : ndarray, shape (n, 2)
        ``[v (m/s), omega (rad/s)]`` at the start of each sample.
    u : ndarray, shape (n, 2)
        ``[u_r, u_l]`` (V) held over it.
    next_vw : ndarray, shape (n, 2)
        ``[v, omega]`` one sample later.
    """
    vw = np.empty((0, 2))
    while len(vw) < n:
        c = rng.uniform(-1.05, 1.05, size=(2 * n, 2))
        vw = np.vstack([vw, c[np.abs(c).sum(axis=1) <= 1.05]])
    vw = vw[:n] * [v_scale, w_scale]
    u = rng.uniform(-u_max, u_max, size=(n, 2))
    edge = rng.random(n) < 0.2
    u[edge, rng.integers(0, 2, size=int(edge.sum()))] = u_max * rng.choice([-1.0, 1.0],
                                                                          int(edge.sum()))
    state = np.zeros((n, 5))
    state[:, 3:] = vw
    h = min(h_max, T)
    nxt = integrate(model, state, u, T, h_max=h)
    return vw, u, nxt[:, 3:]


# ---------------------------------------------------------------------- predictor
def _fixed_point_input(system: GaussianFuzzySystem, head: tuple[float, float], target: float,
                       tol: float = 1e-12, max_iter: int = 60) -> float | None:
    """The input ``u`` in ``[-1, 1]`` with ``system((head..., u)) = target``, or None.

    Newton steps kept inside a bracket that shrinks by bisection whenever a step leaves
    it, so it converges whenever the residual changes sign over the range.
    """
    def g(u: float) -> tuple[float, float]:
        f, d = system.gradient((head[0], head[1], u))
        return f - target, float(d[2])

    lo, hi = -1.0, 1.0
    g_lo, g_hi = g(lo)[0], g(hi)[0]
    if g_lo == 0.0:
        return lo
    if g_hi == 0.0:
        return hi
    if g_lo * g_hi > 0:
        return None
    u = 0.5 * (lo + hi)
    for _ in range(max_iter):
        r, d = g(u)
        if abs(r) <= tol:
            return u
        if (r < 0) == (g_lo < 0):
            lo, g_lo = u, r
        else:
            hi = u
        step = u - r / d if d != 0.0 else None
        u = step if step is not None and lo < step < hi else 0.5 * (lo + hi)
    return u


class ConsequentKalman:
    """Kalman filter of one fuzzy system's consequents (the ``"kalman"`` law).

    The system's output is linear in its consequents, ``f(x) = phi(x) @ ybar``, so with
    the random-walk model ``ybar(k+1) = ybar(k) + w``, ``cov(w) = q I``, and the
    measurement ``y = phi(x) @ ybar + v``, ``var(v) = r``, the best linear estimate is the
    Kalman filter (Ljung 1999, ch. 11)::

        P     <- P + q I
        K      = P phi / (r + phi' P phi)
        ybar  <- ybar + K (y - phi' ybar)
        P     <- P - K phi' P

    Parameters
    ----------
    M : int
        Number of rules.
    r : float
        Variance of a sample's error (normalised units^2), > 0.
    q : float
        Variance of the random walk per sample (normalised units^2), >= 0.
    p0 : float
        Prior variance of every consequent (normalised units^2), > 0.
    """

    def __init__(self, M: int, r: float, q: float, p0: float) -> None:
        self.M, self.r, self.q, self.p0 = int(M), float(r), float(q), float(p0)
        self.reset()

    def reset(self) -> None:
        """Back to the prior covariance ``p0 I``."""
        self.P = np.eye(self.M) * self.p0

    def update(self, system: GaussianFuzzySystem, x, y: float) -> float:
        """One measurement ``y`` at input ``x``: update ``system``'s consequents.

        Returns
        -------
        float
            The prediction error ``f(x) - y`` before the update (``nan``, and nothing
            changed, when it is not finite).
        """
        phi = system.firing(x)
        err = float(y) - float(phi @ system.ybar)
        if not math.isfinite(err):
            return math.nan
        P = self.P
        P[np.diag_indices_from(P)] += self.q
        Pphi = P @ phi
        gain = Pphi / (self.r + float(phi @ Pphi))
        system.shift_consequents(gain * err)
        P -= np.outer(gain, Pphi)
        # Round-off would slowly break the symmetry that the update assumes.
        P += P.T
        P *= 0.5
        return -err


class FuzzyPredictor:
    """Adaptive fuzzy model of the velocities and multi-step state predictor (Figs. 1-2).

    System 1 maps ``[v(k-1), omega(k-1), u_r(k-1) + u_l(k-1)]`` to ``v(k)``, system 2 maps
    ``[omega(k-1), v(k-1), u_r(k-1) - u_l(k-1)]`` to ``omega(k)``; one step is the
    controller period ``T``. The pose follows from the velocities by
    :func:`wmr_components.kinematics.pose_step`.

    Parameters
    ----------
    model : RobotParameters
        The controller's approximate model (eq. (17)); sampled by ``init="data"`` and used
        for the normalisation scales.
    T : float
        Controller period (s).
    adapt : bool
        Adapt online in :meth:`observe` (False: the non-adaptive fuzzy NMPC).
    alpha : float
        Learning rate of eqs. (23)-(25), ``0 <= alpha < 2``.
    init : {"data", "rules"}
        ``"data"``: consequents by least squares on one-step samples of ``model`` (and
        widths by a small grid search); ``"rules"``: consequents at the centres of the
        output sets named in Tables 1 and 2.
    seed : int
        Seed of the sampling of ``model``.
    **options
        ``u_max`` (12 V), ``v_scale``/``w_scale`` (m/s, rad/s; default
        :func:`reachable_scales` of ``model``), ``n_samples`` (2000), ``tune_widths``
        (True), ``premise_rate`` (1.0: centres and widths learn with the same ``alpha``
        as the consequents, as in the paper; 0 adapts the consequents only),
        ``max_premise_step`` (0.02), ``sigma_min_ratio`` (0.5),
        ``sigma_max_ratio`` (2.0), ``xbar_limit`` (1.5), ``ybar_limit`` (3.0),
        ``h_max`` (0.002 s, sampling integrator step); the adaptation law
        ``adaptation`` (``"gradient"``, the paper's, or ``"kalman"``; see the module
        docstring) and the Kalman law's ``noise`` (``[sigma_v (m/s), sigma_omega
        (rad/s)]``, >= 0, default ``[0.01, 0.01]``), ``drift`` (normalised std of the
        consequents' random walk per sample, >= 0; default 5e-5) and ``prior``
        (normalised std of the consequents, > 0; default 0.1). ``alpha`` and the
        premise options belong to the gradient law. ``kernels``: ``"auto"`` (default;
        the C kernels of :mod:`wmr_components.fuzzy.native` when they can be built here,
        else numpy), ``"native"`` (the C kernels, or a ValueError saying why not) or
        ``"numpy"`` (the reference paths).

    Attributes
    ----------
    systems : tuple of GaussianFuzzySystem
        ``(system 1, system 2)`` in normalised units.
    v_scale, w_scale, u_scale : float
        Normalisation scales (m/s, rad/s, V).
    last_error : ndarray, shape (2,)
        ``[v, omega]`` one-step prediction error (m/s, rad/s) found by the last
        :meth:`observe` (prediction minus measurement), nan before the second call.
    events : list of str
        Warnings (skipped samples).
    """

    _OPTIONS = {
        "u_max": 12.0, "v_scale": None, "w_scale": None, "n_samples": 2000,
        "tune_widths": True, "premise_rate": 1.0, "max_premise_step": 0.02,
        "sigma_min_ratio": 0.5, "sigma_max_ratio": 2.0, "xbar_limit": 1.5,
        "ybar_limit": 3.0, "h_max": 0.002, "adaptation": "gradient", "noise": None,
        "drift": 5e-5, "prior": 0.1, "kernels": "auto",
    }

    #: Every keyword option the constructor accepts besides ``model``, ``T``, ``adapt``.
    OPTION_NAMES = ("alpha", "init", "seed", *_OPTIONS)

    def __init__(self, model: RobotParameters, T: float = 0.1, adapt: bool = True,
                 alpha: float = 0.92, init: str = "data", seed: int = 0, **options):
        unknown = sorted(set(options) - set(self._OPTIONS))
        if unknown:
            raise ValueError(f"unknown FuzzyPredictor option(s) {unknown}; "
                             f"expected some of {sorted(self._OPTIONS)}")
        T = checks.finite("T", T, positive=True)
        if not (checks.is_real(alpha) and 0 <= alpha < 2):
            # The one check of the learning rate (the NMPC passes it through).
            raise ValueError(f"alpha: the learning rate must be a number in [0, 2) (the "
                             f"update contracts for any alpha < 2), got {alpha!r}")
        if init not in ("data", "rules"):
            raise ValueError(f"init must be 'data' or 'rules', got {init!r}")
        opt = {**self._OPTIONS, **options}
        if opt["adaptation"] not in ADAPTATION_LAWS:
            raise ValueError(f"adaptation must be one of {list(ADAPTATION_LAWS)}, got "
                             f"{opt['adaptation']!r}")
        noise = checks.vector("noise", (0.01, 0.01) if opt["noise"] is None else opt["noise"],
                              2, nonneg=True)
        drift = checks.finite("drift", opt["drift"], nonneg=True)
        prior = checks.finite("prior", opt["prior"], positive=True)
        opt.update(noise=noise, drift=drift, prior=prior)
        self.adaptation = opt["adaptation"]
        self.model = model
        self.T = float(T)
        self.adapt = bool(adapt)
        self.alpha = float(alpha)
        self.init = init
        self.options = opt
        self.events: list = []
        u_max = float(opt["u_max"])
        vs, ws = reachable_scales(model, u_max)
        self.v_scale = float(opt["v_scale"] or vs)
        self.w_scale = float(opt["w_scale"] or ws)
        self.u_scale = 2.0 * u_max
        self.systems = self._build(init, np.random.default_rng(seed))
        for s in self.systems:
            s.xbar_bounds = (-opt["xbar_limit"], opt["xbar_limit"])
            s.sigma_bounds = (opt["sigma_min_ratio"] * s.sigma, opt["sigma_max_ratio"] * s.sigma)
            s.ybar_bounds = (-opt["ybar_limit"], opt["ybar_limit"])
            np.clip(s.ybar, *s.ybar_bounds, out=s.ybar)
        self._initial = tuple(s.copy() for s in self.systems)
        # The Kalman law: the error of a sample is the target's noise plus the
        # regressor's (its own velocity enters with a gain of about one), in normalised
        # units, with a floor that keeps the gain defined for a noise-free sensor.
        self._kalman = None
        if self.adaptation == "kalman":
            self._kalman = []
            for s, sd in zip(self.systems, (noise[0] / self.v_scale, noise[1] / self.w_scale),
                             strict=True):
                r = max(2.0 * sd * sd, _R_FLOOR)
                self._kalman.append(ConsequentKalman(s.M, r, drift * drift, prior * prior))
        self._prev = None
        self.last_error = np.full(2, np.nan)
        self._kernel = PairKernel()
        self._native = self._native_pair(opt["kernels"])

    @property
    def kernels(self) -> str:
        """``"native"`` when the C kernels serve this predictor, else ``"numpy"``."""
        return "numpy" if self._native is None else "native"

    def _native_pair(self, kernels: str) -> NativePair | None:
        if kernels not in ("auto", "native", "numpy"):
            raise ValueError(f"kernels must be 'auto', 'native' or 'numpy', got {kernels!r}")
        if kernels == "numpy":
            return None
        lib = fuzzy_native.load()
        pair = None
        if lib is not None:
            pair = NativePair(lib, self.v_scale, self.w_scale, self.u_scale)
            if not pair.bind(*self.systems):
                pair = None
        if pair is None and kernels == "native":
            why = fuzzy_native.unavailable_reason() or "these systems are not served by them"
            raise ValueError(f"kernels='native': the fuzzy C kernels are not available "
                             f"({why}); use 'auto' or 'numpy'")
        return pair

    def _served(self) -> NativePair | None:
        """The C kernels bound to the current systems, or None: numpy serves them."""
        nat = self._native
        return nat if nat is not None and nat.bind(*self.systems) else None

    # -------------------------------------------------------------- construction
    def _inputs(self, v, w, u_r, u_l):
        """Normalised inputs of both systems for arrays of samples, shapes (B, 3)."""
        vn, wn = np.asarray(v) / self.v_scale, np.asarray(w) / self.w_scale
        us = (np.asarray(u_r) + np.asarray(u_l)) / self.u_scale
        ud = (np.asarray(u_r) - np.asarray(u_l)) / self.u_scale
        return np.column_stack([vn, wn, us]), np.column_stack([wn, vn, ud])

    def _build(self, init: str, rng: np.random.Generator):
        if init == "rules":
            xbar, sigma = fuzzy_rules.paper_layout()
            centres = fuzzy_rules.OUTPUT_CENTRES
            return tuple(
                GaussianFuzzySystem(centres[fuzzy_rules.consequent_indices(tab)], xbar, sigma)
                for tab in (fuzzy_rules.TABLE_1, fuzzy_rules.TABLE_2)
            )
        opt = self.options
        vw, u, nxt = _sample_model(self.model, self.T, self.v_scale, self.w_scale,
                                   opt["u_max"], int(opt["n_samples"]), rng,
                                   h_max=float(opt["h_max"]))
        X1, X2 = self._inputs(vw[:, 0], vw[:, 1], u[:, 0], u[:, 1])
        targets = (nxt[:, 0] / self.v_scale, nxt[:, 1] / self.w_scale)
        grid = (0.7, 1.0, 1.4) if opt["tune_widths"] else (1.0,)
        systems = []
        for X, y in zip((X1, X2), targets, strict=True):
            best = None
            for f0 in grid:
                for f1 in grid:
                    for f2 in grid:
                        xbar, sigma = fuzzy_rules.paper_layout((f0, f1, f2))
                        s = GaussianFuzzySystem(np.zeros(len(xbar)), xbar, sigma)
                        Phi = s.basis(X)
                        # A tiny ridge keeps rules that the data hardly fires near zero
                        # instead of at huge values that would surface after adaptation.
                        G = Phi.T @ Phi
                        G[np.diag_indices_from(G)] += 1e-6 * len(X)
                        coef = np.linalg.solve(G, Phi.T @ y)
                        res = float(np.mean((Phi @ coef - y) ** 2))
                        if best is None or res < best[0]:
                            best = (res, coef, xbar, sigma)
            systems.append(GaussianFuzzySystem(best[1], best[2], best[3]))
        return tuple(systems)

    def reset(self) -> None:
        """Back to the state after construction for a new run.

        Forgets the adaptation (the systems become copies of the initial ones), the
        stored previous sample, the last error, the events and the fast path's tables.
        """
        self.systems = tuple(s.copy() for s in self._initial)
        self._prev = None
        self.last_error = np.full(2, np.nan)
        self.events.clear()
        self._kernel.clear()
        for kf in self._kalman or ():
            kf.reset()

    def set_alpha(self, alpha: float) -> None:
        """Change the learning rate of the gradient law (during a run).

        Raises
        ------
        ValueError
            When ``alpha`` is not in ``[0, 2)``.
        """
        if not (checks.is_real(alpha) and 0 <= alpha < 2):
            raise ValueError(f"alpha: the learning rate must be a number in [0, 2) (the "
                             f"update contracts for any alpha < 2), got {alpha!r}")
        self.alpha = float(alpha)

    # -------------------------------------------------------------- one step
    def one_step(self, v: float, w: float, u_r: float, u_l: float) -> tuple[float, float]:
        """Velocities one period ahead from the fuzzy systems.

        Parameters
        ----------
        v, w : float
            ``v(k-1)`` (m/s), ``omega(k-1)`` (rad/s).
        u_r, u_l : float
            Voltages over the period (V).

        Returns
        -------
        (float, float)
            ``v(k)`` (m/s), ``omega(k)`` (rad/s).
        """
        v1, w1, _ = self._velocities(v, w, u_r, u_l, False)
        return v1, w1

    def steady_voltages(self, v: float, w: float) -> tuple[float, float] | None:
        """Voltages that the adapted model says hold ``v`` (m/s), ``omega`` (rad/s) steady.

        Each fuzzy system has its own voltage input (the sum for ``v``, the difference
        for ``omega``), so the fixed point ``f(v, omega, u) = v`` splits into two scalar
        equations, solved by safeguarded Newton steps within the voltage range. The NMPC
        uses it for the reference input of its cost: a reference input from any other
        model would pull the optimum off the reference by the R-weighted mismatch.

        Parameters
        ----------
        v : float
            Linear velocity to hold (m/s).
        w : float
            Angular velocity to hold (rad/s).

        Returns
        -------
        (float, float) or None
            ``(u_r, u_l)`` (V), or None when a system has no fixed point in range.
        """
        vn, wn = v / self.v_scale, w / self.w_scale
        s1, s2 = self.systems
        nat = self._served()
        if nat is not None:
            us, ud = nat.steady_inputs(vn, wn)
        else:
            us = _fixed_point_input(s1, (vn, wn), vn)
            ud = _fixed_point_input(s2, (wn, vn), wn)
        if us is None or ud is None:
            return None
        u_sum, u_diff = us * self.u_scale, ud * self.u_scale
        return 0.5 * (u_sum + u_diff), 0.5 * (u_sum - u_diff)

    def one_step_batch(self, v, w, u_r, u_l) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`one_step` for a batch, through the batch path of the systems.

        Parameters
        ----------
        v, w : array_like, shape (B,)
            ``v(k-1)`` (m/s), ``omega(k-1)`` (rad/s).
        u_r, u_l : array_like, shape (B,)
            Voltages over the period (V).

        Returns
        -------
        v1, w1 : ndarray, shape (B,)
            ``v(k)`` (m/s), ``omega(k)`` (rad/s).
        """
        X1, X2 = self._inputs(v, w, u_r, u_l)
        return (self.v_scale * self.systems[0].evaluate_batch(X1),
                self.w_scale * self.systems[1].evaluate_batch(X2))

    def _velocities(self, v: float, w: float, u_r: float, u_l: float,
                    derivatives: bool):
        """Next velocities (m/s, rad/s) as floats, and their derivatives.

        The one-step model of :func:`wmr_components.fuzzy.kernels.predict_horizon`: with
        ``derivatives`` the third item is ``(a00, a01, a10, a11, bv, bw)``, the entries
        of ``A = d(v1, w1)/d(v, w)`` and of ``B = [[bv, bv], [bw, -bw]] =
        d(v1, w1)/d(u_r, u_l)`` (else None). The fused :class:`PairKernel` serves it
        unless the inputs are so far from every rule that its firing strengths
        underflow; then each system's log-shifted path does.
        """
        vs, ws, us_ = self.v_scale, self.w_scale, self.u_scale
        vn, wn = v / vs, w / ws
        usum, udif = (u_r + u_l) / us_, (u_r - u_l) / us_
        s1, s2 = self.systems
        pair = self._kernel.evaluate(s1, s2, vn, wn, usum, udif, derivatives)
        if pair is None:
            if not derivatives:
                return vs * s1.evaluate((vn, wn, usum)), ws * s2.evaluate((wn, vn, udif)), None
            f1, g1 = s1.gradient((vn, wn, usum))
            f2, g2 = s2.gradient((wn, vn, udif))
        else:
            f1, f2, g1, g2 = pair
        if not derivatives:
            return vs * f1, ws * f2, None
        return vs * f1, ws * f2, (g1[0], g1[1] * vs / ws, g2[1] * ws / vs, g2[0],
                                  g1[2] * vs / us_, g2[2] * ws / us_)

    # -------------------------------------------------------------- interface
    def observe(self, state, u_prev) -> None:
        """Take the measurement at sample ``k`` and adapt from the prediction of ``k-1``.

        Parameters
        ----------
        state : array_like, shape (5,)
            Measured ``[x, y, theta, v, omega]`` at sample ``k`` (extra entries ignored).
        u_prev : array_like, shape (2,)
            Voltages ``[u_r, u_l]`` (V) applied over ``[k-1, k)``.
        """
        v, w = float(state[3]), float(state[4])
        u_r, u_l = float(u_prev[0]), float(u_prev[1])
        finite = math.isfinite
        if not (finite(v) and finite(w) and finite(u_r) and finite(u_l)):
            self.events.append("fuzzy: non-finite measurement or voltage, sample skipped")
            self._prev = None
            return
        if self._prev is not None:
            pv, pw = self._prev
            vn, wn = pv / self.v_scale, pw / self.w_scale
            x1 = (vn, wn, (u_r + u_l) / self.u_scale)
            x2 = (wn, vn, (u_r - u_l) / self.u_scale)
            s1, s2 = self.systems
            if self.adapt and self._kalman is not None:
                e1 = self._kalman[0].update(s1, x1, v / self.v_scale)
                e2 = self._kalman[1].update(s2, x2, w / self.w_scale)
                if not (math.isfinite(e1) and math.isfinite(e2)):
                    self.events.append("fuzzy: non-finite prediction, adaptation skipped")
            elif self.adapt:
                opt = self.options
                rate, step = opt["premise_rate"], opt["max_premise_step"]
                nat = self._served()
                if nat is not None:
                    e1, e2 = nat.adapt_pair(x1, v / self.v_scale, x2, w / self.w_scale,
                                            self.alpha, rate, step)
                else:
                    e1 = s1.adapt(x1, v / self.v_scale, self.alpha, premise_rate=rate,
                                  max_premise_step=step)
                    e2 = s2.adapt(x2, w / self.w_scale, self.alpha, premise_rate=rate,
                                  max_premise_step=step)
                if not (math.isfinite(e1) and math.isfinite(e2)):
                    self.events.append("fuzzy: non-finite prediction, adaptation skipped")
            else:
                e1 = s1.evaluate(x1) - v / self.v_scale
                e2 = s2.evaluate(x2) - w / self.w_scale
            self.last_error = np.array([e1 * self.v_scale, e2 * self.w_scale])
        self._prev = (v, w)

    def rollout(self, state, u_seq) -> np.ndarray:
        """:meth:`predict` without the Jacobian.

        Parameters
        ----------
        state : array_like, shape (5,)
            ``[x (m), y (m), theta (rad), v (m/s), omega (rad/s)]`` at sample ``k``.
        u_seq : array_like, shape (N, 2)
            Voltages ``[u_r, u_l]`` (V) for samples ``k .. k+N-1``.

        Returns
        -------
        ndarray, shape (N, 5)
            Predicted states at ``k+1 .. k+N``.
        """
        return self.predict(state, u_seq, jacobian=False)[0]

    def predict(self, state, u_seq, jacobian: bool = True):
        """Predict the state over a horizon and its sensitivity to the voltages.

        Parameters
        ----------
        state : array_like, shape (5,)
            ``[x (m), y (m), theta (rad), v (m/s), omega (rad/s)]`` at sample ``k``.
        u_seq : array_like, shape (N, 2)
            Voltages ``[u_r, u_l]`` (V) for samples ``k .. k+N-1``.
        jacobian : bool
            Compute the Jacobian (else ``None`` is returned in its place).

        Returns
        -------
        traj : ndarray, shape (N, 5)
            Predicted states at ``k+1 .. k+N``.
        jac : ndarray, shape (N, 5, N, 2) or None
            ``jac[j, :, i, :] = d traj[j] / d u_seq[i]`` (zero for ``i > j``), in the
            states' units per V.

        Notes
        -----
        The fused kernel :func:`wmr_components.fuzzy.kernels.predict_horizon` over
        :meth:`_velocities`; ``tests/test_fuzzy_consistency.py`` pins it to
        :func:`wmr_components.kinematics.pose_step` and :meth:`one_step`; with
        ``kernels == "native"`` the same in C (:meth:`NativePair.predict`,
        ``tests/test_fuzzy_native.py``).
        """
        nat = self._served()
        if nat is not None:
            return nat.predict(state, u_seq, self.T, jacobian)
        return predict_horizon(self._velocities, state, u_seq, self.T, jacobian)
