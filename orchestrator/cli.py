"""The ``wmr-cosim`` command line (also ``python -m orchestrator``).

Exit status: 0 success; 1 a run that failed part-way (its results are still written);
2 bad input (scenario, ``--set``, FMU file, output folder, arguments), refused before
anything ran; 130 a run interrupted by Ctrl-C or SIGTERM (its results are still written).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from .errors import ScenarioError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="wmr-cosim",
        description="FMI co-simulation of a differential-drive robot under adaptive fuzzy NMPC.")
    p.add_argument("--debug", action="store_true", help="show Python tracebacks on errors")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("build-fmus", help="build every FMU in fmus/")
    b.add_argument("--out", type=Path, default=Path("build/fmus"),
                   help="output folder (default: build/fmus)")

    r = sub.add_parser("run", help="run a scenario file")
    r.add_argument("scenario", type=Path, help="a TOML scenario, e.g. scenarios/paper_case1.toml")
    r.add_argument("--out", type=Path, default=None,
                   help="output folder (default: results/<scenario name>)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value by its dotted path (repeatable)")
    r.add_argument("--no-plots", action="store_true", help="do not write PNG plots")

    rep = sub.add_parser("report", help="reproduce the paper: Table 4 and Figs. 4-7")
    rep.add_argument("--out", type=Path, default=Path("results/report"),
                     help="output folder (default: results/report)")
    rep.add_argument("--jobs", type=int, default=None,
                     help="parallel processes (default: number of CPUs)")
    rep.add_argument("--stop-time", type=float, default=None,
                     help="shorten every run to this many seconds (default: the scenarios')")

    be = sub.add_parser("bench", help="performance figures (see benchmarks/)")
    be.add_argument("--out", type=Path, default=Path("results/bench"),
                    help="output folder (default: results/bench)")
    be.add_argument("--repeat", type=int, default=5, help="repetitions per measurement")
    be.add_argument("--quick", action="store_true", help="fewer repetitions, shorter runs")

    v = sub.add_parser("validate", help="check an FMU file and print what is wrong")
    v.add_argument("fmu", type=Path)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    debug = args.debug or os.environ.get("WMR_COSIM_DEBUG") == "1"
    try:
        return _dispatch(args)
    except ScenarioError as exc:
        if debug:
            raise
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of stdout went away (e.g. `| head`): nothing left to tell it.
        sys.stderr.close()
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a one-line message beats a traceback for users
        if debug:
            raise
        print(f"error: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
        return 1


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _on_sigterm(handler):
    """Install a SIGTERM handler (main thread only); return the previous one."""
    if threading.current_thread() is not threading.main_thread() or handler is None:
        return None
    return signal.signal(signal.SIGTERM, handler)


def _one_line(exc: object) -> str:
    """A message on one line: the lines of a multi-line message joined by spaces."""
    parts = [p.strip() for p in str(exc).splitlines()]
    return " ".join(p for p in parts if p)


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "build-fmus":
        from fmus.build import build_all

        for path in build_all(args.out):
            print(path)
        return 0
    if args.command == "validate":
        from fmus.validate import main_validate

        return main_validate(args.fmu)
    if args.command == "run":
        from .simulation import run_scenario

        # SIGTERM (a batch scheduler's time limit, `kill`) stops the run like Ctrl-C: the
        # master catches it, and the rows so far, metrics.json and the plots are written.
        previous = _on_sigterm(_raise_interrupt)
        try:
            res = run_scenario(args.scenario, args.out, args.overrides,
                               plots=not args.no_plots, keep_in_memory=False)
        finally:
            _on_sigterm(previous)
        m = res.metrics
        for key in ("mse_position", "mse_velocity", "max_abs_u", "wall_time_s",
                    "controller_step_ms_median", "controller_step_ms_p99"):
            value = m.get(key)
            if isinstance(value, float):
                print(f"{key:26s} {value:.6g}")
            elif value is not None:  # "inf" or "nan", as metrics.json spells them
                print(f"{key:26s} {value}")
        print(f"results in {res.out_dir}")
        if res.error is not None:
            print(f"error: {_one_line(res.error)}", file=sys.stderr)
            interrupted = any(e.get("kind") == "interrupted" for e in m.get("events", ()))
            return 130 if interrupted else 1
        return 0
    if args.command == "report":
        from .report import make_report

        make_report(args.out, jobs=args.jobs, stop_time=args.stop_time)
        return 0
    if args.command == "bench":
        from benchmarks.run import run_benchmarks

        run_benchmarks(args.out, repeat=args.repeat, quick=args.quick)
        return 0
    raise AssertionError(args.command)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
