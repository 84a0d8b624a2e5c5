"""The Python API: load a scenario, step it, read signals, get results.

Example
-------
>>> from wmr_cosim import Simulation
>>> sim = Simulation.from_file("scenarios/paper_case1.toml",
...                            overrides=["simulation.stop_time=2"])  # doctest: +SKIP
>>> sim.run_until(1.0)                                                # doctest: +SKIP
>>> sim.get("plant.x")                                                # doctest: +SKIP
>>> res = sim.run()                                                   # doctest: +SKIP
>>> res["plant.x"].shape, res.metrics["mse_position"]                 # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from wmr_cosim.errors import ComponentError, ScenarioError
from wmr_cosim.hosting import blas, child
from wmr_cosim.hosting.fmi.backend import keep_cwd
from wmr_cosim.master.algorithm import Master
from wmr_cosim.master.system import build_system
from wmr_cosim.output.analyses import Analysis, context_of, make_analyses
from wmr_cosim.output.metrics import jsonable
from wmr_cosim.output.observers import CsvWriter, MemoryRecorder, PlotBuffer
from wmr_cosim.output.outdir import (
    OutputLock,
    check_output_size,
    default_out_dir,
    prepare_out_dir,
    write_json_atomic,
)
from wmr_cosim.scenario.schema import Scenario, load_scenario

__all__ = ["Results", "Simulation", "run_scenario"]

#: Bytes the placeholder metrics.json holds from the start (blanks after the JSON), so
#: that the final one can be written over it in place when the run filled the disk.
METRICS_RESERVE = 64 * 1024


@dataclass
class Results:
    """What a run produced.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Seconds, one row per base step.
    signals : dict of str to ndarray, shape (n,)
        ``component.variable`` -> values.
    metrics : dict
        As written to ``metrics.json``.
    error : str or None
        The failure that stopped the run early, if any.
    out_dir : Path or None
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    metrics: dict[str, Any]
    error: str | None = None
    out_dir: Path | None = None
    files: list[Path] = field(default_factory=list)
    #: ``(time, signals)`` of the thinned plot buffer (at most a few thousand evenly
    #: spaced rows of the plotted signals), None when the run made no plots.
    plot_data: tuple[np.ndarray, dict[str, np.ndarray]] | None = None
    #: The metric keys the command line prints after the run, in order.
    summary: tuple[str, ...] = ("wall_time_s", "real_time_factor")

    def __getitem__(self, signal: str) -> np.ndarray:
        try:
            return self.signals[signal]
        except KeyError:
            raise KeyError(f"no signal {signal!r}; recorded: {sorted(self.signals)}") from None

    @property
    def ok(self) -> bool:
        """True when the run reached its stop time."""
        return self.error is None


class Simulation:
    """A scenario made ready to run: components built, wiring checked.

    Parameters
    ----------
    scenario : Scenario
    out_dir : Path, optional
        Where ``signals.csv`` is streamed during the run and where :meth:`run` writes
        ``metrics.json`` and the plots. None keeps everything in memory.
    keep_in_memory : bool
        Keep every recorded row in memory for :meth:`results` (default True; the command
        line turns it off, so that a long run's memory stays flat: its metrics and plots
        come from observers that keep only what they need).
    plots : bool
        Write PNG plots at the end of :meth:`run` (only with ``out_dir``).
    allow_modules : iterable of path
        Folders whose modules the scenario's ``type`` keys may name, besides the
        project's own components and registered packages
        (:mod:`wmr_cosim.hosting.python_component`).

    Notes
    -----
    With ``out_dir``, the folder is the run's alone while it runs (a lock file; a second
    run on it is refused), ``metrics.json`` exists from the start with ``completed =
    false`` and is replaced in one step at the end. A Simulation is used by one thread
    at a time: a call while another thread is inside it raises ``RuntimeError``.
    """

    def __init__(self, scenario: Scenario, out_dir: Path | str | None = None,
                 keep_in_memory: bool = True, plots: bool = True,
                 allow_modules=()) -> None:
        self.scenario = scenario
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.plots = plots
        self._guard = threading.RLock()  # re-entered by run -> results -> close
        self._lock: OutputLock | None = None
        self._made_out_dir = False
        # Held until the results are final (wmr_cosim.hosting.blas says why and when).
        self._blas = blas.needed(scenario) and blas.one_thread()
        try:
            self.system = build_system(scenario, allow_modules)
        except BaseException:
            self._release_blas()
            raise
        try:
            keep = keep_in_memory or self.out_dir is None
            n_rec = len(self.system.recorded)
            check_output_size(scenario, n_rec if self.out_dir is not None else 0,
                              n_rec if keep else None)
            if self.out_dir is not None:
                self._made_out_dir = prepare_out_dir(self.out_dir)
                self._lock = OutputLock(self.out_dir)
                self._lock.acquire()
            self.observers = self._observers(keep)
            self.master = Master(self.system, list(self.observers.values()))
            if self.out_dir is not None:
                try:
                    write_json_atomic(self.out_dir / "metrics.json", {
                        "scenario": scenario.name, "completed": False, "error": None,
                        "note": "the run has not ended yet"}, reserve=METRICS_RESERVE)
                except OSError as exc:  # nothing ran yet: the folder is bad input
                    raise ScenarioError(str(self.out_dir / "metrics.json"), "",
                                        f"cannot be written ({exc}); expected an output "
                                        "folder with room for the results") from None
        except BaseException:
            self.system.terminate()
            if self._lock is not None:
                self._lock.release()
            self._release_blas()
            raise
        self._results: Results | None = None

    def _release_blas(self) -> None:
        if self._blas:
            self._blas = False
            blas.release()

    @contextlib.contextmanager
    def _exclusive(self):
        """One thread at a time inside this simulation."""
        if not self._guard.acquire(blocking=False):
            raise RuntimeError("this Simulation is in use by another thread; a Simulation "
                               "runs one step at a time: use one per thread")
        try:
            yield
        finally:
            self._guard.release()

    def _observers(self, keep: bool) -> dict[str, object]:
        """The observers of this run: the scenario's analyses; the CSV, the plot buffer
        and the in-memory rows as asked."""
        sc, system = self.scenario, self.system
        self.analyses: dict[str, Analysis] = make_analyses(sc.analyses, context_of(sc))
        obs: dict[str, object] = {f"analysis:{k}": a for k, a in self.analyses.items()}
        recorded = system.recorded_signals
        #: The signals of ``signals.png`` (output.plots.signals_to_plot), when plotting.
        self._generic_plot: list[str] = []
        if self.out_dir is not None:
            obs["csv"] = CsvWriter(self.out_dir / "signals.csv", recorded)
            if self.plots:
                from wmr_cosim.output.plots import signals_to_plot

                kinds = [system.kind_of(s) for s in recorded]
                self._generic_plot = signals_to_plot(recorded, kinds)
                wanted = dict.fromkeys(self._generic_plot)
                for a in self.analyses.values():
                    wanted.update(dict.fromkeys(a.plot_signals))
                obs["plots"] = PlotBuffer(list(wanted))
        if keep:
            obs["memory"] = MemoryRecorder(sc.n_ticks + 1, recorded)
        return obs

    @classmethod
    def from_file(cls, path: str | Path, overrides: list[str] | None = None,
                  **kwargs: Any) -> Simulation:
        """Load, check and build a scenario file (see :func:`wmr_cosim.load_scenario`)."""
        return cls(load_scenario(path, overrides), **kwargs)

    # -- stepping ------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Current simulation time (s)."""
        return self.master.time

    def initialize(self) -> None:
        """Initialise the components (done by the first step if not called)."""
        with self._exclusive(), keep_cwd():
            self.master.initialize()

    def step(self) -> float:
        """Advance one base step; return the new time (s).

        Raises :class:`ComponentError` when a component fails; the failure is kept
        (``results()`` reports it) and the simulation cannot be stepped further.
        """
        self.initialize()
        with self._exclusive():
            self.master.step()
            return self.master.time

    def run_until(self, t: float) -> float:
        """Advance to time ``t`` (s), at most the stop time; return the new time.

        Failures as for :meth:`step`.
        """
        self.initialize()
        with self._exclusive():
            self.master.run_until(t)
            return self.master.time

    def close(self) -> None:
        """Terminate the components and close ``signals.csv`` (also done by :meth:`run`
        and :meth:`results`); stepping afterwards raises ``RuntimeError``, and so does
        closing while another thread steps or runs this simulation."""
        with self._exclusive():
            self.master.close()
            self._release_blas()
            if self._lock is not None:
                self._lock.release()

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def get(self, signal: str) -> float:
        """Current value of ``component.variable``."""
        return self.master.get(signal)

    @property
    def signals(self) -> list[str]:
        """Names of all recorded signals."""
        return list(self.system.signals)

    # -- running to the end ----------------------------------------------------------
    def run(self, progress: bool | None = None, stream=None) -> Results:
        """Run to the stop time (or until a component fails) and collect the results.

        Parameters
        ----------
        progress : bool, optional
            Show a progress line; default: only when ``stream`` is a terminal.
        stream : file, optional
            Where the progress line goes (default ``sys.stderr``).
        """
        stream = stream if stream is not None else sys.stderr
        show = stream.isatty() if progress is None else progress
        reporter = _Progress(self.scenario, stream) if show else None
        with self._exclusive(), keep_cwd(), _stop_on_signals(self.master):
            self.master.run(reporter)
        if reporter is not None:
            reporter.done()
        return self.results()

    def results(self) -> Results:
        """The results so far (after :meth:`run`, the whole run); writes the files once.

        Raises ``RuntimeError`` while another thread steps or runs this simulation."""
        with self._exclusive():
            if self._results is None:
                self._results = self._final_results()
            return self._results

    def _final_results(self) -> Results:
        """Close the run, compute its metrics and write its files (once: see results)."""
        m = self.master
        try:
            m.close()  # results are final: close the CSV, terminate the components
        finally:
            self._release_blas()
            if self._lock is not None and self.out_dir is None:
                self._lock.release()
        sc = self.scenario
        memory = self.observers.get("memory")
        if memory is not None:
            time, signals = memory.arrays()
        else:
            time, signals = np.zeros(0), {}
        events = m.all_events()
        metrics: dict[str, Any] = {}
        for name, analysis in self.analyses.items():
            try:
                metrics.update(analysis.result(m))
            except Exception as exc:  # the results on disk matter more than a statistic
                metrics["metrics_error"] = f"[{name}]: {type(exc).__name__}: {exc}"
        metrics["settle_time"] = sc.settle_time
        metrics["wall_time_s"] = m.wall_time
        start = sc.start_time
        end = m.last_recorded if m.last_recorded is not None else start
        metrics["simulated_time_s"] = end - start
        metrics["real_time_factor"] = (end - start) / m.wall_time if m.wall_time > 0 else None
        metrics["ticks"] = m.n
        metrics["step_ms"] = _step_ms(m, self.system.components)
        metrics["events"] = events
        metrics["scenario"] = sc.name
        metrics["stop_time"] = sc.stop_time
        metrics["end_time"] = end
        metrics["completed"] = m.error is None and m.finished
        metrics["error"] = _describe(m.error, m.time) if m.error is not None else None
        metrics["rejected_steps"] = m.rejected_steps
        metrics["batch_stepping"] = m.batches
        metrics["algebraic_loops"] = [
            {"signals": lp.signals, "handled": sc.loops.mode} for lp in self.system.loops]
        stop = m.stop_request
        metrics["stop_request"] = None if stop is None else {
            "component": stop.component, "time": stop.time, "message": stop.message}
        metrics = jsonable(metrics)
        buffer = self.observers.get("plots")
        summary = tuple(k for a in self.analyses.values() for k in a.summary)
        res = Results(time=time, signals=signals, metrics=metrics,
                      error=metrics["error"], out_dir=self.out_dir,
                      plot_data=buffer.arrays() if buffer is not None else None,
                      **({"summary": tuple(dict.fromkeys(summary))} if summary else {}))
        if self.out_dir is not None:
            try:
                res.files = self._write(res)
            finally:
                self._lock.release()
        return res

    def discard(self) -> None:
        """Give up before running: terminate the components and remove ``signals.csv``
        (and the output folder, if this simulation created it and it is empty)."""
        with self._exclusive():
            self.master.close()
            self._release_blas()
            if self.out_dir is not None:
                for name in ("signals.csv", "metrics.json"):
                    (self.out_dir / name).unlink(missing_ok=True)
                if self._lock is not None:
                    self._lock.release()
                if self._made_out_dir:
                    try:
                        self.out_dir.rmdir()
                    except OSError:
                        pass  # not empty: someone else's files

    def _write(self, res: Results) -> list[Path]:
        out = self.out_dir
        out.mkdir(parents=True, exist_ok=True)
        files = [out / "signals.csv"]
        try:
            write_json_atomic(out / "metrics.json", res.metrics)
        except OSError as exc:
            if res.error is None:
                raise
            # A full disk fails the CSV first, then metrics.json: say both, run's first.
            raise OSError(exc.errno, f"{exc.strerror}; before that the run failed: "
                          f"{res.error}") from None
        files.append(out / "metrics.json")
        if res.plot_data is not None:
            files += self._plot(res, out)
        return files

    def _plot(self, res: Results, out: Path) -> list[Path]:
        """Every analysis' plots, then ``signals.png``; a failed plot is an event."""
        from wmr_cosim.output.plots import plot_signals

        time, signals = res.plot_data
        if len(time) < 2:
            return []
        title = self.scenario.name
        total: dict[str, int] = {}  # numeric recorded signals per component
        for s in self.system.recorded_signals:
            if self.system.kind_of(s) != "string":
                component = s.split(".", 1)[0]
                total[component] = total.get(component, 0) + 1
        generic = {s: signals[s] for s in self._generic_plot if s in signals}
        makers = [lambda a=a: a.plot(time, signals, out, title) for a in self.analyses.values()]
        makers.append(lambda: plot_signals(time, generic, out, title, total))
        files: list[Path] = []
        for make in makers:
            try:
                files += make()
            except Exception as exc:  # a plot is not worth the results already written
                res.metrics["events"].append({
                    "time": res.metrics["end_time"], "component": "master",
                    "kind": "plot_failed", "message": f"{type(exc).__name__}: {exc}"})
                write_json_atomic(self.out_dir / "metrics.json", res.metrics)
        return files


def _step_ms(master: Master, components) -> dict[str, dict[str, float]]:
    """Median and 99th percentile of each component's measured step times (ms)."""
    out = {}
    for name in components:
        st = master.step_times(name)
        if st.size:
            out[name] = {"median": float(np.median(st) * 1e3),
                         "p99": float(np.percentile(st, 99) * 1e3)}
    return out


def run_scenario(path: str | Path, out_dir: str | Path | None = None,
                 overrides: list[str] | None = None, progress: bool | None = None,
                 keep_in_memory: bool = True, plots: bool = True,
                 allow_modules=(), on_ready=None, progress_stream=None) -> Results:
    """Load, run and write one scenario; the function behind ``wmr-cosim run``.

    ``out_dir`` defaults to ``results/<scenario name>`` (the name made safe as a folder
    name). ``on_ready(sim)``, if given, is called once the simulation is built, before
    its initialisation (the supervisor's hook: initialisation runs the FMUs' code).

    Raises
    ------
    ScenarioError
        For bad input, found before the run: the scenario, the output folder, and a
        component that cannot be initialised with the scenario's parameters (an FMU
        refusing ``m_c = -1`` in initialisation mode, say). A crash of an FMU's process
        or a stop (Ctrl-C, SIGTERM) during initialisation, and failures after it, do not
        raise: the run stops, and its results so far are written.
    """
    scenario = load_scenario(path, overrides)
    out = Path(out_dir) if out_dir is not None else default_out_dir(scenario.name)
    sim = Simulation(scenario, out, keep_in_memory=keep_in_memory, plots=plots,
                     allow_modules=allow_modules)
    if on_ready is not None:
        on_ready(sim)
    try:
        sim.initialize()
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: an interrupted run, said so
        sim.master.record_failure(exc)
        return sim.results()
    except ComponentError as exc:
        if getattr(exc, "crashed", False):  # native code died: not bad input, a failed run
            sim.master.record_failure(exc)
            return sim.results()
        sim.discard()
        spec = scenario.components.get(exc.component)
        key = f"components.{exc.component}" if spec is not None else ""
        if spec is not None and spec.parameters:
            key += ".parameters"
        raise ScenarioError(scenario.source, key, f"component {exc.component!r} could not be "
                            f"initialised: {exc.message}") from None
    return sim.run(progress, progress_stream)


@contextlib.contextmanager
def _stop_on_signals(master: Master):
    """Turn Ctrl-C and SIGTERM into a stop at the next tick boundary while the master
    runs, so that no row is half-recorded; a second signal interrupts at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if master.stop_requested:
            raise KeyboardInterrupt(master.stop_requested)
        master.stop_requested = f"interrupted by {signal.Signals(signum).name}"
        child.STOP.set()  # an FMU's process busy in a step is killed within half a second

    child.STOP.clear()
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        child.STOP.clear()


def _describe(error: BaseException, t: float) -> str:
    """The failure that stopped a run, as one line."""
    if isinstance(error, KeyboardInterrupt):
        return f"interrupted at t = {t:.6g} s; the results so far are written"
    return str(error) or type(error).__name__


class _Progress:
    """A one-line progress display on a stream, shown once a run takes over a second."""

    def __init__(self, scenario: Scenario, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.start = _time.perf_counter()
        self.t0 = scenario.start_time
        self.span = scenario.stop_time - scenario.start_time
        self.shown = False
        self.last = 0.0

    def __call__(self, t: float) -> None:
        now = _time.perf_counter()
        if now - self.start < 1.0 or now - self.last < 0.2:
            return
        self.last = now
        frac = (t - self.t0) / self.span
        bar = "#" * int(30 * frac)
        rate = (t - self.t0) / (now - self.start)
        self.stream.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  t = {t:8.2f} s  "
                          f"({rate:6.1f}x real time)")
        self.stream.flush()
        self.shown = True

    def done(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
