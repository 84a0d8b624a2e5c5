"""Fused fast paths of the fuzzy predictor, pinned to their readable originals by tests.

At 45 rules and five states, what a prediction costs is the number of numpy calls, not
the arithmetic. Two kernels cut the calls down:

:class:`PairKernel`
    Both fuzzy systems of :class:`wmr_components.fuzzy.predictor.FuzzyPredictor` and their
    input gradients at one sample with two matrix products (instead of a dozen numpy
    calls per system in :meth:`GaussianFuzzySystem.gradient`). It rests on
    :func:`quadratic_tables`: ``log z_l`` is a quadratic form in the input, so it is
    linear in the features ``phi(x) = [x^2, x, 1]``.

:func:`predict_horizon`
    The multi-step prediction: the exact-arc pose step of
    :func:`wmr_components.kinematics.pose_step` written out in float arithmetic, with the
    sensitivities propagated as one 5 x 5 transition per step.

``tests/test_fuzzy_consistency.py`` ties both to :class:`GaussianFuzzySystem` and
:func:`~wmr_components.kinematics.pose_step`; ``tests/test_fuzzy_kernels.py`` ties the
named layout below to :func:`quadratic_tables`.

Layout of the tables
--------------------
For one system with ``n`` inputs, ``A = 1 / sigma^2`` and ``C = xbar / sigma^2`` (both
``(M, n)``), ``z = exp(phi(x) @ K)`` are the firing strengths and ``s = z @ H`` holds
every sum the output and its gradient need:

================  ==========================  =========================================
entry of ``s``    value                       use
================  ==========================  =========================================
``SUM_ZY``        ``sum_l z_l ybar_l``        numerator of eq. (20)
``SUM_Z``         ``sum_l z_l``               denominator ``b`` of eq. (20)
``SUM_ZYA[i]``    ``sum_l z_l ybar_l A_li``   gradient, ``x_i`` terms
``SUM_ZA[i]``     ``sum_l z_l A_li``          gradient, ``x_i`` terms
``SUM_ZYC[i]``    ``sum_l z_l ybar_l C_li``   gradient, constant terms
``SUM_ZC[i]``     ``sum_l z_l C_li``          gradient, constant terms
================  ==========================  =========================================

so that ``f = s[SUM_ZY] / s[SUM_Z]`` and, since ``d log z_l / d x_i = C_li - A_li x_i``,
``df/dx_i = ((s[SUM_ZYC[i]] - x_i s[SUM_ZYA[i]]) - f (s[SUM_ZC[i]] - x_i s[SUM_ZA[i]]))
/ s[SUM_Z]``. :class:`PairKernel` sets the two systems' tables side by side (``K`` and
``H`` block-diagonal: system 1 in the first block, system 2 in the second).
"""

from __future__ import annotations

import math

import numpy as np
from wmr_components.fuzzy.system import GaussianFuzzySystem
from wmr_components.kinematics import sinc

__all__ = [
    "N_FEATURES",
    "N_INPUTS",
    "N_SUMS",
    "PairKernel",
    "SUM_Z",
    "SUM_ZA",
    "SUM_ZC",
    "SUM_ZY",
    "SUM_ZYA",
    "SUM_ZYC",
    "predict_horizon",
    "quadratic_tables",
]

#: Inputs of each of the predictor's systems: ``[own velocity, other velocity, voltage]``.
N_INPUTS = 3
#: Features of one system: ``phi(x) = [x_0^2, .., x_{n-1}^2, x_0, .., x_{n-1}, 1]``.
N_FEATURES = 2 * N_INPUTS + 1
#: Rows of ``K`` (entries of ``phi``): the squares, the inputs, the constant.
FEAT_SQUARES = slice(0, N_INPUTS)
FEAT_LINEAR = slice(N_INPUTS, 2 * N_INPUTS)
FEAT_ONE = 2 * N_INPUTS
#: Entries of ``s = z @ H`` for one system (see the module docstring).
SUM_ZY = 0
SUM_Z = 1
SUM_ZYA = slice(2, 2 + N_INPUTS)
SUM_ZA = slice(2 + N_INPUTS, 2 + 2 * N_INPUTS)
SUM_ZYC = slice(2 + 2 * N_INPUTS, 2 + 3 * N_INPUTS)
SUM_ZC = slice(2 + 3 * N_INPUTS, 2 + 4 * N_INPUTS)
N_SUMS = 2 + 4 * N_INPUTS

# Blocks of the pair's tables: system 1 (v) first, system 2 (omega) second.
_K1, _K2 = slice(0, N_FEATURES), slice(N_FEATURES, 2 * N_FEATURES)
_H1, _H2 = slice(0, N_SUMS), slice(N_SUMS, 2 * N_SUMS)
# Outputs of both systems in the pair's sums (precomputed: index arithmetic per call
# would cost more than the lookups).
_ZY1, _Z1 = SUM_ZY, SUM_Z
_ZY2, _Z2 = N_SUMS + SUM_ZY, N_SUMS + SUM_Z

# Below this the firing strengths have underflowed (every rule far away): the caller
# must take the log-shifted path of GaussianFuzzySystem instead.
_UNDERFLOW = 1e-200


def quadratic_tables(system: GaussianFuzzySystem, K: np.ndarray | None = None,
                     H: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Tables that evaluate a fuzzy system and its input gradient with two products.

    ``log z_l = -1/2 sum_i (x_i - xbar_li)^2 / sigma_li^2 = phi(x) @ K[:, l]`` and
    ``exp(phi(x) @ K) @ H`` holds the sums of the module docstring's table.

    Parameters
    ----------
    system : GaussianFuzzySystem
        ``M`` rules over ``n`` inputs.
    K, H : ndarray, optional
        Arrays (or views) of the shapes below to fill in place.

    Returns
    -------
    K : ndarray, shape (2 n + 1, M)
        Rows in the order of ``phi``: ``-A / 2`` (n rows), ``C`` (n rows) and
        ``-sum_i xbar_i C_i / 2``.
    H : ndarray, shape (M, 2 + 4 n)
        Columns ``ybar``, ``1``, ``ybar A``, ``A``, ``ybar C``, ``C``.
    """
    M, n = system.xbar.shape
    # Contiguous temporaries, then one copy into each output: ufuncs writing into
    # strided views of the callers' block tables are several times slower.
    inv = system.inv_sigma
    A = inv * inv
    C = system.xbar * A
    y = system.ybar[:, None]
    k = np.concatenate([-0.5 * A.T, C.T, np.dot(system.xbar * C, np.full(n, -0.5))[None]])
    h = np.concatenate([y, np.ones((M, 1)), y * A, A, y * C, C], axis=1)
    if K is None:
        K = k
    else:
        K[...] = k
    if H is None:
        H = h
    else:
        H[...] = h
    return K, H


class PairKernel:
    """The predictor's two fuzzy systems at one sample, with their input gradients.

    System 1 takes ``(v, omega, u_sum)``, system 2 ``(omega, v, u_diff)`` (normalised),
    each with :data:`N_INPUTS` inputs. The tables of :func:`quadratic_tables` are kept
    and rebuilt only when a system's ``generation`` (or the system object) changes.

    Attributes
    ----------
    key : tuple or None
        ``(system 1, its generation, system 2, its generation)`` the tables were built
        for; None: no tables yet (or :meth:`clear`-ed). It holds the system objects
        themselves, not their ids, so that a reset or a deep copy can never meet tables
        of other parameters.
    """

    def __init__(self) -> None:
        self.key = None
        self._K = self._H = None

    def clear(self) -> None:
        """Forget the tables' key, so the next call rebuilds them."""
        self.key = None

    def tables(self, s1: GaussianFuzzySystem,
               s2: GaussianFuzzySystem) -> tuple[np.ndarray, np.ndarray]:
        """Block tables of both systems, rebuilt when one has changed.

        Parameters
        ----------
        s1, s2 : GaussianFuzzySystem
            Systems 1 and 2, each with :data:`N_INPUTS` inputs.

        Returns
        -------
        K : ndarray, shape (2 N_FEATURES, M1 + M2)
        H : ndarray, shape (M1 + M2, 2 N_SUMS)
        """
        key = self.key
        if (key is None or key[0] is not s1 or key[2] is not s2
                or key[1] != s1.generation or key[3] != s2.generation):
            M1, M2 = s1.M, s2.M
            if self._K is None or self._K.shape != (2 * N_FEATURES, M1 + M2):
                # Off-diagonal blocks stay zero: each system sees only its own features.
                self._K = np.zeros((2 * N_FEATURES, M1 + M2))
                self._H = np.zeros((M1 + M2, 2 * N_SUMS))
            K, H = self._K, self._H
            quadratic_tables(s1, K[_K1, :M1], H[:M1, _H1])
            quadratic_tables(s2, K[_K2, M1:], H[M1:, _H2])
            self.key = (s1, s1.generation, s2, s2.generation)
        return self._K, self._H

    def evaluate(self, s1: GaussianFuzzySystem, s2: GaussianFuzzySystem, vn: float,
                 wn: float, us: float, ud: float, gradients: bool = True):
        """Both systems at normalised inputs, with their input gradients.

        Parameters
        ----------
        s1, s2 : GaussianFuzzySystem
            Systems 1 and 2.
        vn, wn : float
            Normalised ``v`` and ``omega`` (dimensionless).
        us, ud : float
            Normalised voltage sum and difference (dimensionless).
        gradients : bool
            Also return the input gradients.

        Returns
        -------
        (f1, f2, g1, g2) or None
            Outputs (normalised) and gradient tuples (3 floats each) w.r.t. each
            system's own input order (None without ``gradients``); None instead of the
            whole tuple when an input is so far from every rule that the firing strengths
            underflow (the caller then takes the log-shifted path of
            :meth:`GaussianFuzzySystem.gradient`).
        """
        K, H = self.tables(s1, s2)
        vv, ww = vn * vn, wn * wn
        # In the order of K's rows: phi of system 1 at (vn, wn, us), then of system 2
        # at (wn, vn, ud); the squares are shared between the two.
        feats = np.array([vv, ww, us * us, vn, wn, us, 1.0,
                          ww, vv, ud * ud, wn, vn, ud, 1.0])
        sums = np.dot(np.exp(np.dot(feats, K)), H).tolist()
        z1, z2 = sums[_Z1], sums[_Z2]
        if not (z1 > _UNDERFLOW and z2 > _UNDERFLOW):
            return None
        f1, f2 = sums[_ZY1] / z1, sums[_ZY2] / z2
        if not gradients:
            return f1, f2, None, None
        # One unpacking names every sum (layout: module docstring; suffixes: the input
        # each belongs to); it is also faster than indexing the list 24 times.
        (_, _, zyA1_v, zyA1_w, zyA1_u, zA1_v, zA1_w, zA1_u,
         zyC1_v, zyC1_w, zyC1_u, zC1_v, zC1_w, zC1_u,
         _, _, zyA2_w, zyA2_v, zyA2_d, zA2_w, zA2_v, zA2_d,
         zyC2_w, zyC2_v, zyC2_d, zC2_w, zC2_v, zC2_d) = sums
        g1 = (((zyC1_v - vn * zyA1_v) - f1 * (zC1_v - vn * zA1_v)) / z1,
              ((zyC1_w - wn * zyA1_w) - f1 * (zC1_w - wn * zA1_w)) / z1,
              ((zyC1_u - us * zyA1_u) - f1 * (zC1_u - us * zA1_u)) / z1)
        g2 = (((zyC2_w - wn * zyA2_w) - f2 * (zC2_w - wn * zA2_w)) / z2,
              ((zyC2_v - vn * zyA2_v) - f2 * (zC2_v - vn * zA2_v)) / z2,
              ((zyC2_d - ud * zyA2_d) - f2 * (zC2_d - ud * zA2_d)) / z2)
        return f1, f2, g1, g2


def predict_horizon(velocities, state, u_seq, T: float, jacobian: bool = True):
    """States over a horizon from a one-step velocity model, with the Jacobian.

    Parameters
    ----------
    velocities : callable
        ``velocities(v, w, u_r, u_l, derivatives) -> (v1, w1, d)``: the velocities one
        sample ahead (m/s, rad/s) from ``v`` (m/s), ``w`` (rad/s) and the voltages (V);
        with ``derivatives`` ``d = (a00, a01, a10, a11, bv, bw)``, the entries of
        ``A = d(v1, w1)/d(v, w)`` and of ``B = [[bv, bv], [bw, -bw]] = d(v1, w1)/d(u_r,
        u_l)`` (else None).
    state : array_like, shape (5,)
        ``[x (m), y (m), theta (rad), v (m/s), omega (rad/s)]`` at sample ``k``.
    u_seq : array_like, shape (N, 2)
        Voltages ``[u_r, u_l]`` (V) for samples ``k .. k+N-1``.
    T : float
        Sample time (s).
    jacobian : bool
        Compute the Jacobian (else None is returned in its place).

    Returns
    -------
    traj : ndarray, shape (N, 5)
        Predicted states at ``k+1 .. k+N``.
    jac : ndarray, shape (N, 5, N, 2) or None
        ``jac[j, :, i, :] = d traj[j] / d u_seq[i]`` (zero for ``i > j``).

    Notes
    -----
    The pose step is :func:`wmr_components.kinematics.pose_step` in float arithmetic, and
    the sensitivities are propagated as ``J_j = Phi_j J_{j-1}`` plus the direct effect
    ``Gamma_j`` of ``u_seq[j]`` (``Phi = [[P, half (I + A)], [0, A]]``,
    ``Gamma = [[half B], [B]]``, ``half`` the derivative of the pose w.r.t. either end's
    velocities): for five states numpy's per-call cost, not the arithmetic, is what a
    step costs.
    """
    u_rows = np.asarray(u_seq, dtype=float).reshape(-1, 2).tolist()
    N = len(u_rows)
    x, y, th = float(state[0]), float(state[1]), float(state[2])
    v, w = float(state[3]), float(state[4])
    cos, sin = math.cos, math.sin
    rows = []
    jac = J = phi = None
    if jacobian:
        jac = np.zeros((N, 5, N, 2))
        J = jac.reshape(N, 5, 2 * N)
        phi = np.zeros((5, 5))
        phi[0, 0] = phi[1, 1] = phi[2, 2] = 1.0
    for j, (u_r, u_l) in enumerate(u_rows):
        v1, w1, d = velocities(v, w, u_r, u_l, jacobian)
        vm, wm = 0.5 * (v + v1), 0.5 * (w + w1)
        a = 0.5 * T * wm
        S, dS = sinc(a)
        c, s = cos(th + a), sin(th + a)
        Tv = T * vm
        if jacobian:
            a00, a01, a10, a11, bv, bw = d
            # Each mean velocity is half of each end's, so one ``half`` serves both ends.
            hxv, hyv = 0.5 * T * c * S, 0.5 * T * s * S
            hxw = 0.25 * T * Tv * (c * dS - s * S)
            hyw = 0.25 * T * Tv * (s * dS + c * S)
            hth = 0.5 * T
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
