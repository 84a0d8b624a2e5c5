"""Paper case 1 end to end, and the controller's step latency in it.

Runs ``scenarios/paper_case1.toml`` (60 s simulated; 10 s with ``quick``) through
:class:`wmr_cosim.Simulation` with in-memory recording and no files, as a user's
Python script would. Reported per run, then the median over the repetitions:

- wall time of the run loop (s) and the real-time factor ``simulated / wall``; the
  set-up (scenario check, FMU extraction, building the fuzzy model) is reported apart,
  since it does not grow with the simulated time;
- the controller's ``do_step`` latency (median and 99th percentile, ms) over the run's
  samples, which the controller times itself (``step_times``).

Run alone: ``python -m wmr_benchmarks.bench_case1 [--repeat N] [--quick]``.
"""

from __future__ import annotations

import time
from typing import Any

from .common import figure, main_for, median, percentile, scenario_path

TARGET_RTF = 60.0           # at least 60x faster than real time
TARGET_STEP_P99_MS = 2.0    # controller step p99 <= 2 ms


def run_once(stop_time: float | None = None) -> dict[str, Any]:
    """One run of paper case 1.

    Parameters
    ----------
    stop_time : float, optional
        Simulated seconds (default: the scenario's 60 s).

    Returns
    -------
    dict
        ``simulated_s``, ``setup_s``, ``wall_s`` (run loop), ``step_ms_median``,
        ``step_ms_p99``, ``n_steps``, ``mse_position`` (m^2).
    """
    from wmr_cosim import Simulation, load_scenario

    overrides = [f"simulation.stop_time={stop_time!r}"] if stop_time is not None else None
    t0 = time.perf_counter()
    sim = Simulation(load_scenario(scenario_path("paper_case1"), overrides), plots=False)
    sim.initialize()
    setup = time.perf_counter() - t0
    res = sim.run(progress=False)
    if not res.ok:
        raise RuntimeError(f"paper case 1 failed: {res.error}")
    steps_ms = [1e3 * s for s in sim.master.step_times("controller")]
    sc = sim.scenario
    return {
        "simulated_s": sc.stop_time - sc.start_time,
        "setup_s": setup,
        "wall_s": sim.master.wall_time,
        "step_ms_median": median(steps_ms),
        "step_ms_p99": percentile(steps_ms, 99.0),
        "step_ms_max": max(steps_ms),
        "n_steps": len(steps_ms),
        "mse_position": res.metrics.get("mse_position"),
    }


def run(repeat: int = 5, quick: bool = False) -> dict[str, Any]:
    """Measure case 1 ``repeat`` times; return figures and the raw runs.

    Parameters
    ----------
    repeat : int
        Repetitions (the figures are medians over them).
    quick : bool
        Simulate 10 s instead of 60 s.

    Returns
    -------
    dict
        ``figures`` (name -> :func:`wmr_benchmarks.common.figure`), ``runs`` (list of
        :func:`run_once` results).
    """
    stop = 10.0 if quick else None
    runs = [run_once(stop) for _ in range(max(1, repeat))]
    wall = median([r["wall_s"] for r in runs])
    sim_s = runs[0]["simulated_s"]
    figures = {
        "case1_wall_s": figure(wall, "s", simulated_s=sim_s),
        "case1_realtime_factor": figure(sim_s / wall, "x", (">=", TARGET_RTF)),
        "case1_setup_s": figure(median([r["setup_s"] for r in runs]), "s"),
        "controller_step_ms_median": figure(median([r["step_ms_median"] for r in runs]), "ms"),
        "controller_step_ms_p99": figure(median([r["step_ms_p99"] for r in runs]), "ms",
                                         ("<=", TARGET_STEP_P99_MS)),
        "controller_step_ms_max": figure(median([r["step_ms_max"] for r in runs]), "ms"),
    }
    return {"figures": figures, "runs": runs}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_case1``."""
    main_for("bench_case1", run, argv)


if __name__ == "__main__":
    main()
