"""``wmr-cosim bench``, registered as an entry point (see ``orchestrator.cli``)."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]


def register(sub) -> None:
    """``wmr-cosim bench [--out DIR] [--repeat N] [--quick]``."""
    be = sub.add_parser("bench", help="performance figures (see benchmarks/)")
    be.add_argument("--out", type=Path, default=Path("results/bench"),
                    help="output folder (default: results/bench)")
    be.add_argument("--repeat", type=int, default=5, help="repetitions per measurement")
    be.add_argument("--quick", action="store_true", help="fewer repetitions, shorter runs")
    be.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    from .run import run_benchmarks

    run_benchmarks(args.out, repeat=args.repeat, quick=args.quick)
    return 0
