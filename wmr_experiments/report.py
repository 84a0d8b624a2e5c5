"""``wmr-cosim report``: the paper's experiments with four controllers, Table 4 and Figs. 4-7.

Each paper scenario (``scenarios/paper_case1.toml``, ``paper_case2.toml``) is run with:

- ``adaptive``: the adaptive fuzzy NMPC, as the scenario file has it (the paper);
- ``non_adaptive``: the same NMPC with the fuzzy model frozen after initialisation;
- ``baseline``: the python-control LQR on the linearised error model (non-adaptive);
- ``oracle``: the NMPC predicting with the exact plant model, i.e. the plant's true
  parameters and, in case 2, the disturbance (on during the whole metric window);
  it bounds what any predictor can do with these horizons and weights.

Only the controller changes between the four runs; the plant, its uncertainty and the
reference are the scenario's. The runs are independent and run in parallel processes.
"""

from __future__ import annotations

import copy
import csv
import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from fmus.plant_table import table
from orchestrator.scenario import find_scenario, load_scenario, parse_scenario

__all__ = ["CONTROLLERS", "PAPER_TABLE4", "make_report", "scenario_variant"]

CASES = ("paper_case1", "paper_case2")
CONTROLLERS = ("adaptive", "non_adaptive", "baseline", "oracle")
LABELS = {
    "adaptive": "adaptive fuzzy NMPC",
    "non_adaptive": "non-adaptive fuzzy NMPC",
    "baseline": "linear LQR baseline (python-control)",
    "oracle": "exact-model NMPC (oracle)",
}
#: Table 4 of the paper (mean square errors after reaching the trajectory).
PAPER_TABLE4 = {
    "adaptive": {"mse_position": 0.0019, "mse_velocity": 0.099},
    "non_adaptive": {"mse_position": 0.0453, "mse_velocity": 0.3445},
}


def scenario_variant(data: dict[str, Any], controller: str) -> dict[str, Any]:
    """Scenario data with the controller component replaced by one of :data:`CONTROLLERS`.

    Parameters
    ----------
    data : dict
        A paper scenario as parsed from TOML (its controller is the adaptive NMPC).
    controller : str
        One of ``adaptive``, ``non_adaptive``, ``baseline``, ``oracle``.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; expected one of {CONTROLLERS}")
    d = copy.deepcopy(data)
    d["name"] = f"{data.get('name', 'scenario')}_{controller}"
    ctrl = d["components"]["controller"]
    params = ctrl.setdefault("parameters", {})
    if controller == "adaptive":
        params["predictor"] = "fuzzy"
    elif controller == "non_adaptive":
        params["predictor"] = "fuzzy-fixed"
    elif controller == "oracle":
        plant = d["components"]["plant"].get("parameters", {})
        params["predictor"] = "oracle"
        physical = table().names("physical")
        params["oracle_model"] = {k: v for k, v in plant.items() if k in physical}
        dist = d["components"].get("disturbance")
        if dist is not None:
            dp = dist.get("parameters", {})
            params["oracle"] = {"tau_d": [float(dp.get("tau_d_v", 0.0)),
                                          float(dp.get("tau_d_w", 0.0))]}
    else:
        keep = ("trajectory", "model", "T", "u_min", "u_max")
        ctrl["type"] = "components.baseline:LQRBaseline"
        ctrl["parameters"] = {k: v for k, v in params.items() if k in keep}
    return d


def _run_one(args: tuple[dict[str, Any], str, str, float | None]) -> dict[str, Any]:
    from orchestrator.simulation import Simulation

    data, source, out_dir, stop_time = args
    if stop_time is not None:
        data = copy.deepcopy(data)
        data["simulation"]["stop_time"] = stop_time
    sim = Simulation(parse_scenario(data, source), out_dir, keep_in_memory=False)
    res = sim.run(progress=False)
    return res.metrics, res.plot_data


def make_report(out_dir: Path | str = "results/report", jobs: int | None = None,
                stop_time: float | None = None, cases: tuple[str, ...] = CASES,
                controllers: tuple[str, ...] = CONTROLLERS) -> dict[str, Any]:
    """Run every case with every controller and write the table and the figures.

    Parameters
    ----------
    out_dir : Path
        Output folder; each run's own results go to ``out_dir/<case>/<controller>/``.
    jobs : int, optional
        Parallel processes (default: the number of CPUs).
    stop_time : float, optional
        Shorten every run (s); default: the scenarios' 60 s.
    cases, controllers : tuple of str
        Subsets, for tests.

    Returns
    -------
    dict
        ``{case: {controller: metrics}}``, also written as ``report.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from fmus.build import ensure_fmu

    ensure_fmu("wmr")  # build once here, not in each worker at the same time
    tasks, keys = [], []
    for case in cases:
        path = find_scenario(case)
        data = load_scenario(path).data
        for ctrl in controllers:
            variant = scenario_variant(data, ctrl)
            parse_scenario(copy.deepcopy(variant), str(path))  # refuse bad input up front
            tasks.append((variant, str(path), str(out / case / ctrl), stop_time))
            keys.append((case, ctrl))
    jobs = jobs or os.cpu_count() or 1
    if jobs > 1 and len(tasks) > 1:
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
            outcomes = list(pool.map(_run_one, tasks))
    else:
        outcomes = [_run_one(t) for t in tasks]
    results: dict[str, dict[str, Any]] = {}
    data: dict[tuple[str, str], Any] = {}
    for (case, ctrl), (m, plot_data) in zip(keys, outcomes):
        results.setdefault(case, {})[ctrl] = m
        data[case, ctrl] = plot_data
    (out / "report.json").write_text(json.dumps(results, indent=2) + "\n")
    write_table4(results, out)
    write_figures(out, results, data)
    return results


def _fmt(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def write_table4(results: dict[str, dict[str, Any]], out: Path) -> None:
    """Write ``table4.csv`` and ``table4.md``: measured MSEs beside the paper's."""
    rows = []
    for case, by_ctrl in results.items():
        for ctrl, m in by_ctrl.items():
            paper = PAPER_TABLE4.get(ctrl, {}) if case == "paper_case1" else {}
            rows.append({
                "case": case, "controller": ctrl,
                "mse_position": m.get("mse_position"), "mse_velocity": m.get("mse_velocity"),
                "paper_mse_position": paper.get("mse_position"),
                "paper_mse_velocity": paper.get("mse_velocity"),
                "max_abs_u": m.get("max_abs_u"), "n_events": len(m.get("events", [])),
                "completed": m.get("completed"),
            })
    with open(out / "table4.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        "| case | controller | MSE position (m^2) | MSE velocity | paper position | "
        "paper velocity | max abs u (V) | events |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['case']} | {LABELS[r['controller']]} | {_fmt(r['mse_position'])} | "
                     f"{_fmt(r['mse_velocity'])} | {_fmt(r['paper_mse_position'])} | "
                     f"{_fmt(r['paper_mse_velocity'])} | {_fmt(r['max_abs_u'])} | "
                     f"{r['n_events']} |")
    lines += ["", "MSEs over the controller instants with t >= 10 s (settle time). The paper "
              "gives Table 4 for its case 1 only; 'n/a' where it has no value."]
    (out / "table4.md").write_text("\n".join(lines) + "\n")


def write_figures(out: Path, results: dict[str, dict[str, Any]],
                  data: dict[tuple[str, str], Any]) -> list[Path]:
    """Figs. 4-7 of the paper as PNG files in ``out``.

    ``data[case, controller]`` is the ``(time, signals)`` plot data of each run (the
    thinned buffer its :class:`~orchestrator.simulation.Results` carries).
    """

    def _load(_out, case, ctrl):
        return data.get((case, ctrl))

    from orchestrator.plots import pyplot, save_figure

    plt = pyplot()
    written = []
    styles = {"adaptive": ("C0", "-"), "non_adaptive": ("C3", "-"),
              "baseline": ("C2", "-."), "oracle": ("C4", ":")}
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
        ax.legend(fontsize=8, loc="upper left")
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
        for ctrl, (t, s) in c2.items():
            err = np.hypot(s["plant.x"] - s["reference.x"], s["plant.y"] - s["reference.y"])
            ax.semilogy(t, np.maximum(err, 1e-16), color=styles[ctrl][0], lw=1.1,
                        label=LABELS[ctrl])
        ax.axvline(5.0, color="r", ls=":", lw=1.0, label="disturbance on")
        ax.axvline(10.0, color="k", ls=":", lw=0.8, label="settle time (metrics from here)")
        ax.set(xlabel="time (s)", ylabel="position error (m)",
               title="Fig. 7 (c): position error with the disturbance (case 2)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        written.append(save_figure(fig, out / "fig7c_error.png"))
    return written

