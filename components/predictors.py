"""Multi-step predictors for the NMPC: the exact-model oracle, the offset-free model and
a factory.

Every predictor offers the interface the NMPC uses (duck typed)::

    observe(state, u_prev) -> None
        state (5,) measured at sample k; u_prev (2,) the voltages applied over [k-1, k).
        Adaptive predictors learn here.
    predict(state, u_seq) -> (traj, jac)
        state (5,) at k; u_seq (N, 2) voltages for samples k..k+N-1; traj (N, 5) the
        predicted states at k+1..k+N and jac (N, 5, N, 2) = d traj[j] / d u_seq[i].

and optionally ``rollout(state, u_seq) -> traj`` (the trajectory without the Jacobian),
which the NMPC's line search uses when present.

:class:`OraclePredictor` integrates the plant's equations (eqs. (10)-(11), those the
plant FMU integrates; see ``docs/equations.md``) with the plant's true parameters, so it
is the ideal predictor a learned model is measured against.

:class:`DisturbanceObserverPredictor` is the same integrator with the controller's
*nominal* model plus an integrating input disturbance estimated online from the
one-step velocity errors: the classic offset-free MPC construction (Muske & Badgwell,
"Disturbance modeling for offset-free linear model predictive control", J. Process
Control 12, 2002; Pannocchia & Rawlings, AIChE J. 49, 2003; for the nonlinear case
Morari & Maeder, "Nonlinear offset-free model predictive control", Automatica 48,
2012). It is the fair non-fuzzy baseline of the adaptive model: both learn from the same
one-step errors, one a 2-parameter disturbance, the other 90 consequents.

:func:`make_predictor` is the one place that maps a predictor kind (``"fuzzy"``,
``"fuzzy-fixed"``, ``"oracle"``, ``"offset-free"``) and its scenario parameters to an
object; an option it would not use is an error, never silently dropped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from wmr_components import checks
from wmr_components.fuzzy.predictor import FuzzyPredictor
from wmr_components.robot_model import RobotParameters, steady_state_voltages_float

__all__ = ["DisturbanceObserverPredictor", "OraclePredictor", "PREDICTOR_KINDS",
           "make_predictor"]

PREDICTOR_KINDS = ("fuzzy", "fuzzy-fixed", "oracle", "offset-free")


def _seconds(name: str, value) -> float:
    """A duration (s): a finite number > 0."""
    if not (checks.is_real(value) and value > 0):
        raise ValueError(f"OraclePredictor: {name} must be a number > 0 (s), got {value!r}")
    return float(value)


class OraclePredictor:
    """Exact-model predictor: RK4 integration of eq. (10) with forward sensitivities.

    Each sample interval of length ``T`` is integrated with fixed RK4 substeps no longer
    than ``h_max`` (the scheme of the FMU, with a coarser step). The Jacobian comes from
    forward sensitivities: the derivative of an RK4 map with substeps no longer than
    ``jac_h_max`` is propagated exactly (forward mode, no finite differences). The
    default ``jac_h_max = 0.05`` s (two substeps) costs a fifth of ``h_max = 0.01`` and is
    accurate to about 1e-5 relative, which only affects how fast Gauss-Newton converges,
    not where; pass ``jac_h_max = h_max`` for the exact derivative of the predicted map.
    The pose does not enter the dynamics, which leaves only four tangent directions per
    interval: initial ``v``, initial ``omega`` and the two voltages; the ``x``, ``y``
    columns are unit vectors and the ``theta`` column is the rotated position increment
    (exact for RK4, whose heading stages do not depend on the position).

    The arithmetic is scalar Python on purpose: with five states, per-call overhead of
    numpy ufuncs costs about ten times more than the floating point work.

    Parameters
    ----------
    model : RobotParameters
        The true parameters (the plant's). With ``L_a > 0`` the motor currents are not
        measured, so the model is used with the algebraic currents of ``L_a = 0``.
    T : float
        Sample time (s), > 0.
    h_max : float
        Largest RK4 substep (s), > 0.
    tau_d : array_like, shape (2,)
        Known constant disturbance ``[tau_d_v (N), tau_d_w (N m)]``; may be reassigned
        (attribute ``tau_d``) between calls.
    jac_h_max : float
        Largest RK4 substep of the sensitivity integration (s), > 0.
    """

    def __init__(self, model: RobotParameters | None = None, T: float = 0.1,
                 h_max: float = 0.01, tau_d=(0.0, 0.0), jac_h_max: float = 0.05) -> None:
        p = model if model is not None else RobotParameters()
        if not isinstance(p, RobotParameters):
            p = RobotParameters.from_dict(p)
        T, h_max, jac_h_max = (_seconds(n, x) for n, x in
                               (("T", T), ("h_max", h_max), ("jac_h_max", jac_h_max)))
        self.model = p
        self.T = T
        self.n_sub = max(1, math.ceil(self.T / h_max - 1e-9))
        self.h = self.T / self.n_sub
        self.n_jac = max(1, math.ceil(self.T / jac_h_max - 1e-9))
        self.h_jac = self.T / self.n_jac
        self.tau_d = tuple(float(x) for x in tau_d)
        m, inertia = p.mass, p.inertia
        self._a1 = (2.0 * p.K2 / p.r**2 + p.F_v_lin) / m
        self._a2 = p.m_c * p.d / m
        self._b1 = (2.0 * p.b**2 * p.K2 / p.r**2 + p.F_v_ang) / inertia
        self._b2 = p.m_c * p.d / inertia
        self._fcv = p.F_c_lin / m
        self._fcw = p.F_c_ang / inertia
        self._eps = p.eps_sgn
        self._gv = p.K1 / (p.r * m)
        self._gw = p.K1 * p.b / (p.r * inertia)
        self._m, self._I = m, inertia

    # -- interface -----------------------------------------------------------------
    def steady_voltages(self, v: float, w: float) -> tuple[float, float]:
        """Voltages (V) that hold ``v`` (m/s), ``omega`` (rad/s) on the exact model.

        With the known disturbance ``tau_d``; see :func:`steady_state_voltages_float`.
        """
        return steady_state_voltages_float(self.model, v, w, self.tau_d[0], self.tau_d[1])

    def observe(self, state, u_prev) -> None:
        """The oracle knows the model; nothing to learn."""

    def rollout(self, state, u_seq) -> np.ndarray:
        """Predicted states at ``k+1..k+N``, shape (N, 5), without the Jacobian."""
        return self._run(state, u_seq, jacobian=False)[0]

    def predict(self, state, u_seq) -> tuple[np.ndarray, np.ndarray]:
        """Predict ``N`` samples ahead.

        Parameters
        ----------
        state : array_like, shape (5,)
            ``[x (m), y (m), theta (rad), v (m/s), omega (rad/s)]`` at sample k.
        u_seq : array_like, shape (N, 2)
            Voltages (V) held over samples k..k+N-1.

        Returns
        -------
        traj : ndarray, shape (N, 5)
            States at samples k+1..k+N.
        jac : ndarray, shape (N, 5, N, 2)
            ``jac[j, :, i, :] = d traj[j] / d u_seq[i]`` (zero for ``i > j``).
        """
        return self._run(state, u_seq, jacobian=True)

    # -- implementation ------------------------------------------------------------
    def _run(self, state, u_seq, jacobian: bool):
        u_seq = np.asarray(u_seq, dtype=float)
        if u_seq.ndim != 2 or u_seq.shape[1] != 2:
            raise ValueError(f"u_seq must have shape (N, 2), got {u_seq.shape}")
        n = u_seq.shape[0]
        x, y, th, v, w = (float(c) for c in np.asarray(state, dtype=float)[:5])
        traj = np.empty((n, 5))
        jac = np.zeros((n, 5, n, 2)) if jacobian else None
        jflat = jac.reshape(n, 5, 2 * n) if jacobian else None
        tv_, tw_ = self.tau_d
        for k, (ur, ul) in enumerate(u_seq.tolist()):
            cu = self._gv * (ur + ul) - tv_ / self._m
            cw = self._gw * (ur - ul) - tw_ / self._I
            if jacobian:
                _, _, _, _, _, tan = self._interval_tangent(th, v, w, cu, cw)
                dx, dy, th1, v1, w1 = self._interval(th, v, w, cu, cw)
                # Phi: d(state_{k+1}) / d(state_k); B: d(state_{k+1}) / d(u_k).
                phi = np.eye(5)
                phi[0, 2], phi[1, 2] = -dy, dx
                phi[:, 3] = tan[0]
                phi[:, 4] = tan[1]
                gv, gw = self._gv, self._gw
                tc, td = tan[2], tan[3]
                jflat[k, :, 2 * k] = [gv * a + gw * b for a, b in zip(tc, td, strict=True)]
                jflat[k, :, 2 * k + 1] = [gv * a - gw * b for a, b in zip(tc, td, strict=True)]
                if k:
                    jflat[k, :, :2 * k] = phi @ jflat[k - 1, :, :2 * k]
            else:
                dx, dy, th1, v1, w1 = self._interval(th, v, w, cu, cw)
            x += dx
            y += dy
            th, v, w = th1, v1, w1
            row = traj[k]
            row[0], row[1], row[2], row[3], row[4] = x, y, th, v, w
        return traj, jac

    def _f(self, th, v, w, cu, cw):
        fv = cu - self._a1 * v - self._a2 * w * w
        fw = cw - self._b1 * w + self._b2 * w * v
        if self._fcv:
            fv -= self._fcv * math.tanh(v / self._eps)
        if self._fcw:
            fw -= self._fcw * math.tanh(w / self._eps)
        return v * math.cos(th), v * math.sin(th), w, fv, fw

    def _interval(self, th, v, w, cu, cw):
        if self._fcv or self._fcw:
            return self._interval_generic(th, v, w, cu, cw)
        # Frictionless fast path with the derivative inlined: function calls are the
        # largest cost of scalar Python here.
        h = self.h
        hh, h6 = 0.5 * h, h / 6.0
        a1, a2, b1, b2 = self._a1, self._a2, self._b1, self._b2
        cos, sin = math.cos, math.sin
        dx = dy = 0.0
        for _ in range(self.n_sub):
            k1t, k1v = w, cu - a1 * v - a2 * w * w
            k1w = cw - b1 * w + b2 * w * v
            c1, s1 = v * cos(th), v * sin(th)
            t2, v2, w2 = th + hh * k1t, v + hh * k1v, w + hh * k1w
            k2v, k2w = cu - a1 * v2 - a2 * w2 * w2, cw - b1 * w2 + b2 * w2 * v2
            c2, s2 = v2 * cos(t2), v2 * sin(t2)
            t3, v3, w3 = th + hh * w2, v + hh * k2v, w + hh * k2w
            k3v, k3w = cu - a1 * v3 - a2 * w3 * w3, cw - b1 * w3 + b2 * w3 * v3
            c3, s3 = v3 * cos(t3), v3 * sin(t3)
            t4, v4, w4 = th + h * w3, v + h * k3v, w + h * k3w
            k4v, k4w = cu - a1 * v4 - a2 * w4 * w4, cw - b1 * w4 + b2 * w4 * v4
            c4, s4 = v4 * cos(t4), v4 * sin(t4)
            dx += h6 * (c1 + 2.0 * (c2 + c3) + c4)
            dy += h6 * (s1 + 2.0 * (s2 + s3) + s4)
            th += h6 * (k1t + 2.0 * (w2 + w3) + w4)
            v += h6 * (k1v + 2.0 * (k2v + k3v) + k4v)
            w += h6 * (k1w + 2.0 * (k2w + k3w) + k4w)
        return dx, dy, th, v, w

    def _interval_generic(self, th, v, w, cu, cw):
        h = self.h
        hh, h6 = 0.5 * h, h / 6.0
        f = self._f
        dx = dy = 0.0
        for _ in range(self.n_sub):
            a = f(th, v, w, cu, cw)
            b = f(th + hh * a[2], v + hh * a[3], w + hh * a[4], cu, cw)
            c = f(th + hh * b[2], v + hh * b[3], w + hh * b[4], cu, cw)
            d = f(th + h * c[2], v + h * c[3], w + h * c[4], cu, cw)
            dx += h6 * (a[0] + 2.0 * (b[0] + c[0]) + d[0])
            dy += h6 * (a[1] + 2.0 * (b[1] + c[1]) + d[1])
            th += h6 * (a[2] + 2.0 * (b[2] + c[2]) + d[2])
            v += h6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3])
            w += h6 * (a[4] + 2.0 * (b[4] + c[4]) + d[4])
        return dx, dy, th, v, w

    def _coeffs(self, th, v, w, cu, cw):
        """Derivative at one stage and the Jacobian entries the tangents need."""
        c, s = math.cos(th), math.sin(th)
        a1, b1 = self._a1, self._b1
        fv = cu - a1 * v - self._a2 * w * w
        fw = cw - b1 * w + self._b2 * w * v
        if self._fcv:
            tnh = math.tanh(v / self._eps)
            fv -= self._fcv * tnh
            a1 = a1 + self._fcv / self._eps * (1.0 - tnh * tnh)
        if self._fcw:
            tnh = math.tanh(w / self._eps)
            fw -= self._fcw * tnh
            b1 = b1 + self._fcw / self._eps * (1.0 - tnh * tnh)
        vc, vs = v * c, v * s
        # d(fx, fy)/d(theta, v) and d(fv, fw)/d(v, w) at this stage.
        jac = (c, s, vs, vc, -a1, -2.0 * self._a2 * w, self._b2 * w, self._b2 * v - b1)
        return (vc, vs, w, fv, fw), jac

    def _interval_tangent(self, th, v, w, cu, cw):
        """One interval with coarse RK4 substeps, returning the pose increment, the end
        velocities and four tangents ``[tx, ty, tth, tv, tw]`` (directions: initial v,
        initial omega, cu, cw)."""
        h = self.h_jac
        hh, h6 = 0.5 * h, h / 6.0
        co = self._coeffs
        dx = dy = 0.0
        tans = [[0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0],
                [0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        forcing = ((0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0))
        for _ in range(self.n_jac):
            a, ja = co(th, v, w, cu, cw)
            b, jb = co(th + hh * a[2], v + hh * a[3], w + hh * a[4], cu, cw)
            c, jc = co(th + hh * b[2], v + hh * b[3], w + hh * b[4], cu, cw)
            d, jd = co(th + h * c[2], v + h * c[3], w + h * c[4], cu, cw)
            dx += h6 * (a[0] + 2.0 * (b[0] + c[0]) + d[0])
            dy += h6 * (a[1] + 2.0 * (b[1] + c[1]) + d[1])
            th += h6 * (a[2] + 2.0 * (b[2] + c[2]) + d[2])
            v += h6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3])
            w += h6 * (a[4] + 2.0 * (b[4] + c[4]) + d[4])
            # The tangent equations are linear in the tangent; x and y tangents never feed
            # back, so only (tth, tv, tw) pass between stages.
            for t, (fu, fw_) in zip(tans, forcing, strict=True):
                tth0, tv0, tw0 = t[2], t[3], t[4]
                sx = sy = sth = sv = sw = 0.0
                tth, tv, tw = tth0, tv0, tw0
                for wt, step, (c_, s_, vs, vc, jvv, jvw, jwv, jww) in (
                        (1.0, hh, ja), (2.0, hh, jb), (2.0, h, jc), (1.0, 0.0, jd)):
                    kx = tv * c_ - vs * tth
                    ky = tv * s_ + vc * tth
                    kv = fu + jvv * tv + jvw * tw
                    kw = fw_ + jwv * tv + jww * tw
                    sx += wt * kx
                    sy += wt * ky
                    sth += wt * tw
                    sv += wt * kv
                    sw += wt * kw
                    tth, tv, tw = tth0 + step * tw, tv0 + step * kv, tw0 + step * kw
                t[0] += h6 * sx
                t[1] += h6 * sy
                t[2] = tth0 + h6 * sth
                t[3] = tv0 + h6 * sv
                t[4] = tw0 + h6 * sw
        return dx, dy, th, v, w, tans


class DisturbanceObserverPredictor:
    """The nominal model with an estimated constant disturbance (offset-free MPC).

    The model is eq. (10) with the controller's parameters and an unknown constant
    disturbance ``tau = [tau_v (N), tau_w (N m)]`` (the ``tau_d`` inputs of eq. (10)),
    which stands for everything the nominal model gets wrong at the current operating
    point: parameter errors, friction, external loads. After each sample the one-step
    prediction from the previous measurement, ``(v, omega)(k | k-1)``, is compared with
    the measurement and the estimate is corrected by a fraction ``gain`` of the step
    that would remove the error (Newton's step through the 2 x 2 sensitivity
    ``S = d (v, omega)(k | k-1) / d tau``, computed with the prediction)::

        tau(k) = tau(k-1) - gain * S^-1 [(v, omega)(k | k-1) - (v, omega)(k)]

    a deadbeat observer of the integrating disturbance for ``gain = 1`` and a filter of
    time constant about ``1 / gain`` samples below. Given the sensor's ``noise`` instead,
    the correction is the Kalman filter's for the random-walk disturbance (the
    covariance ``P`` starts at the prior ``prior`` and the walk is ``drift`` per sample,
    both stated in the one-step prediction's units so that it is tuned as the fuzzy
    model's Kalman law is; the default ``drift`` is this observer's best for the noisy
    case)::

        P <- P + S^-1 diag(drift^2) S^-T,   K = P S' (S P S' + 2 diag(noise^2))^-1
        tau <- tau - K [(v, omega)(k | k-1) - (v, omega)(k)],   P <- (I - K S) P

    which is deadbeat while ``P`` is large and averages the noise once it is small. At a
    steady operating point the estimate makes the one-step prediction exact, so the NMPC
    built on it tracks without offset. Predictions and their Jacobians are those of
    :class:`OraclePredictor` with the estimate as its known disturbance;
    ``steady_voltages`` includes it, so the NMPC's reference input is the model's and the
    estimate's.

    Parameters
    ----------
    model : RobotParameters
        The controller's nominal model.
    T : float
        Sample time (s).
    gain : float
        Observer gain in ``(0, 1]`` (1: deadbeat), without ``noise``. Default 0.5: the
        deadbeat observer is the best on the paper's circle, but with the 0.2 s delay of
        ``delay_case1`` its estimate chases the transient model error and the NMPC ends
        up driving backwards; 0.5 works in every scenario of the report.
    noise : list of 2 float, optional
        The sensor's noise ``[sigma_v (m/s), sigma_omega (rad/s)]``, >= 0: use the Kalman
        correction (``gain`` is then not used).
    drift : list of 2 float
        Random walk of the one-step prediction per sample ``[m/s, rad/s]`` (Kalman
        correction; default ``[1e-3, 1e-3]``: of the values tried for the noisy case,
        1e-4 to 3e-3, the best for this observer).
    prior : list of 2 float
        Prior std of the one-step prediction ``[m/s, rad/s]`` (Kalman correction;
        default ``[1, 1]``: the first samples are deadbeat).
    tau_max : list of 2 float, optional
        Bound on ``|tau|`` ``[N, N m]``, > 0 (default: the largest force and torque the
        nominal motors give at 12 V, ``2 K1 12 / r`` and ``b`` times that).
    h_max, jac_h_max : float
        Integrator steps of the predictions (s), see :class:`OraclePredictor`.

    Attributes
    ----------
    tau : tuple of 2 float
        The current estimate ``[tau_v (N), tau_w (N m)]``.
    last_error : ndarray, shape (2,)
        The last one-step error ``[v, omega]`` (prediction minus measurement), nan
        before the second sample.
    events : list of str
        Notes (skipped samples).
    """

    OPTION_NAMES = ("gain", "noise", "drift", "prior", "tau_max", "h_max", "jac_h_max")

    def __init__(self, model: RobotParameters, T: float = 0.1, gain: float = 0.5,
                 noise=None, drift=(1e-3, 1e-3), prior=(1.0, 1.0), tau_max=None,
                 h_max: float = 0.01, jac_h_max: float = 0.05) -> None:
        if not (checks.is_real(gain) and 0 < gain <= 1):
            raise ValueError(f"observer: gain must be a number in (0, 1], got {gain!r}")
        self.gain = float(gain)
        self.noise = (None if noise is None else
                      checks.vector("observer: noise", noise, 2, nonneg=True))
        self.drift = checks.vector("observer: drift", drift, 2, nonneg=True)
        self.prior = checks.vector("observer: prior", prior, 2, nonneg=True)
        if np.any(self.prior <= 0):
            raise ValueError(f"observer: prior must be two numbers > 0, got "
                             f"{self.prior.tolist()}")
        self.model = model
        self.oracle = OraclePredictor(model, T=T, h_max=h_max, jac_h_max=jac_h_max)
        self.T = self.oracle.T
        if tau_max is None:
            f = 2.0 * model.K1 * 12.0 / model.r
            tau_max = (f, model.b * f)
        self.tau_max = tuple(checks.vector("observer: tau_max", tau_max, 2).tolist())
        if min(self.tau_max) <= 0:
            raise ValueError(f"observer: tau_max must be two numbers > 0, got "
                             f"{list(self.tau_max)}")
        self.events: list = []
        self.reset()

    @property
    def tau(self) -> tuple[float, float]:
        """The disturbance estimate ``(tau_v (N), tau_w (N m))``."""
        return self.oracle.tau_d

    def reset(self) -> None:
        """Forget the estimate and the previous sample."""
        self.oracle.tau_d = (0.0, 0.0)
        self._prev = None
        self.last_error = np.full(2, np.nan)
        self.events.clear()
        # Covariance of the estimate (N^2 ...), set from the prior at the first sample,
        # where the sensitivity that converts it is known.
        self._P = None

    def observe(self, state, u_prev) -> None:
        """Correct the estimate from the one-step error of the previous sample.

        Parameters
        ----------
        state : array_like, shape (5,)
            Measured state at sample ``k``.
        u_prev : array_like, shape (2,)
            Voltages (V) applied over ``[k-1, k)``.
        """
        state = np.asarray(state, dtype=float)[:5]
        u = np.asarray(u_prev, dtype=float)[:2]
        if not (np.all(np.isfinite(state)) and np.all(np.isfinite(u))):
            self.events.append("observer: non-finite measurement or voltage, sample skipped")
            self._prev = None
            return
        if self._prev is not None:
            traj, jac = self.oracle.predict(self._prev, u[None, :])
            err = traj[0, 3:5] - state[3:5]
            # d(v1, w1)/d(u_r, u_l) = [gv a + gw b, gv a - gw b] with a, b the
            # sensitivities to the two forcing terms; tau enters them as -tau/m, -tau/I.
            o = self.oracle
            J = jac[0, 3:5, 0, :]
            d_cu = (J[:, 0] + J[:, 1]) / (2.0 * o._gv)
            d_cw = (J[:, 0] - J[:, 1]) / (2.0 * o._gw)
            S = np.column_stack([-d_cu / o._m, -d_cw / o._I])
            try:
                if self.noise is None:
                    step = self.gain * np.linalg.solve(S, err)
                else:
                    step = self._kalman_step(S, err)
            except np.linalg.LinAlgError:
                step = None
            if step is None or not np.all(np.isfinite(step)):
                self.events.append("observer: singular sensitivity, estimate kept")
            else:
                tau = np.array(o.tau_d) - step
                lim = np.array(self.tau_max)
                o.tau_d = tuple(np.clip(tau, -lim, lim).tolist())
            self.last_error = err
        self._prev = state.copy()

    def _kalman_step(self, S: np.ndarray, err: np.ndarray) -> np.ndarray:
        """The Kalman correction of the estimate (to be subtracted) for the one-step
        error ``err`` (prediction minus measurement) with sensitivity ``S``."""
        Sinv = np.linalg.inv(S)
        if self._P is None:
            self._P = Sinv @ np.diag(self.prior ** 2) @ Sinv.T
        P = self._P + Sinv @ np.diag(self.drift ** 2) @ Sinv.T
        Rn = np.diag(np.maximum(2.0 * self.noise ** 2, 1e-30))
        K = P @ S.T @ np.linalg.inv(S @ P @ S.T + Rn)
        P = (np.eye(2) - K @ S) @ P
        self._P = 0.5 * (P + P.T)
        return K @ err

    def steady_voltages(self, v: float, w: float) -> tuple[float, float]:
        """Voltages (V) that hold ``v`` (m/s), ``omega`` (rad/s) on the nominal model
        with the estimated disturbance."""
        return self.oracle.steady_voltages(v, w)

    def rollout(self, state, u_seq) -> np.ndarray:
        """Predicted states at ``k+1..k+N``, shape (N, 5), without the Jacobian."""
        return self.oracle.rollout(state, u_seq)

    def predict(self, state, u_seq) -> tuple[np.ndarray, np.ndarray]:
        """States and Jacobian as :meth:`OraclePredictor.predict`, with the estimate."""
        return self.oracle.predict(state, u_seq)


# The scenario parameters each kind uses besides ``alpha``; one given to a kind that
# does not use it would be silently dropped, so it is refused instead.
_OWN_PARAMETERS = {"fuzzy": ("fuzzy",), "fuzzy-fixed": ("fuzzy",),
                   "oracle": ("oracle", "oracle_model"), "offset-free": ("observer",)}
_ORACLE_OPTIONS = ("h_max", "jac_h_max", "tau_d")


def make_predictor(kind, model: RobotParameters, T: float = 0.1, *, alpha: float | None = None,
                   fuzzy=None, oracle=None, oracle_model=None, observer=None):
    """Build a predictor from its scenario parameters: the one map from kind to object.

    Parameters
    ----------
    kind : str or predictor object
        ``"fuzzy"`` (the paper's adaptive fuzzy model), ``"fuzzy-fixed"`` (the same
        without adaptation), ``"oracle"`` (exact model) or ``"offset-free"`` (the
        nominal model with a disturbance observer). An object that already has
        ``observe`` and ``predict`` is returned as it is.
    model : RobotParameters
        The controller's approximate model: it initialises the fuzzy systems and is the
        oracle's model unless ``oracle_model`` is given.
    T : float
        Sample time (s).
    alpha : float, optional
        Learning rate of the fuzzy kinds, in ``[0, 2)`` (checked by
        :class:`~wmr_components.fuzzy.predictor.FuzzyPredictor`; default 0.92); a ``fuzzy``
        table's own ``alpha`` takes precedence. The oracle does not learn and ignores
        it, so one scenario can switch kinds without dropping its learning rate.
    fuzzy : mapping, optional
        Fuzzy kinds only: further ``FuzzyPredictor`` options (``init``, ``seed``,
        ``u_max``, ...). ``adapt`` is decided by the kind; it may be given only with the
        kind's own value.
    oracle : mapping, optional
        Oracle only: ``h_max``, ``jac_h_max`` (s) and ``tau_d`` (``[N, N m]``).
    oracle_model : mapping or RobotParameters, optional
        Oracle only: the true parameters (default: ``model``).
    observer : mapping, optional
        Offset-free only: :class:`DisturbanceObserverPredictor` options (``gain``,
        ``tau_max``, ``h_max``, ``jac_h_max``).

    Returns
    -------
    predictor
        An object with ``observe`` and ``predict`` (see the module docstring).

    Raises
    ------
    ValueError
        Naming the parameter: an unknown kind, a table that is not a table, an unknown
        option, an option for another kind (it would be dropped) or a conflicting
        ``adapt``.
    """
    # An empty table carries nothing that could be dropped, so it counts as not given.
    given = {name: value for name, value in
             (("fuzzy", fuzzy), ("oracle", oracle), ("oracle_model", oracle_model),
              ("observer", observer))
             if value is not None and not (isinstance(value, Mapping) and not value)}
    if hasattr(kind, "predict") and hasattr(kind, "observe"):
        if given:
            raise ValueError(f"{', '.join(given)}: options of the built-in predictors, but "
                             f"predictor is an object ({type(kind).__name__}), which is "
                             f"used as it is; remove them")
        return kind
    if not isinstance(kind, str):
        raise ValueError(f"predictor must be one of {list(PREDICTOR_KINDS)} or an object "
                         f"with observe() and predict(), got {kind!r}")
    if kind not in PREDICTOR_KINDS:
        raise ValueError(f"predictor must be one of {list(PREDICTOR_KINDS)}, got {kind!r}")
    foreign = [name for name in given if name not in _OWN_PARAMETERS[kind]]
    if foreign:
        them = "them" if len(foreign) > 1 else "it"
        raise ValueError(f"{', '.join(foreign)}: not used by predictor {kind!r}; remove "
                         f"{them} or choose a predictor that uses {them}")
    if kind == "oracle":
        options = checks.table("oracle", oracle, "a table of options") or {}
        unknown = sorted(set(options) - set(_ORACLE_OPTIONS))
        if unknown:
            raise ValueError(f"predictor 'oracle': unknown option(s) {unknown}; "
                             f"expected some of {list(_ORACLE_OPTIONS)}")
        true_model = (checks.robot_model("oracle_model", oracle_model)
                      if oracle_model is not None else model)
        return OraclePredictor(true_model, T=T, **options)
    if kind == "offset-free":
        options = checks.table("observer", observer, "a table of options") or {}
        unknown = sorted(set(options) - set(DisturbanceObserverPredictor.OPTION_NAMES))
        if unknown:
            raise ValueError(f"predictor 'offset-free': unknown option(s) {unknown}; "
                             f"expected some of {list(DisturbanceObserverPredictor.OPTION_NAMES)}")
        return DisturbanceObserverPredictor(model, T=T, **options)
    options = checks.table("fuzzy", fuzzy, "a table of options") or {}
    adapt = kind == "fuzzy"
    if "adapt" in options:
        if checks.boolean("fuzzy: 'adapt'", options.pop("adapt")) != adapt:
            raise ValueError(f"fuzzy: 'adapt' conflicts with predictor {kind!r}, which "
                             f"{'adapts' if adapt else 'does not adapt'}; the kind "
                             f"decides (\"fuzzy\" adapts, \"fuzzy-fixed\" does not): "
                             f"remove 'adapt'")
    allowed = FuzzyPredictor.OPTION_NAMES
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"predictor {kind!r}: unknown option(s) {unknown}; "
                         f"expected some of {sorted(allowed)}")
    if alpha is not None:
        options = {"alpha": alpha, **options}
    return FuzzyPredictor(model, T=T, adapt=adapt, **options)
