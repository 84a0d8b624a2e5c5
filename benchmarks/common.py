"""Helpers shared by the benchmark modules: timing, statistics, machine description."""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any


def scenario_path(name: str) -> Path:
    """The file of a shipped scenario (``paper_case1``), wherever the project is installed."""
    from wmr_cosim.scenario.schema import find_scenario

    path = find_scenario(name)
    if not path.exists():
        raise FileNotFoundError(f"no shipped scenario {name!r}")
    return path

#: Distributions whose versions decide the figures; missing ones are reported as None.
VERSIONED = ("numpy", "scipy", "fmpy", "clarabel", "qpsolvers", "osqp", "daqp", "proxsuite",
             "libcosimpy")


def median(values: Sequence[float]) -> float:
    """Median of a non-empty sequence (same unit as the values)."""
    return float(statistics.median(values))


def percentile(values: Sequence[float], p: float) -> float:
    """The ``p``-th percentile (0..100) with linear interpolation, as numpy's default."""
    xs = sorted(values)
    if not xs:
        raise ValueError("percentile of an empty sequence")
    k = (len(xs) - 1) * p / 100.0
    lo = math.floor(k)
    hi = min(lo + 1, len(xs) - 1)
    return float(xs[lo] + (xs[hi] - xs[lo]) * (k - lo))


def time_per_call(fn: Callable[[], Any], number: int, repeat: int) -> list[float]:
    """Seconds per call of ``fn``, one mean over ``number`` calls for each of ``repeat`` rounds.

    A mean over a batch is used for calls of microseconds, where one ``perf_counter``
    pair would cost as much as the call; the rounds give the spread.
    """
    out = []
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - start) / number)
    return out


def cpu_ticks(stat: str = "/proc/stat") -> tuple[int, int] | None:
    """``(stolen, total)`` CPU time of the whole machine so far, in clock ticks, from the
    first line of ``stat`` (Linux's ``/proc/stat``); None where there is no such file or
    line.

    Stolen time is time a virtual machine's CPUs were ready to run while the host ran
    something else (other guests, its own work): a load the benchmarks cannot see in
    their own processes and cannot avoid.
    """
    try:
        with open(stat) as f:
            fields = f.readline().split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    # user nice system idle iowait irq softirq steal [guest guest_nice, counted in user]
    try:
        ticks = [int(x) for x in fields[1:9]]
    except ValueError:
        return None
    return ticks[7], sum(ticks)


def steal_share(before: tuple[int, int] | None,
                after: tuple[int, int] | None) -> float | None:
    """Fraction (0..1) of the machine's CPU time stolen between two :func:`cpu_ticks`
    readings; None when either is missing or no tick passed."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])


def cpu_model() -> str:
    """CPU model name from ``/proc/cpuinfo`` (or :func:`platform.processor`)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict[str, Any]:
    """Description of the machine and software the figures were taken on."""
    versions = {}
    for dist in VERSIONED:
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    try:
        load = list(os.getloadavg())
    except (AttributeError, OSError):
        load = None
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "load_average": load,
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": versions,
    }


def figure(value: float, unit: str, target: tuple[str, float] | None = None,
           **extra: Any) -> dict[str, Any]:
    """One reported figure: ``value`` in ``unit`` and, optionally, a target
    ``(">=" or "<=", bound)`` with its PASS/MISS verdict."""
    out: dict[str, Any] = {"value": float(value), "unit": unit}
    if target is not None:
        op, bound = target
        ok = value >= bound if op == ">=" else value <= bound
        out["target"] = {"op": op, "value": float(bound)}
        out["status"] = "PASS" if ok else "MISS"
    out.update(extra)
    return out


def dump(result: dict[str, Any]) -> None:
    """Print a module's result as JSON (for ``python -m wmr_benchmarks.bench_x``)."""
    print(json.dumps(result, indent=2, default=float))


def main_for(module: str, run: Callable[[int, bool], dict[str, Any]],
             argv: list[str] | None = None) -> None:
    """Command line shared by the ``python -m wmr_benchmarks.<module>`` entry points.

    Parses ``--repeat N`` and ``--quick``, runs ``run(repeat, quick)`` and prints the
    result as JSON.
    """
    import argparse

    p = argparse.ArgumentParser(prog=f"python -m wmr_benchmarks.{module}")
    p.add_argument("--repeat", type=int, default=5, help="repetitions per measurement")
    p.add_argument("--quick", action="store_true", help="fewer repetitions, shorter runs")
    a = p.parse_args(argv)
    dump(run(a.repeat, a.quick))
