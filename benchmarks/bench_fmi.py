"""Master overhead on a system with integer and boolean connections: two ``Types2``
test FMUs, against the bare FMPy loop making the same FMI calls.

``Types2`` is the test kit's FMU of every FMI 2 type (``tests/testfmus/README.md``):
``y_int = u_int + int_offset`` (10), ``y_bool = not u_bool``, and ``counter`` (Integer,
the number of ``doStep`` calls) and ``toggle`` (Boolean, flips at each ``doStep``) change
at every step without feedthrough. Instance ``a`` feeds instance ``b``:
``a.counter -> b.u_int`` and ``a.toggle -> b.u_bool``, so both inputs change at every
step (the master, which skips inputs that did not change, gets no free ride) and the
result is known: at row ``k`` (time ``k h``), ``b.y_int = k + 10`` and
``b.y_bool = (k even)``. Stepped ``n_steps`` times of 0.02 s by

- ``orchestrator``: :class:`wmr_cosim.Simulation` with both FMUs in this process
  (``isolation = "none"``) and in-memory recording of every output. Real-only
  co-simulation FMUs go through the C batch stepper; these have Integer, Boolean and
  String outputs, so this is the master's general Python path (type conversion and
  range checks of the integer inputs);
- ``fmpy_bare``: FMPy's ``FMU2Slave`` doing per step what the master does (it records
  every output of both instances, so it reads them all): ``setInteger`` and
  ``setBoolean`` of ``b``'s two inputs, a read of ``b``'s 9 outputs (they depend on the
  new inputs), ``doStep`` of both, a read of the 9 outputs of each (one
  ``getReal``/``getInteger``/``getBoolean``/``getString`` per instance and read).

Only the stepping loop is timed; the repetitions of both are interleaved, figures are
medians, the ratio is ``orchestrator / fmpy_bare`` of the medians. No target: the
FMI-semantics requirement (<= 1.1x a bare loop) is stated for Real-only systems, which
``bench_master`` measures.

The kit is compiled on first use (system C compiler and FMPy's FMI headers, see
:func:`kit_fmu`); without them the section has no figures and says why in a note.

Run alone: ``python -m wmr_benchmarks.bench_fmi [--repeat N] [--quick]``.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path
from typing import Any

from .common import figure, main_for, median

H = 0.02  # s, communication step (as bench_master)
#: The test kit, next to the benchmarks in the repository (not part of an installed wheel).
TESTS_DIR = Path(__file__).resolve().parent.parent / "tests"
#: Outputs of Types2 by FMI type, in the order FMPy's getters return them.
REALS = ("y_real", "t_out")
INTEGERS = ("y_int", "y_enum", "counter")
BOOLEANS = ("y_bool", "toggle")
STRINGS = ("y_str", "label")
INT_OFFSET = 10  # Types2's default int_offset


def kit_fmu(name: str, out_dir: Path | None = None) -> Path:
    """Build (once; again only when a source is newer) the test kit FMU ``name``.

    Parameters
    ----------
    name : str
        A kit FMU, e.g. ``"Types2"`` or ``"Integrator2"``.
    out_dir : Path, optional
        Where the ``.fmu`` goes; default ``bench-testfmus`` in this user's cache
        (:func:`wmr_cosim.hosting.userfiles.cache_root`).

    Returns
    -------
    Path
        The ``.fmu`` file.

    Raises
    ------
    Exception
        When the kit is not there (an installed package without the repository's
        ``tests``) or cannot be compiled (no C compiler, no FMPy headers): callers turn
        it into a note.
    """
    if not (TESTS_DIR / "testfmus" / "kit.py").is_file():
        raise FileNotFoundError(f"the test FMU kit is not at {TESTS_DIR / 'testfmus'} "
                                "(benchmarks run from an installed package)")
    if str(TESTS_DIR) not in sys.path:
        # Appended, not prepended: the tests folder must not shadow installed modules.
        sys.path.append(str(TESTS_DIR))
    from testfmus.kit import build

    if out_dir is None:
        from wmr_cosim.hosting.userfiles import cache_root

        out_dir = cache_root() / "bench-testfmus"
    return Path(build(name, Path(out_dir)))


# -- orchestrator ------------------------------------------------------------------
def scenario_text(fmu: Path, n_steps: int) -> str:
    """TOML of two Types2 instances, ``a``'s Integer and Boolean outputs into ``b``."""
    return textwrap.dedent(f"""\
        name = "bench_fmi_types"
        connections = [["a.counter", "b.u_int"], ["a.toggle", "b.u_bool"]]
        [simulation]
        stop_time = {n_steps * H!r}
        base_step = {H!r}
        [components.a]
        fmu = "{fmu.as_posix()}"
        isolation = "none"
        step = {H!r}
        [components.b]
        fmu = "{fmu.as_posix()}"
        isolation = "none"
        step = {H!r}
        """)


def _expected(k: int) -> tuple[int, bool]:
    """``(b.y_int, b.y_bool)`` at row ``k``: ``b`` was fed ``a.counter = k`` and
    ``a.toggle = (k odd)``."""
    return k + INT_OFFSET, k % 2 == 0


def time_orchestrator(scenario: Path) -> tuple[float, int]:
    """Seconds of the master's run loop, and the largest deviation of ``b.y_int`` and
    ``b.y_bool`` from :func:`_expected` over all rows (0 when correct)."""
    from wmr_cosim import Simulation

    sim = Simulation.from_file(scenario, plots=False)
    sim.initialize()
    res = sim.run(progress=False)
    if not res.ok:
        raise RuntimeError(f"orchestrator run failed: {res.error}")
    worst = 0
    for k, (yi, yb) in enumerate(zip(res["b.y_int"], res["b.y_bool"])):
        ei, eb = _expected(k)
        worst = max(worst, abs(int(yi) - ei), int(bool(yb) != eb))
    return sim.master.wall_time, worst


# -- bare FMPy ---------------------------------------------------------------------
def time_fmpy_bare(unzipdir: str, n_steps: int) -> tuple[float, int]:
    """The FMPy loop of the module docstring; seconds, and the deviation of ``b``'s
    last outputs from :func:`_expected` (0 when correct)."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(unzipdir)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    reals, ints = [vr[n] for n in REALS], [vr[n] for n in INTEGERS]
    bools, strs = [vr[n] for n in BOOLEANS], [vr[n] for n in STRINGS]
    u_int, u_bool = [vr["u_int"]], [vr["u_bool"]]
    fmus = []
    for name in ("a", "b"):
        f = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        fmus.append(f)
    a, b = fmus

    def read(f):
        return f.getReal(reals), f.getInteger(ints), f.getBoolean(bools), f.getString(strs)

    ya, yb = read(a), read(b)
    start = time.perf_counter()
    for k in range(n_steps):
        t = k * H
        b.setInteger(u_int, [ya[1][2]])   # a.counter
        b.setBoolean(u_bool, [ya[2][1]])  # a.toggle
        yb = read(b)
        a.doStep(t, H)
        b.doStep(t, H)
        ya, yb = read(a), read(b)
    wall = time.perf_counter() - start
    for f in fmus:
        f.terminate()
        f.freeInstance()
    # b's outputs now still follow the inputs it got at the last step, row n - 1.
    ei, eb = _expected(n_steps - 1)
    worst = max(abs(yb[1][0] - ei), int(bool(yb[2][0]) != eb), abs(ya[1][2] - n_steps))
    return wall, worst


# -- together ------------------------------------------------------------------------
def run(repeat: int = 5, quick: bool = False, n_steps: int | None = None,
        kit_dir: Path | None = None) -> dict[str, Any]:
    """Measure both ``repeat`` times, interleaved.

    Parameters
    ----------
    repeat : int
        Repetitions (figures are medians).
    quick : bool
        600 steps instead of 3000.
    n_steps : int, optional
        Number of 0.02 s steps (overrides ``quick``).
    kit_dir : Path, optional
        Where the kit FMU is built (default: see :func:`kit_fmu`).

    Returns
    -------
    dict
        ``figures``, ``times_s`` (name -> list of loop seconds), ``notes``.
    """
    n = n_steps or (600 if quick else 3000)
    notes: list[str] = []
    try:
        fmu = kit_fmu("Types2", kit_dir)
    except Exception as exc:  # no compiler, no headers, no kit: a note, not a failure
        notes.append(f"Types2 test FMU not available, integer/boolean row not measured: "
                     f"{type(exc).__name__}: {str(exc).strip().splitlines()[0]}")
        return {"figures": {}, "times_s": {}, "notes": notes}
    work = Path(tempfile.mkdtemp(prefix="wmr-bench-fmi-"))
    times: dict[str, list[float]] = {"orchestrator": [], "fmpy_bare": []}
    worst = 0
    try:
        scenario = work / "bench_fmi_types.toml"
        scenario.write_text(scenario_text(fmu, n))
        unzipdir = str(work / "unzipped")
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unzipdir)
        for _ in range(max(1, repeat)):
            t_orch, w_orch = time_orchestrator(scenario)
            t_bare, w_bare = time_fmpy_bare(unzipdir, n)
            times["orchestrator"].append(t_orch)
            times["fmpy_bare"].append(t_bare)
            worst = max(worst, w_orch, w_bare)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    orch, bare = median(times["orchestrator"]), median(times["fmpy_bare"])
    if worst:
        notes.append(f"Types2 pair: b.y_int/b.y_bool deviate from the expected values by "
                     f"up to {worst}: the timings are of a wrong exchange")
    figures = {
        "fmi_types_steps": figure(n, "steps"),
        "fmi_types_orchestrator_us_per_step": figure(1e6 * orch / n, "us"),
        "fmi_types_fmpy_bare_us_per_step": figure(1e6 * bare / n, "us"),
        "fmi_types_ratio_vs_fmpy_bare": figure(orch / bare, "x"),
        "fmi_types_max_abs_diff_vs_expected": figure(worst, "1"),
    }
    return {"figures": figures, "times_s": times, "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_fmi``."""
    main_for("bench_fmi", run, argv)


if __name__ == "__main__":
    main()
