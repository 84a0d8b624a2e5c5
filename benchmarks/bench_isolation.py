"""The cost of running the plant FMU in a process of its own (``isolation = "process"``).

The built-in ``WMR`` FMU (paper case 1 plant parameters, 0.02 s steps, the open-loop
voltage schedule of :mod:`.bench_master`) is stepped ``n_steps`` times by the
orchestrator (:class:`wmr_cosim.Simulation`, in-memory recording) three ways:

- ``in_process``: ``isolation = "none"`` (the master's C batch stepper steps it);
- ``fast``: ``isolation = "process"`` with the shared-memory step channel
  (:mod:`wmr_cosim.hosting.fmi.host`: the master's C batch stepper posts each step's request,
  the child's C loop answers it, the parent waits in C, spinning while that pays and
  asleep on a futex otherwise);
- ``pipe``: the same child with ``WMR_COSIM_NO_FAST_IPC=1``: one pipe round trip per
  step through Python on both sides (the fallback, and what isolation cost before).

Only the master's run loop is timed (``Master.wall_time``), per step. The overhead of
isolation is ``fast - in_process`` per step. Then paper case 1 (60 s; 10 s with
``quick``) with the plant isolated (``--set components.plant.isolation="process"``)
gives the real-time factor of a closed loop whose plant runs in its own process, next to
the same case in-process. The repetitions of all variants are interleaved so that a slow
phase of a shared machine hits them alike; figures are medians, with the spread (min and
max over the repetitions) beside them. The notes give the load average and how the fast
channel's waits ended (answers seen while spinning, seen late after a descheduled spin,
or after a sleep): on a machine with fewer free cores than the two processes need,
spinning stops paying and the channel sleeps, which costs a futex wake-up per step.
Each repetition also records the share of the machine's CPU time stolen meanwhile
(:func:`.common.steal_share`): on a virtual machine whose host is busy, a process woken
on an idle virtual CPU waits for the host to run that CPU, and this wait, tens to
hundreds of microseconds, falls on every sleep of the channel. The notes set each
repetition's figures beside its stolen share, with the medians over the quiet ones.

Run alone: ``python -m wmr_benchmarks.bench_isolation [--repeat N] [--quick]``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from .bench_master import scenario_text as master_scenario
from .common import cpu_ticks, figure, main_for, median, scenario_path, steal_share

TARGET_OVERHEAD_US = 15.0   # isolated (fast path) - in-process, per plant step
TARGET_CASE1_RTF = 100.0    # paper case 1 with the plant isolated
#: Below this share of stolen CPU time a repetition counts as taken on a quiet host.
QUIET_STEAL = 0.05
MODES = ("in_process", "fast", "pipe")
_ENV = "WMR_COSIM_NO_FAST_IPC"


def scenario_text(n_steps: int, isolation: str) -> str:
    """TOML of the open-loop scenario (``Schedule`` driver -> built-in WMR FMU)."""
    return master_scenario("wmr", n_steps, name="bench_isolation",
                           plant={"isolation": isolation})


class _Pipe:
    """Within the block, isolated FMUs step through the pipe (the fallback)."""

    def __init__(self, on: bool) -> None:
        self.on = on
        self.saved: str | None = None

    def __enter__(self) -> None:
        self.saved = os.environ.get(_ENV)
        if self.on:
            os.environ[_ENV] = "1"
        else:
            os.environ.pop(_ENV, None)

    def __exit__(self, *exc) -> None:
        if self.saved is None:
            os.environ.pop(_ENV, None)
        else:
            os.environ[_ENV] = self.saved


def _plant_backend(sim) -> Any:
    """The plant's backend (:class:`wmr_cosim.hosting.fmi.host.ProcessBackend` when isolated),
    taken after initialisation: the component lets go of it when the run ends."""
    return getattr(sim.system.components["plant"], "backend", None)


def _channel(backend) -> dict[str, Any]:
    """How the plant exchanged: ``ipc`` and the parent's wait counts."""
    out: dict[str, Any] = {"ipc": getattr(backend, "ipc", "in-process")}
    waits = getattr(backend, "ipc_waits", None)
    if waits is not None:
        out["waits"] = waits
    if getattr(backend, "ipc_note", None):
        out["note"] = backend.ipc_note
    return out


def _mean_wake(waits: list[dict[str, Any]], side: str) -> str:
    """The mean wake-up after a sleep over runs' wait counts (``side``: ``""`` for the
    parent, ``"child_"``), as text."""
    slept = sum(w[f"{side}slept"] for w in waits)
    if not slept:
        return "none"
    total = sum(w[f"{side}wake_us"] * w[f"{side}slept"] for w in waits)
    return f"{total / slept:.0f} us on average"


def time_open_loop(scenario: Path, mode: str) -> tuple[float, dict[str, Any]]:
    """Seconds of the run loop of ``scenario`` in ``mode`` (see :data:`MODES`), and how
    the plant exchanged."""
    from wmr_cosim import Simulation

    with _Pipe(mode == "pipe"):
        sim = Simulation.from_file(scenario, plots=False)
        sim.initialize()
        backend = _plant_backend(sim)
        res = sim.run(progress=False)
    if not res.ok:
        raise RuntimeError(f"{mode} run failed: {res.error}")
    return sim.master.wall_time, _channel(backend)


def time_case1(stop_time: float, isolated: bool) -> tuple[float, float, dict[str, Any]]:
    """Paper case 1 run loop: ``(wall s, simulated s, channel)``, the plant isolated or
    not."""
    from wmr_cosim import Simulation, load_scenario

    overrides = [f"simulation.stop_time={stop_time!r}",
                 f'components.plant.isolation="{"process" if isolated else "none"}"']
    with _Pipe(False):
        sim = Simulation(load_scenario(scenario_path("paper_case1"), overrides), plots=False)
        sim.initialize()
        backend = _plant_backend(sim)
        res = sim.run(progress=False)
    if not res.ok:
        raise RuntimeError(f"paper case 1 failed: {res.error}")
    sc = sim.scenario
    return sim.master.wall_time, sc.stop_time - sc.start_time, _channel(backend)


def _spread(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "max": max(values)}


def run(repeat: int = 5, quick: bool = False, n_steps: int | None = None) -> dict[str, Any]:
    """Measure every variant ``repeat`` times, interleaved.

    Parameters
    ----------
    repeat : int
        Repetitions (figures are medians).
    quick : bool
        600 open-loop steps instead of 3000, and case 1 over 10 s instead of 60 s.
    n_steps : int, optional
        Number of 0.02 s open-loop steps (overrides ``quick``).

    Returns
    -------
    dict
        ``figures``, ``per_step_us`` (mode -> list over the repetitions), ``case1_rtf``
        (``isolated`` / ``in_process`` -> lists), ``notes``.
    """
    n = n_steps or (600 if quick else 3000)
    stop = 10.0 if quick else 60.0
    notes: list[str] = []
    load_before = os.getloadavg()
    work = Path(tempfile.mkdtemp(prefix="wmr-bench-isolation-"))
    per_step: dict[str, list[float]] = {m: [] for m in MODES}
    rtf: dict[str, list[float]] = {"isolated": [], "in_process": []}
    channels: dict[str, list[dict[str, Any]]] = {m: [] for m in (*MODES, "case1")}
    steal: list[float | None] = []  # share of CPU time stolen during each repetition
    try:
        scenarios = {m: work / f"{m}.toml" for m in MODES}
        for m, path in scenarios.items():
            path.write_text(scenario_text(n, "none" if m == "in_process" else "process"))
        for m in MODES:  # warm-up: first loads, first compilation of host_loop.c
            time_open_loop(scenarios[m], m)
        for _ in range(max(1, repeat)):
            ticks0 = cpu_ticks()
            for m in MODES:
                wall, channel = time_open_loop(scenarios[m], m)
                per_step[m].append(1e6 * wall / n)
                channels[m].append(channel)
            for isolated in (True, False):
                wall, sim_s, channel = time_case1(stop, isolated)
                rtf["isolated" if isolated else "in_process"].append(sim_s / wall)
                if isolated:
                    channels["case1"].append(channel)
            steal.append(steal_share(ticks0, cpu_ticks()))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    load_after = os.getloadavg()
    for m in ("fast", "pipe"):
        used = {c["ipc"] for c in channels[m]}
        want = "shared-memory" if m == "fast" else "pipe"
        if used != {want}:
            notes.append(f"{m}: the plant exchanged through {sorted(used)}, not {want!r} "
                         f"({channels[m][-1].get('note')})")
    for label, key in (("open loop", "fast"), ("case 1", "case1")):
        waits = [c["waits"] for c in channels[key] if "waits" in c]
        if waits:
            n_ = {k: sum(w[k] for w in waits) for k in waits[0]}
            parent, child = _mean_wake(waits, ""), _mean_wake(waits, "child_")
            notes.append(
                f"fast channel, {label}, over all runs: the parent saw {n_['spun']} answers "
                f"while spinning ({n_['late']} of them late) and {n_['slept']} after a "
                f"sleep (its wake-ups: {parent}); the child saw {n_['child_spun']} "
                f"requests while spinning ({n_['child_late']} late) and "
                f"{n_['child_slept']} after a sleep (its wake-ups: {child}); the two "
                f"shared one CPU for {n_['together']} answers (moved to it "
                f"{n_['moves']} times). A "
                "wake-up is the time from the other side's post to the sleeper running "
                "again: a property of the machine (tens of us when a CPU has to come out "
                "of idle), and what each sleep adds to a step")
    notes.append("load average (1, 5, 15 min) before: "
                 + ", ".join(f"{x:.2f}" for x in load_before) + "; after: "
                 + ", ".join(f"{x:.2f}" for x in load_after)
                 + f"; cores usable: {len(os.sched_getaffinity(0))}")
    med = {m: median(v) for m, v in per_step.items()}
    overhead = [f - i for f, i in zip(per_step["fast"], per_step["in_process"])]
    notes += _steal_notes(steal, overhead, rtf["isolated"])
    overhead_pipe = [q - i for q, i in zip(per_step["pipe"], per_step["in_process"])]
    figures = {
        "isolation_steps": figure(n, "steps"),
        "isolation_in_process_us_per_step": figure(med["in_process"], "us",
                                                   **_spread(per_step["in_process"])),
        "isolation_fast_us_per_step": figure(med["fast"], "us", **_spread(per_step["fast"])),
        "isolation_pipe_us_per_step": figure(med["pipe"], "us", **_spread(per_step["pipe"])),
        "isolation_overhead_us_per_step": figure(median(overhead), "us",
                                                 ("<=", TARGET_OVERHEAD_US),
                                                 **_spread(overhead)),
        "isolation_pipe_overhead_us_per_step": figure(median(overhead_pipe), "us",
                                                      **_spread(overhead_pipe)),
        "isolation_case1_simulated_s": figure(stop, "s"),
        "isolation_case1_realtime_factor": figure(median(rtf["isolated"]), "x",
                                                  (">=", TARGET_CASE1_RTF),
                                                  **_spread(rtf["isolated"])),
        "isolation_case1_in_process_realtime_factor": figure(median(rtf["in_process"]), "x",
                                                             **_spread(rtf["in_process"])),
    }
    if all(x is not None for x in steal):
        figures["isolation_cpu_steal_percent"] = figure(100 * median(steal), "%",
                                                        min=100 * min(steal),
                                                        max=100 * max(steal))
    return {"figures": figures, "per_step_us": per_step, "case1_rtf": rtf, "steal": steal,
            "notes": notes}


def _steal_notes(steal: list[float | None], overhead: list[float],
                 rtf: list[float]) -> list[str]:
    """Notes that set each repetition's overhead (us per step) and isolated case 1
    real-time factor beside the share of CPU time stolen meanwhile (``steal``, 0..1 or
    None where ``/proc/stat`` is missing), and the medians over the quiet ones."""
    if any(x is None for x in steal):
        return ["CPU time stolen: not known here (no /proc/stat)"]
    each = "; ".join(f"{o:.1f} us, {r:.0f}x at {100 * x:.1f} %"
                     for o, r, x in zip(overhead, rtf, steal))
    quiet = [i for i, x in enumerate(steal) if x < QUIET_STEAL]
    text = ("per repetition, the overhead per step and case 1 isolated, beside the share "
            f"of CPU time stolen meanwhile (the host ran something else): {each}. ")
    if quiet:
        text += (f"Over the {len(quiet)} of {len(steal)} repetitions with under "
                 f"{100 * QUIET_STEAL:.0f} % stolen: overhead "
                 f"{median([overhead[i] for i in quiet]):.1f} us per step, case 1 isolated "
                 f"{median([rtf[i] for i in quiet]):.0f}x (the targets' figures above are "
                 "over every repetition)")
    else:
        text += (f"No repetition had under {100 * QUIET_STEAL:.0f} % stolen: the figures "
                 "were all taken while the host was slow to run this machine's CPUs")
    return [text]


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_isolation``."""
    main_for("bench_isolation", run, argv)


if __name__ == "__main__":
    main()
