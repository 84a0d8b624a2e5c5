"""``wmr-cosim bench``, registered as an entry point (see ``wmr_cosim.cli.main``)."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]


def register(sub) -> None:
    """``wmr-cosim bench [--out DIR] [--repeat N] [--quick] [--sections LIST]``."""
    be = sub.add_parser("bench", help="performance figures (see benchmarks/)")
    be.add_argument("--out", type=Path, default=Path("results/bench"),
                    help="output folder (default: results/bench)")
    be.add_argument("--repeat", type=int, default=5, help="repetitions per measurement")
    be.add_argument("--quick", action="store_true", help="fewer repetitions, shorter runs")
    be.add_argument("--sections", default=None, metavar="LIST",
                    help="comma-separated sections to measure (default: all); the others "
                         "of an existing OUT/bench.json with the same settings are kept")
    be.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    from wmr_cosim.errors import ScenarioError

    from .run import SECTIONS, run_benchmarks

    if args.repeat < 1:
        raise ScenarioError("--repeat", str(args.repeat), "expected a whole number >= 1")
    sections = None
    if args.sections is not None:
        sections = [s.strip() for s in args.sections.split(",") if s.strip()]
        known = [key for key, _, _ in SECTIONS]
        unknown = [s for s in sections if s not in known]
        if unknown or not sections:
            raise ScenarioError("--sections", args.sections,
                                f"expected a comma-separated list of some of {known}")
    run_benchmarks(args.out, repeat=args.repeat, quick=args.quick, sections=sections)
    return 0
