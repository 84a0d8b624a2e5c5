"""Small dense-ish quadratic programs for the NMPC.

Problem::

    minimise    1/2 z' P z + q' z
    subject to  lb <= z <= ub,   G z <= h   (optional)

with ``z`` of a fixed size ``n``. Two back ends:

- any solver known to ``qpsolvers`` (default ``"clarabel"``): the problem is passed as
  ``scipy.sparse`` CSC matrices to :func:`qpsolvers.solve_problem` on every call;
- ``"clarabel-persistent"`` (through :class:`QPSolver` or :class:`PersistentClarabel`,
  not :func:`solve_qp`): one :class:`clarabel.DefaultSolver` is built for the fixed
  sparsity pattern (dense upper triangle of ``P``, ``[G; I; -I]``) and its data are
  updated in place on every call, which skips the set-up and symbolic factorisation
  (tens of microseconds instead of hundreds). Each solve still starts the interior-point
  iterations afresh (no warm start).

:class:`QPSolver` with ``"clarabel"`` uses the second as a checked fast path for the
first (see its docstring). Both report a :class:`QPResult` with a success flag and the
solver's status instead of raising when the solver does not converge, so the caller can
fall back.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

__all__ = ["PERSISTENT", "QPResult", "QPSolver", "available_solvers", "solve_qp"]

PERSISTENT = "clarabel-persistent"
_PERSISTENT_ALIASES = {"clarabel-persistent", "clarabel_persistent", "clarabel-inplace"}
# Clarabel treats bounds at or beyond this magnitude as absent.
_INF = 1e20


@dataclass
class QPResult:
    """Outcome of one QP solve.

    Attributes
    ----------
    x : ndarray of shape (n,) or None
        The solution, or whatever the solver returned when it did not succeed (``None``
        when it returned nothing).
    success : bool
        True only when the solver reports an optimal solution.
    status : str
        The solver's status (``"Solved"``, ``"MaxIterations"``, an exception message...).
    solver : str
        Back end used.
    solve_time : float
        Wall time of the call (s).
    info : dict
        Extra solver output (objective, iterations, ...).
    """

    x: np.ndarray | None
    success: bool
    status: str
    solver: str
    solve_time: float = 0.0
    info: dict = field(default_factory=dict)


def available_solvers() -> list[str]:
    """Names accepted by :class:`QPSolver`: the ``qpsolvers`` back ends plus the persistent one."""
    import qpsolvers

    return sorted(qpsolvers.available_solvers) + [PERSISTENT]


def _check_solver(name: str) -> str:
    if not isinstance(name, str):
        raise ValueError(f"solver must be a string, one of {available_solvers()}, got {name!r}")
    if name in _PERSISTENT_ALIASES:
        return PERSISTENT
    import qpsolvers

    if name not in qpsolvers.available_solvers:
        raise ValueError(f"solver: unknown or unavailable QP solver {name!r}; "
                         f"expected one of {available_solvers()}")
    return name


def solve_qp(P, q, lb=None, ub=None, G=None, h=None, solver: str = "clarabel",
             **options) -> QPResult:
    """Solve one QP through ``qpsolvers`` (built afresh each call).

    Parameters
    ----------
    P : array_like or sparse, shape (n, n)
        Symmetric positive semi-definite Hessian.
    q : array_like, shape (n,)
    lb, ub : array_like, shape (n,), optional
        Bounds on ``z`` (``+-inf`` allowed).
    G : array_like or sparse, shape (m, n), optional
    h : array_like, shape (m,), optional
    solver : str
        A ``qpsolvers`` solver name (``qpsolvers.available_solvers``).
        ``"clarabel-persistent"`` is refused: use :class:`QPSolver`.
    **options
        Passed to the solver (e.g. ``max_iter``, ``tol_feas`` for Clarabel).

    Returns
    -------
    QPResult
    """
    start = time.perf_counter()
    import qpsolvers

    solver = _check_solver(solver)
    if solver == PERSISTENT:
        # A persistent solver pays off only when it is kept between calls; one built per
        # call would be a slower qpsolvers.
        raise ValueError(f"solve_qp: {PERSISTENT!r} keeps a solver alive between calls, "
                         f"which a one-shot function cannot; use "
                         f"QPSolver(n, {PERSISTENT!r}) or PersistentClarabel(n) and call its "
                         f"solve() repeatedly")
    P = sp.csc_matrix(P, dtype=float)
    q = np.asarray(q, dtype=float)
    Gs = None if G is None else sp.csc_matrix(G, dtype=float)
    hs = None if h is None else np.asarray(h, dtype=float)
    try:
        problem = qpsolvers.Problem(P, q, Gs, hs, lb=None if lb is None else np.asarray(lb, float),
                                    ub=None if ub is None else np.asarray(ub, float))
        with warnings.catch_warnings():
            # A failed solve is reported through QPResult; qpsolvers would also warn.
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem, solver=solver, **options)
    except Exception as exc:  # solvers raise many types; the caller decides what to do
        return QPResult(None, False, f"{type(exc).__name__}: {exc}", solver,
                        time.perf_counter() - start)
    status = sol.extras.get("status") if isinstance(sol.extras, dict) else None
    status = str(status) if status is not None else ("found" if sol.found else "not found")
    x = None if sol.x is None else np.asarray(sol.x, dtype=float)
    ok = bool(sol.found) and x is not None and bool(np.all(np.isfinite(x)))
    return QPResult(x, ok, status, solver, time.perf_counter() - start,
                    {"obj": sol.obj} if sol.obj is not None else {})


class PersistentClarabel:
    """A Clarabel solver kept alive for a fixed problem size, with in-place data updates.

    The sparsity pattern is fixed once: the full upper triangle of ``P`` (so any dense
    symmetric ``P`` fits; zeros are stored explicitly) and the constraint matrix
    ``A = [G; I; -I]`` in the cone ``A z + s = b``, ``s >= 0`` with
    ``b = [h; ub; -lb]``. ``G`` must keep the pattern it had on the first call (its
    values may change; pass it dense or with the same structure).

    Parameters
    ----------
    n : int
        Number of variables.
    m : int
        Number of general inequality rows ``G z <= h`` (0 for bounds only).
    **settings
        Clarabel settings (``max_iter``, ``tol_gap_abs``, ...), set on
        :class:`clarabel.DefaultSettings`.
    """

    def __init__(self, n: int, m: int = 0, **settings) -> None:
        import clarabel

        self._clarabel = clarabel
        self.n, self.m = int(n), int(m)
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        # Presolve may drop rows with infinite bounds, which would change the data layout
        # between calls and forbid in-place updates.
        self.settings.presolve_enable = False
        for key, value in settings.items():
            if not hasattr(self.settings, key):
                raise ValueError(f"unknown Clarabel setting {key!r}")
            setattr(self.settings, key, value)
        rows, cols = np.triu_indices(self.n)
        # CSC order of the upper triangle: column by column, rows ascending.
        order = np.lexsort((rows, cols))
        self._rows, self._cols = rows[order], cols[order]
        # The same entries as flat (C-order) indices: np.take into the buffer is one call.
        self._flat = self._rows * self.n + self._cols
        self._pvals = np.empty(self._rows.size)
        self._b = np.empty(self.m + 2 * self.n)
        # Views of b's parts, made once: slicing per call costs more than filling them.
        self._b_h, self._b_ub = self._b[:self.m], self._b[self.m:self.m + self.n]
        self._b_lb = self._b[self.m + self.n:]
        # The bounds b was last sent with, as lists: constant bounds (the NMPC's) are
        # then neither refilled nor sent again.
        self._b_sent: tuple | None = None
        self._solved = clarabel.SolverStatus.Solved
        self._solver = None
        self._G_pattern = None

    def _build(self, q, G) -> None:
        clarabel = self._clarabel
        P = sp.csc_matrix((self._pvals, (self._rows, self._cols)), shape=(self.n, self.n))
        P.sort_indices()
        eye = sp.identity(self.n, format="csc")
        blocks = [eye, -eye]
        if self.m:
            Gd = np.asarray(G.toarray() if sp.issparse(G) else G, dtype=float)
            mask = Gd != 0
            self._G_pattern = mask
            Gc = sp.csc_matrix(np.where(mask, Gd, 0.0))
            blocks.insert(0, Gc)
        A = sp.vstack(blocks, format="csc")
        A.sort_indices()
        self._A = A
        coo = A.tocoo()  # keeps the CSC storage order of A.data
        self._A_rows, self._A_cols = coo.row, coo.col
        self._A_in_g = coo.row < self.m
        self._solver = clarabel.DefaultSolver(P, q, A, self._b,
                                              [clarabel.NonnegativeConeT(self._b.size)],
                                              self.settings)

    def solve(self, P, q, lb=None, ub=None, G=None, h=None) -> QPResult:
        """Solve with new data (same sizes; same ``G`` pattern as the first call).

        Parameters
        ----------
        P : ndarray, shape (n, n)
            Symmetric Hessian (only the upper triangle is read).
        q : ndarray, shape (n,)
        lb, ub : ndarray, shape (n,), optional
        G : ndarray, shape (m, n), optional; required when ``m > 0``
        h : ndarray, shape (m,), optional; required when ``m > 0``

        Returns
        -------
        QPResult
        """
        start = time.perf_counter()
        n, m = self.n, self.m
        if not isinstance(P, np.ndarray):
            P = P.toarray() if sp.issparse(P) else P
        P = np.asarray(P, dtype=float)
        q = np.asarray(q, dtype=float)
        if P.shape != (n, n) or q.shape != (n,):
            raise ValueError(f"PersistentClarabel expects P ({n}, {n}) and q ({n},), "
                             f"got {P.shape} and {q.shape}")
        if m and (G is None or h is None):
            raise ValueError(f"PersistentClarabel was built with {m} rows of G z <= h; "
                             f"pass G and h")
        # The method, not np.take: its dispatch costs more than the copy of a few entries.
        P.take(self._flat, out=self._pvals)
        b = self._fill_b(lb, ub, h)
        try:
            if self._solver is None:
                self._build(q, G)
            else:
                self._update(q, G, b)
            res = self._solver.solve()
        except ValueError:
            self._b_sent = None
            raise
        except Exception as exc:  # Clarabel raises on numerical trouble in some versions
            self._b_sent = None
            return QPResult(None, False, f"{type(exc).__name__}: {exc}", PERSISTENT,
                            time.perf_counter() - start)
        xs = res.x  # a list: checked in Python, faster than numpy for a few numbers
        ok = res.status == self._solved and all(map(math.isfinite, xs))
        return QPResult(np.array(xs, dtype=float), ok, str(res.status), PERSISTENT,
                        time.perf_counter() - start,
                        {"obj": res.obj_val, "iterations": res.iterations})

    def _update(self, q: np.ndarray, G, b: np.ndarray | None) -> None:
        """Send the new data (``b`` None: the bounds are those the solver has) to the
        solver.

        As lists: Clarabel reads a list's floats directly but an array's one numpy scalar
        at a time, which costs several microseconds per call (more with cold caches, as
        between the samples of a co-simulation).
        """
        data = {"P": self._pvals.tolist(), "q": q.tolist()}
        if self.m:
            Gd = np.asarray(G.toarray() if sp.issparse(G) else G, dtype=float)
            if np.any((Gd != 0) & ~self._G_pattern):
                raise ValueError("G has non-zeros outside the pattern of the first call")
            data["A"] = self._A_values(Gd).tolist()
            b = self._b
        if b is not None:
            data["b"] = b.tolist()
        self._solver.update(**data)

    def _fill_b(self, lb, ub, h) -> np.ndarray | None:
        """Write ``b = [h; ub; -lb]`` (capped at ``_INF``, absent bounds as ``_INF``).

        Returns
        -------
        ndarray or None
            ``b``, or None when the bounds equal those of the last call (``b`` already
            holds them and the solver has them).
        """
        sent = (None if h is None else np.asarray(h, dtype=float).tolist(),
                None if ub is None else np.asarray(ub, dtype=float).tolist(),
                None if lb is None else np.asarray(lb, dtype=float).tolist())
        if sent == self._b_sent:
            return None
        # Ufuncs into views of b: its parts are filled without temporaries.
        if self.m:
            np.minimum(np.asarray(h, dtype=float), _INF, out=self._b_h)
        if ub is None:
            self._b_ub.fill(_INF)
        else:
            np.minimum(ub, _INF, out=self._b_ub)
        if lb is None:
            self._b_lb.fill(_INF)
        else:
            np.negative(lb, out=self._b_lb)
            np.minimum(self._b_lb, _INF, out=self._b_lb)
        self._b_sent = sent
        return self._b

    def _A_values(self, Gd: np.ndarray) -> np.ndarray:
        # Values of A in its CSC storage order with the G block replaced.
        vals = self._A.data.copy()
        g = self._A_in_g
        vals[g] = Gd[self._A_rows[g], self._A_cols[g]]
        return vals


class QPSolver:
    """A QP solver for problems of one size, chosen by name.

    With ``solver="clarabel"`` (the default) and ``fast_path=True`` the problem is solved
    by Clarabel through ``qpsolvers`` *and* kept in a :class:`PersistentClarabel` updated
    in place. The persistent instance serves as the fast path only while it gives the
    same solutions: the first ``verify_first`` solves, and every ``verify_every``-th one
    after, run both and compare them (``max |x1 - x2| <= verify_tol * max(1, |x|)``).
    A disagreement switches the fast path off for good and records an event; a solve that
    the fast path does not finish is redone through ``qpsolvers``. Why: ``qpsolvers``
    builds and factorises a new Clarabel problem on every call (hundreds of
    microseconds), an in-place update skips that (tens), and the check keeps the
    ``qpsolvers`` result as the reference.

    Parameters
    ----------
    n : int
        Number of variables.
    solver : str
        ``"clarabel-persistent"`` (fast path only, unchecked) or any ``qpsolvers``
        solver (default ``"clarabel"``).
    m : int
        Rows of ``G z <= h`` (0 for bounds only).
    options : dict, optional
        Solver settings (e.g. ``{"max_iter": 50}`` for Clarabel).
    fast_path : bool
        Use the checked persistent Clarabel instance when ``solver == "clarabel"``.
    verify_first, verify_every : int
        Solves checked against ``qpsolvers`` at the start, and the period of the checks
        after that.
    verify_tol : float
        Agreement required between the two paths: the solutions within
        ``verify_tol * max(1, |x|)`` of each other, or, where the QP is so flat that two
        optimal solutions differ more (long horizons, where a direction of the voltages
        hardly changes the cost), the fast path's objective within
        ``verify_tol * max(1, |J|)`` of the reference's and its solution within the
        bounds: then both are optimal to the solvers' tolerance.
    """

    def __init__(self, n: int, solver: str = "clarabel", m: int = 0,
                 options: dict | None = None, fast_path: bool = True,
                 verify_first: int = 5, verify_every: int = 1000,
                 verify_tol: float = 1e-6) -> None:
        self.name = _check_solver(solver)
        self.n, self.m = int(n), int(m)
        self.options = dict(options or {})
        if not isinstance(fast_path, bool):
            raise ValueError(f"fast_path must be true or false, got {fast_path!r}")
        self.checked = fast_path and self.name == "clarabel"
        self._persistent = (PersistentClarabel(self.n, self.m, **self.options)
                            if self.name == PERSISTENT or self.checked else None)
        self.verify_first = int(verify_first)
        self.verify_every = max(1, int(verify_every))
        self.verify_tol = float(verify_tol)
        self.n_solves = 0
        self.n_checks = 0
        self.max_disagreement = 0.0
        self.events: list[dict] = []

    def solve(self, P, q, lb=None, ub=None, G=None, h=None) -> QPResult:
        """Solve ``min 1/2 z'Pz + q'z`` s.t. ``lb <= z <= ub``, ``G z <= h``.

        Shapes and units as in :func:`solve_qp`; returns a :class:`QPResult`.
        """
        self.n_solves += 1
        if self._persistent is None:
            return solve_qp(P, q, lb, ub, G, h, solver=self.name, **self.options)
        if not self.checked:
            return self._persistent.solve(P, q, lb, ub, G, h)
        k = self.n_solves
        check = k <= self.verify_first or k % self.verify_every == 0
        fast = self._persistent.solve(P, q, lb, ub, G, h)
        if not check and fast.success:
            return fast
        ref = solve_qp(P, q, lb, ub, G, h, solver=self.name, **self.options)
        if check and fast.success and ref.success:
            self.n_checks += 1
            diff = float(np.max(np.abs(fast.x - ref.x)))
            self.max_disagreement = max(self.max_disagreement, diff)
            if diff > self.verify_tol * max(1.0, float(np.max(np.abs(ref.x)))) \
                    and not self._equally_optimal(fast.x, ref.x, P, q, lb, ub, G, h):
                self._persistent = None  # from now on, qpsolvers only
                self.events.append({
                    "kind": "qp_fast_path_off",
                    "message": f"persistent Clarabel differs from qpsolvers by {diff:.3g} "
                               f"at solve {k}; using qpsolvers from now on"})
        return ref

    def _equally_optimal(self, x, ref, P, q, lb, ub, G, h) -> bool:
        """Whether ``x`` is feasible and its objective no worse than ``ref``'s (both
        within the tolerance)."""
        P = P.toarray() if sp.issparse(P) else np.asarray(P, dtype=float)
        q = np.asarray(q, dtype=float)
        tol = self.verify_tol * max(1.0, float(np.max(np.abs(ref))))
        if lb is not None and np.any(x < np.asarray(lb, dtype=float) - tol):
            return False
        if ub is not None and np.any(x > np.asarray(ub, dtype=float) + tol):
            return False
        if G is not None and h is not None:
            Gd = G.toarray() if sp.issparse(G) else np.asarray(G, dtype=float)
            if np.any(Gd @ x > np.asarray(h, dtype=float) + tol):
                return False
        j_x = 0.5 * float(x @ P @ x) + float(q @ x)
        j_ref = 0.5 * float(ref @ P @ ref) + float(q @ ref)
        return j_x <= j_ref + self.verify_tol * max(1.0, abs(j_ref))
