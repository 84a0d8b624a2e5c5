"""Gaussian fuzzy system of eqs. (19)-(21) with the gradients of its online update.

:class:`GaussianFuzzySystem` is the readable reference of the fuzzy model: singleton
fuzzifier, product inference, centre-average defuzzifier, Gaussian membership
functions; ``df/dx`` and the gradients of ``e = (f - y)^2 / 2`` w.r.t. ``ybar``,
``xbar``, ``sigma`` (eqs. (23)-(25)) and the online gradient-descent update. The fused
evaluation of the predictor's two systems (:mod:`wmr_components.fuzzy.kernels`) is pinned
to it by ``tests/test_fuzzy_consistency.py``.

Stability of the online update
------------------------------
The plain gradient step changes the output at the same input by
``-alpha * (f - y) * G`` to first order, where ``G = |d f / d params|^2`` (premise terms
weighted by ``premise_rate``). For the consequents alone ``G = sum(phi^2) <= 1``, so the
paper's law contracts for any ``alpha < 2``; the premise terms can make ``G`` large
(narrow widths, inputs far from a centre). The step is therefore divided by
``max(1, G)`` - the paper's law wherever it is well-conditioned, a normalised-LMS step
otherwise - so the a-posteriori error is ``(1 - alpha G / max(1, G)) (f - y)`` with
``|.| < 1`` for ``0 < alpha < 2``. In addition the parameters can be kept within bounds
(``ybar_bounds``, ``xbar_bounds``, ``sigma_bounds``: a width never collapses), a single
step of a centre or width is limited to ``max_premise_step``, and a sample whose data or
result is not finite changes nothing.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["GaussianFuzzySystem"]


class GaussianFuzzySystem:
    """Gaussian fuzzy system of eq. (19) with ``M`` rules over ``n`` inputs.

    ``f(x) = sum_l ybar_l z_l / sum_l z_l`` with
    ``z_l = prod_i exp(-(x_i - xbar_li)^2 / (2 sigma_li^2))``. Inputs and output are in
    the caller's units (dimensionless, normalised ones for
    :class:`wmr_components.fuzzy.predictor.FuzzyPredictor`).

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
        changing one directly).
    ybar_bounds, xbar_bounds, sigma_bounds : tuple of (lo, hi) or None
        Limits enforced by :meth:`adapt` (arrays broadcastable to the parameter).
    generation : int
        Grows whenever the parameters change through this class, so that tables derived
        from them (:class:`wmr_components.fuzzy.kernels.PairKernel`) know when to rebuild.

    Raises
    ------
    ValueError
        When the shapes do not match or a width is not > 0.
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
    def inv_sigma(self) -> np.ndarray:
        """``1 / sigma``, shape (M, n), cached (up to date after :meth:`refresh`).

        Do not write to it: the fused kernels read it instead of dividing again.
        """
        return self._inv_sigma

    @property
    def M(self) -> int:
        """Number of rules."""
        return self.xbar.shape[0]

    @property
    def n(self) -> int:
        """Number of inputs."""
        return self.xbar.shape[1]

    def refresh(self) -> None:
        """Recompute the cached inverse widths and mark derived tables stale.

        Call it after changing any parameter in place (``ybar``, ``xbar`` or ``sigma``).
        """
        np.divide(1.0, self.sigma, out=self._inv_sigma)
        self.generation += 1

    def changed(self) -> None:
        """Mark derived tables stale after an in-place change that kept ``1 / sigma``
        current (the C kernels' adaptation writes it with the widths)."""
        self.generation += 1

    def copy(self) -> GaussianFuzzySystem:
        """An independent copy.

        Returns
        -------
        GaussianFuzzySystem
            New arrays of the parameters; the bounds are shared (never changed in
            place).
        """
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

    def firing(self, x) -> np.ndarray:
        """Normalised firing strengths ``phi_l(x) = z_l / b`` at one input, shape (M,).

        ``f(x) = phi(x) @ ybar``; a new array (the consequents' regressor of the
        Kalman update of :class:`wmr_components.fuzzy.predictor.ConsequentKalman`).
        """
        self._forward(x)
        return self._z * (1.0 / self._b)

    def shift_consequents(self, delta) -> None:
        """Add ``delta`` (shape (M,)) to the consequents, within ``ybar_bounds``."""
        ybar = self._Y[:, 0]
        ybar += delta
        if self.ybar_bounds is not None:
            lo, hi = self.ybar_bounds
            np.minimum(np.maximum(ybar, lo, out=ybar), hi, out=ybar)
        self.generation += 1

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
