"""Model Exchange and error-controlled communication steps: what they cost and what
they buy.

**Model Exchange against FMPy.** The WMR plant (``WMR.fmu``, paper case 1 parameters,
the open-loop voltage schedule of :mod:`wmr_benchmarks.bench_master`) integrated over
``stop`` seconds (20 s; quick: 4 s) through its Model Exchange interface by

- ``orchestrator``: a scenario with ``interface = "model-exchange"``, run by
  :class:`wmr_cosim.Simulation` (CVODE through FMPy's SUNDIALS bindings, see
  :mod:`wmr_cosim.master.model_exchange`), communication step 0.02 s;
- ``fmpy``: ``fmpy.simulate_fmu(fmi_type="ModelExchange", solver="CVode")`` with the
  same schedule as an input table (each switch a repeated time row, so the voltages are
  held like the master's zero-order hold and FMPy stops there as an input event),
  ``output_interval`` 0.02 s;

both at ``rtol`` :data:`RTOL` and ``atol = rtol`` (the WMR states declare no nominal,
so that is FMPy's rule ``rtol * nominal`` as well). Timed in this process: our
:meth:`~wmr_cosim.Simulation.run`, and FMPy's ``simulate_fmu`` given an extracted
FMU, its parsed model description and an instantiated FMU (so neither side pays for
unzipping, parsing or loading the library; both pay for initialisation, integration,
recording). The trajectories are compared on the 0.02 s grid (``x``, ``y``), and both
against a reference: FMPy at ``rtol = 1e-10``. The number of right-hand-side
evaluations (``fmi2GetDerivatives`` calls) of each is counted in one extra, untimed run.
Our master stops CVODE at every communication point (``CVodeSetStopTime``: inputs from
outside the group change only there), FMPy integrates past its output points and
interpolates, so the two take different steps at the same tolerance; FMPy is also timed
at ``rtol / 10`` to compare at similar accuracy.

**Error-controlled communication steps.** Two kit ``Integrator2`` FMUs in a loop
(``tests/testfmus/README.md``): co-simulation, Jacobi, 0.1 s steps, inputs held over a
step, ``x1' = x2, x2' = -x1`` with the exact solution ``x1 = sin t, x2 = cos t``. With
fixed steps this is explicit Euler (the amplitude grows by ``sqrt(1 + h^2)`` a step);
``[simulation] step_control = { rtol = 1e-3 }`` redoes steps whose coupling error
estimate is too large as half steps from saved FMU states. Figures: wall time of the
run with and without it, the rejected steps (``metrics["rejected_steps"]``), the largest
error against the exact solution on the recorded grid, and the fixed step ``h / 2^k``
(smallest ``k``) whose error is no larger than the controlled run's, with its wall time.

Repetitions are interleaved; figures are medians (the machine is shared). Target:
``me_ratio_vs_fmpy <= 1.2``.

Run alone: ``python -m wmr_benchmarks.bench_me [--repeat N] [--quick]``.
"""

from __future__ import annotations

import shutil
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .bench_fmi import kit_fmu
from .bench_master import PARAMS, H, _fmu, scenario_text, schedule
from .common import figure, main_for, median

TARGET_ME_RATIO = 1.2   # orchestrator <= 1.2x FMPy's own Model Exchange loop
RTOL = 1e-6             # the master's default model-exchange tolerance
RTOL_REFERENCE = 1e-10  # FMPy's run taken as the reference trajectory
INPUTS = ("u_r", "u_l", "tau_d_v", "tau_d_w")

SC_STEP = 0.1           # s, communication step of the Integrator2 loop
SC_CONTROL = "step_control = { rtol = 1e-3 }"
SC_MAX_HALVINGS = 6     # the step control's default max_depth: search as deep as it goes


# -- Model Exchange ------------------------------------------------------------------
def me_scenario_text(fmu: Path, n_steps: int, rtol: float) -> str:
    """TOML of the open-loop scenario with the plant as model exchange."""
    return scenario_text(fmu, n_steps, name="bench_me",
                         plant={"interface": "model-exchange", "rtol": rtol, "atol": rtol})


def input_table(n_steps: int) -> np.ndarray:
    """The schedule as FMPy's input (structured array ``time, u_r, u_l, tau_d_v,
    tau_d_w``): every switch is two rows at the same time, old then new values, which
    FMPy treats as a discontinuity (no interpolation across it, an input event)."""
    rows, k, prev = [], 0, None
    for n, a, b in schedule(n_steps):
        t = k * H
        if prev is not None:
            rows.append((t, *prev, 0.0, 0.0))
        rows.append((t, a, b, 0.0, 0.0))
        prev = (a, b)
        k += n
    rows.append((n_steps * H, *prev, 0.0, 0.0))
    return np.array(rows, dtype=[("time", np.float64)] + [(u, np.float64) for u in INPUTS])


def time_orchestrator_me(scenario: Path, count: bool = False
                         ) -> tuple[float, np.ndarray, int | None]:
    """Seconds of :meth:`Simulation.run`, the ``(x, y)`` rows (m), and with ``count``
    the number of derivative evaluations (the count wraps the call, so such a run is
    not the timed one)."""
    from wmr_cosim import Simulation

    sim = Simulation.from_file(scenario, plots=False)
    sim.initialize()
    calls = [0]
    if count:
        backend = sim.system.components["plant"].backend
        inner = backend.get_derivatives

        def counted(*args):
            calls[0] += 1
            return inner(*args)

        backend.get_derivatives = counted  # looked up at each evaluation by MEGroup
    start = time.perf_counter()
    res = sim.run(progress=False)
    wall = time.perf_counter() - start
    if not res.ok:
        raise RuntimeError(f"orchestrator model-exchange run failed: {res.error}")
    return wall, np.c_[res["plant.x"], res["plant.y"]], calls[0] if count else None


def time_fmpy_me(unzipdir: str, md: Any, n_steps: int, rtol: float, count: bool = False
                 ) -> tuple[float, np.ndarray, int | None]:
    """Seconds of ``simulate_fmu`` on a loaded FMU (module docstring), the ``(x, y)``
    rows (m), and with ``count`` the number of derivative evaluations."""
    from fmpy import simulate_fmu
    from fmpy.simulation import instantiate_fmu

    # No logger argument: FMPy then installs no process-wide logger proxy (which would
    # outlive this call, see tests/testfmus/README.md).
    fmu = instantiate_fmu(unzipdir, md, "ModelExchange")
    calls = [0]
    if count:
        inner = fmu.getDerivatives

        def counted(*args):
            calls[0] += 1
            return inner(*args)

        fmu.getDerivatives = counted  # FMPy's solver binds it when the run starts
    inputs = input_table(n_steps)
    try:
        start = time.perf_counter()
        res = simulate_fmu(unzipdir, model_description=md, fmu_instance=fmu,
                           fmi_type="ModelExchange", solver="CVode", relative_tolerance=rtol,
                           output_interval=H, stop_time=n_steps * H, input=inputs,
                           start_values=dict(PARAMS), record_events=False,
                           output=["x", "y"])
        wall = time.perf_counter() - start
    finally:
        fmu.freeInstance()
    if len(res) != n_steps + 1:
        raise RuntimeError(f"FMPy returned {len(res)} rows, expected {n_steps + 1}")
    return wall, np.c_[res["x"], res["y"]], calls[0] if count else None


def measure_me(repeat: int, stop: float, work: Path) -> dict[str, Any]:
    """The Model Exchange figures (see the module docstring) over ``stop`` seconds."""
    from fmpy import read_model_description

    n = round(stop / H)
    fmu = _fmu()
    unzipdir = str(work / "wmr")
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzipdir)
    md = read_model_description(unzipdir)
    scenario = work / "bench_me.toml"
    scenario.write_text(me_scenario_text(fmu, n, RTOL))
    times: dict[str, list[float]] = {"orchestrator": [], "fmpy": [], "fmpy_tighter": []}
    # One untimed run of each first: what a first run pays once (loading the SUNDIALS
    # bindings, first-touch of the FMU's code) is not the cost per run compared here.
    time_orchestrator_me(scenario)
    time_fmpy_me(unzipdir, md, n, RTOL)
    for _ in range(max(1, repeat)):
        t, ours, _ = time_orchestrator_me(scenario)
        times["orchestrator"].append(t)
        t, theirs, _ = time_fmpy_me(unzipdir, md, n, RTOL)
        times["fmpy"].append(t)
        t, tighter, _ = time_fmpy_me(unzipdir, md, n, RTOL / 10)
        times["fmpy_tighter"].append(t)
    _, ref, _ = time_fmpy_me(unzipdir, md, n, RTOL_REFERENCE)
    _, _, rhs_ours = time_orchestrator_me(scenario, count=True)
    _, _, rhs_fmpy = time_fmpy_me(unzipdir, md, n, RTOL, count=True)
    med = {k: median(v) for k, v in times.items()}
    figures = {
        "me_simulated_s": figure(n * H, "s"),
        "me_orchestrator_wall_s": figure(med["orchestrator"], "s"),
        "me_fmpy_wall_s": figure(med["fmpy"], "s"),
        "me_ratio_vs_fmpy": figure(med["orchestrator"] / med["fmpy"], "x",
                                   ("<=", TARGET_ME_RATIO)),
        "me_max_abs_diff_xy": figure(float(np.max(np.abs(ours - theirs))), "m"),
        "me_orchestrator_max_err_xy": figure(float(np.max(np.abs(ours - ref))), "m"),
        "me_fmpy_max_err_xy": figure(float(np.max(np.abs(theirs - ref))), "m"),
        "me_orchestrator_rhs_evals": figure(rhs_ours, "calls"),
        "me_fmpy_rhs_evals": figure(rhs_fmpy, "calls"),
        "me_fmpy_tighter_wall_s": figure(med["fmpy_tighter"], "s"),
        "me_fmpy_tighter_max_err_xy": figure(float(np.max(np.abs(tighter - ref))), "m"),
        "me_ratio_vs_fmpy_tighter": figure(med["orchestrator"] / med["fmpy_tighter"], "x"),
    }
    return {"figures": figures, "times_s": times}


# -- error-controlled communication steps ----------------------------------------------
def sc_scenario_text(fmu: Path, stop: float, h: float, control: bool) -> str:
    """TOML of the Integrator2 loop (module docstring), with or without step control."""
    return textwrap.dedent(f"""\
        name = "bench_step_control"
        connections = [["a.y", "b.u"], ["b.y", "a.u"]]
        [simulation]
        stop_time = {stop!r}
        base_step = {h!r}
        algorithm = "jacobi"
        {SC_CONTROL if control else ""}
        [components.a]
        fmu = "{fmu.as_posix()}"
        interface = "co-simulation"
        isolation = "none"
        step = {h!r}
        parameters = {{ gain = 1.0, x0 = 0.0 }}
        [components.b]
        fmu = "{fmu.as_posix()}"
        interface = "co-simulation"
        isolation = "none"
        step = {h!r}
        parameters = {{ gain = -1.0, x0 = 1.0 }}
        """)


def time_loop(scenario: Path) -> tuple[float, float, int]:
    """Seconds of the master's run loop, the largest error (1) of ``a.y``, ``b.y``
    against ``sin t``, ``cos t`` on the recorded grid, and the rejected steps."""
    from wmr_cosim import Simulation

    sim = Simulation.from_file(scenario, plots=False)
    sim.initialize()
    res = sim.run(progress=False)
    if not res.ok:
        raise RuntimeError(f"step-control run failed: {res.error}")
    t = res.time
    err = max(float(np.max(np.abs(res["a.y"] - np.sin(t)))),
              float(np.max(np.abs(res["b.y"] - np.cos(t)))))
    return sim.master.wall_time, err, int(res.metrics.get("rejected_steps", 0))


def measure_step_control(repeat: int, stop: float, work: Path, fmu: Path
                         ) -> dict[str, Any]:
    """The step-control figures (see the module docstring) over ``stop`` seconds."""
    fixed, controlled = work / "sc_fixed.toml", work / "sc_controlled.toml"
    fixed.write_text(sc_scenario_text(fmu, stop, SC_STEP, False))
    controlled.write_text(sc_scenario_text(fmu, stop, SC_STEP, True))
    times: dict[str, list[float]] = {"fixed": [], "controlled": []}
    for _ in range(max(1, repeat)):
        t, err_fixed, _ = time_loop(fixed)
        times["fixed"].append(t)
        t, err_ctl, rejected = time_loop(controlled)
        times["controlled"].append(t)
    notes = []
    # The fixed step that is as accurate: halve until the error is no larger.
    match = None
    for k in range(1, SC_MAX_HALVINGS + 1):
        h = SC_STEP / 2 ** k
        p = work / f"sc_fixed_{k}.toml"
        p.write_text(sc_scenario_text(fmu, stop, h, False))
        _, err, _ = time_loop(p)
        if err <= err_ctl:
            walls = [time_loop(p)[0] for _ in range(max(1, repeat))]
            match = (h, median(walls), err)
            times["fixed_equal_error"] = walls
            break
    med = {k: median(v) for k, v in times.items()}
    figures = {
        "stepctl_fixed_wall_s": figure(med["fixed"], "s"),
        "stepctl_controlled_wall_s": figure(med["controlled"], "s"),
        "stepctl_ratio_controlled_vs_fixed": figure(med["controlled"] / med["fixed"], "x"),
        "stepctl_rejected_steps": figure(rejected, "steps"),
        "stepctl_fixed_max_err": figure(err_fixed, "1"),
        "stepctl_controlled_max_err": figure(err_ctl, "1"),
        "stepctl_error_reduction": figure(err_fixed / err_ctl, "x"),
    }
    if match is not None:
        figures["stepctl_fixed_equal_error_step_s"] = figure(match[0], "s")
        figures["stepctl_fixed_equal_error_wall_s"] = figure(match[1], "s")
        figures["stepctl_fixed_equal_error_max_err"] = figure(match[2], "1")
    else:
        notes.append(f"step control: no fixed step down to {SC_STEP / 2 ** SC_MAX_HALVINGS} s "
                     f"is as accurate as the controlled run ({err_ctl:.3g})")
    if rejected == 0:
        notes.append("step control rejected no step: the controlled run is the fixed one")
    return {"figures": figures, "times_s": times, "notes": notes}


# -- together ------------------------------------------------------------------------
def run(repeat: int = 5, quick: bool = False, stop: float | None = None,
        kit_dir: Path | None = None) -> dict[str, Any]:
    """Measure both parts ``repeat`` times each (see the module docstring).

    Parameters
    ----------
    repeat : int
        Repetitions (figures are medians).
    quick : bool
        4 s simulated instead of 20 s.
    stop : float, optional
        Simulated time (s) of both parts (overrides ``quick``); a multiple of 0.1 s.
    kit_dir : Path, optional
        Where the kit's ``Integrator2`` is built (default: see
        :func:`wmr_benchmarks.bench_fmi.kit_fmu`).

    Returns
    -------
    dict
        ``figures``, ``times_s`` (part -> name -> list of seconds), ``notes``.
    """
    stop = stop or (4.0 if quick else 20.0)
    notes: list[str] = []
    work = Path(tempfile.mkdtemp(prefix="wmr-bench-me-"))
    try:
        me = measure_me(repeat, stop, work)
        figures, times = dict(me["figures"]), {"me": me["times_s"]}
        try:
            integrator = kit_fmu("Integrator2", kit_dir)
        except Exception as exc:  # no compiler, no headers, no kit: a note, not a failure
            notes.append("Integrator2 test FMU not available, step control not measured: "
                         f"{type(exc).__name__}: {str(exc).strip().splitlines()[0]}")
        else:
            sc = measure_step_control(repeat, stop, work, integrator)
            figures.update(sc["figures"])
            times["step_control"] = sc["times_s"]
            notes += sc["notes"]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"figures": figures, "times_s": times, "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_me``."""
    main_for("bench_me", run, argv)


if __name__ == "__main__":
    main()
