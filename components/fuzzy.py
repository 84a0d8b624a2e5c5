"""Adaptive fuzzy model of the robot's velocity dynamics, actuators included (Section 3).

Two pieces:

:class:`GaussianFuzzySystem`
    The fuzzy system of eqs. (19)-(21): singleton fuzzifier, product inference,
    centre-average defuzzifier, Gaussian membership functions; with ``df/dx`` and the
    gradients of ``e = (f - y)^2 / 2`` w.r.t. ``ybar``, ``xbar``, ``sigma`` (eqs. (23)-(25))
    and the online gradient-descent update.

:class:`FuzzyPredictor`
    The two parallel systems of Fig. 2 (45 rules each, rule bases of Tables 1 and 2 in
    :mod:`components.fuzzy_rules`) as a one-sample (``T``) model of ``v`` and ``omega``,
    adapted online from measurements, and a multi-step predictor of the full state with
    the pose from the exact-arc kinematics of :mod:`components.kinematics` and the
    Jacobian of the predicted trajectory w.r.t. the voltage sequence (for the NMPC).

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

Fig. 3 (the membership functions) is missing from the text; the choice here, in
normalised units: own velocity N/Z/P at -1, 0, 1 (width 0.5); other velocity NB..PB at
-1, -0.5, 0, 0.5, 1 (width 0.25); voltage input N/Z/P at -1, 0, 1 (width 0.5); output
sets NB..PB at -1, -2/3, ..., 1 (only used by ``init="rules"``). With ``init="data"`` the
widths are scaled per input by the best of a small grid of factors (offline, by the
least-squares residual) and the consequents are fitted by linear least squares.

Stability of the online update
------------------------------
The plain gradient step changes the output at the same input by
``-alpha * (f - y) * G`` to first order, where ``G = |d f / d params|^2`` (premise terms
weighted by ``premise_rate``). For the consequents alone ``G = sum(phi^2) <= 1``, so the
paper's law contracts for any ``alpha < 2``; the premise terms can make ``G`` large
(narrow widths, inputs far from a centre). The step is therefore divided by
``max(1, G)`` - the paper's law wherever it is well-conditioned, a normalised-LMS step
otherwise - so the a-posteriori error is ``(1 - alpha G / max(1, G)) (f - y)`` with
``|.| < 1`` for ``0 < alpha < 2``. In addition the widths are kept within
``[sigma_min_ratio, sigma_max_ratio]`` times their initial values (a width never
collapses), centres within ``+/- xbar_limit`` and consequents within ``+/- ybar_limit``
(normalised), a single step of a centre or width is limited to ``max_premise_step``, and a
sample whose data or result is not finite is skipped (recorded in ``events``).
At a steady operating point repeated samples drive the one-step error to zero
geometrically, which is what lets the closed loop absorb parameter errors, friction and
constant disturbances.
"""

from __future__ import annotations

import math

import numpy as np

from . import checks, fuzzy_rules
from .kinematics import sinc
from .robot_model import RobotParameters, integrate

__all__ = [
    "GaussianFuzzySystem",
    "FuzzyPredictor",
    "reachable_scales",
    "paper_layout",
]


class GaussianFuzzySystem:
    """Gaussian fuzzy system of eq. (19) with ``M`` rules over ``n`` inputs.

    ``f(x) = sum_l ybar_l z_l / sum_l z_l`` with
    ``z_l = prod_i exp(-(x_i - xbar_li)^2 / (2 sigma_li^2))``.

    The firing strengths are computed in log space and shifted by their maximum before the
    exponential, so ``f`` and all gradients stay finite for any input (far from every
    centre the nearest rule dominates instead of ``0/0``).

    Parameters
    ----------
    ybar : array_like, shape (M,)
        Consequent centres.
    xbar : array_like, shape (M, n)
        Membership-function centres.
    sigma : array_like, shape (M, n)
        Membership-function widths, > 0.

    Attributes
    ----------
    ybar, xbar, sigma : ndarray
        The parameters (updated in place by :meth:`adapt`; call :meth:`refresh` after
        changing ``sigma`` directly).
    ybar_bounds, xbar_bounds, sigma_bounds : tuple of (lo, hi) or None
        Limits enforced by :meth:`adapt` (arrays broadcastable to the parameter).
    """

    def __init__(self, ybar, xbar, sigma):
        xbar = np.array(xbar, dtype=float)
        sigma = np.array(sigma, dtype=float)
        ybar = np.array(ybar, dtype=float).reshape(-1)
        if xbar.ndim != 2 or sigma.shape != xbar.shape:
            raise ValueError("xbar and sigma must both have shape (M, n)")
        if ybar.shape != (xbar.shape[0],):
            raise ValueError("ybar must have shape (M,)")
        if not np.all(sigma > 0):
            raise ValueError("every width sigma must be > 0")
        M, n = xbar.shape
        self.xbar = xbar
        self.sigma = sigma
        # ybar lives in column 0 of _Y, column 1 is ones: one matmul z @ _Y gives the
        # numerator a and the denominator b of eq. (20) together.
        self._Y = np.ones((M, 2))
        self._Y[:, 0] = ybar
        self.ybar_bounds = None
        self.xbar_bounds = None
        self.sigma_bounds = None
        # Work buffers of the single-sample path: no per-call allocation of (M, n) arrays.
        self._x = np.empty(n)
        self._D = np.empty((M, n))
        self._E = np.empty((M, n))
        self._E2 = np.empty((M, n))
        self._EI = np.empty((M, n))
        self._q = np.empty(M)
        self._z = np.empty(M)
        self._w = np.empty(M)
        self._ab = np.empty(2)
        self._neg_half = np.full(n, -0.5)
        self._b = 1.0
        self._inv_sigma = np.empty((M, n))
        # Bumped whenever the parameters change through this class, so that derived
        # tables (FuzzyPredictor's fast path) know when to rebuild.
        self.generation = 0
        self.refresh()

    @property
    def ybar(self) -> np.ndarray:
        """Consequent centres, shape (M,) (a view: in-place changes take effect)."""
        return self._Y[:, 0]

    @ybar.setter
    def ybar(self, value) -> None:
        self._Y[:, 0] = value
        self.generation += 1

    @property
    def M(self) -> int:
        """Number of rules."""
        return self.xbar.shape[0]

    @property
    def n(self) -> int:
        """Number of inputs."""
        return self.xbar.shape[1]

    def refresh(self) -> None:
        """Recompute the cached inverse widths after ``sigma`` changed.

        Call it after changing any parameter in place (``ybar``, ``xbar`` or ``sigma``):
        it also marks tables derived from the parameters as stale.
        """
        np.divide(1.0, self.sigma, out=self._inv_sigma)
        self.generation += 1

    def quadratic_form(self, K: np.ndarray | None = None,
                       H: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Tables that evaluate the system and its input gradient with two products.

        ``log z_l = -1/2 sum_i (x_i - xbar_li)^2 / sigma_li^2`` is a quadratic in ``x``:
        ``log z = phi(x) @ K`` with ``phi(x) = [x^2, x, 1]`` (7 entries for n = 3). And
        ``z @ H`` holds every sum the output and its gradient need:
        ``[sum z ybar, sum z, sum z ybar A, sum z A, sum z ybar C, sum z C]`` with
        ``A = 1/sigma^2``, ``C = xbar/sigma^2`` (n columns each), since
        ``d log z_l / d x_i = C_li - A_li x_i``.

        Parameters
        ----------
        K, H : ndarray, optional
            Arrays (or views) of the shapes below to fill in place.

        Returns
        -------
        K : ndarray, shape (2 n + 1, M)
        H : ndarray, shape (M, 2 + 4 n)
        """
        M, n = self.xbar.shape
        # Contiguous temporaries, then one copy into each output: ufuncs writing into
        # strided views of the callers' block tables are several times slower.
        A = self._inv_sigma * self._inv_sigma
        C = self.xbar * A
        y = self._Y[:, :1]
        k = np.concatenate([-0.5 * A.T, C.T, np.dot(self.xbar * C, self._neg_half)[None]])
        h = np.concatenate([self._Y, y * A, A, y * C, C], axis=1)
        if K is None:
            K = k
        else:
            K[...] = k
        if H is None:
            H = h
        else:
            H[...] = h
        return K, H

    def copy(self) -> GaussianFuzzySystem:
        """An independent copy (parameters and bounds)."""
        other = GaussianFuzzySystem(self.ybar, self.xbar, self.sigma)
        other.ybar_bounds = self.ybar_bounds
        other.xbar_bounds = self.xbar_bounds
        other.sigma_bounds = self.sigma_bounds
        return other

    # ------------------------------------------------------------------ single sample
    def _forward(self, x) -> float:
        """Fill the buffers for input ``x``; return ``f(x)``.

        After the call ``_z`` holds the firing strengths scaled by a common factor and
        ``_b`` their sum with the same factor, so ``_z / _b`` is ``z_l / b`` of eq. (20).
        """
        D, E, z = self._D, self._E, self._z
        self._x[:] = x
        np.subtract(self._x, self.xbar, out=D)
        np.multiply(D, self._inv_sigma, out=E)
        np.multiply(E, E, out=self._E2)
        np.matmul(self._E2, self._neg_half, out=self._q)        # log z_l
        np.exp(self._q, out=z)
        ab = np.matmul(z, self._Y, out=self._ab)
        a, b = float(ab[0]), float(ab[1])
        if not b > 1e-200:
            # Far from every rule the exponentials underflow: shift the logs by their
            # maximum (z_l / b does not change) so the nearest rule dominates.
            q = self._q
            np.subtract(q, q.max(), out=q)
            np.exp(q, out=z)
            ab = np.matmul(z, self._Y, out=self._ab)
            a, b = float(ab[0]), float(ab[1])
        self._b = b
        return a / b

    def _premise_terms(self, f: float) -> None:
        """``w = phi (ybar - f)`` and ``EI = (x - xbar) / sigma^2`` into the buffers."""
        w = self._w
        np.subtract(self._Y[:, 0], f, out=w)
        w *= self._z
        w *= 1.0 / self._b
        np.multiply(self._E, self._inv_sigma, out=self._EI)

    def evaluate(self, x) -> float:
        """Output ``f(x)`` of eq. (19).

        Parameters
        ----------
        x : array_like, shape (n,)

        Returns
        -------
        float
        """
        return self._forward(x)

    def gradient(self, x) -> tuple[float, np.ndarray]:
        """Output and input gradient.

        Parameters
        ----------
        x : array_like, shape (n,)

        Returns
        -------
        f : float
        dfdx : ndarray, shape (n,)
            ``df/dx_i = -sum_l phi_l (ybar_l - f) (x_i - xbar_li) / sigma_li^2``.
        """
        f = self._forward(x)
        self._premise_terms(f)
        return f, -(self._w @ self._EI)

    def error_gradients(self, x, y: float):
        """Output, input gradient and the gradients of ``e = (f - y)^2 / 2`` (eqs. (23)-(25)).

        Eq. (23) of the paper prints ``(f - y) / b``; the derivative of (19) is
        ``(f - y) z_l / b``, used here (eqs. (24)-(25) carry the ``z_l``).

        Parameters
        ----------
        x : array_like, shape (n,)
        y : float
            Target output.

        Returns
        -------
        f : float
        dfdx : ndarray, shape (n,)
        g_ybar : ndarray, shape (M,)
        g_xbar : ndarray, shape (M, n)
        g_sigma : ndarray, shape (M, n)
        """
        f = self._forward(x)
        self._premise_terms(f)
        r = f - float(y)
        dfdx = -(self._w @ self._EI)
        g_ybar = (r / self._b) * self._z
        g_xbar = (r * self._w)[:, None] * self._EI
        g_sigma = g_xbar * self._E
        return f, dfdx, g_ybar, g_xbar, g_sigma

    def adapt(self, x, y: float, alpha: float, premise_rate: float = 1.0,
              max_premise_step: float = np.inf) -> float:
        """One gradient-descent step of eqs. (23)-(25) towards ``f(x) = y``.

        The step is ``alpha / max(1, G)`` times the gradient (premise part times
        ``premise_rate``), ``G`` the squared norm of ``df/dparams`` with the same weights,
        so the first-order change of ``f(x)`` never overshoots for ``alpha < 2``. Premise
        steps are clipped to ``max_premise_step`` per element and the parameters to their
        bounds. Nothing changes if a value is not finite.

        Parameters
        ----------
        x : array_like, shape (n,)
        y : float
            Measured output.
        alpha : float
            Learning rate (the paper's ``alpha``), ``0 <= alpha < 2``.
        premise_rate : float
            Learning rate of centres and widths relative to ``alpha`` (0 adapts only the
            consequents).
        max_premise_step : float
            Largest change of one centre or width per step.

        Returns
        -------
        float
            The prediction error ``f(x) - y`` before the update (``nan`` if skipped).
        """
        f = self._forward(x)
        r = f - float(y)
        if not math.isfinite(r):
            return math.nan
        phi = self._z * (1.0 / self._b)
        G = float(np.dot(phi, phi))
        if premise_rate > 0:
            self._premise_terms(f)
            dfx = self._w[:, None] * self._EI          # d f / d xbar
            dfs = dfx * self._E                        # d f / d sigma
            # vdot of the flattened (M, n) arrays: the sums of squares without einsum's
            # set-up cost, which dominates for 45 x 3 entries.
            G += premise_rate * (float(np.vdot(dfx, dfx)) + float(np.vdot(dfs, dfs)))
        if not math.isfinite(G):
            return math.nan
        step = alpha * r / max(1.0, G)
        ybar = self._Y[:, 0]
        ybar -= step * phi
        # np.clip's Python wrapper costs more than the clipping; the ufuncs do the same.
        if self.ybar_bounds is not None:
            lo, hi = self.ybar_bounds
            np.minimum(np.maximum(ybar, lo, out=ybar), hi, out=ybar)
        if premise_rate > 0:
            ps = step * premise_rate
            lim = max_premise_step
            dfx *= ps
            dfs *= ps
            if lim != np.inf:
                np.minimum(np.maximum(dfx, -lim, out=dfx), lim, out=dfx)
                np.minimum(np.maximum(dfs, -lim, out=dfs), lim, out=dfs)
            xbar, sigma = self.xbar, self.sigma
            xbar -= dfx
            sigma -= dfs
            if self.xbar_bounds is not None:
                lo, hi = self.xbar_bounds
                np.minimum(np.maximum(xbar, lo, out=xbar), hi, out=xbar)
            if self.sigma_bounds is not None:
                lo, hi = self.sigma_bounds
                np.minimum(np.maximum(sigma, lo, out=sigma), hi, out=sigma)
            # A width must stay positive even without bounds.
            np.maximum(sigma, 1e-6, out=sigma)
            self.refresh()
        else:
            self.generation += 1
        return r

    # ------------------------------------------------------------------ batches
    def basis(self, X) -> np.ndarray:
        """Normalised firing strengths ``phi_l(x) = z_l / b`` of a batch.

        ``f(X) = basis(X) @ ybar``: the consequents enter linearly, which the least-squares
        initialisation uses.

        Parameters
        ----------
        X : array_like, shape (B, n)

        Returns
        -------
        ndarray, shape (B, M)
        """
        return self._batch(X)[1]

    def _batch(self, X) -> tuple[np.ndarray, np.ndarray]:
        """``E = (x - xbar) / sigma``, shape (B, M, n), and :meth:`basis`, shape (B, M)."""
        X = np.asarray(X, dtype=float)
        E = (X[:, None, :] - self.xbar[None]) * self._inv_sigma[None]
        logz = -0.5 * np.einsum("bmi,bmi->bm", E, E)
        logz -= logz.max(axis=1, keepdims=True)
        z = np.exp(logz)
        return E, z / z.sum(axis=1, keepdims=True)

    def evaluate_batch(self, X, derivatives: bool = False):
        """Outputs (and optionally input gradients) of a batch of inputs.

        Parameters
        ----------
        X : array_like, shape (B, n)
        derivatives : bool

        Returns
        -------
        f : ndarray, shape (B,)
        dfdx : ndarray, shape (B, n)
            Only with ``derivatives=True``.
        """
        E, phi = self._batch(X)
        f = phi @ self.ybar
        if not derivatives:
            return f
        w = phi * (self.ybar[None] - f[:, None])
        dfdx = -np.einsum("bm,bmi->bi", w, E * self._inv_sigma[None])
        return f, dfdx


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


_OWN_C = np.array([-1.0, 0.0, 1.0])
_OTHER_C = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
_VOLT_C = np.array([-1.0, 0.0, 1.0])
_WIDTHS = np.array([0.5, 0.25, 0.5])
_OUT_C = np.linspace(-1.0, 1.0, 7)


def paper_layout(width_factors=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Centres and widths of the 45 rules in normalised units (see module docstring).

    Parameters
    ----------
    width_factors : sequence of 3 floats
        Factors on the default widths of the own-velocity, other-velocity and voltage
        inputs.

    Returns
    -------
    xbar, sigma : ndarray, shape (45, 3)
    """
    idx = fuzzy_rules.rule_indices()
    xbar = np.column_stack([_OWN_C[idx[:, 0]], _OTHER_C[idx[:, 1]], _VOLT_C[idx[:, 2]]])
    sigma = np.broadcast_to(_WIDTHS * np.asarray(width_factors, float), xbar.shape).copy()
    return xbar, sigma


def _sample_model(model: RobotParameters, T: float, v_scale: float, w_scale: float,
                  u_max: float, n: int, rng: np.random.Generator):
    """One-step transitions of ``model`` over its operating range.

    States are drawn uniformly from the reachable diamond ``|v|/v_s + |w|/w_s <= 1.05``
    (where a robot driven by bounded voltages actually is), voltages uniformly from the
    box with a fifth of the samples on its edges (saturated controllers sit there).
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
    h = min(0.002, T)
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


class FuzzyPredictor:
    """Adaptive fuzzy model of the velocities and multi-step state predictor (Figs. 1-2).

    System 1 maps ``[v(k-1), omega(k-1), u_r(k-1) + u_l(k-1)]`` to ``v(k)``, system 2 maps
    ``[omega(k-1), v(k-1), u_r(k-1) - u_l(k-1)]`` to ``omega(k)``; one step is the
    controller period ``T``. The pose follows from the velocities by
    :func:`components.kinematics.pose_step`.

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
        ``h_max`` (0.002 s, sampling integrator step).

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
        "ybar_limit": 3.0, "h_max": 0.002,
    }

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
        self._prev = None
        self.last_error = np.full(2, np.nan)
        self._pair_key = None
        self._K = self._H = None

    # -------------------------------------------------------------- construction
    def _inputs(self, v, w, u_r, u_l):
        """Normalised inputs of both systems for arrays of samples, shapes (B, 3)."""
        vn, wn = np.asarray(v) / self.v_scale, np.asarray(w) / self.w_scale
        us = (np.asarray(u_r) + np.asarray(u_l)) / self.u_scale
        ud = (np.asarray(u_r) - np.asarray(u_l)) / self.u_scale
        return np.column_stack([vn, wn, us]), np.column_stack([wn, vn, ud])

    def _build(self, init: str, rng: np.random.Generator):
        if init == "rules":
            xbar, sigma = paper_layout()
            return tuple(
                GaussianFuzzySystem(_OUT_C[fuzzy_rules.consequent_indices(tab)], xbar, sigma)
                for tab in (fuzzy_rules.TABLE_1, fuzzy_rules.TABLE_2)
            )
        opt = self.options
        vw, u, nxt = _sample_model(self.model, self.T, self.v_scale, self.w_scale,
                                   opt["u_max"], int(opt["n_samples"]), rng)
        X1, X2 = self._inputs(vw[:, 0], vw[:, 1], u[:, 0], u[:, 1])
        targets = (nxt[:, 0] / self.v_scale, nxt[:, 1] / self.w_scale)
        grid = (0.7, 1.0, 1.4) if opt["tune_widths"] else (1.0,)
        systems = []
        for X, y in zip((X1, X2), targets, strict=True):
            best = None
            for f0 in grid:
                for f1 in grid:
                    for f2 in grid:
                        xbar, sigma = paper_layout((f0, f1, f2))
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
        self._pair_key = None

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

        Returns
        -------
        (float, float) or None
            ``(u_r, u_l)`` (V), or None when a system has no fixed point in range.
        """
        vn, wn = v / self.v_scale, w / self.w_scale
        s1, s2 = self.systems
        us = _fixed_point_input(s1, (vn, wn), vn)
        ud = _fixed_point_input(s2, (wn, vn), wn)
        if us is None or ud is None:
            return None
        u_sum, u_diff = us * self.u_scale, ud * self.u_scale
        return 0.5 * (u_sum + u_diff), 0.5 * (u_sum - u_diff)

    def one_step_batch(self, v, w, u_r, u_l) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`one_step` for arrays of samples (shape (B,) each); returns two (B,) arrays."""
        X1, X2 = self._inputs(v, w, u_r, u_l)
        return (self.v_scale * self.systems[0].evaluate_batch(X1),
                self.w_scale * self.systems[1].evaluate_batch(X2))

    def _pair_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Block tables of both systems for :meth:`_pair` (rebuilt when one has changed).

        The key holds the system objects themselves (not their ids), so a reset or a
        deep copy can never meet tables of other parameters.
        """
        s1, s2 = self.systems
        key = self._pair_key
        if (key is None or key[0] is not s1 or key[2] is not s2
                or key[1] != s1.generation or key[3] != s2.generation):
            M1, M2 = s1.M, s2.M
            if self._K is None or self._K.shape != (14, M1 + M2):
                # Off-diagonal blocks stay zero: each system sees only its own features.
                self._K = np.zeros((14, M1 + M2))
                self._H = np.zeros((M1 + M2, 28))
            K, H = self._K, self._H
            s1.quadratic_form(K[:7, :M1], H[:M1, :14])
            s2.quadratic_form(K[7:, M1:], H[M1:, 14:])
            self._pair_key = (s1, s1.generation, s2, s2.generation)
        return self._K, self._H

    def _pair(self, vn: float, wn: float, us: float, ud: float, gradients: bool = True):
        """Both systems at normalised inputs, with their input gradients.

        Two small matrix products (:meth:`GaussianFuzzySystem.quadratic_form`) instead of
        a dozen numpy calls per system: at 45 rules the calls, not the arithmetic, cost.

        Returns
        -------
        (f1, f2, g1, g2) or None
            Outputs and gradient tuples w.r.t. each system's own input order (None
            without ``gradients``); None instead of the tuple when an input is so far
            from every rule that the firing strengths underflow (the caller then takes
            the log-shifted path of :meth:`GaussianFuzzySystem.gradient`).
        """
        K, H = self._pair_tables()
        vv, ww = vn * vn, wn * wn
        feats = np.array([vv, ww, us * us, vn, wn, us, 1.0, ww, vv, ud * ud, wn, vn, ud, 1.0])
        t = np.dot(np.exp(np.dot(feats, K)), H).tolist()
        b1, b2 = t[1], t[15]
        if not (b1 > 1e-200 and b2 > 1e-200):
            return None
        f1, f2 = t[0] / b1, t[14] / b2
        if not gradients:
            return f1, f2, None, None
        # df/dx_i = (sum z ybar dq_i - f sum z dq_i) / b with dq_i = C_i - A_i x_i.
        g1 = (((t[8] - vn * t[2]) - f1 * (t[11] - vn * t[5])) / b1,
              ((t[9] - wn * t[3]) - f1 * (t[12] - wn * t[6])) / b1,
              ((t[10] - us * t[4]) - f1 * (t[13] - us * t[7])) / b1)
        g2 = (((t[22] - wn * t[16]) - f2 * (t[25] - wn * t[19])) / b2,
              ((t[23] - vn * t[17]) - f2 * (t[26] - vn * t[20])) / b2,
              ((t[24] - ud * t[18]) - f2 * (t[27] - ud * t[21])) / b2)
        return f1, f2, g1, g2

    def _velocities(self, v: float, w: float, u_r: float, u_l: float,
                    derivatives: bool):
        """Next velocities (m/s, rad/s) as floats; with ``derivatives`` also the entries
        ``(a00, a01, a10, a11, bv, bw)`` of ``A = d(v1, w1)/d(v, w)`` and of
        ``B = [[bv, bv], [bw, -bw]] = d(v1, w1)/d(u_r, u_l)``."""
        vs, ws, us_ = self.v_scale, self.w_scale, self.u_scale
        vn, wn = v / vs, w / ws
        usum, udif = (u_r + u_l) / us_, (u_r - u_l) / us_
        pair = self._pair(vn, wn, usum, udif, derivatives)
        if pair is None:
            s1, s2 = self.systems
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
        if not all(math.isfinite(a) for a in (v, w, u_r, u_l)):
            self.events.append("fuzzy: non-finite measurement or voltage, sample skipped")
            self._prev = None
            return
        if self._prev is not None:
            pv, pw = self._prev
            vn, wn = pv / self.v_scale, pw / self.w_scale
            x1 = (vn, wn, (u_r + u_l) / self.u_scale)
            x2 = (wn, vn, (u_r - u_l) / self.u_scale)
            s1, s2 = self.systems
            if self.adapt:
                opt = self.options
                kw = {"premise_rate": opt["premise_rate"],
                      "max_premise_step": opt["max_premise_step"]}
                e1 = s1.adapt(x1, v / self.v_scale, self.alpha, **kw)
                e2 = s2.adapt(x2, w / self.w_scale, self.alpha, **kw)
                if not (math.isfinite(e1) and math.isfinite(e2)):
                    self.events.append("fuzzy: non-finite prediction, adaptation skipped")
            else:
                e1 = s1.evaluate(x1) - v / self.v_scale
                e2 = s2.evaluate(x2) - w / self.w_scale
            self.last_error = np.array([e1 * self.v_scale, e2 * self.w_scale])
        self._prev = (v, w)

    def rollout(self, state, u_seq) -> np.ndarray:
        """Predicted states at ``k+1 .. k+N``, shape (N, 5), without the Jacobian."""
        return self.predict(state, u_seq, jacobian=False)[0]

    def predict(self, state, u_seq, jacobian: bool = True):
        """Predict the state over a horizon and its sensitivity to the voltages.

        Parameters
        ----------
        state : array_like, shape (5,)
            ``[x, y, theta, v, omega]`` at sample ``k``.
        u_seq : array_like, shape (N, 2)
            Voltages ``[u_r, u_l]`` (V) for samples ``k .. k+N-1``.
        jacobian : bool
            Compute the Jacobian (else ``None`` is returned in its place).

        Returns
        -------
        traj : ndarray, shape (N, 5)
            Predicted states at ``k+1 .. k+N``.
        jac : ndarray, shape (N, 5, N, 2)
            ``jac[j, :, i, :] = d traj[j] / d u_seq[i]`` (zero for ``i > j``).

        Notes
        -----
        The pose step of :func:`components.kinematics.pose_step` is written out in
        float arithmetic (``tests/test_fuzzy_consistency.py`` pins the two together),
        and the sensitivities are propagated as one 5 x 5 transition per step,
        ``J_j = Phi_j J_{j-1}`` plus the direct effect ``Gamma_j`` of ``u_seq[j]``: for
        five states numpy's per-call cost, not the arithmetic, is what a step costs.
        """
        u_rows = np.asarray(u_seq, dtype=float).reshape(-1, 2).tolist()
        N = len(u_rows)
        x, y, th = float(state[0]), float(state[1]), float(state[2])
        v, w = float(state[3]), float(state[4])
        T = self.T
        cos, sin = math.cos, math.sin
        rows = []
        jac = J = phi = None
        if jacobian:
            jac = np.zeros((N, 5, N, 2))
            J = jac.reshape(N, 5, 2 * N)
            phi = np.zeros((5, 5))
            phi[0, 0] = phi[1, 1] = phi[2, 2] = 1.0
        for j, (u_r, u_l) in enumerate(u_rows):
            v1, w1, d = self._velocities(v, w, u_r, u_l, jacobian)
            vm, wm = 0.5 * (v + v1), 0.5 * (w + w1)
            a = 0.5 * T * wm
            S, dS = sinc(a)
            c, s = cos(th + a), sin(th + a)
            Tv = T * vm
            if jacobian:
                a00, a01, a10, a11, bv, bw = d
                # half = d pose / d (v0, w0) = d pose / d (v1, w1) (each mean is half).
                hxv, hyv = 0.5 * T * c * S, 0.5 * T * s * S
                hxw = 0.25 * T * Tv * (c * dS - s * S)
                hyw = 0.25 * T * Tv * (s * dS + c * S)
                hth = 0.5 * T
                # Phi = [[Pp, half (I + A)], [0, A]]; Gamma = [[half B], [B]].
                phi[0, 2], phi[1, 2] = -Tv * s * S, Tv * c * S
                phi[0, 3] = hxv * (1.0 + a00) + hxw * a10
                phi[0, 4] = hxv * a01 + hxw * (1.0 + a11)
                phi[1, 3] = hyv * (1.0 + a00) + hyw * a10
                phi[1, 4] = hyv * a01 + hyw * (1.0 + a11)
                phi[2, 3] = hth * a10
                phi[2, 4] = hth * (1.0 + a11)
                phi[3, 3], phi[3, 4], phi[4, 3], phi[4, 4] = a00, a01, a10, a11
                Jj = J[j]
                if j:
                    np.matmul(phi, J[j - 1], out=Jj)
                gx, gy, gt = hxv * bv + hxw * bw, hyv * bv + hyw * bw, hth * bw
                Jj[0, 2 * j] += gx
                Jj[0, 2 * j + 1] += gx - 2.0 * hxw * bw
                Jj[1, 2 * j] += gy
                Jj[1, 2 * j + 1] += gy - 2.0 * hyw * bw
                Jj[2, 2 * j] += gt
                Jj[2, 2 * j + 1] -= gt
                Jj[3, 2 * j] += bv
                Jj[3, 2 * j + 1] += bv
                Jj[4, 2 * j] += bw
                Jj[4, 2 * j + 1] -= bw
            x += Tv * c * S
            y += Tv * s * S
            th += T * wm
            rows.append((x, y, th, v1, w1))
            v, w = v1, w1
        traj = np.array(rows, dtype=float).reshape(N, 5)
        return traj, jac
