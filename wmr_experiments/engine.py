"""Many independent runs on a Dask cluster: the engine under ``wmr-cosim sweep``.

One call, :func:`run_many`, takes a list of :class:`RunTask` (scenario *data*, never a
built simulation: only plain, picklable values cross a process boundary) and returns one
:class:`RunResult` per task, in the order of the tasks, whatever the order they finished
in. A run that fails, in any way, is a result with ``ok = False`` and its reason, never
an exception of :func:`run_many`:

- a bad scenario (a drawn parameter an FMU refuses, a Python component that refuses its
  parameters): the reason the engine gives;
- a run that stops part-way (a component fails at some time): the engine's error, and
  the metrics up to that time;
- a worker process that dies while running it (a crash in native code, e.g. an FMU with
  ``isolation = "none"`` that segfaults): ``KilledWorker``. At most one run per worker
  thread is in flight (the next is submitted when a result has arrived), so a worker
  never holds a run that waits behind another: a worker that dies loses only the run it
  was running. On a cluster that :func:`cluster` starts, the scheduler gives up on a run
  the first time its worker dies (``allowed-failures = 0``); the nanny starts a fresh
  worker process and the other runs go on. (An existing cluster keeps its own
  ``allowed-failures``, 3 by default: a crashing run is tried that many more times.)
  The price is one round trip to the scheduler between two runs of a worker, small
  beside a run (docs/bench.md). FMU files named by path run in a child process of their
  own by default (``isolation = "process"``), where a crash is already contained by the
  engine and reported as a failed run without losing a worker.

Workers are processes (``LocalCluster(processes=True, threads_per_worker=1)``), one per
CPU by default, or the workers of an existing cluster (``scheduler="tcp://host:8786"``).
Each run executes in the worker process itself (:func:`execute`), so the engine's
per-process caches serve every run a worker gets: an FMU is extracted once per worker
(``wmr_cosim.hosting.fmi.archive.extract``) and its shared library stays loaded. Dask's
nanny gives each worker one BLAS/OpenMP thread, and the engine its share of the cores
(``WMR_COSIM_CORES``, :mod:`wmr_cosim.hosting.cores`: what its master's threads and its
isolated FMUs' spinning may count on); :data:`CLUSTER_CONFIG` also turns the
worker's own housekeeping down (its statistical profiler alone samples the running
run's stack many times a second). An existing cluster takes these settings from its own
configuration, e.g. ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=0 dask scheduler``
and ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False dask worker ADDRESS --nthreads 1``.

Example::

    from wmr_experiments.engine import RunTask, run_many
    tasks = [RunTask(key=i, data=data_i, source="scenarios/paper_case1.toml") for ...]
    for r in run_many(tasks, workers=2):
        print(r.key, r.ok, r.error, r.metrics.get("mse_position"))

``wmr-cosim report`` runs on it too: one task per case and controller, with ``out_dir``
set (each run writes its own folder), ``plot_data=True`` (the thinned signals for its
figures come back with the metrics) and, for the runs whose fuzzy model it maps,
``collect`` naming the function that reads the model after the run.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import os
import socket
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["CLUSTER_CONFIG", "PREFETCH", "RunResult", "RunTask", "cluster", "dask_available",
           "default_workers", "execute", "run_local", "run_many", "warm_up"]

#: Scheduler settings of the clusters :func:`cluster` starts (see the module docstring).
CLUSTER_CONFIG = {
    "distributed.scheduler.allowed-failures": 0,
    # One task per worker thread at a time (the client submits no more anyway).
    "distributed.scheduler.worker-saturation": 1.0,
    # Runs are seconds long; do not let work stealing move runs around.
    "distributed.scheduler.work-stealing": False,
    # A worker's own housekeeping, which takes a share of a core from the runs: the
    # statistical profiler (stack samples at short intervals), the GIL monitor, the
    # system and memory monitors and the event-loop health check, at long intervals or
    # off.
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.tick.interval": "500ms",
    # The environment of the worker processes: one BLAS/OpenMP thread each, and not the
    # MALLOC_TRIM_THRESHOLD_=65536 Dask sets by default (it returns freed memory to the
    # system at once, so the NMPC's many small numpy arrays cost a page fault each, and
    # a run of case 1 in a worker was slower than in a plain process; docs/bench.md).
    "distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1,
                                            "OPENBLAS_NUM_THREADS": 1},
}
#: Runs in flight per worker thread (1: a dying worker loses only its own run).
PREFETCH = 1


@dataclass(frozen=True)
class RunTask:
    """One run to make: everything a worker needs, as plain data.

    Attributes
    ----------
    key : int or str
        The caller's name of the run (comes back in :attr:`RunResult.key`).
    data : dict
        Scenario data as ``tomllib`` parses it, overrides already applied
        (``wmr_cosim.scenario.schema.apply_overrides``); checked again in the worker.
    source : str
        The scenario file the data came from: relative FMU paths are resolved against
        its folder, and messages name it. Give an absolute path for remote workers.
    out_dir : str, optional
        Where the run writes ``signals.csv`` and ``metrics.json`` (None: nothing is
        written; the metrics come back all the same).
    plots : bool
        Write the run's PNG plots into ``out_dir``.
    plot_data : bool
        Send back the thinned ``(time, signals)`` plot buffer (needs ``out_dir`` and
        ``plots``).
    allow_modules : tuple of str
        Folders whose modules the scenario's ``type`` keys may name.
    collect : str, optional
        ``"module:function"`` of a function called in the worker with the finished
        :class:`wmr_cosim.Simulation` (its components still in memory); what it
        returns (plain, picklable data) comes back in :attr:`RunResult.collected`. A
        name, not a function, so that nothing but data crosses to the worker.
    """

    key: Any
    data: dict[str, Any]
    source: str
    out_dir: str | None = None
    plots: bool = False
    plot_data: bool = False
    allow_modules: tuple[str, ...] = ()
    collect: str | None = None


@dataclass
class RunResult:
    """What one run gave.

    Attributes
    ----------
    key : int or str
        The task's key.
    ok : bool
        True when the run reached its stop time (or ended on a component's request).
    error : str or None
        Why it failed, on one line.
    metrics : dict
        ``metrics.json`` of the run (as far as it got; empty when it never started).
    plot_data : tuple or None
        ``(time, signals)`` when the task asked for it.
    collected : object
        What the task's ``collect`` function returned (None without one).
    worker : str
        ``host:pid`` of the process that ran it ("" when it never reached one).
    seconds : float
        Wall time in the worker: checking, building, running and writing.
    """

    key: Any
    ok: bool
    error: str | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    plot_data: Any = None
    collected: Any = None
    worker: str = ""
    seconds: float = 0.0

    @property
    def status(self) -> str:
        """``"ok"`` or ``"failed"``."""
        return "ok" if self.ok else "failed"


def _one_line(text: object) -> str:
    parts = [p.strip() for p in str(text).splitlines()]
    return " ".join(p for p in parts if p)


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def execute(task: RunTask) -> RunResult:
    """Run one task in this process and return its result; never raises for a run's
    failure (only ``KeyboardInterrupt`` and ``SystemExit`` pass)."""
    from wmr_cosim.errors import ComponentError
    from wmr_cosim.scenario.schema import parse_scenario
    from wmr_cosim.simulation import Simulation

    start = time.perf_counter()
    result = RunResult(key=task.key, ok=False, worker=_worker_name())
    sim = None
    try:
        scenario = parse_scenario(copy.deepcopy(task.data), task.source)
        sim = Simulation(scenario, task.out_dir, keep_in_memory=False, plots=task.plots,
                         allow_modules=task.allow_modules)
        try:
            sim.initialize()
        except ComponentError as exc:
            sim.discard()
            sim = None
            result.error = _one_line(f"component {exc.component!r} could not be "
                                     f"initialised: {exc.message}")
            return result
        res = sim.run(progress=False)
        finished, sim = sim, None
        result.metrics = res.metrics
        result.ok = res.error is None
        result.error = None if res.error is None else _one_line(res.error)
        if task.plot_data:
            result.plot_data = res.plot_data
        if task.collect:
            try:
                result.collected = _function(task.collect)(finished)
            except Exception as exc:
                result.ok = False
                result.error = _one_line(f"collecting {task.collect} after the run failed: "
                                         f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # a failed run is a row, never a lost study
        if sim is not None:
            with contextlib.suppress(Exception):
                sim.close()
        result.error = _one_line(f"{type(exc).__name__}: {exc}")
    finally:
        result.seconds = time.perf_counter() - start
    return result


def _function(name: str) -> Callable[[Any], Any]:
    """The function ``"module:function"`` names."""
    import importlib

    module, _, attr = name.partition(":")
    if not module or not attr:
        raise ValueError(f"expected \"module:function\", got {name!r}")
    return getattr(importlib.import_module(module), attr)


def run_local(tasks: Sequence[RunTask], *,
              on_result: Callable[[RunResult], None] | None = None) -> list[RunResult]:
    """Run every task in this process, one after the other: :func:`run_many`'s results
    without a cluster (and without its protection: a crash in native code ends this
    process). For one worker where Dask is not installed."""
    results = []
    for task in tasks:
        res = execute(task)
        results.append(res)
        if on_result is not None:
            on_result(res)
    return results


def dask_available() -> bool:
    """Whether Dask's distributed scheduler can be imported here."""
    import importlib.util

    return importlib.util.find_spec("distributed") is not None


def default_workers() -> int:
    """The CPUs this process may use (one worker each)."""
    from wmr_cosim.hosting.cores import usable_cores

    return usable_cores()


@contextlib.contextmanager
def cluster(workers: int | None = None, scheduler: str | None = None,
            connect_timeout: float = 20.0) -> Iterator[Any]:
    """A ``distributed.Client``: on a new local cluster of ``workers`` processes, or
    connected to the scheduler at ``scheduler`` (``tcp://host:8786``).

    Raises
    ------
    wmr_cosim.errors.ScenarioError
        When the scheduler cannot be reached or has no worker (source ``--scheduler``).
    """
    from wmr_cosim.errors import ScenarioError

    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise ImportError(f"parameter studies need Dask's distributed scheduler ({exc}); "
                          "install them with: pip install \"wmr-cosim[studies]\"") from None

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{connect_timeout}s")
        except Exception as exc:  # no answer, or one that is not a scheduler's (garbage)
            raise ScenarioError("--scheduler", scheduler, "cannot connect to the Dask "
                                f"scheduler ({type(exc).__name__}: {_one_line(exc)}); "
                                "expected the address a `dask scheduler` prints, e.g. "
                                "tcp://10.0.0.5:8786") from None
        try:
            try:
                client.wait_for_workers(1, timeout=connect_timeout)
            except (TimeoutError, OSError):
                raise ScenarioError("--scheduler", scheduler, "the scheduler has no worker "
                                    f"after {connect_timeout:g} s; start `dask worker "
                                    f"{scheduler}` on the worker machines") from None
            yield client
        finally:
            client.close()
        return
    n = int(workers) if workers else default_workers()
    if n < 1:
        raise ScenarioError("--workers", str(workers), "expected a whole number >= 1")
    with dask.config.set(CLUSTER_CONFIG):
        # Each worker counts only its share of the cores (wmr_cosim.hosting.cores), so that
        # its master's threads and its isolated FMUs' spinning do not crowd the others.
        from wmr_cosim.hosting.cores import ENV

        share = max(1, default_workers() // n)
        lc = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                          dashboard_address=":0", silence_logs=logging.CRITICAL,
                          env={ENV: str(share)})
        try:
            client = Client(lc)
            try:
                yield client
            finally:
                client.close()
        finally:
            lc.close()


def _progress_bar(total: int, desc: str, show: bool | None):
    """A tqdm bar (``show`` None: on terminals), a line at every tenth (None elsewhere),
    or nothing (``show`` False); returns ``(update(n_failed), close())``."""
    stream = sys.stderr
    if total == 0 or show is False:
        return (lambda failed: None), (lambda: None)
    if show is None:
        show = stream.isatty()
    if show:
        try:
            from tqdm import tqdm
        except ImportError:
            tqdm = None
        if tqdm is not None:
            bar = tqdm(total=total, desc=desc, unit="run", file=stream, dynamic_ncols=True)

            def update(failed: int) -> None:
                bar.set_postfix_str(f"{failed} failed", refresh=False)
                bar.update(1)

            return update, bar.close
    state = {"done": 0, "next": max(1, total // 10), "start": time.perf_counter()}

    def line(failed: int) -> None:
        state["done"] += 1
        d = state["done"]
        if d >= state["next"] or d == total:
            state["next"] = d + max(1, total // 10)
            rate = d / max(1e-9, time.perf_counter() - state["start"])
            stream.write(f"{desc}: {d}/{total} runs done, {failed} failed "
                         f"({rate:.2f} runs/s)\n")
            stream.flush()

    return line, (lambda: None)


def _killed(exc: BaseException) -> bool:
    return type(exc).__name__ == "KilledWorker"


def run_many(tasks: Sequence[RunTask], *, workers: int | None = None,
             scheduler: str | None = None, client: Any = None,
             progress: bool | None = None, desc: str = "runs",
             on_result: Callable[[RunResult], None] | None = None) -> list[RunResult]:
    """Run every task on a cluster; one :class:`RunResult` per task, in task order.

    Parameters
    ----------
    tasks : sequence of RunTask
    workers : int, optional
        Worker processes of a new local cluster (default: the CPUs usable here).
    scheduler : str, optional
        Address of an existing Dask scheduler to use instead.
    client : distributed.Client, optional
        An open client to use (neither a cluster is started nor one connected to).
    progress : bool, optional
        True: a progress bar; False: nothing; None (default): a bar when stderr is a
        terminal, otherwise a line on stderr per tenth of the runs.
    desc : str
        The progress bar's label.
    on_result : callable, optional
        Called with each result as it arrives (in the order the runs finish).

    Notes
    -----
    Ctrl-C cancels the runs not finished yet and raises ``KeyboardInterrupt``; the
    results that had arrived have been passed to ``on_result``.
    """
    tasks = list(tasks)
    if not tasks:
        return []
    if client is None:
        with cluster(workers, scheduler) as cl:
            return run_many(tasks, client=cl, progress=progress, desc=desc,
                            on_result=on_result)
    from distributed import as_completed

    batch = uuid.uuid4().hex[:8]
    index: dict[str, int] = {}
    results: list[RunResult | None] = [None] * len(tasks)
    update, close = _progress_bar(len(tasks), desc, progress)
    failed = 0
    pending = iter(range(len(tasks)))
    running: set[Any] = set()
    done = as_completed()

    def submit_more() -> None:
        # At most PREFETCH runs per worker thread in flight: a worker that dies loses
        # only the run it was running (see the module docstring).
        free = PREFETCH * _threads(client) - len(running)
        for _ in range(max(free, 0 if running else 1)):
            i = next(pending, None)
            if i is None:
                return
            key = f"wmr-run-{batch}-{i}"
            index[key] = i
            fut = client.submit(execute, tasks[i], key=key, pure=False, retries=0)
            running.add(fut)
            done.add(fut)

    try:
        submit_more()
        for fut in done:
            running.discard(fut)
            i = index[fut.key]
            res = _collect(fut, tasks[i])
            fut.release()
            results[i] = res
            failed += not res.ok
            if on_result is not None:
                on_result(res)
            update(failed)
            submit_more()
    except BaseException:
        for fut in running:
            fut.cancel()
        raise
    finally:
        close()
    return results  # type: ignore[return-value]


def _threads(client: Any) -> int:
    """Worker threads connected to ``client``'s scheduler now."""
    try:
        return sum(client.nthreads().values())
    except Exception:  # the scheduler is busy or restarting a worker: one at a time
        return 1


def _collect(fut: Any, task: RunTask) -> RunResult:
    """The result of a finished future; a failure of the task itself is a failed run."""
    if fut.status == "finished":
        try:
            return fut.result()
        except Exception as exc:  # the result did not survive the trip back
            return RunResult(key=task.key, ok=False,
                             error=_one_line(f"{type(exc).__name__}: {exc}"))
    if fut.status == "error":
        exc = fut.exception()
        if _killed(exc):
            why = ("the worker process running it died (a crash in native code, e.g. an "
                   "FMU with isolation = \"none\"; FMUs in a process of their own, "
                   "isolation = \"process\", cost only their run)")
            first = _one_line(exc).split(". ")[0]  # Dask's advice after it is generic
            return RunResult(key=task.key, ok=False,
                             error=_one_line(f"{why}: KilledWorker: {first}"))
        return RunResult(key=task.key, ok=False,
                         error=_one_line(f"{type(exc).__name__}: {exc}"))
    why = "its result was lost with its worker" if fut.status == "lost" else fut.status
    return RunResult(key=task.key, ok=False, error=f"the run failed: {why}")


def warm_up(client: Any) -> None:
    """Import the engine in every worker of ``client`` (the first run of each worker
    then costs what later runs cost, apart from FMU extraction)."""
    client.run(_import_engine)


def _import_engine() -> str:
    import wmr_cosim.master.system  # noqa: F401
    import wmr_cosim.simulation  # noqa: F401

    return _worker_name()


def source_path(path: str | Path) -> str:
    """``path`` made absolute (a task's ``source`` for workers elsewhere in the tree)."""
    return str(Path(path).resolve())
