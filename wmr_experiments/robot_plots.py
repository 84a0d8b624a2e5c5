"""The robot's plots: trajectory, velocities and voltages (matplotlib, no display)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from wmr_cosim.output.plots import pyplot, save_figure

__all__ = ["plot_columns", "plot_run"]


def plot_columns(plant: str = "plant", reference: str = "reference",
                 controller: str = "controller") -> list[str]:
    """The signals :func:`plot_run` draws, for the thinned buffer that feeds it."""
    return [f"{plant}.{v}" for v in ("x", "y", "v", "omega")] + \
        [f"{reference}.{v}" for v in ("x", "y", "v", "omega")] + \
        [f"{controller}.{v}" for v in ("u_r", "u_l")]


def plot_run(time: np.ndarray, signals: dict[str, np.ndarray], out_dir: Path, *,
             plant: str = "plant", reference: str = "reference", controller: str = "controller",
             u_bounds: tuple[float, float] | None = (-12.0, 12.0), title: str = "") -> list[Path]:
    """Write ``trajectory.png``, ``velocities.png`` and ``voltages.png`` where the signals exist.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Seconds.
    signals : dict of str to ndarray
        Recorded columns ``component.variable``.
    out_dir : Path
    plant, reference, controller : str
        Component names to read ``x, y, v, omega`` and ``u_r, u_l`` from.
    u_bounds : (float, float) or None
        Voltage bounds (V) drawn as dashed lines.

    Returns
    -------
    list of Path
        The files written.
    """
    plt = pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def get(c, v):
        return signals.get(f"{c}.{v}")

    if get(plant, "x") is not None and get(plant, "y") is not None:
        fig, ax = plt.subplots(figsize=(6, 6))
        if get(reference, "x") is not None and get(reference, "y") is not None:
            ax.plot(get(reference, "x"), get(reference, "y"), "k--", lw=1.2, label="desired")
        ax.plot(get(plant, "x"), get(plant, "y"), "C0", lw=1.5, label="actual")
        ax.plot(get(plant, "x")[:1], get(plant, "y")[:1], "C0o", label="start")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend()
        ax.set_title(title or "Trajectory")
        written.append(save_figure(fig, out_dir / "trajectory.png"))

    if get(plant, "v") is not None:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for ax, var, unit in zip(axes, ("v", "omega"), ("m/s", "rad/s")):
            if get(plant, var) is None:
                continue
            if get(reference, var) is not None:
                ax.plot(time, get(reference, var), "k--", lw=1.2, label="desired")
            ax.plot(time, get(plant, var), "C0", lw=1.2, label="actual")
            ax.set_ylabel(f"{var} ({unit})")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best")
        axes[-1].set_xlabel("time (s)")
        axes[0].set_title(title or "Velocities")
        written.append(save_figure(fig, out_dir / "velocities.png"))

    if get(controller, "u_r") is not None:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for ax, var, label in zip(axes, ("u_r", "u_l"), ("right wheel", "left wheel")):
            if get(controller, var) is None:
                continue
            ax.step(time, get(controller, var), "C1", where="post", lw=1.0, label=label)
            if u_bounds is not None:
                for b in u_bounds:
                    ax.axhline(b, color="r", ls=":", lw=1.0)
            ax.set_ylabel(f"{var} (V)")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best")
        axes[-1].set_xlabel("time (s)")
        axes[0].set_title(title or "Motor voltages")
        written.append(save_figure(fig, out_dir / "voltages.png"))
    return written
