"""Systems of many FMUs: N WMR plants driven open loop, our master against libcosim.

For N = 1, 8, 32, 128 (quick: 1, 8, 32) copies of ``WMR.fmu`` (each with its own input
voltages and start position, 0.02 s steps, 10 s; quick: 2 s) every measurement runs in a
fresh child process, so that set-up includes what a user's first run pays (extracting
the FMU, loading its library, instantiating and initialising every copy):

- ``ours``: :class:`wmr_cosim.Simulation` with every output recorded in memory, on one
  thread (``workers = 1``) and with the default (``workers = "auto"``: up to one thread
  per core from 8 FMUs on);
- ``libcosim``: libcosim (OSP) through ``libcosimpy``, the same FMU file and start values,
  one ``simulate_until`` to the end (its thread pool steps the slaves in parallel), with
  no observer (the target's baseline: it reads no outputs while it runs) and with a
  last-value observer (which reads every variable each step, closer to our recorder).

Set-up is from the imports done to ready to step (ours: scenario, build, initialise;
libcosim: execution, slaves, start values, whose initialisation then happens inside the
first step and so counts against libcosim's run time); the imports are reported apart.
The figures are per plant step (run wall time / (N steps)); the repetitions of the peers
are interleaved.

Run alone: ``python -m wmr_benchmarks.bench_many [--repeat N] [--quick]``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path
from typing import Any

from .common import figure, main_for, median

TARGET_RATIO = 0.8        # ours <= 0.8x libcosim per plant step, N >= 32
TARGET_SETUP_RATIO = 1.0  # set-up no slower than libcosim's
H = 0.02
SIZES = (1, 8, 32, 128)
QUICK_SIZES = (1, 8, 32)


def inputs(i: int) -> dict[str, float]:
    """Start values of plant ``i``: voltages (V) and start position (m)."""
    return {"u_r": 6.0 + 0.01 * i, "u_l": 5.0 - 0.01 * i, "y0": float(i)}


def scenario_text(n: int, stop_time: float, workers: str | int) -> str:
    """TOML of ``n`` open-loop WMR plants."""
    w = f'"{workers}"' if isinstance(workers, str) else str(workers)
    lines = [f'name = "many{n}"', "[simulation]", f"stop_time = {stop_time!r}",
             f"base_step = {H!r}", f"workers = {w}"]
    for i in range(n):
        vals = ", ".join(f"{k} = {v!r}" for k, v in inputs(i).items())
        lines += [f"[components.p{i}]", 'fmu = "wmr"', f"step = {H!r}",
                  f"parameters = {{ {vals} }}"]
    return "\n".join(lines) + "\n"


OURS_CHILD = textwrap.dedent(r'''
    import json, sys, time
    t0 = time.perf_counter()
    from wmr_cosim import Simulation
    # what the run will import anyway (the engine imports lazily), so that set-up is
    # work, as libcosimpy's import loads all of libcosim
    import fmpy.fmi2, fmpy.model_description, lxml.etree, numpy
    import wmr_cosim.hosting.fmi.fmi2, wmr_cosim.hosting.fmi.native  # noqa: E401
    import wmr_cosim.master.algorithm, wmr_fmus.build  # noqa: E401
    import wmr_cosim.master.system
    imports = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim = Simulation.from_file(sys.argv[1], plots=False)
    sim.initialize()
    setup = time.perf_counter() - t0
    res = sim.run(progress=False)
    if not res.ok:
        raise SystemExit(f"run failed: {res.error}")
    n = int(sys.argv[2])
    batches = res.metrics["batch_stepping"]
    print(json.dumps({"import_s": imports, "setup_s": setup, "run_s": sim.master.wall_time,
                      "threads": batches[0]["threads"] if batches else 0,
                      "final": [float(res[f"p{i}.x"][-1]) for i in (0, n - 1)]}))
''')

LIBCOSIM_CHILD = textwrap.dedent(r'''
    import json, sys, time
    t0 = time.perf_counter()
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    imports = time.perf_counter() - t0
    t0 = time.perf_counter()
    fmu, spec = sys.argv[1], json.loads(sys.argv[2])
    log_output_level(CosimLogLevel.ERROR)
    h_ns = int(round(spec["h"] * 1e9))
    ex = CosimExecution.from_step_size(h_ns)
    obs = CosimObserver.create_last_value()
    if spec["observer"]:
        ex.add_observer(obs)
    idx, vr = [], None
    for i, start in enumerate(spec["starts"]):
        k = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name=f"p{i}"))
        if vr is None:
            vr = {v.name.decode(): v.reference for v in ex.slave_variables(k)}
        for name, value in start.items():
            assert ex.real_initial_value(k, vr[name], value), name
        idx.append(k)
    setup = time.perf_counter() - t0
    start = time.perf_counter()
    assert ex.simulate_until(spec["steps"] * h_ns)
    run = time.perf_counter() - start
    # without an observer nothing was read: only the observed run's end is compared
    final = [obs.last_real_values(idx[i], [vr["x"]])[0] for i in (0, len(idx) - 1)] \
        if spec["observer"] else []
    print(json.dumps({"import_s": imports, "setup_s": setup, "run_s": run, "final": final}))
''')


ROBOTS_CHILD = textwrap.dedent(r'''
    import json, sys
    from wmr_cosim import Simulation, load_scenario
    from wmr_cosim.scenario.schema import find_scenario
    sim = Simulation(load_scenario(find_scenario("eight_robots"), json.loads(sys.argv[1])),
                     plots=False)
    res = sim.run(progress=False)
    if not res.ok:
        raise SystemExit(f"run failed: {res.error}")
    print(json.dumps({"rtf": res.metrics["real_time_factor"],
                      "mse_position_robot0": res.metrics["mse_position"]}))
''')


def run_robots(repeat: int = 1, quick: bool = False) -> dict[str, Any]:
    """The eight-robot scenario's real-time factor: controllers in processes of their own
    with ``workers = 1`` (one step after the other) and ``workers = 2`` (two at once), and
    all in this process.

    Returns
    -------
    dict
        ``figures`` and ``rows`` (the medians).
    """
    stop = 5.0 if quick else 20.0
    base = [f"simulation.stop_time={stop!r}"]
    in_process = [f'components.controller{i}.isolation="none"' for i in range(8)]
    configs = {"workers1": base + ["simulation.workers=1"],
               "workers2": base + ["simulation.workers=2"],
               "in_process": base + ["simulation.workers=1", *in_process]}
    got: dict[str, list[dict]] = {k: [] for k in configs}
    for _ in range(max(1, repeat)):
        for label, overrides in configs.items():
            r = _child([ROBOTS_CHILD, json.dumps(overrides)])
            if "error" in r:
                raise RuntimeError(f"eight robots, {label}: {r['error']}")
            got[label].append(r)
    row = {f"{k}_rtf": median([g["rtf"] for g in v]) for k, v in got.items()}
    row["simulated_s"] = stop
    mse = {g["mse_position_robot0"] for v in got.values() for g in v}
    figures = {f"robots8_rtf_{k}": figure(row[f"{k}_rtf"], "x") for k in configs}
    figures["robots8_distinct_mse_robot0"] = figure(len(mse), "values")
    return {"figures": figures, "rows": [row]}


def _child(args: list[str]) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-c", *args], capture_output=True, text=True,
                          timeout=900)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["failed"]
        return {"error": tail[0]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _have_libcosim() -> bool:
    import importlib.util

    return importlib.util.find_spec("libcosimpy") is not None


def run(repeat: int = 3, quick: bool = False) -> dict[str, Any]:
    """Measure ours (1 thread, auto) and libcosim for every N, ``repeat`` times.

    Returns
    -------
    dict
        ``figures``, ``rows`` (one per N: medians in s and us per plant step), ``notes``.
    """
    from wmr_fmus.build import ensure_fmu

    sizes = QUICK_SIZES if quick else SIZES
    stop = 2.0 if quick else 10.0
    steps = int(round(stop / H))
    fmu = str(Path(ensure_fmu("wmr")).resolve())
    libcosim = _have_libcosim()
    notes: list[str] = []
    if not libcosim:
        notes.append("libcosimpy is not installed: the libcosim columns are missing "
                     "(pip install libcosimpy, or the bench extra)")
    rows, figures = [], {}
    with tempfile.TemporaryDirectory(prefix="wmr-bench-many-") as work:
        for n in sizes:
            paths = {}
            for label, workers in (("ours_1", 1), ("ours_auto", "auto")):
                p = Path(work) / f"many{n}-{label}.toml"
                p.write_text(scenario_text(n, stop, workers))
                paths[label] = str(p)
            spec = {"h": H, "steps": steps, "starts": [inputs(i) for i in range(n)]}
            samples: dict[str, list[dict]] = {k: [] for k in (
                "ours_1", "ours_auto", "libcosim", "libcosim_observed")}
            for _ in range(max(1, repeat)):
                for label in ("ours_1", "ours_auto"):
                    r = _child([OURS_CHILD, paths[label], str(n)])
                    if "error" in r:
                        raise RuntimeError(f"N = {n}, {label}: {r['error']}")
                    samples[label].append(r)
                for label, observer in (("libcosim", False), ("libcosim_observed", True)):
                    if not libcosim:
                        break
                    r = _child([LIBCOSIM_CHILD, fmu, json.dumps({**spec,
                                                                 "observer": observer})])
                    if "error" in r:
                        notes.append(f"libcosim failed at N = {n}: {r['error']}")
                        libcosim = False
                    else:
                        samples[label].append(r)
            row: dict[str, Any] = {"N": n, "threads_auto": samples["ours_auto"][0]["threads"]}
            for label, got in samples.items():
                if not got:
                    continue
                row[f"{label}_import_s"] = median([g["import_s"] for g in got])
                row[f"{label}_setup_s"] = median([g["setup_s"] for g in got])
                row[f"{label}_us_per_plant_step"] = \
                    1e6 * median([g["run_s"] for g in got]) / (n * steps)
            ours = row["ours_auto_us_per_plant_step"]
            figures[f"many_N{n}_ours_us_per_plant_step"] = figure(ours, "us")
            figures[f"many_N{n}_ours_1thread_us_per_plant_step"] = figure(
                row["ours_1_us_per_plant_step"], "us")
            figures[f"many_N{n}_setup_s"] = figure(row["ours_auto_setup_s"], "s")
            if samples["libcosim"] and samples["libcosim_observed"]:
                final = samples["ours_auto"][0]["final"]
                row["max_abs_diff_final_x_m"] = max(
                    abs(a - b) for a, b in zip(final, samples["libcosim_observed"][0]["final"]))
                row["ratio_vs_libcosim"] = ours / row["libcosim_us_per_plant_step"]
                row["ratio_vs_libcosim_observed"] = \
                    ours / row["libcosim_observed_us_per_plant_step"]
                row["setup_ratio_vs_libcosim"] = \
                    row["ours_auto_setup_s"] / row["libcosim_setup_s"]
                figures[f"many_N{n}_libcosim_us_per_plant_step"] = figure(
                    row["libcosim_us_per_plant_step"], "us")
                figures[f"many_N{n}_libcosim_observed_us_per_plant_step"] = figure(
                    row["libcosim_observed_us_per_plant_step"], "us")
                figures[f"many_N{n}_libcosim_setup_s"] = figure(row["libcosim_setup_s"], "s")
                target = ("<=", TARGET_RATIO) if n >= 32 else None
                figures[f"many_N{n}_ratio_vs_libcosim"] = figure(
                    row["ratio_vs_libcosim"], "x", target)
                figures[f"many_N{n}_setup_ratio_vs_libcosim"] = figure(
                    row["setup_ratio_vs_libcosim"], "x", ("<=", TARGET_SETUP_RATIO))
                figures[f"many_N{n}_max_abs_diff_final_x"] = figure(
                    row["max_abs_diff_final_x_m"], "m")
            rows.append(row)
    notes.append("many FMUs: the ratio is ours (workers = \"auto\", every output recorded) "
                 "over libcosim's simulate_until with no observer (it reads nothing while "
                 "it runs); *_libcosim_observed_* adds a last-value observer; set-up "
                 "excludes the imports (reported in rows)")
    robots = run_robots(1 if quick else max(1, repeat), quick)
    figures.update(robots["figures"])
    notes.append("eight robots (scenarios/eight_robots.toml, "
                 f"{robots['rows'][0]['simulated_s']:g} s): real-time factor with the "
                 "controllers in processes of their own, workers = 1 and 2, and all in "
                 "one process; robots8_distinct_mse_robot0 = 1 means every configuration "
                 "gave the same result")
    return {"figures": figures, "rows": rows, "robots": robots["rows"], "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_many``."""
    main_for("bench_many", run, argv)


if __name__ == "__main__":
    main()
