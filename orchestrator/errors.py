"""Exceptions of the orchestrator, each carrying what a user needs to fix the cause."""

from __future__ import annotations


def one_line(exc: object) -> str:
    """A message on one line: the lines of a multi-line message joined by spaces."""
    parts = [p.strip() for p in str(exc).splitlines()]
    return " ".join(p for p in parts if p)


class ScenarioError(ValueError):
    """A scenario (or a ``--set`` override) that cannot run.

    Parameters
    ----------
    source : str
        The scenario file (or ``"--set"``) the problem is in.
    key : str
        The dotted TOML path of the offending value, e.g. ``components.plant.step``.
    message : str
        What is wrong and what is expected.
    """

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = str(source)
        self.key = key
        self.message = message
        where = f"{self.source}: {key}" if key else self.source
        super().__init__(f"{where}: {message}")


class MissingExtra(RuntimeError):
    """A command needs an optional dependency that is not installed; nothing has run.

    ``wmr-cosim`` reports it with exit status 2, like a bad input.

    Parameters
    ----------
    what : str
        What needs it (a command or a feature), e.g. ``"export-fmu"``.
    package : str
        The missing package, e.g. ``"PythonFMU"``.
    extra : str
        The project's extra that installs it, e.g. ``"interop"``.
    """

    def __init__(self, what: str, package: str, extra: str) -> None:
        self.what, self.package, self.extra = what, package, extra
        super().__init__(f"{what} needs {package}, which is not installed; install it with: "
                         f"pip install \"wmr-cosim[{extra}]\" (in a checkout: "
                         f"pip install -e \".[{extra}]\")")


class ComponentError(RuntimeError):
    """A component failed during a run (its step raised, an FMU call failed, a NaN appeared).

    Parameters
    ----------
    component : str
        Name of the component in the scenario.
    time : float
        Simulation time (s) at which the failure happened.
    message : str
        What happened.
    """

    def __init__(self, component: str, time: float, message: str) -> None:
        self.component = component
        self.time = time
        self.message = message
        super().__init__(f"component {component!r} failed at t = {time:.6g} s: {message}")


class StopRequested(Exception):
    """A component asks to end the simulation (an FMU's terminate request).

    Not a failure: the run ends normally at ``time`` with the rows so far, and the
    request is recorded as an event.

    Parameters
    ----------
    component : str
        Name of the component in the scenario.
    time : float
        The time (s) the component reached.
    message : str
        What the component said.
    """

    def __init__(self, component: str, time: float, message: str) -> None:
        self.component = component
        self.time = time
        self.message = message
        super().__init__(f"component {component!r} asked to end the simulation at "
                         f"t = {time:.9g} s: {message}")
