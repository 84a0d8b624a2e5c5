"""The ``wmr-cosim`` subcommands of this package (registered as entry points).

Each ``register_*`` adds one sub-parser; the work is imported only when the command
runs, so that ``wmr-cosim --help`` stays fast.
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

__all__ = ["register_crosscheck", "register_export_fmu", "register_export_ssp",
           "register_report", "register_sweep"]


def register_report(sub) -> None:
    """``wmr-cosim report [--out DIR] [--jobs N] [--stop-time S]``."""
    rep = sub.add_parser("report", help="reproduce the paper: Table 4 and Figs. 4-7")
    rep.add_argument("--out", type=Path, default=Path("results/report"),
                     help="output folder (default: results/report)")
    rep.add_argument("--jobs", type=int, default=None,
                     help="worker processes of the study engine (default: number of CPUs)")
    rep.add_argument("--stop-time", type=float, default=None,
                     help="shorten every run to this many seconds (default: the scenarios')")
    rep.set_defaults(handler=_report)


def _report(args: argparse.Namespace) -> int:
    import sys

    from wmr_cosim.errors import ScenarioError

    from .report import ReportRunsFailed, make_report

    if args.jobs is not None and args.jobs < 1:
        raise ScenarioError("--jobs", str(args.jobs), "expected a whole number >= 1")
    try:
        make_report(args.out, jobs=args.jobs, stop_time=args.stop_time)
    except ReportRunsFailed as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


def _common(p) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value by its dotted path (repeatable)")
    p.add_argument("--allow-module", dest="allow_modules", action="append", default=[],
                   type=Path, metavar="PATH",
                   help="a folder whose Python modules the scenario's type keys may name")


def register_export_fmu(sub) -> None:
    """``wmr-cosim export-fmu SCENARIO --component NAME -o OUT.fmu [--fmi-version 2|3]``."""
    p = sub.add_parser("export-fmu", help="a Python component of a scenario as a "
                       "co-simulation FMU (PythonFMU)")
    p.add_argument("scenario", type=Path, help="a scenario file or a shipped scenario's name")
    p.add_argument("--component", required=True, help="the component's name in the scenario")
    p.add_argument("-o", "--out", type=Path, required=True, help="the .fmu file to write")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                   help="2: PythonFMU (default); 3: PythonFMU3")
    p.add_argument("--model-identifier", default=None,
                   help="the FMU's model identifier (default: the component's name)")
    _common(p)
    p.set_defaults(handler=_export_fmu)


def _export_fmu(args: argparse.Namespace) -> int:
    from .export_fmu import export_fmu

    path = export_fmu(args.scenario, args.component, args.out, overrides=args.overrides,
                      fmi_version=args.fmi_version, model_identifier=args.model_identifier,
                      allow_modules=args.allow_modules)
    print(path)
    return 0


def register_export_ssp(sub) -> None:
    """``wmr-cosim export-ssp SCENARIO -o SYSTEM.ssp [--rates scenario|single]``."""
    p = sub.add_parser("export-ssp", help="a scenario as an SSP 1.0 archive (every component "
                       "an FMU)")
    p.add_argument("scenario", type=Path, help="a scenario file or a shipped scenario's name")
    p.add_argument("-o", "--out", type=Path, required=True, help="the .ssp file to write")
    p.add_argument("--rates", choices=("scenario", "single"), default="scenario",
                   help="component steps: the scenario's (default) or every one at the base "
                        "step (for single-rate masters)")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default=None,
                   help="the algorithm to annotate (default: the scenario's)")
    p.add_argument("--no-initial-inputs", action="store_true",
                   help="do not give connected inputs start values from an initialisation "
                        "in our master")
    _common(p)
    p.set_defaults(handler=_export_ssp)


def _export_ssp(args: argparse.Namespace) -> int:
    from .ssp import export_ssp

    path = export_ssp(args.scenario, args.out, overrides=args.overrides, rates=args.rates,
                      algorithm=args.algorithm, allow_modules=args.allow_modules,
                      initial_inputs=not args.no_initial_inputs)
    print(path)
    return 0


def register_crosscheck(sub) -> None:
    """``wmr-cosim crosscheck SYSTEM [--masters LIST] [--out DIR] [--tolerance T]``."""
    from .crosscheck import DEFAULT_TIMEOUT, DEFAULT_TOLERANCE, MASTERS

    p = sub.add_parser("crosscheck", help="run one system (scenario or SSP) in every "
                       "co-simulation master here and compare")
    p.add_argument("system", type=Path, help="a scenario (file or shipped name) or an .ssp")
    p.add_argument("--masters", default=None,
                   help=f"comma-separated, some of {','.join(MASTERS)} (default: all)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: results/crosscheck/<name>)")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE,
                   help=f"largest difference that passes (default {DEFAULT_TOLERANCE:g})")
    p.add_argument("--stop-time", type=float, default=None,
                   help="shorten every run to this time (s)")
    p.add_argument("--rates", choices=("single", "scenario"), default="single",
                   help="a scenario's export: every FMU at the base step (default; FMPy "
                        "needs it) or at the scenario's steps")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                   help=f"longest run of one foreign master in s (default {DEFAULT_TIMEOUT:g})")
    _common(p)
    p.set_defaults(handler=_crosscheck)


def _crosscheck(args: argparse.Namespace) -> int:
    from .crosscheck import crosscheck

    masters = [m.strip() for m in args.masters.split(",") if m.strip()] if args.masters \
        else None
    report = crosscheck(args.system, masters=masters, out=args.out, tolerance=args.tolerance,
                        overrides=args.overrides, stop_time=args.stop_time, rates=args.rates,
                        timeout=args.timeout, allow_modules=args.allow_modules)
    print((Path(report["out_dir"]) / "crosscheck.md").read_text(), end="")
    return 0 if report["ok"] else 1


def register_sweep(sub) -> None:
    """``wmr-cosim sweep STUDY [--out DIR] [--workers N] [--scheduler ADDRESS] [--resume]``."""
    p = sub.add_parser("sweep", help="a parameter study: many runs of one scenario on a Dask "
                       "cluster (see wmr_experiments/study.py)")
    p.add_argument("study", type=Path, help="a study file (e.g. studies/robustness_case1.toml) "
                   "or a shipped study's name")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: results/<study name>)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="worker processes of a local cluster (default: number of CPUs)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="use the workers of an existing Dask cluster, e.g. "
                            "tcp://10.0.0.5:8786")
    p.add_argument("--resume", action="store_true",
                   help="skip the runs already in the output folder's runs.csv")
    p.set_defaults(handler=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    from wmr_cosim.errors import MissingExtra, ScenarioError

    from .engine import dask_available
    from .study import load_study, run_study

    if args.workers is not None and args.workers < 1:
        raise ScenarioError("--workers", str(args.workers), "expected a whole number >= 1")
    # SIGTERM (a batch scheduler's time limit, `kill`) stops the study like Ctrl-C, from
    # the check of the study file on: the runs that finished are written, and --resume
    # goes on from there.
    previous = _on_sigterm()
    try:
        study = load_study(args.study)
        if not dask_available():  # refused before anything is written (exit 2: nothing ran)
            raise MissingExtra("wmr-cosim sweep (parameter studies on Dask's distributed "
                               "scheduler)", "dask.distributed", "studies")
        summary = run_study(study, args.out, workers=args.workers, scheduler=args.scheduler,
                            resume=args.resume)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    where = f"on {summary['workers']} workers" if summary["workers"] else "(nothing to run)"
    print(f"{summary['finished']} of {summary['runs']} runs ({summary['executed']} run now, "
          f"{summary['failed']} failed) in {summary['elapsed_s']:.1f} s {where}")
    print(f"results in {summary['out_dir']} (summary.md, runs.csv)")
    return 0


def _on_sigterm():
    """Turn SIGTERM into KeyboardInterrupt (main thread only); the previous handler."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, interrupt)
