"""QP cost: one NMPC quadratic program through each solver a user could pick.

The problems are real: every QP the adaptive fuzzy NMPC solves in a closed-loop run of
paper case 1 is captured (``P``, ``q``, ``lb``, ``ub``, by wrapping the controller's
``qp.solve``), so every solver sees identical data. On them are timed

- ``qpsolvers_clarabel``: :func:`wmr_components.qp.solve_qp` with ``solver="clarabel"``, i.e.
  ``qpsolvers.solve_problem`` building a new Clarabel problem per call (the reference);
- ``clarabel_persistent``: one :class:`wmr_components.qp.PersistentClarabel` updated in place
  (the controller's checked fast path);
- ``clarabel_fresh``: Clarabel's own ``DefaultSolver`` built anew each call, without
  qpsolvers in between (what qpsolvers itself costs);
- ``qpsolvers_osqp``, ``qpsolvers_daqp``, ``qpsolvers_proxqp``: the other qpsolvers back
  ends, where installed (the ``bench`` extra), with their default settings.

Reported: median time per solve (us), the ratio to the reference and the largest
difference of each solver's solution from the reference's (V). Then how the solve time
grows with the horizons: QPs from :meth:`wmr_components.nmpc.NMPCController.linearise` at
states of the same run, for ``Np`` from 5 to 40 and ``Nc`` from 1 to 10.

Run alone: ``python -m wmr_benchmarks.bench_qp [--repeat N] [--quick]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .common import figure, main_for, median, scenario_path

REFERENCE = "qpsolvers_clarabel"
OTHER_QPSOLVERS = ("osqp", "daqp", "proxqp")
NP_GRID = (5, 10, 20, 40)
NC_GRID = (1, 2, 5, 10)


def capture(stop_time: float) -> tuple[list[tuple[np.ndarray, ...]], dict[str, Any]]:
    """Run paper case 1 for ``stop_time`` s and keep every QP the controller solved.

    Returns
    -------
    qps : list of (P, q, lb, ub)
        Copies of the data, in the order solved.
    run : dict
        ``time`` (s) and ``states`` (n, 5) at the controller instants, and the
        controller's parameters, for :func:`horizon_qps`.
    """
    from wmr_cosim import Simulation, load_scenario

    sc = load_scenario(scenario_path("paper_case1"),
                       [f"simulation.stop_time={stop_time!r}"])
    sim = Simulation(sc, plots=False)
    ctrl = sim.system.components["controller"]
    qps: list[tuple[np.ndarray, ...]] = []
    inner = ctrl.qp.solve

    def solve(P, q, lb=None, ub=None, G=None, h=None):
        qps.append(tuple(np.array(a, dtype=float) for a in (P, q, lb, ub)))
        return inner(P, q, lb, ub, G, h)

    ctrl.qp.solve = solve
    res = sim.run(progress=False)
    if not res.ok:
        raise RuntimeError(f"paper case 1 failed: {res.error}")
    k = max(1, round(sc.components["controller"].step / sc.base_step))
    states = np.column_stack([res[f"plant.{s}"][::k] for s in ("x", "y", "theta", "v", "omega")])
    return qps, {"time": res.time[::k], "states": states,
                 "parameters": dict(sc.components["controller"].parameters)}


def horizon_qps(run: dict[str, Any], Np: int, Nc: int, n_states: int) -> list[tuple]:
    """First Gauss-Newton QPs of an ``(Np, Nc)`` controller at ``n_states`` recorded states.

    The plan linearised about is the feed-forward one (the controller's initial plan), so
    the QPs are those of a controller that starts at that state.
    """
    from wmr_components.nmpc import NMPCController

    params = {**run["parameters"], "Np": Np, "Nc": Nc}
    ctrl = NMPCController(**params)
    idx = np.unique(np.linspace(0, len(run["time"]) - 1, n_states).round().astype(int))
    out = []
    for i in idx:
        t = float(run["time"][i])
        ctrl.initialize(t, ctrl.T)
        d = ctrl.linearise(run["states"][i], t, ctrl._plan)
        out.append((d["P"], d["q"], d["lb"], d["ub"]))
    return out


# -- solvers ---------------------------------------------------------------------------
def _clarabel_fresh() -> Callable:
    import clarabel
    import scipy.sparse as sp

    settings = clarabel.DefaultSettings()
    settings.verbose = False

    def solve(P, q, lb, ub):
        n = q.size
        Pu = sp.csc_matrix(np.triu(P))
        eye = sp.identity(n, format="csc")
        A = sp.vstack([eye, -eye], format="csc")
        b = np.concatenate([ub, -lb])
        s = clarabel.DefaultSolver(Pu, q, A, b, [clarabel.NonnegativeConeT(2 * n)], settings)
        r = s.solve()
        return np.asarray(r.x) if r.status == clarabel.SolverStatus.Solved else None

    return solve


def solvers(n: int) -> tuple[dict[str, Callable], list[str]]:
    """Solver name -> ``solve(P, q, lb, ub) -> x or None`` for problems of ``n`` variables,
    and notes on the solvers left out."""
    import qpsolvers
    from wmr_components.qp import PersistentClarabel, solve_qp

    def via_qpsolvers(name):
        def solve(P, q, lb, ub):
            r = solve_qp(P, q, lb, ub, solver=name)
            return r.x if r.success else None
        return solve

    persistent = PersistentClarabel(n)

    def solve_persistent(P, q, lb, ub):
        r = persistent.solve(P, q, lb, ub)
        return r.x if r.success else None

    out = {REFERENCE: via_qpsolvers("clarabel"), "clarabel_persistent": solve_persistent,
           "clarabel_fresh": _clarabel_fresh()}
    notes = []
    for name in OTHER_QPSOLVERS:
        if name in qpsolvers.available_solvers:
            out[f"qpsolvers_{name}"] = via_qpsolvers(name)
        else:
            notes.append(f"QP solver {name!r} is not installed (pip install "
                         f"'wmr-cosim[bench]'): not measured")
    return out, notes


def compare(qps: list[tuple], repeat: int, names: tuple[str, ...] | None = None
            ) -> tuple[dict[str, dict[str, float]], list[str]]:
    """Time every solver on every problem, ``repeat`` interleaved rounds.

    Returns
    -------
    stats : dict
        Solver -> ``us`` (median per solve), ``max_diff`` (largest ``|x - x_ref|``, V),
        ``failures`` (problems without a solution).
    notes : list of str
    """
    fns, notes = solvers(qps[0][1].size)
    if names is not None:
        fns = {k: v for k, v in fns.items() if k in names}
    per_round: dict[str, list[float]] = {k: [] for k in fns}
    ref_x = [fns[REFERENCE](*qp) for qp in qps]
    max_diff = dict.fromkeys(fns, 0.0)
    failures = dict.fromkeys(fns, 0)
    for r in range(max(1, repeat)):
        for name, fn in fns.items():
            dts = []
            for qp, xr in zip(qps, ref_x):
                start = time.perf_counter()
                x = fn(*qp)
                dts.append(time.perf_counter() - start)
                if r == 0:
                    if x is None or xr is None:
                        failures[name] += x is None
                    else:
                        max_diff[name] = max(max_diff[name], float(np.max(np.abs(x - xr))))
            per_round[name].append(median(dts))
    stats = {k: {"us": 1e6 * median(v), "max_diff": max_diff[k], "failures": failures[k]}
             for k, v in per_round.items()}
    return stats, notes


def run(repeat: int = 5, quick: bool = False) -> dict[str, Any]:
    """Solver comparison on the case 1 QPs and the horizon scaling.

    Parameters
    ----------
    repeat : int
        Rounds over the problem set (figures are medians).
    quick : bool
        A shorter capture run, fewer problems and a 2 x 2 horizon grid.

    Returns
    -------
    dict
        ``figures``, ``solvers`` (per-solver stats), ``scaling`` (list of dicts with
        ``Np``, ``Nc``, ``n_vars`` and ``us`` per solver), ``n_problems``, ``notes``.
    """
    qps, run_data = capture(5.0 if quick else 20.0)
    stats, notes = compare(qps, repeat)
    ref = stats[REFERENCE]["us"]
    figures = {"qp_problems": figure(len(qps), "QPs")}
    for name, s in stats.items():
        figures[f"qp_{name}_us"] = figure(s["us"], "us")
        if name != REFERENCE:
            figures[f"qp_ratio_{name}_vs_{REFERENCE}"] = figure(s["us"] / ref, "x")
            figures[f"qp_maxdiff_{name}"] = figure(s["max_diff"], "V")
    np_grid, nc_grid = ((5, 40), (1, 10)) if quick else (NP_GRID, NC_GRID)
    scaling = []
    for Np in np_grid:
        for Nc in nc_grid:
            if Nc > Np:
                continue
            hq = horizon_qps(run_data, Np, Nc, 6 if quick else 20)
            st, _ = compare(hq, max(1, repeat), names=(REFERENCE, "clarabel_persistent",
                                                       "qpsolvers_daqp"))
            scaling.append({"Np": Np, "Nc": Nc, "n_vars": 2 * Nc,
                            "us": {k: v["us"] for k, v in st.items()},
                            "max_diff": {k: v["max_diff"] for k, v in st.items()}})
    return {"figures": figures, "solvers": stats, "scaling": scaling,
            "n_problems": len(qps), "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_qp``."""
    main_for("bench_qp", run, argv)


if __name__ == "__main__":
    main()
