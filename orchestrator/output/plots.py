"""PNG plots of any run: each recorded output against time, a panel per component.

Plots that mean something in a domain (a robot's trajectory) come from analyses
(:mod:`wmr_cosim.output.analyses`); :func:`pyplot` and :func:`save_figure` serve them too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["MAX_LINES", "MAX_PANELS", "plot_signals", "pyplot", "save_figure",
           "signals_to_plot"]

#: Panels (components) in ``signals.png`` at the most; the title says when some are left.
MAX_PANELS = 12
#: Lines in one panel at the most; its legend says when some are left.
MAX_LINES = 10


def pyplot():
    """matplotlib's pyplot on the non-interactive Agg back end (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> Path:
    """Lay out, save as PNG and close ``fig``; return ``path``."""
    plt = pyplot()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _panels(names: Sequence[str]) -> dict[str, list[str]]:
    panels: dict[str, list[str]] = {}
    for name in names:
        component = name.split(".", 1)[0]
        panels.setdefault(component, []).append(name)
    return panels


def signals_to_plot(signals: Sequence[str], kinds: Sequence[str]) -> list[str]:
    """The signals :func:`plot_signals` draws: numeric ones (real, integer, boolean),
    at most :data:`MAX_LINES` of each of the first :data:`MAX_PANELS` components."""
    numeric = [s for s, k in zip(signals, kinds) if k in ("real", "integer", "boolean")]
    panels = _panels(numeric)
    return [s for comp in list(panels)[:MAX_PANELS] for s in panels[comp][:MAX_LINES]]


def plot_signals(time: np.ndarray, signals: Mapping[str, np.ndarray], out_dir: Path,
                 title: str = "", total: Mapping[str, int] | None = None) -> list[Path]:
    """Write ``signals.png``: one panel per component, its signals against time.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Seconds.
    signals : mapping of str to ndarray, each shape (n,)
        ``component.variable`` columns (as :func:`signals_to_plot` chose them).
    out_dir : Path
    title : str
        The figure's title (the scenario's name).
    total : mapping of str to int, optional
        Each component's number of numeric recorded signals, so that a panel says how
        many it leaves out.

    Returns
    -------
    list of Path
        ``[out_dir / "signals.png"]``, or ``[]`` when there is nothing to draw.
    """
    panels = _panels([s for s in signals if len(signals[s]) == len(time)])
    if not panels or len(time) < 2:
        return []
    plt = pyplot()
    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.2 + 2.1 * n), sharex=True, squeeze=False)
    for ax, (component, names) in zip(axes[:, 0], panels.items()):
        for name in names:
            values = np.asarray(signals[name], dtype=float)
            ax.plot(time, values, lw=1.1, label=name.split(".", 1)[1])
        shown = len(names)
        left = (total or {}).get(component, shown) - shown
        ax.set_ylabel(component)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small",
                  title=f"{left} more not shown" if left > 0 else None,
                  title_fontsize="x-small")
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].set_title(title or "Recorded outputs")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [save_figure(fig, out_dir / "signals.png")]
