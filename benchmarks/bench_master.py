"""Master overhead: the plant FMU alone, driven for 3000 steps by the orchestrator and
by its peers.

The same ``WMR.fmu`` (paper case 1 plant parameters, 0.02 s steps, a voltage schedule
with sign changes) is stepped ``n_steps`` times by

- ``orchestrator``: a scenario with the FMU and a :class:`wmr_components.sources.Schedule`
  driver, run by :class:`wmr_cosim.Simulation` with in-memory recording of every
  signal (the master's own loop: scheduling, zero-order hold, checks, recording). The
  FMU is named by path, which would put it in a child process by default
  (``isolation = "process"``); the scenario asks for ``isolation = "none"``, so this
  is the in-process master, like the FMPy loops below;
- ``fmpy_bare``: the loop a user would write with FMPy's ``FMU2Slave``: ``setReal`` of
  the 4 inputs, ``doStep``, ``getReal`` of the 9 outputs per step, nothing recorded;
- ``fmpy_ctypes``: the same with pre-built ctypes arrays and the raw ``fmi2*`` calls,
  the least Python that can drive the FMU (a floor, not a peer a user would write);
- ``fmu_dostep_only``: ``doStep`` alone, i.e. the FMU's own integration cost;
- ``libcosim_step``/``libcosim_until``: libcosim (OSP) through ``libcosimpy`` in a child
  process: per step an override of the 4 inputs, ``step(1)`` and a read of the 9 outputs
  through a last-value observer; and ``simulate_until`` per schedule segment (libcosim's
  own loop in C++).

Only the stepping loop is timed (instantiation and initialisation are not). The
repetitions of all peers are interleaved so that a slow phase of a shared machine hits
them alike; ratios are ``orchestrator / peer`` of the medians.

Run alone: ``python -m wmr_benchmarks.bench_master [--repeat N] [--quick]``.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path
from typing import Any

from .common import figure, main_for, median

# orchestrator <= 1.1x a bare FMPy loop for a Real-only system (the FMI-semantics
# requirement; it was 1.3).
TARGET_OVERHEAD = 1.1
H = 0.02
INPUTS = ("u_r", "u_l", "tau_d_v", "tau_d_w")
OUTPUTS = ("x", "y", "theta", "v", "omega", "i_r", "i_l", "w_r", "w_l")
# Paper case 1 plant (Table 3 plus friction).
PARAMS = {"m_c": 36.0, "I_c": 15.625, "K1": 7.2, "K2": 2.592, "F_v_lin": 5.0, "F_c_lin": 4.0,
          "F_v_ang": 2.0, "F_c_ang": 1.5, "eps_sgn": 0.01, "x0": 19.0, "y0": 24.0,
          "theta0": 1.5707963267948966}
# (fraction of the run, u_r, u_l): voltage steps with sign changes.
SEGMENTS = ((0.2, 3.92, 3.29), (0.2, 8.0, -4.0), (0.2, -6.0, 6.0), (0.2, 12.0, 11.0),
            (0.2, 0.0, 0.0))


def schedule(n_steps: int) -> list[tuple[int, float, float]]:
    """``(number of steps, u_r (V), u_l (V))`` segments adding up to ``n_steps``."""
    out, used = [], 0
    for i, (frac, a, b) in enumerate(SEGMENTS):
        n = n_steps - used if i == len(SEGMENTS) - 1 else round(frac * n_steps)
        out.append((n, a, b))
        used += n
    return out


def _fmu() -> Path:
    from wmr_fmus.build import ensure_fmu

    return Path(ensure_fmu("wmr"))


# -- orchestrator ------------------------------------------------------------------
def scenario_text(fmu: Path | str, n_steps: int, *, name: str = "bench_master",
                  plant: dict[str, Any] | None = None) -> str:
    """TOML of the open-loop scenario: ``Schedule`` driver -> WMR FMU.

    Parameters
    ----------
    fmu : Path or str
        The plant's ``fmu`` (a file, or a built-in name such as ``"wmr"``).
    n_steps : int
        Number of 0.02 s steps.
    name : str
        The scenario's name.
    plant : dict, optional
        More keys of the plant's table (strings or numbers); ``isolation = "none"``
        unless given.
    """
    times, u_r, u_l, k = [], [], [], 0
    for n, a, b in schedule(n_steps):
        times.append(round(k * H, 10))
        u_r.append(a)
        u_l.append(b)
        k += n
    ptxt = ", ".join(f"{key} = {val!r}" for key, val in PARAMS.items())
    keys = {"isolation": "none", **(plant or {})}
    ktxt = "".join(f"\n{key} = {json.dumps(val)}" for key, val in keys.items())
    fmu_txt = fmu.as_posix() if isinstance(fmu, Path) else fmu
    return textwrap.dedent(f"""\
        name = "{name}"
        connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]
        [simulation]
        stop_time = {n_steps * H!r}
        base_step = {H!r}
        [components.driver]
        type = "components.sources:Schedule"
        step = {H!r}
        parameters = {{ times = {times}, u_r = {u_r}, u_l = {u_l} }}
        [components.plant]
        fmu = "{fmu_txt}"
        step = {H!r}
        parameters = {{ {ptxt} }}""") + ktxt + "\n"


def time_orchestrator(scenario: Path) -> tuple[float, list[float]]:
    """Seconds of the orchestrator's run loop, and the final outputs of the plant."""
    from wmr_cosim import Simulation

    sim = Simulation.from_file(scenario, plots=False)
    sim.initialize()
    res = sim.run(progress=False)
    if not res.ok:
        raise RuntimeError(f"orchestrator run failed: {res.error}")
    return sim.master.wall_time, [float(res[f"plant.{o}"][-1]) for o in OUTPUTS]


# -- bare FMPy ---------------------------------------------------------------------
class _Bare:
    """One FMPy ``FMU2Slave`` instance of the WMR FMU, initialised with ``PARAMS``."""

    def __init__(self, unzipdir: str) -> None:
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(unzipdir)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.in_vrs = [vr[n] for n in INPUTS]
        self.out_vrs = [vr[n] for n in OUTPUTS]
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="plant")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.setReal([vr[k] for k in PARAMS], list(PARAMS.values()))
        self.fmu.exitInitializationMode()

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _per_step_inputs(n_steps: int) -> list[list[float]]:
    rows = []
    for n, a, b in schedule(n_steps):
        rows += [[a, b, 0.0, 0.0]] * n
    return rows


def time_fmpy_bare(unzipdir: str, n_steps: int) -> tuple[float, list[float]]:
    """The public-API FMPy loop (see the module docstring); seconds and final outputs."""
    b = _Bare(unzipdir)
    fmu, in_vrs, out_vrs = b.fmu, b.in_vrs, b.out_vrs
    inputs = _per_step_inputs(n_steps)
    y = []
    start = time.perf_counter()
    for k in range(n_steps):
        fmu.setReal(in_vrs, inputs[k])
        fmu.doStep(k * H, H)
        y = fmu.getReal(out_vrs)
    wall = time.perf_counter() - start
    b.close()
    return wall, y


def time_fmpy_ctypes(unzipdir: str, n_steps: int, dostep_only: bool = False) -> float:
    """Pre-built ctypes arrays and raw ``fmi2*`` calls; seconds of the loop."""
    b = _Bare(unzipdir)
    fmu = b.fmu
    comp = fmu.component
    n_in, n_out = len(b.in_vrs), len(b.out_vrs)
    in_vr = (ctypes.c_uint * n_in)(*b.in_vrs)
    out_vr = (ctypes.c_uint * n_out)(*b.out_vrs)
    in_val = (ctypes.c_double * n_in)()
    out_val = (ctypes.c_double * n_out)()
    inputs = _per_step_inputs(n_steps)
    set_real, get_real, do_step = fmu.fmi2SetReal, fmu.fmi2GetReal, fmu.fmi2DoStep
    if dostep_only:
        in_val[0], in_val[1] = inputs[0][0], inputs[0][1]
        set_real(comp, in_vr, n_in, in_val)
        start = time.perf_counter()
        for k in range(n_steps):
            do_step(comp, k * H, H, 1)
        wall = time.perf_counter() - start
    else:
        start = time.perf_counter()
        for k in range(n_steps):
            u = inputs[k]
            in_val[0], in_val[1], in_val[2], in_val[3] = u
            set_real(comp, in_vr, n_in, in_val)
            do_step(comp, k * H, H, 1)
            get_real(comp, out_vr, n_out, out_val)
        wall = time.perf_counter() - start
    b.close()
    return wall


# -- libcosim ----------------------------------------------------------------------
LIBCOSIM_CHILD = textwrap.dedent(r'''
    import json, sys, time
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    fmu_path, spec = sys.argv[1], json.loads(sys.argv[2])
    log_output_level(CosimLogLevel.ERROR)
    h_ns = int(round(spec["h"] * 1e9))  # libcosim counts integer nanoseconds

    def setup():
        ex = CosimExecution.from_step_size(h_ns)
        idx = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu_path, instance_name="plant"))
        vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        ovr = CosimManipulator.create_override()
        ex.add_manipulator(ovr)
        for name, value in spec["params"].items():
            assert ex.real_initial_value(idx, vr[name], value), name
        return ex, idx, vr, obs, ovr

    out = {}
    # Per step: override the inputs, one step, read the outputs (the master's loop).
    ex, idx, vr, obs, ovr = setup()
    in_vrs = [vr[n] for n in spec["inputs"]]
    out_vrs = [vr[n] for n in spec["outputs"]]
    rows = [[a, b, 0.0, 0.0] for n, a, b in spec["schedule"] for _ in range(n)]
    y = None
    start = time.perf_counter()
    for u in rows:
        ovr.slave_real_values(idx, in_vrs, u)
        ex.step(1)
        y = obs.last_real_values(idx, out_vrs)
    out["step_s"] = time.perf_counter() - start
    out["final"] = list(y)
    del ex
    # libcosim's own loop: simulate_until the end of each schedule segment.
    ex, idx, vr, obs, ovr = setup()
    start = time.perf_counter()
    k = 0
    for n, a, b in spec["schedule"]:
        ovr.slave_real_values(idx, in_vrs, [a, b, 0.0, 0.0])
        k += n
        assert ex.simulate_until(k * h_ns)
    out["until_s"] = time.perf_counter() - start
    out["final_until"] = list(obs.last_real_values(idx, out_vrs))
    print(json.dumps(out))
''')


def time_libcosim(fmu: Path, n_steps: int) -> dict[str, Any] | None:
    """Run :data:`LIBCOSIM_CHILD` once; None (with the reason) if libcosimpy is missing."""
    spec = {"h": H, "params": PARAMS, "schedule": schedule(n_steps), "inputs": list(INPUTS),
            "outputs": list(OUTPUTS)}
    proc = subprocess.run([sys.executable, "-c", LIBCOSIM_CHILD, str(fmu), json.dumps(spec)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1:] or ["failed"]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _have_libcosim() -> bool:
    import importlib.util

    return importlib.util.find_spec("libcosimpy") is not None


# -- together ------------------------------------------------------------------------
def run(repeat: int = 5, quick: bool = False, n_steps: int | None = None) -> dict[str, Any]:
    """Measure every peer ``repeat`` times, interleaved.

    Parameters
    ----------
    repeat : int
        Repetitions (figures are medians).
    quick : bool
        600 steps instead of 3000.
    n_steps : int, optional
        Number of 0.02 s steps (overrides ``quick``).

    Returns
    -------
    dict
        ``figures``, ``times_s`` (name -> list of loop seconds), ``notes``.
    """
    n = n_steps or (600 if quick else 3000)
    fmu = _fmu()
    notes: list[str] = []
    work = Path(tempfile.mkdtemp(prefix="wmr-bench-master-"))
    try:
        scenario = work / "bench_master.toml"
        scenario.write_text(scenario_text(fmu, n))
        unzipdir = str(work / "unzipped")
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unzipdir)
        times: dict[str, list[float]] = {k: [] for k in (
            "orchestrator", "fmpy_bare", "fmpy_ctypes", "fmu_dostep_only")}
        libcosim = _have_libcosim()
        if libcosim:
            times["libcosim_step"] = []
            times["libcosim_until"] = []
        else:
            notes.append("libcosimpy is not installed: libcosim not measured "
                         "(pip install libcosimpy)")
        max_diff = 0.0
        for _ in range(max(1, repeat)):
            t_orch, y_orch = time_orchestrator(scenario)
            t_bare, y_bare = time_fmpy_bare(unzipdir, n)
            times["orchestrator"].append(t_orch)
            times["fmpy_bare"].append(t_bare)
            times["fmpy_ctypes"].append(time_fmpy_ctypes(unzipdir, n))
            times["fmu_dostep_only"].append(time_fmpy_ctypes(unzipdir, n, dostep_only=True))
            max_diff = max(max_diff, max(abs(a - b) for a, b in zip(y_orch, y_bare)))
            if libcosim:
                lc = time_libcosim(fmu, n)
                if "error" in lc:
                    notes.append(f"libcosim failed: {lc['error']}")
                    del times["libcosim_step"], times["libcosim_until"]
                    libcosim = False
                else:
                    times["libcosim_step"].append(lc["step_s"])
                    times["libcosim_until"].append(lc["until_s"])
                    max_diff = max(max_diff, max(abs(a - b)
                                                 for a, b in zip(y_orch, lc["final"])))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    med = {k: median(v) for k, v in times.items() if v}
    orch = med["orchestrator"]
    figures = {
        "master_steps": figure(n, "steps"),
        "master_orchestrator_us_per_step": figure(1e6 * orch / n, "us"),
        "master_fmpy_bare_us_per_step": figure(1e6 * med["fmpy_bare"] / n, "us"),
        "master_fmu_dostep_us_per_step": figure(1e6 * med["fmu_dostep_only"] / n, "us"),
        "master_ratio_vs_fmpy_bare": figure(orch / med["fmpy_bare"], "x",
                                            ("<=", TARGET_OVERHEAD)),
        "master_ratio_vs_fmpy_ctypes": figure(orch / med["fmpy_ctypes"], "x"),
    }
    if "libcosim_step" in med:
        figures["master_libcosim_step_us_per_step"] = figure(
            1e6 * med["libcosim_step"] / n, "us")
        figures["master_ratio_vs_libcosim_step"] = figure(orch / med["libcosim_step"], "x")
        figures["master_ratio_vs_libcosim_until"] = figure(orch / med["libcosim_until"], "x")
    figures["master_max_abs_diff_final_outputs"] = figure(max_diff, "SI")
    return {"figures": figures, "times_s": times, "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_master``."""
    main_for("bench_master", run, argv)


if __name__ == "__main__":
    main()
