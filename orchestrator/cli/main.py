"""The ``wmr-cosim`` command line (also ``python -m wmr_cosim``).

The engine's own commands are ``run``, ``validate`` and ``build-fmus``. Every other
command (``report``, ``bench``, ``sweep``, ...) is registered by an installed package
under the entry-point group ``wmr_cosim.commands``: its value names a function
``register(subparsers)`` that adds one ``argparse`` sub-parser and sets its ``handler``
default, a function ``handler(args) -> int`` (the exit status). The engine imports
nothing above itself; a broken plugin costs only its own command.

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
import traceback
from importlib import metadata
from pathlib import Path

from wmr_cosim.errors import MissingExtra, ScenarioError, one_line

__all__ = ["COMMAND_GROUP", "main", "one_line"]

#: Entry-point group of the commands that packages add.
COMMAND_GROUP = "wmr_cosim.commands"


def _register_build(sub) -> None:
    b = sub.add_parser("build-fmus", help="build every named FMU (fmu = \"NAME\") into this "
                       "user's cache")
    b.add_argument("--out", type=Path, default=None,
                   help="also copy the built FMUs into this folder (runs load named FMUs "
                        "from the cache only)")
    b.set_defaults(handler=_build_fmus)


def _register_run(sub) -> None:
    r = sub.add_parser("run", help="run a scenario file")
    r.add_argument("scenario", type=Path,
                   help="a TOML scenario (e.g. scenarios/paper_case1.toml), or the name of "
                        "one that an installed package ships (e.g. paper_case1)")
    r.add_argument("--out", type=Path, default=None,
                   help="output folder (default: results/<scenario name>)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value by its dotted path (repeatable)")
    r.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    r.add_argument("--allow-module", dest="allow_modules", action="append", default=[],
                   type=Path, metavar="PATH",
                   help="a folder whose Python modules the scenario's type keys may name "
                        "(repeatable; the project's own components are always allowed)")
    r.add_argument("--max-processes", type=int, default=None, metavar="N",
                   help="the most processes of its own the system may start (isolated "
                        "components; default: sized to this machine)")
    r.set_defaults(handler=_run)


def _register_validate(sub) -> None:
    v = sub.add_parser("validate", help="check an FMU file and print what is wrong")
    v.add_argument("fmu", type=Path)
    v.add_argument("--set", dest="parameters", action="append", default=[],
                   metavar="NAME=VALUE", help="a parameter value for the check and the smoke "
                   "run (repeatable; VALUE is read as TOML)")
    v.set_defaults(handler=_validate)


#: The engine's own commands, by name.
_OWN = {"build-fmus": _register_build, "run": _register_run, "validate": _register_validate}


def _command_of(argv: list[str]) -> str | None:
    """The command ``argv`` names (its first word that is not an option), if any."""
    return next((a for a in argv if not a.startswith("-")), None)


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; a plug-in's command is loaded only when it is the one asked for
    (``command``), or for help (None, or a name that is not an engine command)."""
    p = argparse.ArgumentParser(
        prog="wmr-cosim",
        description="FMI co-simulation: run scenarios, SSP systems and FMUs; the commands "
                    "of installed packages besides.")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    p.add_argument("--debug", action="store_true",
                   help="show the Python traceback of an error (the exit status stays)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in _OWN.values():
        register(sub)
    if command in _OWN:
        return p
    points = sorted(metadata.entry_points(group=COMMAND_GROUP), key=lambda e: e.name)
    if any(ep.name == command for ep in points):
        points = [ep for ep in points if ep.name == command]
    for ep in points:
        try:
            ep.load()(sub)
        except Exception as exc:  # one broken plugin must not take the others down
            print(f"warning: command {ep.name!r} ({ep.value}) is unavailable: "
                  f"{type(exc).__name__}: {exc}", file=sys.stderr)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status.

    Called as the command (``argv`` None), ``run`` executes in a supervised worker
    process (:mod:`wmr_cosim.cli.supervise`), so that a crash inside an FMU's code costs
    the run, never its results; called from Python with ``argv``, it runs in this
    process (set ``WMR_COSIM_SUPERVISE=1`` to supervise there too).
    """
    args = _parser(_command_of(sys.argv[1:] if argv is None else argv)).parse_args(argv)
    debug = args.debug or os.environ.get("WMR_COSIM_DEBUG") == "1"
    supervise = (argv is None or os.environ.get("WMR_COSIM_SUPERVISE") == "1") and \
        os.environ.get("WMR_COSIM_SUPERVISE") != "0" and hasattr(os, "fork")
    if args.command == "run" and supervise:
        args.handler = _run_supervised
    try:
        return int(args.handler(args))
    except (ScenarioError, MissingExtra) as exc:
        if debug:
            traceback.print_exc()
        print(f"error: {one_line(exc)}", file=sys.stderr)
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
            traceback.print_exc()
        print(f"error: {type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
        return 1


def _version() -> str:
    """The installed distribution's version (``unknown`` when run from an uninstalled
    tree)."""
    try:
        return metadata.version("wmr-cosim")
    except metadata.PackageNotFoundError:
        return "unknown"


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _on_sigterm(handler):
    """Install a SIGTERM handler (main thread only); return the previous one."""
    if threading.current_thread() is not threading.main_thread() or handler is None:
        return None
    return signal.signal(signal.SIGTERM, handler)


def _build_fmus(args: argparse.Namespace) -> int:
    """Build every registered named FMU into the cache (and copy it to ``--out``)."""
    import shutil

    from wmr_cosim.hosting.fmi.builtins import builtin_fmu, names
    from wmr_cosim.hosting.userfiles import file_mode

    missing: list[MissingExtra] = []
    for name in names():
        try:
            path = builtin_fmu(name)
        except MissingExtra as exc:  # build the others, then refuse naming the extra
            missing.append(exc)
            continue
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            copy = args.out / path.name
            shutil.copyfile(path, copy)
            os.chmod(copy, file_mode())
            path = copy
        print(path)
    if missing:
        raise missing[0]
    return 0


def _validate(args: argparse.Namespace) -> int:
    from wmr_cosim.cli.validate import main_validate
    from wmr_cosim.scenario.schema import apply_overrides

    params = apply_overrides({}, args.parameters) if args.parameters else {}
    return main_validate(args.fmu, params)


def _run_supervised(args: argparse.Namespace) -> int:
    from wmr_cosim.cli.supervise import run_supervised

    return run_supervised(args, run_command)


def _run(args: argparse.Namespace) -> int:
    return run_command(args)


def run_command(args: argparse.Namespace, on_ready=None, progress_stream=None) -> int:
    """``wmr-cosim run`` in this process: run, print the summary, return the exit status."""
    from wmr_cosim.hosting.child import set_process_limit
    from wmr_cosim.simulation import run_scenario

    # SIGTERM (a batch scheduler's time limit, `kill`) stops the run like Ctrl-C: the
    # master catches it, and the rows so far, metrics.json and the plots are written.
    restore = set_process_limit(getattr(args, "max_processes", None))
    previous = _on_sigterm(_raise_interrupt)
    try:
        res = run_scenario(args.scenario, args.out, args.overrides,
                           plots=not args.no_plots, keep_in_memory=False,
                           allow_modules=args.allow_modules, on_ready=on_ready,
                           progress_stream=progress_stream)
    finally:
        _on_sigterm(previous)
        restore()
    m = res.metrics
    for key in res.summary:  # the analyses' keys, or the engine's own
        value = m.get(key)
        if isinstance(value, float):
            print(f"{key:26s} {value:.6g}")
        elif value is not None:  # "inf" or "nan", as metrics.json spells them
            print(f"{key:26s} {value}")
    print(f"results in {res.out_dir}")
    if res.error is not None:
        print(f"error: {one_line(res.error)}", file=sys.stderr)
        interrupted = any(e.get("kind") == "interrupted" for e in m.get("events", ()))
        return 130 if interrupted else 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
