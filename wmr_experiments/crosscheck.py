"""``wmr-cosim crosscheck SYSTEM``: one system in every co-simulation master here.

SYSTEM is a scenario (``.toml`` or a shipped name) or an SSP (``.ssp``). A scenario is
first written as an SSP with every component an FMU (:func:`wmr_experiments.ssp.
export_ssp`; its Python components exported as in :mod:`wmr_experiments.export_fmu`),
by default single-rate (``rates="single"``: every FMU at the base step, the exported
controller still sampling on its own grid), because FMPy's SSP simulation steps every
FMU with one step size. Then the same archive runs in:

=================== ========================================================================
master              algorithm settings (why the comparison is like with like)
=================== ========================================================================
ours-jacobi         our master reading the SSP (:mod:`wmr_cosim.scenario.ssp`), Jacobi: every
                    component reads the values as they stood when the tick began; each FMU
                    at its SSP step; connected values exchanged in initialisation mode.
                    The reference of every comparison.
ours-gauss-seidel   the same, Gauss-Seidel (in the SSP's order). Without direct
                    feedthrough between FMUs, the same numbers as Jacobi.
libcosim            libcosim (libcosimpy) loading the archive with its SSP loader:
                    ``fixed_step_algorithm`` (every FMU steps from the same values, then all
                    outputs are transferred: Jacobi), base step from the SSD's
                    ``osp:FixedStepAlgorithm``, each FMU's ``osp:StepSizeHint``; values
                    propagated in initialisation mode; each component's SSV applied.
fmpy                ``fmpy.ssp.simulation.simulate_ssp``: one fixed step for every FMU, all
                    stepped from the same values (Jacobi); it exchanges nothing during
                    initialisation (every connector starts at 0.0) and does not apply the
                    SSD's ParameterBindings itself, so the SSVs are passed as its
                    ``parameter_set`` (String parameters, which it cannot set, must be at
                    their start values). Skipped for an SSP with several step sizes,
                    LinearTransformations (it looks for them in the wrong namespace and
                    never applies them) or FMI 3.0 FMUs.
ecospy              ecos (ecospy) loading the archive: ``fixed_step_algorithm`` at the base
                    step (parallel, Jacobi), the SSP's one named parameter set, values
                    exchanged in initialisation mode. Skipped where it cannot load (its
                    library needs ``libtbb.so.12``: ``apt-get install libtbb12``) and for
                    an SSP with several step sizes (it steps a coarser model every k-th
                    base step by the base step only).
=================== ========================================================================

For a scenario with Python components, ``ours-sampled-jacobi`` and
``ours-sampled-gauss-seidel`` also run the scenario itself (the components in-process,
*sampled*): listed for information, because a sampled controller's voltage reaches the
plant at its sample instant, an exported one's one communication step later (see
``wmr_experiments/INTEROP.md``).

Each foreign master runs in a child process (:mod:`wmr_experiments.foreign_masters`; a
crash there costs only its row). The
table gives, for each master, the largest absolute difference of each recorded signal
(every output connector of the SSP) from ``ours-jacobi`` over the communication points
both recorded (FMPy and libcosim record after each step, not at the start time), the
position MSE computed from that master's own recorded values with the definition of
:mod:`wmr_experiments.tracking` (controller sample instants with ``t >= settle_time``), the
wall time of the whole run inside the master (loading, initialisation, simulation) and
a verdict: ``pass`` when every difference is within ``tolerance`` (default 1e-9),
``differs`` otherwise, ``expected`` where a documented difference explains it (named in
the reason): FMPy when the system has a connected output that is not 0 at the start time
(FMPy's connectors all start at 0.0), ours-gauss-seidel when outputs with direct
feedthrough (or LinearTransformations) feed other FMUs, ``skipped`` (with the reason) when the
master is not available or cannot run this SSP, which is no failure, and ``failed`` when
it ran and broke.
Written as ``crosscheck.md``, ``crosscheck.csv`` (one row per master and signal) and
``crosscheck.json``; each run's values in ``runs/<master>.npz``.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from wmr_cosim.errors import ScenarioError

from .tracking import roles_of

__all__ = ["MASTERS", "REFERENCE", "Run", "crosscheck"]

MASTERS = ("ours-jacobi", "ours-gauss-seidel", "libcosim", "fmpy", "ecospy")
REFERENCE = "ours-jacobi"
SAMPLED = ("ours-sampled-jacobi", "ours-sampled-gauss-seidel")
DEFAULT_TOLERANCE = 1e-9
#: Longest run of one foreign master (s).
DEFAULT_TIMEOUT = 1800.0

SETTINGS = {
    "ours-jacobi": "our master on the SSP, Jacobi; each FMU at its SSP step; connected "
                   "values exchanged in initialisation mode",
    "ours-gauss-seidel": "our master on the SSP, Gauss-Seidel in the SSP's order; otherwise "
                         "as ours-jacobi",
    "libcosim": "libcosim SSP loader, fixed_step_algorithm (Jacobi), base step "
                "osp:FixedStepAlgorithm, osp:StepSizeHint per FMU; initial values propagated",
    "fmpy": "fmpy.ssp.simulate_ssp, one fixed step (Jacobi); no exchange in initialisation "
            "(connectors start at 0.0); SSVs passed as parameter_set",
    "ecospy": "ecos SSP loader, fixed_step_algorithm at the base step (Jacobi, parallel); "
              "the SSP's named parameter set; initial values exchanged",
    "ours-sampled-jacobi": "the scenario itself, Python components in-process (sampled), "
                           "Jacobi: information (a sampled controller has no step delay)",
    "ours-sampled-gauss-seidel": "the scenario itself, Python components in-process "
                                 "(sampled), Gauss-Seidel: information",
}


@dataclass
class Run:
    """One master's run: ``ticks`` (base-step indices of the recorded rows) and the
    recorded signals by ``component.variable``."""

    master: str
    status: str = "ok"
    reason: str = ""
    settings: str = ""
    wall_time_s: float | None = None
    version: str = ""
    ticks: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    signals: dict[str, np.ndarray] = field(default_factory=dict)


def crosscheck(system: str | Path, masters=None, out: str | Path | None = None,
               tolerance: float = DEFAULT_TOLERANCE, overrides=(), stop_time: float | None = None,
               rates: str = "single", timeout: float = DEFAULT_TIMEOUT,
               allow_modules=()) -> dict[str, Any]:
    """Run ``system`` in ``masters`` and compare (module docstring).

    Parameters
    ----------
    system : str or Path
        A scenario (file or shipped name) or an ``.ssp`` archive.
    masters : sequence of str, optional
        Some of :data:`MASTERS` (default: all); ``ours-jacobi`` always runs.
    out : str or Path, optional
        Output folder (default ``results/crosscheck/<name>``).
    tolerance : float
        Largest difference for ``pass``.
    overrides : sequence of str
        ``--set`` values for a scenario (an SSP runs as it is).
    stop_time : float, optional
        Shorter run (s), in every master.
    rates : str
        ``"single"`` or ``"scenario"`` for a scenario's export (:func:`export_ssp`).
    timeout : float
        Longest run of one foreign master (s).

    Returns
    -------
    dict
        What ``crosscheck.json`` holds.
    """
    chosen = _chosen_masters(masters, tolerance)
    source = _Source.read(system, overrides, stop_time)
    out_dir = Path(out) if out is not None else Path("results") / "crosscheck" / source.name
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "runs").mkdir(exist_ok=True)
    ssp, notes = _the_ssp(source, out_dir, rates, allow_modules)
    case = _Case.read(ssp, out_dir, stop_time)
    runs = _run_masters(chosen, case, out_dir, timeout)
    if source.has_python:
        runs.update(_run_sampled(chosen, source, case, overrides, allow_modules))
    _save_runs(runs, out_dir)
    roles, k, settle = _metric_sampling(case)
    feedthrough = _feedthrough(case.sys_)
    report = _compare(runs, tolerance, roles, case.start, case.stop, case.n_ticks, case.base,
                      k, settle, feedthrough, _expected(case, runs, feedthrough))
    report.update({"system": str(system), "ssp": str(ssp), "tolerance": tolerance,
                   "start_time": case.start, "stop_time": case.stop, "base_step": case.base,
                   "metric_sample_step": k * case.base, "settle_time": settle,
                   "rates": rates if not source.is_ssp else "as in the SSP", "notes": notes,
                   "out_dir": str(out_dir)})
    _write(report, out_dir)
    return report


def _chosen_masters(masters, tolerance: float) -> list[str]:
    """The masters to run, the reference first (and ``tolerance`` checked)."""
    if not (tolerance >= 0 and math.isfinite(tolerance)):
        raise ScenarioError("--tolerance", "", f"expected a number >= 0, got {tolerance!r}")
    chosen = list(MASTERS) if not masters else list(dict.fromkeys(masters))
    unknown = [m for m in chosen if m not in MASTERS]
    if unknown:
        raise ScenarioError("--masters", "", f"unknown master(s) {unknown}; expected some of "
                            f"{list(MASTERS)}")
    if REFERENCE not in chosen:
        chosen.insert(0, REFERENCE)
    return chosen


@dataclass
class _Source:
    """What ``crosscheck`` was given: an SSP, or a scenario (loaded, with the
    overrides)."""

    path: Path
    name: str
    scenario: Any = None    #: wmr_cosim.scenario.schema.Scenario, None for an SSP

    @property
    def is_ssp(self) -> bool:
        return self.scenario is None

    @property
    def has_python(self) -> bool:
        """A scenario with Python components (exported as FMUs, and also run sampled)."""
        return self.scenario is not None and any(
            s.kind == "python" for s in self.scenario.components.values())

    @classmethod
    def read(cls, system: str | Path, overrides, stop_time: float | None) -> _Source:
        from wmr_cosim.scenario.schema import find_scenario, load_scenario

        path = Path(find_scenario(system))
        if path.suffix.lower() == ".ssp":
            if overrides:
                raise ScenarioError("--set", overrides[0], "applies to a scenario; an SSP runs "
                                    "as it is in every master (--stop-time shortens every run)")
            return cls(path, path.stem)
        ovs = list(overrides) + ([f"simulation.stop_time={stop_time!r}"] if stop_time else [])
        source = cls(path, "", load_scenario(path, ovs))
        source.name = source.scenario.name
        if source.has_python:
            from .export_fmu import builder

            # Its Python components become FMUs: refused before any folder is made.
            builder(2, "crosscheck of a scenario with Python components")
        return source


def _the_ssp(source: _Source, out_dir: Path, rates: str, allow_modules) -> tuple[Path, list]:
    """The SSP every master runs (a scenario is exported into ``out_dir`` first) and the
    notes the report gets about it."""
    if source.is_ssp:
        return source.path, []
    from .ssp import export_ssp

    ssp = out_dir / f"{source.name}.ssp"
    print(f"crosscheck: writing {ssp} (every component an FMU, rates={rates})",
          file=sys.stderr, flush=True)
    export_ssp(source.scenario, ssp, rates=rates, algorithm="jacobi",
               allow_modules=allow_modules)
    if not source.has_python:
        return ssp, []
    return ssp, ["The scenario's Python components were exported as FMUs for every master; "
                 "ours-sampled-* run them in-process (sampled) for information only."]


@dataclass
class _Case:
    """The SSP as every master sees it: the parsed system, its description, its scenario
    in our master, the run's times (s) and the job spec of a foreign master."""

    ssp: Path
    sys_: Any
    info: dict
    scenario: Any
    start: float
    stop: float
    spec: dict

    @property
    def base(self) -> float:
        return self.scenario.base_step

    @property
    def n_ticks(self) -> int:
        return self.scenario.n_ticks

    @property
    def names(self) -> dict[str, str]:
        """SSP component path -> component name."""
        return {c.path: c.name for c in self.sys_.components}

    @classmethod
    def read(cls, ssp: Path, out_dir: Path, stop_time: float | None) -> _Case:
        from wmr_cosim.scenario.schema import load_scenario
        from wmr_cosim.scenario.ssp import parse_ssp

        from .ssp import describe_ssp

        sys_ = parse_ssp(ssp, out_dir / "extracted")
        info = describe_ssp(ssp)
        start = sys_.start_time or 0.0
        stop = stop_time if stop_time is not None else sys_.stop_time
        if stop is None:
            raise ScenarioError(str(ssp), "DefaultExperiment", "no stopTime; give --stop-time")
        scenario = load_scenario(ssp, [f"simulation.stop_time={stop!r}"])
        case = cls(ssp, sys_, info, scenario, start, stop, {})
        case.spec = _foreign_spec(case)
        return case


def _foreign_spec(case: _Case) -> dict:
    """What a foreign master's child process needs
    (:func:`wmr_experiments.foreign_masters.run_master`): plain data."""
    sys_ = case.sys_
    outputs = {c.path: [k for k, kind in c.connectors.items() if kind == "output"
                        and _var(c.info, k).kind in ("real", "integer", "boolean")]
               for c in sys_.components}
    return {"ssp": str(case.ssp.resolve()), "start": case.start, "stop": case.stop,
            "base_step": case.base, "n_steps": case.n_ticks, "outputs": outputs,
            "names": case.names,
            "parameters": {c.path: {k: [_var(c.info, k).kind, v]
                                    for k, v in c.parameters.items()}
                           for c in sys_.components},
            "osp_base_step": sys_.osp_base_step, "set_names": _set_names(case.ssp)}


def _run_masters(chosen: list[str], case: _Case, out_dir: Path, timeout: float
                 ) -> dict[str, Run]:
    """Each chosen master's run of the SSP (a foreign one that cannot run it: skipped)."""
    # Every foreign master runs the FMUs in its own process; so does ours here.
    in_process = [f"components.{c.name}.isolation=none" for c in case.sys_.components]
    runs: dict[str, Run] = {}
    for master in chosen:
        print(f"crosscheck: {master} ...", file=sys.stderr, flush=True)
        if master.startswith("ours-"):
            algorithm = master.removeprefix("ours-")
            runs[master] = _run_ours(master, case.ssp, [f"simulation.stop_time={case.stop!r}",
                                                        f"simulation.algorithm={algorithm}",
                                                        *in_process], case.base, case.start)
            continue
        reason = _cannot(master, case.sys_, case.scenario)
        if reason:
            runs[master] = Run(master, "skipped", reason, SETTINGS[master])
        else:
            runs[master] = _run_child(master, case.spec, out_dir, timeout)
    return runs


def _run_sampled(chosen: list[str], source: _Source, case: _Case, overrides, allow_modules
                 ) -> dict[str, Run]:
    """The scenario itself, its Python components in-process, with each algorithm of an
    ``ours-*`` master chosen (for information)."""
    algorithms = {m.removeprefix("ours-") for m in chosen if m.startswith("ours-")}
    runs = {}
    for master in SAMPLED:
        algorithm = master.removeprefix("ours-sampled-")
        if algorithm not in algorithms:
            continue
        print(f"crosscheck: {master} ...", file=sys.stderr, flush=True)
        runs[master] = _run_ours(master, source.path, list(overrides) + [
            f"simulation.stop_time={case.stop!r}", f"simulation.algorithm={algorithm}"],
            case.base, case.start, allow_modules=allow_modules)
    return runs


def _save_runs(runs: dict[str, Run], out_dir: Path) -> None:
    """Each run's values in ``runs/<master>.npz``."""
    for run in runs.values():
        if run.status == "ok":
            np.savez_compressed(out_dir / "runs" / f"{run.master}.npz", ticks=run.ticks,
                                **{k.replace("/", "_"): v for k, v in run.signals.items()})


def _metric_sampling(case: _Case) -> tuple[dict[str, str], int, float]:
    """The metric roles (role -> component), the controller's sample in base steps and
    the settle time (s) the position MSE uses."""
    names = case.names
    roles = {r: c for r, c in roles_of(case.scenario).items()
             if c in case.scenario.components}
    ctrl = roles.get("controller")
    ctrl_path = next((p for p, n in names.items() if n == ctrl), None)
    described = case.info["components"].get(ctrl_path, {})
    sample = (described.get("sample_step") or described.get("step")
              or (case.scenario.components[ctrl].step if ctrl in case.scenario.components
                  else case.base))
    settle = case.sys_.settle_time if case.sys_.settle_time is not None \
        else case.scenario.settle_time
    return roles, max(1, round(sample / case.base)), settle


def _expected(case: _Case, runs: dict[str, Run], feedthrough: set[str]) -> dict[str, str]:
    """The documented differences of this system: master -> the reason."""
    expected = {}
    zero_start = _zero_start_issues(case.sys_, case.info, runs.get(REFERENCE))
    if zero_start:
        expected["fmpy"] = ("expected: FMPy's SSP simulation starts every connector at 0.0 "
                            "(it exchanges nothing during initialisation), and here connected "
                            "outputs are not 0 at the start time (" + ", ".join(zero_start)
                            + "), so its first step differs")
    names = case.names
    chained = sorted({f"{names[c.source[0]]}.{c.source[1]}" for c in case.sys_.connections
                      if c.transformed or f"{names[c.source[0]]}.{c.source[1]}" in feedthrough})
    if chained:
        expected["ours-gauss-seidel"] = (
            "expected: outputs with direct feedthrough feed other FMUs ("
            + ", ".join(chained[:4]) + (", ..." if len(chained) > 4 else "")
            + "; a LinearTransformation is a gain component here), which Gauss-Seidel "
            "passes on at once and Jacobi one step later")
    return expected


def _var(info, name: str):
    from wmr_cosim.scenario.ssp import variable

    return variable(info, name)


def _feedthrough(sys_) -> set[str]:
    """Recorded signals (``component.output``) that depend directly on a connected input
    (the FMU's ModelStructure): a master that records after ``doStep`` and before setting
    the new inputs (libcosim, FMPy) shows them for the old inputs, ours and ecos for the
    new ones."""
    connected: dict[str, set[str]] = {}
    for conn in sys_.connections:
        connected.setdefault(conn.target[0], set()).add(conn.target[1])
    out = set()
    for c in sys_.components:
        ins = connected.get(c.path, set())
        for name, deps in c.info.depends.items():
            if ins & set(deps) and c.connectors.get(name) == "output":
                out.add(f"{c.name}.{name}")
    return out


def _zero_start_issues(sys_, info: dict, ref: Run | None) -> list[str]:
    """Connections whose source is not 0 after initialisation (in our run) and whose
    destination uses the value at once: a master whose connectors start at 0.0 (FMPy's
    SSP simulation) differs from the first step on. An exported component with inputs
    takes its first sample from the values at the end of initialisation, which the SSV's
    start values give, so it does not count."""
    if ref is None or ref.status != "ok" or not len(ref.ticks) or ref.ticks[0] != 0:
        return []
    names = {c.path: c.name for c in sys_.components}
    out = []
    for conn in sys_.connections:
        dst = info["components"].get(conn.target[0], {})
        if dst.get("kind") == "exported":
            continue
        sig = f"{names[conn.source[0]]}.{conn.source[1]}"
        values = ref.signals.get(sig)
        if values is not None and len(values) and values[0] != 0.0:
            out.append(f"{sig} = {values[0]:.6g}")
    return sorted(set(out))


def _set_names(ssp: Path) -> list[str]:
    """Names of the parameter sets an SSP's SSVs and inline sets declare."""
    import zipfile

    from lxml import etree
    from wmr_cosim.scenario.ssp import NS, parser

    out: list[str] = []
    with zipfile.ZipFile(ssp) as zf:
        for n in zf.namelist():
            if n.endswith((".ssv", ".ssd")):
                root = etree.fromstring(zf.read(n), parser())
                for ps in root.iter(f"{{{NS['ssv']}}}ParameterSet"):
                    if ps.get("name") not in out:
                        out.append(ps.get("name"))
    return out


def _installed(module: str) -> bool:
    """True when ``module`` can be found (not imported: the child process does that)."""
    return importlib.util.find_spec(module) is not None


def _cannot(master: str, sys_, scenario) -> str | None:
    """Why ``master`` cannot run this SSP here, or None."""
    module = {"libcosim": "libcosimpy", "fmpy": "fmpy", "ecospy": "ecospy"}[master]
    if not _installed(module):
        return f"{module} is not installed (pip install {module})"
    fmi3 = [c.path for c in sys_.components if c.info.fmi_version == 3]
    if master == "libcosim":
        if sys_.nested:
            return "libcosim's SSP loader reads the Components of the top-level System only"
        if sys_.system_bindings:
            return "libcosim's SSP loader applies ParameterBindings of components only"
        untyped = [f"{c.path}.{k}" for c in sys_.components for k, t in c.types.items()
                   if t is None]
        if untyped:
            return ("libcosim's SSP loader needs a type element in every connector; "
                    f"missing in {untyped[:3]}")
        if fmi3:
            return f"FMI 3.0 FMUs ({fmi3}) are not run by this libcosim"
    if master == "fmpy":
        steps = {s.step for s in scenario.components.values()}
        if len(steps) > 1:
            return ("FMPy's SSP simulation steps every FMU with one step size; this SSP has "
                    f"{sorted(steps)} s")
        if any(c.transformed for c in sys_.connections):
            return ("FMPy's SSP simulation never applies LinearTransformation (it reads them "
                    "in the ssd namespace, SSP 1.0 puts them in ssc)")
        if fmi3:
            return f"FMPy's SSP simulation runs FMI 1.0/2.0 FMUs only; {fmi3} are FMI 3.0"
        names = [c.path for c in sys_.components]
        for a in names:
            for b in names:
                if a != b and b.startswith(a):
                    return (f"FMPy's SSP simulation matches parameters by name prefix, and "
                            f"component {a!r} is a prefix of {b!r}")
        for c in sys_.components:
            for k, v in c.parameters.items():
                var = _var(c.info, k)
                if var.kind in ("string", "binary") and str(v) != (var.start or ""):
                    return (f"FMPy's SSP simulation cannot set the String parameter "
                            f"{c.path}.{k}, which differs from its start value")
    if master == "ecospy":
        steps = {s.step for s in scenario.components.values()}
        if len(steps) > 1:
            return ("ecos's fixed_step_algorithm steps a model with a coarser step every "
                    "k-th base step, and then by the base step size (ecos 0.7.2): several "
                    f"step sizes ({sorted(steps)} s) do not mean there what they mean here")
        if sys_.nested:
            return "ecos's SSP loader reads the Components of the top-level System only"
        if sys_.system_bindings:
            return "ecos's SSP loader applies ParameterBindings of components only"
        if len(_set_names(sys_.path)) > 1:
            return ("ecos applies one named parameter set, and this SSP has several: "
                    f"{_set_names(sys_.path)}")
    return None


def _run_ours(master: str, path: Path, overrides: list[str], base: float, start: float,
              allow_modules=()) -> Run:
    from wmr_cosim.scenario.schema import load_scenario
    from wmr_cosim.simulation import Simulation

    run = Run(master, settings=SETTINGS[master])
    t0 = time.perf_counter()
    try:
        sc = load_scenario(path, overrides)
        sim = Simulation(sc, keep_in_memory=True, plots=False, allow_modules=allow_modules)
        res = sim.run(progress=False)
    except (ScenarioError, RuntimeError, OSError) as exc:
        return Run(master, "failed", f"{type(exc).__name__}: {exc}", SETTINGS[master])
    run.wall_time_s = time.perf_counter() - t0
    if res.error is not None:
        run.status, run.reason = "failed", str(res.error)
    run.ticks = np.rint((res.time - start) / base).astype(int)
    run.signals = {k: np.asarray(v, dtype=float) for k, v in res.signals.items()
                   if np.asarray(v).dtype.kind in "fiub"}
    return run


def _run_child(master: str, spec: dict, out_dir: Path, timeout: float) -> Run:
    """Run a foreign master in a child process
    (:func:`wmr_experiments.foreign_masters.run_master`)."""
    run = Run(master, settings=SETTINGS[master])
    with tempfile.TemporaryDirectory(prefix="wmr-xcheck-") as tmp:
        spec_path = Path(tmp) / "spec.json"
        data_path = Path(tmp) / "data.npz"
        spec_path.write_text(json.dumps({**spec, "master": master, "out": str(data_path)}))
        cmd = [sys.executable, "-m", "wmr_experiments.foreign_masters", str(spec_path)]
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                                  cwd=str(out_dir), env=env)
        except subprocess.TimeoutExpired:
            return Run(master, "failed", f"timed out after {timeout:g} s", SETTINGS[master])
        report = None
        for line in reversed(proc.stdout.strip().splitlines()):
            if line.startswith("{"):
                try:
                    report = json.loads(line)
                    break
                except json.JSONDecodeError:
                    continue
        if report is None:
            tail = " ".join((proc.stderr or "").strip().splitlines()[-3:])
            return Run(master, "failed", f"the child process exited with status "
                       f"{proc.returncode} without a result: {tail[-400:]}", SETTINGS[master])
        run.status = report["status"]
        run.reason = report.get("reason", "")
        run.wall_time_s = report.get("wall_time_s")
        run.version = report.get("version", "")
        if run.version:
            run.settings = f"{run.settings} ({run.version})"
        if run.status == "ok":
            with np.load(data_path) as z:
                run.ticks = np.asarray(z["__ticks__"], dtype=int)
                run.signals = {k: np.asarray(z[k], dtype=float) for k in z.files
                               if k != "__ticks__"}
    return run


# -- comparing and writing ---------------------------------------------------------------
def _mse(run: Run, roles: dict, start: float, stop: float, n_ticks: int, k: int,
         settle: float) -> float | None:
    """The position MSE from a run's recorded values (the tracking metrics' definition)."""
    from .tracking import TrackingMetrics

    if not roles or run.status != "ok" or not run.signals:
        return None
    names = list(run.signals)
    tm = TrackingMetrics(roles.get("plant", "plant"), roles.get("reference", "reference"),
                         roles.get("controller", "controller"), sample_ticks=k,
                         sample_step=k * (stop - start) / n_ticks, settle_time=settle)
    tm.start(names, ["real"] * len(names), start)
    cols = [run.signals[s] for s in names]
    for row, n in enumerate(run.ticks):
        t = start + (stop - start) * int(n) / n_ticks
        tm.record(int(n), t, [c[row] for c in cols])
    return tm.result()["mse_position"]


def _compare(runs: dict[str, Run], tol: float, roles: dict, start: float, stop: float,
             n_ticks: int, base: float, k: int, settle: float,
             feedthrough: set[str] = frozenset(),
             expected: dict[str, str] | None = None) -> dict[str, Any]:
    """Each master's entry of the report (its differences from the reference and its
    verdict), and whether they all pass."""
    ref = runs[REFERENCE]
    ref_mse = _mse(ref, roles, start, stop, n_ticks, k, settle)
    masters = []
    for name, run in runs.items():
        entry: dict[str, Any] = {"master": name, "status": run.status, "reason": run.reason,
                                 "settings": run.settings, "wall_time_s": run.wall_time_s,
                                 "mse_position": _mse(run, roles, start, stop, n_ticks, k,
                                                      settle),
                                 "signals": {}, "compared_samples": 0}
        _judge(entry, run, ref, tol, feedthrough, expected or {})
        if entry["mse_position"] is not None and ref_mse is not None:
            entry["mse_position_diff"] = abs(entry["mse_position"] - ref_mse)
        masters.append(entry)
    compared = [m for m in masters if m["verdict"] in ("pass", "differs", "failed")]
    # "expected" (a documented limitation of that master) and "skipped" do not fail.
    ok = all(m["verdict"] == "pass" for m in compared) and ref.status == "ok"
    return {"masters": masters, "ok": ok,
            "signals": sorted({s for m in masters for s in m["signals"]}),
            "feedthrough_signals": sorted(feedthrough)}


def _judge(entry: dict[str, Any], run: Run, ref: Run, tol: float, feedthrough: set[str],
           expected: dict[str, str]) -> None:
    """Fill in ``entry``'s differences and verdict for ``run`` against ``ref``."""
    name = run.master
    if name == REFERENCE:
        entry["verdict"] = "reference" if run.status == "ok" else "failed"
        return
    if run.status == "skipped":
        entry["verdict"] = "skipped"
        return
    if run.status != "ok" or ref.status != "ok":
        entry["verdict"] = "failed"
        return
    entry["signals"], entry["compared_samples"] = _differences(run, ref)
    judged = [d for sig, d in entry["signals"].items() if sig not in feedthrough]
    worst = max(judged, default=0.0)
    entry["max_abs_diff"] = worst if entry["signals"] else None
    entry["max_abs_diff_feedthrough"] = max(
        [d for sig, d in entry["signals"].items() if sig in feedthrough], default=None)
    if name in SAMPLED:
        entry["verdict"] = "info"
    elif not entry["signals"]:
        entry["verdict"] = "failed"
        entry["reason"] = "no signal in common with ours-jacobi"
    elif worst <= tol:
        entry["verdict"] = "pass"
    elif name in expected:
        entry["verdict"] = "expected"
        entry["reason"] = expected[name]
    else:
        entry["verdict"] = "differs"


def _differences(run: Run, ref: Run) -> tuple[dict[str, float], int]:
    """The largest absolute difference of each signal ``run`` and ``ref`` both recorded,
    over the base steps both recorded (NaN samples left out), and how many those are."""
    ref_pos = {int(n): i for i, n in enumerate(ref.ticks)}
    rows_run, rows_ref = [], []
    for i, n in enumerate(run.ticks):
        j = ref_pos.get(int(n))
        if j is not None:
            rows_run.append(i)
            rows_ref.append(j)
    out = {}
    for sig, values in run.signals.items():
        if sig not in ref.signals or not rows_run:
            continue
        a = values[rows_run]
        b = ref.signals[sig][rows_ref]
        both = ~(np.isnan(a) | np.isnan(b))
        d = float(np.max(np.abs(a[both] - b[both]))) if both.any() else 0.0
        out[sig] = d if math.isfinite(d) else math.inf
    return out, len(rows_run)


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        if v == 0:
            return "0"
        if not math.isfinite(v):
            return str(v)
        return f"{v:.3g}"
    return str(v)


def _write(report: dict, out: Path) -> None:
    """``crosscheck.json``, ``crosscheck.csv`` and ``crosscheck.md``."""
    (out / "crosscheck.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    _write_csv(report, out / "crosscheck.csv")
    (out / "crosscheck.md").write_text(_markdown(report))


def _write_csv(report: dict, path: Path) -> None:
    """One row per master and signal (a master without signals: one row); text cells as
    :func:`~wmr_cosim.output.outdir.csv_text` writes them (never a spreadsheet formula)."""
    from wmr_cosim.output.outdir import csv_text

    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["master", "status", "verdict", "signal", "max_abs_diff",
                    "compared_samples", "wall_time_s", "mse_position", "reason"])
        for m in report["masters"]:
            head = [csv_text(m["master"]), m["status"], m["verdict"]]
            tail = [str(m["compared_samples"]), _fmt(m["wall_time_s"]),
                    _fmt(m["mse_position"]), csv_text(m["reason"])]
            for sig, d in (m["signals"] or {"": None}).items():
                w.writerow(head + [csv_text(sig), "" if d is None else repr(d)] + tail)


def _markdown(report: dict) -> str:
    """``crosscheck.md``: the masters' table, the differences per signal, the notes."""
    from wmr_cosim.output.outdir import markdown_cell as cell

    masters = report["masters"]
    md = [f"# Cross-check: {cell(report['system'])}", "",
          f"SSP: `{report['ssp']}`; {report['start_time']:g} to {report['stop_time']:g} s, "
          f"base step {report['base_step']:g} s, rates: {report['rates']}; tolerance "
          f"{report['tolerance']:g}; reference: ours-jacobi. Position MSE from each "
          f"master's recorded values at the controller instants (every "
          f"{report['metric_sample_step']:g} s) with t >= {report['settle_time']:g} s.", "",
          "| master | verdict | largest difference | position MSE | wall time (s) | settings |",
          "|---|---|---:|---:|---:|---|"]
    for m in masters:
        verdict = m["verdict"] + (f": {m['reason']}" if m["reason"] else "")
        md.append(f"| {m['master']} | {cell(verdict)} | {_fmt(m.get('max_abs_diff'))} | "
                  f"{_fmt(m['mse_position'])} | {_fmt(m['wall_time_s'])} | "
                  f"{cell(m['settings'])} |")
    shown = [m for m in masters if m["signals"]]
    if shown:
        md += ["", "Largest absolute difference from ours-jacobi, per signal:", "",
               "| signal | " + " | ".join(m["master"] for m in shown) + " |",
               "|---|" + "---:|" * len(shown)]
        for sig in report["signals"]:
            mark = " (*)" if sig in report["feedthrough_signals"] else ""
            md.append(f"| {cell(sig)}{mark} | " + " | ".join(_fmt(m["signals"].get(sig))
                                                             for m in shown) + " |")
        if report["feedthrough_signals"]:
            md += ["", "(*) Outputs with direct feedthrough from a connected input (the "
                   "FMU's ModelStructure): libcosim and FMPy record them right after doStep, "
                   "for the inputs of the step just taken; ours and ecos after the new inputs "
                   "are set. Shown, not part of the verdict; the states they come from are."]
    if report["notes"]:
        md += [""] + [f"- {n}" for n in report["notes"]]
    md += ["", "Overall: " + ("every master that ran agrees within the tolerance"
                              if report["ok"] else "some master differs or failed")]
    return "\n".join(md) + "\n"
