"""The fuzzy predictor's per-sample work in C (``native.c``), with its numpy twin.

What one controller sample of the adaptive fuzzy NMPC costs in numpy is the number of
numpy calls on 45-rule arrays, not their arithmetic (the prediction, the reference
input's fixed points and the adaptation each take many small calls; docs/bench.md has
the figures). :class:`NativePair` does each of them in one call into
``native.c``: the multi-step prediction with its Jacobian, the fixed points of both
systems in their voltage inputs, and one step of the gradient law of both. The numpy paths
(:class:`~wmr_components.fuzzy.system.GaussianFuzzySystem`,
:func:`~wmr_components.fuzzy.kernels.predict_horizon`) stay the readable reference;
``tests/test_fuzzy_native.py`` pins the two together.

The library is compiled on first use with the project's C compiler
(:func:`wmr_cosim.hosting.toolchain.compile_library`, cached by the source's hash). Without a
compiler, or for systems this code does not serve (other than three inputs, more than
:func:`max_rules` rules, bounds of other shapes), the predictor stays on numpy:
:func:`load` says why.
"""

from __future__ import annotations

import ctypes
import math
import threading
from pathlib import Path

import numpy as np
from wmr_components.fuzzy.system import GaussianFuzzySystem

__all__ = ["NativePair", "load", "max_rules", "unavailable_reason"]

_SOURCE = Path(__file__).with_name("native.c")
_LOCK = threading.Lock()
_STATE: dict[str, object] = {}
_P = ctypes.c_void_p
_D = ctypes.c_double


class _System(ctypes.Structure):
    """``wmr_fz_system`` of native.c."""

    _fields_ = [("M", ctypes.c_int), ("Y", _P), ("xbar", _P), ("sigma", _P), ("inv", _P),
                ("sig_lo", _P), ("sig_hi", _P), ("ybar_lo", _D), ("ybar_hi", _D),
                ("xbar_lo", _D), ("xbar_hi", _D)]


def load() -> ctypes.CDLL | None:
    """The compiled ``native.c``, or None (then :func:`unavailable_reason` says why).

    Compiled once per source version and machine; thread-safe.
    """
    with _LOCK:
        if "lib" not in _STATE:
            try:
                _STATE["lib"] = _build()
                _STATE["reason"] = None
            except Exception as exc:      # no compiler, a failed build: numpy serves
                _STATE["lib"] = None
                _STATE["reason"] = f"{type(exc).__name__}: {exc}"
        return _STATE["lib"]


def unavailable_reason() -> str | None:
    """Why :func:`load` gave None (None when the library is loaded or not tried yet)."""
    return _STATE.get("reason")


def max_rules() -> int:
    """Largest number of rules per system the C code serves (0 without the library)."""
    lib = load()
    return int(lib.wmr_fz_max_rules()) if lib is not None else 0


def _build() -> ctypes.CDLL:
    from wmr_cosim.hosting.toolchain import compile_library

    lib = ctypes.CDLL(str(compile_library(_SOURCE)))
    lib.wmr_fz_system_size.restype = ctypes.c_size_t
    lib.wmr_fz_max_rules.restype = ctypes.c_int
    if lib.wmr_fz_system_size() != ctypes.sizeof(_System):
        raise RuntimeError("native.c's system layout differs from ctypes'")
    lib.wmr_fz_eval.argtypes = [_P, _P, _P]
    lib.wmr_fz_eval.restype = _D
    lib.wmr_fz_predict.argtypes = [_P, _P, _P, _P, _P, ctypes.c_int, _D, _P, _P]
    lib.wmr_fz_predict.restype = None
    lib.wmr_fz_fixed_points.argtypes = [_P, _P, _D, _D, _D, ctypes.c_int, _P]
    lib.wmr_fz_fixed_points.restype = ctypes.c_int
    lib.wmr_fz_adapt_pair.argtypes = [_P, _P, _P, _P, _D, _D, _D, _P]
    lib.wmr_fz_adapt_pair.restype = None
    return lib


def _address(a: np.ndarray, shape: tuple[int, ...]) -> int | None:
    """The data address of ``a`` if it is a C-contiguous float64 array of ``shape``."""
    if (not isinstance(a, np.ndarray) or a.dtype != np.float64 or a.shape != shape
            or not a.flags.c_contiguous):
        return None
    return a.ctypes.data


def _scalar_bounds(bounds) -> tuple[float, float] | None:
    """``(lo, hi)`` of scalar bounds (``+-inf`` for None), or None for other shapes."""
    if bounds is None:
        return -math.inf, math.inf
    lo, hi = bounds
    if np.ndim(lo) or np.ndim(hi):
        return None
    return float(lo), float(hi)


class _Bound:
    """One system seen from C: the struct, and what it was built from (kept alive, so
    that its pointers stay valid, and compared by identity before every use)."""

    __slots__ = ("system", "parts", "struct", "ref")

    def __init__(self, system: GaussianFuzzySystem, parts: tuple, struct: _System) -> None:
        self.system, self.parts, self.struct = system, parts, struct
        self.ref = ctypes.addressof(struct)

    def current(self, s: GaussianFuzzySystem) -> bool:
        """Whether ``s`` is the system bound, with the same arrays and bounds."""
        p = self.parts
        return (s is self.system and s._Y is p[0] and s.xbar is p[1] and s.sigma is p[2]
                and s.inv_sigma is p[3] and s.ybar_bounds is p[4]
                and s.xbar_bounds is p[5] and s.sigma_bounds is p[6])


def _bind(s: GaussianFuzzySystem, limit: int) -> _Bound | None:
    """The C view of ``s``, or None when this code does not serve it."""
    M = s.M
    if s.n != 3 or not 0 < M <= limit:
        return None
    parts = (s._Y, s.xbar, s.sigma, s.inv_sigma, s.ybar_bounds, s.xbar_bounds,
             s.sigma_bounds)
    Y, xbar, sigma, inv, yb, xb, sb = parts
    addrs = [_address(Y, (M, 2)), _address(xbar, (M, 3)), _address(sigma, (M, 3)),
             _address(inv, (M, 3))]
    ybar_b, xbar_b = _scalar_bounds(yb), _scalar_bounds(xb)
    if None in addrs or ybar_b is None or xbar_b is None:
        return None
    lo_addr = hi_addr = None
    if sb is not None:
        lo, hi = sb
        lo_addr, hi_addr = _address(lo, (M, 3)), _address(hi, (M, 3))
        if lo_addr is None or hi_addr is None:
            return None
    struct = _System(M, *addrs, lo_addr, hi_addr, *ybar_b, *xbar_b)
    return _Bound(s, parts, struct)


class NativePair:
    """The two fuzzy systems of a :class:`~wmr_components.fuzzy.predictor.FuzzyPredictor`
    in C.

    :meth:`bind` points it at the pair (and re-reads their arrays whenever one was
    replaced: a reset, a copy, new bounds); the other methods work on the pair bound
    last. The bound arrays are referenced, so their memory outlives any use here. One
    instance serves one predictor at a time (it keeps work buffers).

    Parameters
    ----------
    lib : ctypes.CDLL
        :func:`load`'s library.
    v_scale, w_scale, u_scale : float
        The predictor's normalisation scales (m/s, rad/s, V).
    """

    def __init__(self, lib: ctypes.CDLL, v_scale: float, w_scale: float,
                 u_scale: float) -> None:
        self._lib = lib
        self._limit = int(lib.wmr_fz_max_rules())
        self._scales = np.array([v_scale, w_scale, u_scale], dtype=float)
        self._scales_at = self._scales.ctypes.data
        self._bound: list[_Bound | None] = [None, None]
        self._refs: tuple[int, int] | None = None
        # Work buffers with their addresses: numpy's ``.ctypes.data`` costs more per
        # call than copying a result out of a buffer.
        self._x = np.empty(3)
        self._x_at = self._x.ctypes.data
        self._state = np.empty(5)
        self._state_at = self._state.ctypes.data
        # ctypes arrays for a few numbers in and out: their items are Python floats,
        # which numpy's are not (and they cost more to read).
        self._xy = (ctypes.c_double * 8)()
        self._xy_at = ctypes.addressof(self._xy)
        self._y_at = self._xy_at + 6 * ctypes.sizeof(ctypes.c_double)
        self._out = (ctypes.c_double * 2)()
        self._out_at = ctypes.addressof(self._out)
        self._horizons: dict[int, tuple] = {}

    def __deepcopy__(self, memo) -> NativePair:
        # The copy binds its own systems on first use (structs hold raw pointers).
        other = NativePair(self._lib, *self._scales.tolist())
        memo[id(self)] = other
        return other

    def __reduce__(self):
        return (_unpickle, tuple(self._scales.tolist()))

    def bind(self, s1: GaussianFuzzySystem, s2: GaussianFuzzySystem) -> bool:
        """Point the C code at systems 1 (``v``) and 2 (``omega``).

        Returns
        -------
        bool
            Whether both are served here (three inputs, at most :func:`max_rules`
            rules, contiguous float arrays, scalar bounds of centres and consequents);
            when not, nothing is bound and the caller uses numpy.
        """
        b1, b2 = self._bound
        if b1 is None or not b1.current(s1):
            b1 = self._bound[0] = _bind(s1, self._limit)
        if b2 is None or not b2.current(s2):
            b2 = self._bound[1] = _bind(s2, self._limit)
        self._refs = None if b1 is None or b2 is None else (b1.ref, b2.ref)
        return self._refs is not None

    def _pair(self) -> tuple[int, int]:
        if self._refs is None:
            raise RuntimeError("NativePair: no fuzzy systems bound (bind() first)")
        return self._refs

    def predict(self, state, u_seq, T: float, jacobian: bool = True):
        """:func:`wmr_components.fuzzy.kernels.predict_horizon` over the fuzzy one-step model
        of the bound systems.

        Parameters
        ----------
        state : array_like, shape (5,)
            ``[x (m), y (m), theta (rad), v (m/s), omega (rad/s)]`` at sample ``k``
            (extra entries ignored).
        u_seq : array_like, shape (N, 2)
            Voltages ``[u_r, u_l]`` (V) for samples ``k .. k+N-1``.
        T : float
            Sample time (s).
        jacobian : bool
            Also the Jacobian.

        Returns
        -------
        traj : ndarray, shape (N, 5)
        jac : ndarray, shape (N, 5, N, 2) or None
            As :func:`~wmr_components.fuzzy.kernels.predict_horizon` (new arrays).
        """
        r1, r2 = self._pair()
        u_seq = np.asarray(u_seq, dtype=float).reshape(-1, 2)
        N = u_seq.shape[0]
        bufs = self._horizons.get(N)
        if bufs is None:
            u, traj, jac = np.empty((N, 2)), np.empty((N, 5)), np.empty((N, 5, N, 2))
            bufs = self._horizons[N] = (u, u.ctypes.data, traj, traj.ctypes.data, jac,
                                        jac.ctypes.data)
        u, u_at, traj, traj_at, jac, jac_at = bufs
        self._state[:] = state[:5]
        u[...] = u_seq
        self._lib.wmr_fz_predict(r1, r2, self._scales_at, self._state_at, u_at, N,
                                 float(T), traj_at, jac_at if jacobian else None)
        return traj.copy(), (jac.copy() if jacobian else None)

    def steady_inputs(self, vn: float, wn: float, tol: float = 1e-12,
                      max_iter: int = 60) -> tuple[float | None, float | None]:
        """The voltage inputs at which the bound systems hold ``(vn, wn)`` steady.

        :func:`wmr_components.fuzzy.predictor._fixed_point_input` of system 1 at head
        ``(vn, wn)`` with target ``vn`` and of system 2 at head ``(wn, vn)`` with target
        ``wn``, in one call.

        Parameters
        ----------
        vn, wn : float
            Linear and angular velocity (normalised by ``v_scale``, ``w_scale``).
        tol, max_iter
            Residual tolerance and most Newton/bisection steps of each.

        Returns
        -------
        (float or None, float or None)
            The normalised voltage sum (system 1) and difference (system 2) in
            ``[-1, 1]``, None for a system without a fixed point in range.
        """
        r1, r2 = self._pair()
        out = self._out
        found = self._lib.wmr_fz_fixed_points(r1, r2, vn, wn, tol, max_iter, self._out_at)
        return (out[0] if found & 1 else None), (out[1] if found & 2 else None)

    def adapt_pair(self, x1, y1: float, x2, y2: float, alpha: float,
                   premise_rate: float = 1.0,
                   max_premise_step: float = math.inf) -> tuple[float, float]:
        """:meth:`GaussianFuzzySystem.adapt` of both bound systems in C (the same steps,
        bounds and returns); the systems are updated in place, ``1 / sigma`` included.

        Parameters
        ----------
        x1, x2 : sequence of 3 float
            Inputs of systems 1 and 2 (normalised).
        y1, y2 : float
            Their targets (normalised).
        alpha, premise_rate, max_premise_step : float
            As :meth:`GaussianFuzzySystem.adapt`.

        Returns
        -------
        (float, float)
            Each system's error ``f(x) - y`` before its update (nan: that system did
            not change).
        """
        r1, r2 = self._pair()
        xy = self._xy
        xy[0], xy[1], xy[2] = x1
        xy[3], xy[4], xy[5] = x2
        xy[6], xy[7] = y1, y2
        self._lib.wmr_fz_adapt_pair(r1, r2, self._xy_at, self._y_at, alpha,
                                    premise_rate, max_premise_step, self._out_at)
        e1, e2 = self._out
        for bound, e in zip(self._bound, (e1, e2), strict=True):
            if math.isfinite(e):
                bound.system.changed()
        return e1, e2

    def evaluate(self, k: int, x, gradient: bool = False) -> float | tuple[float, np.ndarray]:
        """``f(x)`` (and ``df/dx``, shape (3,)) of a bound system, normalised units."""
        ref = self._pair()[k]
        self._x[:] = x
        if not gradient:
            return self._lib.wmr_fz_eval(ref, self._x_at, None)
        g = np.empty(3)
        return self._lib.wmr_fz_eval(ref, self._x_at, g.ctypes.data), g


def _unpickle(v_scale: float, w_scale: float, u_scale: float) -> NativePair | None:
    # Unpickled where the library cannot be built, a predictor falls back to numpy.
    lib = load()
    return None if lib is None else NativePair(lib, v_scale, w_scale, u_scale)
