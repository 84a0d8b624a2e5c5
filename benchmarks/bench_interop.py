"""Interoperability: paper case 1 in each co-simulation master, and the controller as
an FMU against the in-process controller.

- **Case 1 in each master.** ``wmr-cosim export-ssp`` writes case 1 with every component
  an FMU (single rate: every FMU at 0.02 s, the exported NMPC sampling every 0.1 s), once;
  then :func:`wmr_experiments.crosscheck.crosscheck` runs it in our master (Jacobi, FMUs
  in this process), libcosim, FMPy's SSP simulation and ecos (where it loads). Each
  figure is the wall time of the whole run inside that master: loading the FMUs,
  initialising (which builds the NMPC's fuzzy model, a few seconds), simulating (the
  in-process scenario's figures are the ``case1`` section's). The cross-check's
  verdicts are notes. Quick mode: 2 s simulated, one repetition.
- **Controller step as an FMU.** The exported NMPC, loaded through FMPy's ``FMU2Slave``
  in this process, and the in-process :class:`wmr_components.nmpc.NMPCController` with the
  same parameters are fed the same plant states (those our master recorded in the run
  above) at the controller's instants (open loop), sample by sample in turn; per
  controller step, ``setReal + doStep + getReal`` against
  ``set_inputs + do_step + get_outputs``. Medians over the samples; the difference is
  what the FMU layer (FMI C calls, PythonFMU's calls back into Python, the runtime's
  sample grid) costs per step. Quick mode: 2 s of samples (the first ones, where the
  controller saturates and its QP fast path is still being checked).

No targets: these are figures to read, not to pass.

Run alone: ``python -m wmr_benchmarks.bench_interop [--repeat N] [--quick]``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

from .common import figure, main_for, median, scenario_path

#: Masters timed on case 1.
MASTERS = ("ours-jacobi", "libcosim", "fmpy", "ecospy")


def _case1_masters(ssp: Path, stop: float, work: Path) -> dict[str, Any]:
    from wmr_experiments.crosscheck import crosscheck

    report = crosscheck(ssp, masters=list(MASTERS), out=work / "xcheck", stop_time=stop)
    return report


def _controller_steps(ssp: Path, trace: Path, work: Path) -> dict[str, float]:
    """Per-step wall times (s) of the NMPC as an FMU and in-process, same inputs: the
    plant states that ``trace`` (a cross-check run's ``.npz``) recorded."""
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from wmr_components.nmpc import NMPCController

    from wmr_experiments.export_fmu import EXPORT_DIR

    fmu = work / "controller.fmu"
    if not fmu.exists():
        with zipfile.ZipFile(ssp) as zf:
            fmu.write_bytes(zf.read("resources/controller.fmu"))
    with zipfile.ZipFile(fmu) as zf:
        export = json.loads(zf.read(f"resources/{EXPORT_DIR}/export.json"))
    T = export["sample_step"]
    k = round(T / 0.02)
    names = ("x", "y", "theta", "v", "omega")
    with np.load(trace) as z:
        states = np.stack([z[f"plant.{n}"][::k] for n in names], axis=1)
    times = [i * T for i in range(len(states))]

    comp = NMPCController(**export["parameters"])
    comp.initialize(0.0, T)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    inproc, as_fmu = [], []
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr[n] for n in names], list(map(float, states[0])))
        slave.exitInitializationMode()
        in_vrs, out_vrs = [vr[n] for n in names], [vr["u_r"], vr["u_l"]]
        # Alternately, sample by sample, so that both see the same load on the machine.
        for t, s in zip(times, states):
            values = list(map(float, s))
            t0 = time.perf_counter()
            comp.set_inputs(dict(zip(names, values)))
            comp.do_step(t, T)
            comp.get_outputs()
            t1 = time.perf_counter()
            slave.setReal(in_vrs, values)
            slave.doStep(t, T)
            slave.getReal(out_vrs)
            t2 = time.perf_counter()
            inproc.append(t1 - t0)
            as_fmu.append(t2 - t1)
        slave.terminate()
    finally:
        slave.freeInstance()
        comp.terminate()
        shutil.rmtree(unzip, ignore_errors=True)
    return {"fmu_s": median(as_fmu), "inproc_s": median(inproc), "n": len(times)}


def run(repeat: int = 5, quick: bool = False) -> dict[str, Any]:
    """Measure (module docstring); ``figures`` and ``notes`` as the other sections."""
    from wmr_experiments.ssp import export_ssp

    stop = 2.0 if quick else 60.0
    reps = 1 if quick else max(1, repeat)
    notes: list[str] = []
    work = Path(tempfile.mkdtemp(prefix="wmr-bench-interop-"))
    try:
        ssp = export_ssp(scenario_path("paper_case1"), work / "paper_case1.ssp",
                         rates="single", algorithm="jacobi")
        walls: dict[str, list[float]] = {}
        verdicts = {}
        for _ in range(reps):
            report = _case1_masters(ssp, stop, work)
            for m in report["masters"]:
                if m["wall_time_s"] is not None and m["status"] == "ok":
                    walls.setdefault(m["master"], []).append(m["wall_time_s"])
                verdicts[m["master"]] = (m["verdict"], m.get("max_abs_diff"), m["reason"])
        figures: dict[str, Any] = {}
        for master, values in walls.items():
            key = "case1_wall_s_" + master.replace("-", "_")
            figures[key] = figure(median(values), "s", simulated_s=stop)
        for master, (verdict, diff, reason) in verdicts.items():
            if verdict == "skipped":
                notes.append(f"interop: {master} skipped ({reason})")
            elif master != "ours-jacobi" and verdict != "info":
                notes.append(f"interop: case 1 ({stop:g} s) in {master}: {verdict}, largest "
                             f"difference from ours-jacobi {diff if diff is not None else '-'}")
        trace = work / "xcheck" / "runs" / "ours-jacobi.npz"
        steps = [_controller_steps(ssp, trace, work) for _ in range(reps)]
        fmu_us = median([s["fmu_s"] for s in steps]) * 1e6
        in_us = median([s["inproc_s"] for s in steps]) * 1e6
        figures["controller_step_fmu_us"] = figure(fmu_us, "us", samples=steps[0]["n"])
        figures["controller_step_inprocess_us"] = figure(in_us, "us", samples=steps[0]["n"])
        figures["controller_step_fmu_ratio"] = figure(fmu_us / in_us, "x")
        notes.append(f"interop: the NMPC as an FMU costs {fmu_us - in_us:.0f} us per "
                     f"controller step more than in-process ({fmu_us:.0f} vs {in_us:.0f} us, "
                     "medians; FMPy's FMU2Slave in this process)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"figures": figures, "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_interop``."""
    main_for("bench_interop", run, argv)


if __name__ == "__main__":
    main()
