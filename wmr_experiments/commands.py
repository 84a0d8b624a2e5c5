"""The ``wmr-cosim`` subcommands of this package (registered as entry points).

Each ``register_*`` adds one sub-parser; the work is imported only when the command
runs, so that ``wmr-cosim --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register_report"]


def register_report(sub) -> None:
    """``wmr-cosim report [--out DIR] [--jobs N] [--stop-time S]``."""
    rep = sub.add_parser("report", help="reproduce the paper: Table 4 and Figs. 4-7")
    rep.add_argument("--out", type=Path, default=Path("results/report"),
                     help="output folder (default: results/report)")
    rep.add_argument("--jobs", type=int, default=None,
                     help="parallel processes (default: number of CPUs)")
    rep.add_argument("--stop-time", type=float, default=None,
                     help="shorten every run to this many seconds (default: the scenarios')")
    rep.set_defaults(handler=_report)


def _report(args: argparse.Namespace) -> int:
    from .report import make_report

    make_report(args.out, jobs=args.jobs, stop_time=args.stop_time)
    return 0
