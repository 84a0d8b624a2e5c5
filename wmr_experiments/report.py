"""``wmr-cosim report``: the paper's experiments with six controllers, Table 4, Figs. 4-7,
and the experiments beyond the paper.

Each paper scenario (``scenarios/paper_case1.toml``, ``paper_case2.toml``) is run with:

- ``adaptive``: the adaptive fuzzy NMPC, as the scenario file has it (the paper);
- ``non_adaptive``: the same NMPC with the fuzzy model frozen after initialisation;
- ``baseline``: the python-control LQR on the linearised error model (non-adaptive);
- ``lqi``: the same design with integral action on the position errors
  (:mod:`wmr_components.lqi`);
- ``offset_free``: the same NMPC predicting with the nominal model and a disturbance
  observer (:mod:`wmr_components.offset_free`), the fair non-fuzzy adaptive baseline;
- ``oracle``: the NMPC predicting with the exact plant model, i.e. the plant's true
  parameters and, in case 2, the disturbance (on during the whole metric window);
  it bounds what any predictor can do with these horizons and weights on the circle.

Only the controller changes between the runs; the plant, its uncertainty and the
reference are the scenario's. Case 2's variants also ask for the metric window from the
disturbance's onset (``[metrics] windows = { onset = 5.0 }``), so the table shows how
each controller rides through the step, not only where it settles.

Beyond the paper (``robustness.md``, ``robustness.csv``; :data:`EXPERIMENTS`):

- ``robust``: ``robust_case1.toml`` (longer horizon, velocity weights, multi-start)
  against the paper's settings, from four starts facing away or far from the circle;
- ``delay``: ``delay_case1.toml`` (0.2 s actuation delay, known to the controllers),
  and the paper's NMPC that ignores it;
- ``noisy``: ``noisy_case1.toml`` (sensor noise; the Kalman adaptation law) with every
  controller, and the paper's gradient law under the same noise;
- ``figure_eight``: ``figure_eight.toml`` with every controller;
- ``high_speed``: case 1 on a circle of radius 10 m at 4.5 m/s (0.45 rad/s), close to
  the voltage bound, with the paper's and the robust settings.

and the figure of what the adapted fuzzy model knows off its trajectory
(``coverage.png``: the one-step error at the steady states of a grid of operating
points, before and after case 1 and the figure-eight). The runs are independent: they
go to the study engine (:mod:`.engine`, worker processes of a local Dask cluster), each
writing its own folder, and a failed run is reported without losing the others.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from wmr_cosim.scenario.schema import find_scenario, load_scenario, parse_scenario
from wmr_fmus.plant_table import table

from .engine import RunResult, RunTask, dask_available, default_workers, run_local, run_many

__all__ = ["CONTROLLERS", "EXPERIMENTS", "PAPER_TABLE4", "ReportRunsFailed", "coverage_grid",
           "make_report", "scenario_variant"]

CASES = ("paper_case1", "paper_case2")
CONTROLLERS = ("adaptive", "non_adaptive", "baseline", "lqi", "offset_free", "oracle")
LABELS = {
    "adaptive": "adaptive fuzzy NMPC",
    "non_adaptive": "non-adaptive fuzzy NMPC",
    "baseline": "linear LQR baseline (python-control)",
    "lqi": "LQI: LQR with integral action (python-control)",
    "offset_free": "offset-free NMPC (nominal model + disturbance observer)",
    "oracle": "exact-model NMPC (oracle)",
}
#: Table 4 of the paper (mean square errors after reaching the trajectory).
PAPER_TABLE4 = {
    "adaptive": {"mse_position": 0.0019, "mse_velocity": 0.099},
    "non_adaptive": {"mse_position": 0.0453, "mse_velocity": 0.3445},
}
#: The NMPC parameters that only the fuzzy and the oracle predictors take.
_PREDICTOR_ONLY = ("predictor", "alpha", "fuzzy", "oracle", "oracle_model", "observer")
#: What the linear baselines keep of the NMPC's parameters.
_LINEAR_KEEP = ("trajectory", "model", "T", "u_min", "u_max", "delay")

#: Starts of the robustness experiment: plant parameters over the scenario's.
STARTS = {
    "theta0=-pi": {"theta0": -math.pi},
    "theta0=-pi/2": {"theta0": -math.pi / 2},
    "theta0=pi": {"theta0": math.pi},
    "(40, 0, 0)": {"x0": 40.0, "y0": 0.0, "theta0": 0.0},
}
#: The circle near the voltage bound: 4.5 m/s on a radius of 10 m.
HIGH_SPEED = {"kind": "circle", "center": [10.0, 25.0], "radius": 10.0, "omega": 0.45}
#: The settings of ``robust_case1.toml`` beyond the paper's.
ROBUST_SETTINGS = {"Np": 15, "Nc": 3, "Qv": [10.0, 1.0], "multistart": 2}

#: The experiments beyond the paper: name -> (scenario, description).
EXPERIMENTS = {
    "robust": ("robust_case1", "starts facing away or far off; MSE over t >= 20 s"),
    "delay": ("delay_case1", "0.2 s actuation delay, compensated"),
    "noisy": ("noisy_case1", "sensor noise (seed 1)"),
    "figure_eight": ("figure_eight", "figure-eight a = 7.5 m, 0.2 rad/s"),
    "high_speed": ("paper_case1", "circle R = 10 m at 4.5 m/s; MSE over t >= 20 s"),
}


# ---------------------------------------------------------------------- variants
def scenario_variant(data: dict[str, Any], controller: str) -> dict[str, Any]:
    """Scenario data with the controller component replaced by one of :data:`CONTROLLERS`.

    Parameters
    ----------
    data : dict
        A scenario as parsed from TOML whose controller is the adaptive NMPC (a paper
        scenario or one of the experiments beyond the paper).
    controller : str
        One of :data:`CONTROLLERS`.

    Returns
    -------
    dict
        A deep copy: only the controller's table, the name and, for a scenario with a
        ``disturbance`` component, the metric window ``onset`` (from its ``t_on``)
        differ. A fuzzy law's ``noise`` (the sensor's) is passed on to the offset-free
        NMPC's observer, so both estimators are told the same noise.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; expected one of {CONTROLLERS}")
    d = copy.deepcopy(data)
    d["name"] = f"{data.get('name', 'scenario')}_{controller}"
    dist = d["components"].get("disturbance")
    if dist is not None:
        t_on = float(dist.get("parameters", {}).get("t_on", 5.0))
        windows = d.setdefault("metrics", {}).setdefault("windows", {})
        windows.setdefault("onset", t_on)
    ctrl = d["components"]["controller"]
    params = ctrl.setdefault("parameters", {})
    fuzzy = params.get("fuzzy") or {}
    if controller == "adaptive":
        params["predictor"] = "fuzzy"
    elif controller == "non_adaptive":
        params["predictor"] = "fuzzy-fixed"
    elif controller == "oracle":
        plant = d["components"]["plant"].get("parameters", {})
        params.pop("fuzzy", None)
        params["predictor"] = "oracle"
        physical = table().names("physical")
        params["oracle_model"] = {k: v for k, v in plant.items() if k in physical}
        if dist is not None:
            dp = dist.get("parameters", {})
            params["oracle"] = {"tau_d": [float(dp.get("tau_d_v", 0.0)),
                                          float(dp.get("tau_d_w", 0.0))]}
    elif controller == "offset_free":
        ctrl["type"] = "components.offset_free:OffsetFreeNMPC"
        kept = {k: v for k, v in params.items() if k not in _PREDICTOR_ONLY}
        if "noise" in fuzzy:
            kept["observer"] = {"noise": list(fuzzy["noise"])}
        ctrl["parameters"] = kept
    else:
        ctrl["type"] = ("components.baseline:LQRBaseline" if controller == "baseline"
                        else "components.lqi:LQIBaseline")
        ctrl["parameters"] = {k: v for k, v in params.items() if k in _LINEAR_KEEP}
    return d


def _with_window(d: dict[str, Any], name: str, start: float) -> dict[str, Any]:
    d.setdefault("metrics", {}).setdefault("windows", {})[name] = start
    return d


def _extended_runs(experiments: tuple[str, ...]) -> list[tuple[str, str, dict, str, str]]:
    """``(experiment, variant, scenario data, source path, label)`` of every extra run."""
    runs = []

    def load(name: str):
        path = find_scenario(name)
        return load_scenario(path).data, str(path)

    if "robust" in experiments:
        robust, rsrc = load("robust_case1")
        paper, psrc = load("paper_case1")
        for start, over in STARTS.items():
            d = scenario_variant(robust, "adaptive")
            d["components"]["plant"]["parameters"].update(over)
            d["name"] = f"robust_case1_{_slug(start)}"
            runs.append(("robust", f"robust settings, {start}", d, rsrc,
                         "adaptive fuzzy NMPC, robust settings"))
            d = _with_window(scenario_variant(paper, "adaptive"), "converged", 20.0)
            d["components"]["plant"]["parameters"].update(over)
            d["name"] = f"paper_case1_{_slug(start)}"
            runs.append(("robust", f"paper settings, {start}", d, psrc,
                         "adaptive fuzzy NMPC, paper settings"))
        d = _with_window(scenario_variant(paper, "oracle"), "converged", 20.0)
        d["components"]["plant"]["parameters"].update(STARTS["theta0=-pi/2"])
        d["name"] = "paper_case1_oracle_facing_away"
        runs.append(("robust", "oracle, paper settings, theta0=-pi/2", d, psrc,
                     LABELS["oracle"]))
    if "delay" in experiments:
        data, src = load("delay_case1")
        for ctrl in CONTROLLERS:
            runs.append(("delay", ctrl, scenario_variant(data, ctrl), src, LABELS[ctrl]))
        for ctrl, label in (("adaptive", "adaptive fuzzy NMPC, delay not compensated "
                                          "(the paper's)"),
                            ("baseline", "linear LQR baseline, delay not compensated")):
            d = scenario_variant(data, ctrl)
            d["components"]["controller"]["parameters"]["delay"] = 0.0
            d["name"] = f"delay_case1_{ctrl}_uncompensated"
            runs.append(("delay", f"{ctrl}_uncompensated", d, src, label))
    if "noisy" in experiments:
        data, src = load("noisy_case1")
        for ctrl in CONTROLLERS:
            runs.append(("noisy", ctrl, scenario_variant(data, ctrl), src, LABELS[ctrl]))
        d = scenario_variant(data, "adaptive")
        params = d["components"]["controller"]["parameters"]
        params.pop("fuzzy", None)
        params["alpha"] = 0.92
        d["name"] = "noisy_case1_gradient_law"
        runs.append(("noisy", "adaptive_gradient_law", d, src,
                     "adaptive fuzzy NMPC, the paper's gradient law (alpha = 0.92)"))
    if "figure_eight" in experiments:
        data, src = load("figure_eight")
        for ctrl in CONTROLLERS:
            runs.append(("figure_eight", ctrl, scenario_variant(data, ctrl), src,
                         LABELS[ctrl]))
    if "high_speed" in experiments:
        data, src = load("paper_case1")
        data = _with_window(copy.deepcopy(data), "converged", 20.0)
        data["shared"]["trajectory"] = dict(HIGH_SPEED)
        for ctrl, robust in (("adaptive", False), ("adaptive", True),
                             ("non_adaptive", False), ("lqi", False)):
            d = scenario_variant(data, ctrl)
            if robust:
                d["components"]["controller"]["parameters"].update(ROBUST_SETTINGS)
            tag = f"{ctrl}_robust" if robust else ctrl
            d["name"] = f"high_speed_{tag}"
            label = LABELS[ctrl] + (", robust settings" if robust else
                                    ", paper settings" if ctrl != "lqi" else "")
            runs.append(("high_speed", tag, d, src, label))
    return runs


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


# ---------------------------------------------------------------------- coverage
def coverage_grid(predictor, plant_model, v=None, w=None, u_max: float = 12.0):
    """One-step errors of a fuzzy predictor at the plant's steady states over a grid.

    At an operating point ``(v, omega)`` held by the plant's steady-state voltages
    ``u*`` the plant stays where it is, so the model's one-step error there is
    ``f(v, omega, u*) - (v, omega)``: what the model gets wrong about holding that
    operating point (what the NMPC's reference input and predictions rest on).

    Parameters
    ----------
    predictor : FuzzyPredictor
        The model (its current systems).
    plant_model : RobotParameters
        The true plant.
    v, w : array_like, optional
        Grid axes (m/s, rad/s); default 81 x 81 points over the reachable range.
    u_max : float
        Voltage bound (V): points that need more are masked (nan).

    Returns
    -------
    dict
        ``v``, ``w`` (the axes), ``err_v`` (m/s) and ``err_w`` (rad/s), shape
        ``(len(w), len(v))``, nan where the plant cannot hold the point.
    """
    from wmr_components.robot_model import steady_state_voltages

    v = np.linspace(-4.5, 4.5, 81) if v is None else np.asarray(v, dtype=float)
    w = np.linspace(-5.0, 5.0, 81) if w is None else np.asarray(w, dtype=float)
    V, W = np.meshgrid(v, w)
    u = steady_state_voltages(plant_model, V, W)
    ok = np.all(np.abs(u) <= u_max, axis=-1)
    v1, w1 = predictor.one_step_batch(V.ravel(), W.ravel(), u[..., 0].ravel(),
                                      u[..., 1].ravel())
    err_v = np.where(ok, v1.reshape(V.shape) - V, np.nan)
    err_w = np.where(ok, w1.reshape(W.shape) - W, np.nan)
    return {"v": v, "w": w, "err_v": err_v, "err_w": err_w}


def _coverage(sim) -> dict[str, Any] | None:
    """Grids of the controller's fuzzy model before and after the run (None when the
    controller has no fuzzy model)."""
    from wmr_components.fuzzy.predictor import FuzzyPredictor
    from wmr_components.robot_model import RobotParameters

    ctrl = sim.system.components.get("controller")
    pred = getattr(ctrl, "predictor", None)
    if not isinstance(pred, FuzzyPredictor):
        return None
    plant = sim.scenario.components["plant"].parameters
    physical = table().names("physical")
    truth = RobotParameters.from_dict({k: v for k, v in plant.items() if k in physical})
    after = coverage_grid(pred, truth)
    adapted = pred.systems
    pred.systems = pred._initial
    try:
        before = coverage_grid(pred, truth)
    finally:
        pred.systems = adapted
    return {"before": before, "after": after}


# ---------------------------------------------------------------------- running
def collect_coverage(sim) -> dict[str, Any] | None:
    """The coverage grids of a finished run (the engine's ``collect`` hook)."""
    return _coverage(sim)


class ReportRunsFailed(RuntimeError):
    """Some runs of the report failed; the tables and figures of the others were
    written. ``failed`` maps ``"group/run"`` to the reason."""

    def __init__(self, failed: dict[str, str], out: Path) -> None:
        self.failed = failed
        lines = "; ".join(f"{k}: {v}" for k, v in failed.items())
        super().__init__(f"{len(failed)} run(s) of the report failed ({lines}); the "
                         f"others' tables and figures are in {out}")


def make_report(out_dir: Path | str = "results/report", jobs: int | None = None,
                stop_time: float | None = None, cases: tuple[str, ...] = CASES,
                controllers: tuple[str, ...] = CONTROLLERS,
                experiments: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Run every case with every controller, and the experiments beyond the paper, and
    write the tables and the figures.

    Parameters
    ----------
    out_dir : Path
        Output folder; each run's own results go to ``out_dir/<case>/<controller>/``
        (``out_dir/<experiment>/<variant>/`` for the others).
    jobs : int, optional
        Worker processes (default: the number of CPUs; 1, or Dask not installed: the
        runs go one after the other in this process).
    stop_time : float, optional
        Shorten every run (s); default: the scenarios' 60 s.
    cases, controllers : tuple of str
        Subsets of the paper's table, for tests.
    experiments : tuple of str, optional
        Subset of :data:`EXPERIMENTS` (default: all; ``()``: the paper's table only).

    Returns
    -------
    dict
        ``{case: {controller: metrics}}`` and, when experiments ran, ``"extended"``:
        ``{experiment: {variant: metrics}}``; also written as ``report.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from wmr_cosim.hosting.fmi.builtins import builtin_fmu

    builtin_fmu("wmr")  # build once here, not in each worker at the same time
    experiments = tuple(EXPERIMENTS) if experiments is None else tuple(experiments)
    unknown = sorted(set(experiments) - set(EXPERIMENTS))
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; expected some of "
                         f"{list(EXPERIMENTS)}")
    tasks, keys = [], []

    def add(data: dict[str, Any], source: str, run_dir: Path, cover: bool) -> None:
        if stop_time is not None:
            data = copy.deepcopy(data)
            data["simulation"]["stop_time"] = stop_time
        parse_scenario(copy.deepcopy(data), source)  # refuse bad input before any run
        tasks.append(RunTask(key=len(tasks), data=data, source=source, out_dir=str(run_dir),
                             plots=True, plot_data=True,
                             collect=f"{__name__}:collect_coverage" if cover else None))

    for case in cases:
        path = find_scenario(case)
        data = load_scenario(path).data
        for ctrl in controllers:
            add(scenario_variant(data, ctrl), str(path), out / case / ctrl,
                case == "paper_case1" and ctrl == "adaptive")
            keys.append((case, ctrl, LABELS[ctrl]))
    for exp, variant, data, src, label in _extended_runs(experiments):
        add(data, src, out / exp / _slug(variant), exp == "figure_eight" and variant == "adaptive")
        keys.append((f"extended:{exp}", variant, label))
    outcomes = _run(tasks, jobs)
    results: dict[str, Any] = {}
    data_by_key: dict[tuple[str, str], Any] = {}
    grids: dict[str, Any] = {}
    labels: dict[tuple[str, str], str] = {}
    failed: dict[str, str] = {}
    for (group, name, label), res in zip(keys, outcomes):
        m, plot_data, grid = res.metrics, res.plot_data, res.collected
        if not res.ok:
            failed[f"{group.removeprefix('extended:')}/{name}"] = res.error or "failed"
        if group.startswith("extended:"):
            exp = group.split(":", 1)[1]
            results.setdefault("extended", {}).setdefault(exp, {})[name] = m
        else:
            results.setdefault(group, {})[name] = m
        data_by_key[group, name] = plot_data
        labels[group, name] = label
        if grid is not None:
            grids["case 1 (circle)" if group == "paper_case1" else "figure-eight"] = grid
    (out / "report.json").write_text(json.dumps(results, indent=2) + "\n")
    write_table4(results, out)
    write_figures(out, results, data_by_key)
    if "extended" in results:
        write_robustness(results["extended"], labels, out)
        write_science_figures(out, results["extended"], data_by_key, grids)
    elif grids:
        write_science_figures(out, {}, data_by_key, grids)
    if failed:
        raise ReportRunsFailed(failed, out)
    return results


def _run(tasks: list[RunTask], jobs: int | None) -> list[RunResult]:
    """The report's runs on the study engine: a local Dask cluster of ``jobs`` worker
    processes (default: the CPUs), or this process for one job or without Dask."""
    jobs = min(jobs or default_workers(), len(tasks))
    if jobs > 1 and not dask_available():
        print("report: Dask's distributed scheduler is not installed, so the runs go one "
              "after the other in this process (pip install \"wmr-cosim[studies]\" runs "
              "them in parallel)", file=sys.stderr)
        jobs = 1
    if jobs <= 1:
        return run_local(tasks)
    return run_many(tasks, workers=jobs, progress=False, desc="report")


# ---------------------------------------------------------------------- tables
def _fmt(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{100.0 * x:.1f} %"


#: Columns of Table 4: (key in metrics.json, header).
TABLE4_COLUMNS = (
    ("mse_position", "MSE position (m^2)"),
    ("mse_velocity", "MSE velocity"),
    ("mse_heading", "MSE heading (rad^2)"),
    ("max_position_error", "max position error (m)"),
    ("saturation_fraction", "saturated"),
)
#: Further columns of case 2, from the disturbance's onset (t >= 5 s).
ONSET_COLUMNS = (
    ("mse_position_onset", "MSE position from onset (m^2)"),
    ("max_position_error_onset", "max position error from onset (m)"),
)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """``rows`` (dicts with the same keys) as a CSV file with a header line."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def write_table4(results: dict[str, Any], out: Path) -> None:
    """Write ``table4.csv`` and ``table4.md``: measured metrics beside the paper's MSEs.

    Every row has the MSEs of position, velocity and heading, the largest position
    error and the share of samples with a voltage at its bound (t >= 10 s); case 2's
    rows also the position MSE and largest error from the disturbance's onset.
    """
    rows = []
    for case, by_ctrl in results.items():
        if case not in CASES:
            continue
        for ctrl, m in by_ctrl.items():
            paper = PAPER_TABLE4.get(ctrl, {}) if case == "paper_case1" else {}
            row = {"case": case, "controller": ctrl}
            for key, _ in TABLE4_COLUMNS + ONSET_COLUMNS:
                row[key] = m.get(key)
            row.update({
                "paper_mse_position": paper.get("mse_position"),
                "paper_mse_velocity": paper.get("mse_velocity"),
                "max_abs_u": m.get("max_abs_u"), "n_events": len(m.get("events", [])),
                "completed": m.get("completed"),
            })
            rows.append(row)
    if not rows:
        return
    _write_csv(out / "table4.csv", rows)
    head = [h for _, h in TABLE4_COLUMNS] + [h for _, h in ONSET_COLUMNS]
    lines = [
        "| case | controller | " + " | ".join(head) + " | paper position | paper velocity |",
        "|---|---|" + "---|" * (len(head) + 2),
    ]
    for r in rows:
        cells = [_fmt(r[k]) if k != "saturation_fraction" else _pct(r[k])
                 for k, _ in TABLE4_COLUMNS]
        cells += [_fmt(r[k]) if r["case"] == "paper_case2" else "" for k, _ in ONSET_COLUMNS]
        lines.append(f"| {r['case'][-1]} | {LABELS[r['controller']]} | " + " | ".join(cells)
                     + f" | {_fmt(r['paper_mse_position']) if r['case'] == 'paper_case1' else ''}"
                     f" | {_fmt(r['paper_mse_velocity']) if r['case'] == 'paper_case1' else ''} |")
    lines += ["", "Metrics over the controller instants with t >= 10 s (settle time); case 2's "
              "'from onset' columns over t >= 5 s, the disturbance's onset. 'saturated': the "
              "share of samples with a voltage at +/-12 V. The paper gives Table 4 for its "
              "case 1 only; 'n/a' where it has no value."]
    (out / "table4.md").write_text("\n".join(lines) + "\n")


#: Columns of the robustness table: (key, header).
ROBUSTNESS_COLUMNS = (
    ("mse_position", "MSE position (m^2)"),
    ("mse_position_converged", "MSE position t >= 20 s (m^2)"),
    ("mse_velocity", "MSE velocity"),
    ("mse_heading", "MSE heading (rad^2)"),
    ("max_position_error", "max position error (m)"),
    ("saturation_fraction", "saturated"),
    ("reverse_fraction", "reversing"),
)


def write_robustness(extended: dict[str, dict[str, Any]],
                     labels: dict[tuple[str, str], str], out: Path) -> None:
    """Write ``robustness.csv`` and ``robustness.md``: the experiments beyond the paper."""
    rows = []
    for exp, by_variant in extended.items():
        for variant, m in by_variant.items():
            row = {"experiment": exp, "variant": variant,
                   "controller": labels.get((f"extended:{exp}", variant), variant)}
            for key, _ in ROBUSTNESS_COLUMNS:
                row[key] = m.get(key)
            row["completed"] = m.get("completed")
            row["n_events"] = len(m.get("events", []))
            rows.append(row)
    if not rows:
        return
    _write_csv(out / "robustness.csv", rows)
    head = [h for _, h in ROBUSTNESS_COLUMNS]
    lines = ["| experiment | run | " + " | ".join(head) + " |",
             "|---|---|" + "---|" * len(head)]
    for r in rows:
        cells = [(_pct(r[k]) if k in ("saturation_fraction", "reverse_fraction")
                  else _fmt(r[k]) if r[k] is not None else "") for k, _ in ROBUSTNESS_COLUMNS]
        run = r["controller"] + (f" ({r['variant'].split(', ', 1)[1]})"
                                 if r["experiment"] == "robust" else "")
        lines.append(f"| {r['experiment']} | {run} | " + " | ".join(cells) + " |")
    lines += ["", "Main metrics over t >= 10 s; 'MSE position t >= 20 s' where the run asks "
              "for that window. 'reversing': the share of samples with v v_r < 0. Experiments: "
              + "; ".join(f"{k}: {v[1]} ({v[0]}.toml)" for k, v in EXPERIMENTS.items()) + "."]
    (out / "robustness.md").write_text("\n".join(lines) + "\n")


# ---------------------------------------------------------------------- figures
def write_figures(out: Path, results: dict[str, Any],
                  data: dict[tuple[str, str], Any]) -> list[Path]:
    """Figs. 4-7 of the paper as PNG files in ``out``.

    ``data[case, controller]`` is the ``(time, signals)`` plot data of each run (the
    thinned buffer its :class:`~wmr_cosim.simulation.Results` carries).
    """

    def _load(_out, case, ctrl):
        return data.get((case, ctrl))

    from wmr_cosim.output.plots import pyplot, save_figure

    plt = pyplot()
    written = []
    styles = {"adaptive": ("C0", "-"), "non_adaptive": ("C3", "-"),
              "baseline": ("C2", "-."), "lqi": ("C5", "--"), "offset_free": ("C1", "--"),
              "oracle": ("C4", ":")}
    c1 = {c: _load(out, "paper_case1", c) for c in results.get("paper_case1", {})}
    c1 = {k: v for k, v in c1.items() if v is not None}
    if c1:
        any_run = next(iter(c1.values()))
        fig, ax = plt.subplots(figsize=(6.5, 6.5))
        ax.plot(any_run[1]["reference.x"], any_run[1]["reference.y"], "k--", lw=1.5,
                label="desired")
        for ctrl, (_, s) in c1.items():
            col, ls = styles[ctrl]
            ax.plot(s["plant.x"], s["plant.y"], color=col, ls=ls, lw=1.2, label=LABELS[ctrl])
        ax.plot(any_run[1]["plant.x"][:1], any_run[1]["plant.y"][:1], "ko", label="start")
        ax.set(xlabel="x (m)", ylabel="y (m)", title="Fig. 4: desired and actual trajectories "
               "(case 1)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
        written.append(save_figure(fig, out / "fig4_trajectories.png"))

        fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
        for ax, var, unit in zip(axes, ("v", "omega"), ("m/s", "rad/s")):
            ax.plot(any_run[0], any_run[1][f"reference.{var}"], "k--", lw=1.5, label="desired")
            for ctrl in ("adaptive", "non_adaptive"):
                if ctrl in c1:
                    t, s = c1[ctrl]
                    ax.plot(t, s[f"plant.{var}"], color=styles[ctrl][0], lw=1.1,
                            label=LABELS[ctrl])
            ax.set_ylabel(f"{var} ({unit})")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        axes[0].set_title("Fig. 5: desired and actual velocities (case 1)")
        axes[-1].set_xlabel("time (s)")
        written.append(save_figure(fig, out / "fig5_velocities.png"))

        if "adaptive" in c1:
            t, s = c1["adaptive"]
            fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
            for ax, var, name in zip(axes, ("u_r", "u_l"), ("(a) right wheel", "(b) left wheel")):
                ax.step(t, s[f"controller.{var}"], "C1", where="post", lw=1.1, label=name)
                for b in (-12.0, 12.0):
                    ax.axhline(b, color="r", ls=":", lw=1.0)
                ax.set_ylabel(f"{var} (V)")
                ax.set_ylim(-13.5, 13.5)
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize=8, loc="lower right")
            axes[0].set_title("Fig. 6: motor voltages, adaptive fuzzy NMPC (case 1); "
                              "bounds +/-12 V dotted")
            axes[-1].set_xlabel("time (s)")
            written.append(save_figure(fig, out / "fig6_voltages.png"))

    c2 = {c: _load(out, "paper_case2", c) for c in ("non_adaptive", "adaptive")
          if c in results.get("paper_case2", {})}
    c2 = {k: v for k, v in c2.items() if v is not None}
    if c2:
        fig, axes = plt.subplots(1, len(c2), figsize=(6 * len(c2), 6), squeeze=False)
        for ax, (ctrl, (t, s)), tag in zip(axes[0], c2.items(), ("(a)", "(b)")):
            ax.plot(s["reference.x"], s["reference.y"], "k--", lw=1.5, label="desired")
            ax.plot(s["plant.x"], s["plant.y"], color=styles[ctrl][0], lw=1.2, label="actual")
            on = np.argmax(t >= 5.0)
            ax.plot(s["plant.x"][on], s["plant.y"][on], "rx", ms=9,
                    label="disturbance on (t = 5 s)")
            m = results["paper_case2"][ctrl]
            ax.set(xlabel="x (m)", ylabel="y (m)",
                   title=f"{tag} {LABELS[ctrl]}\nMSE position {_fmt(m.get('mse_position'))} m^2")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="upper left")
        fig.suptitle("Fig. 7: trajectories with an external disturbance (case 2)")
        written.append(save_figure(fig, out / "fig7_disturbance.png"))

        # At the scale of the circle both runs look alike; the error over time shows
        # the disturbance and how each controller copes with it.
        fig, ax = plt.subplots(figsize=(8, 4))
        for ctrl in CONTROLLERS:
            run = _load(out, "paper_case2", ctrl)
            if run is None:
                continue
            t, s = run
            err = np.hypot(s["plant.x"] - s["reference.x"], s["plant.y"] - s["reference.y"])
            col, ls = styles[ctrl]
            ax.semilogy(t, np.maximum(err, 1e-16), color=col, ls=ls, lw=1.1,
                        label=LABELS[ctrl])
        ax.axvline(5.0, color="r", ls=":", lw=1.0, label="disturbance on")
        ax.axvline(10.0, color="k", ls=":", lw=0.8, label="settle time (metrics from here)")
        ax.set(xlabel="time (s)", ylabel="position error (m)",
               title="Fig. 7 (c): position error with the disturbance (case 2)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        written.append(save_figure(fig, out / "fig7c_error.png"))
    return written


def _error(run) -> tuple[np.ndarray, np.ndarray]:
    t, s = run
    return t, np.hypot(s["plant.x"] - s["reference.x"], s["plant.y"] - s["reference.y"])


def write_science_figures(out: Path, extended: dict[str, dict[str, Any]],
                          data: dict[tuple[str, str], Any],
                          grids: dict[str, Any]) -> list[Path]:
    """The figures of the experiments beyond the paper, as PNG files in ``out``.

    ``robust_starts.png`` (trajectories from the four starts, paper against robust
    settings), ``delay.png`` and ``noise.png`` (position error over time),
    ``figure_eight.png`` (trajectories and errors) and ``coverage.png`` (the one-step
    error of the fuzzy model over a grid of operating points, before and after case 1
    and the figure-eight, with the operating points each run visited).
    """
    from wmr_cosim.output.plots import pyplot, save_figure

    plt = pyplot()
    written = []
    styles = {"adaptive": ("C0", "-"), "non_adaptive": ("C3", "-"),
              "baseline": ("C2", "-."), "lqi": ("C5", "--"), "offset_free": ("C1", "--"),
              "oracle": ("C4", ":")}

    def run(exp, variant):
        return data.get((f"extended:{exp}", variant))

    if "robust" in extended:
        fig, axes = plt.subplots(1, 2, figsize=(12, 6))
        for ax, which in zip(axes, ("paper settings", "robust settings")):
            ref = None
            for i, start in enumerate(STARTS):
                r = run("robust", f"{which}, {start}")
                if r is None:
                    continue
                t, s = r
                ref = s
                m = extended["robust"][f"{which}, {start}"]
                ax.plot(s["plant.x"], s["plant.y"], color=f"C{i}", lw=1.1,
                        label=f"{start}: MSE(t>=20 s) {_fmt(m.get('mse_position_converged'))}, "
                              f"reversing {_pct(m.get('reverse_fraction'))}")
                ax.plot(s["plant.x"][:1], s["plant.y"][:1], "o", color=f"C{i}")
            if ref is not None:
                ax.plot(ref["reference.x"], ref["reference.y"], "k--", lw=1.2, label="desired")
            ax.set(xlabel="x (m)", ylabel="y (m)",
                   title=f"adaptive fuzzy NMPC, {which}")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="lower left")
        fig.suptitle("Case 1 from starts facing away or far off (60 s)")
        written.append(save_figure(fig, out / "robust_starts.png"))

    for exp, fname, title in (("delay", "delay.png", "0.2 s actuation delay (delay_case1)"),
                              ("noisy", "noise.png", "sensor noise, seed 1 (noisy_case1)")):
        if exp not in extended:
            continue
        fig, ax = plt.subplots(figsize=(8, 4.5))
        variants = list(CONTROLLERS) + ["adaptive_uncompensated", "baseline_uncompensated",
                                        "adaptive_gradient_law"]
        for variant in variants:
            r = run(exp, variant)
            if r is None:
                continue
            t, err = _error(r)
            col, ls = styles.get(variant, ("k", "-") if variant.startswith("adaptive")
                                 else ("0.5", "-."))
            m = extended[exp][variant]
            ax.semilogy(t, np.maximum(err, 1e-12), color=col, ls=ls, lw=1.0,
                        label=f"{variant}: MSE {_fmt(m.get('mse_position'))}")
        ax.axvline(10.0, color="k", ls=":", lw=0.8)
        ax.set(xlabel="time (s)", ylabel="position error (m)", title=title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        written.append(save_figure(fig, out / fname))

    if "figure_eight" in extended:
        fig, axes = plt.subplots(1, 2, figsize=(13, 5))
        first = None
        for ctrl in CONTROLLERS:
            r = run("figure_eight", ctrl)
            if r is None:
                continue
            t, s = r
            first = first or r
            col, ls = styles[ctrl]
            m = extended["figure_eight"][ctrl]
            axes[0].plot(s["plant.x"], s["plant.y"], color=col, ls=ls, lw=1.0,
                         label=LABELS[ctrl])
            axes[1].semilogy(*_error(r), color=col, ls=ls, lw=1.0,
                             label=f"{ctrl}: MSE {_fmt(m.get('mse_position'))}")
        if first is not None:
            axes[0].plot(first[1]["reference.x"], first[1]["reference.y"], "k--", lw=1.2,
                         label="desired")
        axes[0].set(xlabel="x (m)", ylabel="y (m)", title="figure-eight: trajectories")
        axes[0].set_aspect("equal", adjustable="datalim")
        axes[0].legend(fontsize=7)
        axes[1].set(xlabel="time (s)", ylabel="position error (m)",
                    title="figure-eight: position error")
        axes[1].legend(fontsize=7)
        for ax in axes:
            ax.grid(True, which="both", alpha=0.3)
        written.append(save_figure(fig, out / "figure_eight.png"))

    if grids:
        from matplotlib.colors import LogNorm

        columns = [("initial model", next(iter(grids.values()))["before"], None)]
        for name, g in grids.items():
            key = ("paper_case1", "adaptive") if name.startswith("case 1") else \
                ("extended:figure_eight", "adaptive")
            columns.append((f"after {name}", g["after"], data.get(key)))
        fig, axes = plt.subplots(2, len(columns), figsize=(4.6 * len(columns), 8),
                                 squeeze=False)
        norms = (LogNorm(1e-6, 1.0), LogNorm(1e-6, 1.0))
        for j, (title, g, visited) in enumerate(columns):
            for i, (key, unit) in enumerate((("err_v", "m/s"), ("err_w", "rad/s"))):
                ax = axes[i, j]
                err = np.abs(g[key])
                im = ax.pcolormesh(g["v"], g["w"], np.maximum(err, 1e-9), norm=norms[i],
                                   cmap="viridis", shading="auto")
                if visited is not None:
                    s = visited[1]
                    ax.plot(s["plant.v"], s["plant.omega"], "r.", ms=1.5, alpha=0.6)
                what = "v" if key == "err_v" else "omega"
                ax.set(xlabel="v (m/s)", ylabel="omega (rad/s)",
                       title=f"{title}\n|one-step error of {what}| ({unit})")
                fig.colorbar(im, ax=ax)
        fig.suptitle("What the fuzzy model knows: one-step error at the plant's steady "
                     "states (red: operating points visited; white: beyond 12 V)")
        written.append(save_figure(fig, out / "coverage.png"))
    return written
