"""Parameter studies on Dask: throughput on 1 and 2 workers, and the engine's overhead.

One study (paper case 1, the plant's m_c, I_c, K1, K2 drawn within +/-30 %, the
scenario's adaptive fuzzy NMPC, 20 s simulated, 200 runs; quick mode: 1 s simulated, 4
runs) is run three ways, once each, one after the other (a study of 200 runs is long
enough that a repetition would only double the time):

- ``loop``: :func:`wmr_experiments.engine.execute` on each run in a plain ``for`` loop,
  in one process with the thread settings Dask gives its workers (``OMP_NUM_THREADS``,
  ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` = 1), so the comparison is the engine's
  own cost and not BLAS threading;
- ``dask_1`` and ``dask_2``: :func:`wmr_experiments.engine.run_many` on a local cluster
  of 1 and of 2 worker processes (started once, warmed by one run per worker, timed from
  the first submission to the last result).

Figures: runs per second on 1 and 2 workers; the scaling efficiency
``rate_2 / (2 rate_1)`` (target >= 85 %: the machine has 2 cores); the per-run overhead
of the engine on 1 worker against the loop, as the ratio ``t_dask_1 / t_loop`` (target
<= 1.10, i.e. at most 10 % per run; the percentage is its ``overhead_percent``);
the cluster's start-up time (paid once per study, not per run: reported apart).

Run alone: ``python -m wmr_benchmarks.bench_study [--repeat N] [--quick]``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from .common import figure, main_for

TARGET_EFFICIENCY = 85.0     # %: 2 workers give >= 1.7x the runs per second of 1
TARGET_OVERHEAD = 10.0       # %: the engine costs <= 10 % per run against a plain loop
RUNS = 200                   # runs of the full study
STOP_S = 20.0                # s simulated per run of the full study

STUDY = '''
name = "bench_study"
scenario = "paper_case1"
samples = {samples}
seed = 11
stop_time = {stop}
plots = false
set = {sets}
[vary]
"components.plant.parameters.m_c" = {{ uniform = [25.2, 46.8] }}
"components.plant.parameters.I_c" = {{ uniform = [10.9375, 20.3125] }}
"components.plant.parameters.K1" = {{ uniform = [5.04, 9.36] }}
"components.plant.parameters.K2" = {{ uniform = [1.8144, 3.3696] }}
'''


def _tasks(quick: bool, folder: Path) -> list:
    import json

    from wmr_experiments.engine import RunTask
    from wmr_experiments.study import load_study

    text = STUDY.format(samples=4 if quick else RUNS, stop=1.0 if quick else STOP_S,
                        sets=json.dumps([]))
    path = folder / "bench_study.toml"
    path.write_text(text)
    study = load_study(path)
    return [RunTask(key=r.run, data=r.data, source=study.scenario) for r in study.runs]


def _loop(tasks: list) -> float:
    """Seconds of the plain loop over ``tasks`` (in the loop's own process)."""
    from wmr_experiments.engine import execute

    start = time.perf_counter()
    for t in tasks:
        r = execute(t)
        if not r.ok:
            raise RuntimeError(f"benchmark run {t.key} failed: {r.error}")
    return time.perf_counter() - start


@contextlib.contextmanager
def _loop_process():
    """A process for the plain loop, started with the environment the engine gives its
    workers (``CLUSTER_CONFIG``'s ``distributed.nanny.pre-spawn-environ``)."""
    from wmr_experiments.engine import CLUSTER_CONFIG

    env = {k: str(v) for k, v in CLUSTER_CONFIG["distributed.nanny.pre-spawn-environ"].items()}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=1, mp_context=multiprocessing.get_context("spawn"))
        pool.submit(os.getpid).result()  # started now, with this environment
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    try:
        yield pool
    finally:
        pool.shutdown()


def _dask(client, tasks: list) -> float:
    from wmr_experiments.engine import run_many

    start = time.perf_counter()
    results = run_many(tasks, client=client, progress=False)
    elapsed = time.perf_counter() - start
    bad = [r for r in results if not r.ok]
    if bad:
        raise RuntimeError(f"benchmark run {bad[0].key} failed: {bad[0].error}")
    return elapsed


def run(repeat: int = 5, quick: bool = False) -> dict[str, Any]:
    """Measure the study once each way (``repeat`` is not used: see the module
    docstring); return the figures and the raw times."""
    from wmr_fmus.build import ensure_fmu

    from wmr_experiments.engine import cluster, dask_available

    if not dask_available():
        return {"figures": {}, "notes": ["study: not measured, Dask's distributed scheduler "
                                         "is not installed (pip install "
                                         "\"wmr-cosim[studies]\")"]}
    ensure_fmu("wmr")
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        tasks = _tasks(quick, Path(tmp))
        n = len(tasks)
        starts = {}
        with contextlib.ExitStack() as stack:
            loop = stack.enter_context(_loop_process())
            loop.submit(_loop, tasks[:1]).result()  # warm: imports, FMU extraction
            clients = {}
            for w in (1, 2):
                t0 = time.perf_counter()
                clients[w] = stack.enter_context(cluster(workers=w))
                starts[w] = time.perf_counter() - t0
                _dask(clients[w], tasks[:w])  # warm: one run per worker
            t_loop = loop.submit(_loop, tasks).result()
            t1 = _dask(clients[1], tasks)
            t2 = _dask(clients[2], tasks)
    times = {"loop": [t_loop], "dask_1": [t1], "dask_2": [t2]}
    rate1, rate2 = n / t1, n / t2
    efficiency = 100.0 * rate2 / (2.0 * rate1)
    overhead = 100.0 * (t1 / t_loop - 1.0)
    what = f"adaptive fuzzy NMPC, {1.0 if quick else STOP_S:g} s simulated"
    figures = {
        "study_runs_per_s_1_worker": figure(rate1, "runs/s", runs=n),
        "study_runs_per_s_2_workers": figure(rate2, "runs/s", runs=n),
        "study_scaling_efficiency": figure(efficiency, "%", (">=", TARGET_EFFICIENCY)),
        "study_time_ratio_vs_loop": figure(t1 / t_loop, "x",
                                           ("<=", 1.0 + TARGET_OVERHEAD / 100.0),
                                           overhead_percent=overhead),
        "study_loop_s_per_run": figure(t_loop / n, "s"),
        "study_cluster_start_s_2_workers": figure(starts[2], "s"),
    }
    notes = [f"study benchmark: {n} runs of paper case 1 ({what}), each way once, "
             f"one after the other: loop {t_loop:.2f} s, 1 worker {t1:.2f} s, "
             f"2 workers {t2:.2f} s; cluster start-up {starts[1]:.1f} s (1 worker), "
             f"{starts[2]:.1f} s (2 workers), not included"]
    try:
        load = os.getloadavg()[0]
        if load > (os.cpu_count() or 1) * 0.75:
            notes.append(f"study benchmark: load average {load:.1f} on {os.cpu_count()} "
                         "cores while measuring; other work on the machine lowers the "
                         "scaling efficiency")
    except OSError:
        pass
    return {"figures": figures, "times_s": times, "runs": n, "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_study``."""
    main_for("bench_study", run, argv)


if __name__ == "__main__":
    main()
