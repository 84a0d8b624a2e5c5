"""Components used only by the orchestrator tests: probes and deliberate faults."""

from __future__ import annotations

import math


class Probe:
    """A sampled component that logs the inputs it sees and echoes ``x`` scaled.

    Outputs ``u_r = gain * x`` and ``u_l = -gain * x`` so that it can drive a plant.
    """

    sampled = True
    outputs = ("u_r", "u_l")

    def __init__(self, gain: float = 1.0, inputs: list[str] | None = None,
                 fail_at: float | None = None, nan_at: float | None = None,
                 huge_at: float | None = None) -> None:
        self.inputs = tuple(inputs or ["x"])
        self.gain = gain
        self.fail_at = fail_at
        self.nan_at = nan_at
        self.huge_at = huge_at
        self.seen: list[tuple[float, dict]] = []
        self._in: dict = {}
        self._out = {"u_r": 0.0, "u_l": 0.0}
        self.events: list[dict] = []
        self.step_times: list[float] = []
        self.terminated = False

    def initialize(self, t0, step):
        self._in = {n: 0.0 for n in self.inputs}

    def set_inputs(self, values):
        self._in.update(values)

    def do_step(self, t, h):
        if self.fail_at is not None and t >= self.fail_at - 1e-12:
            raise RuntimeError(f"probe asked to fail at t={self.fail_at}")
        self.seen.append((t, dict(self._in)))
        x = self._in.get("x", 0.0)
        u = math.nan if (self.nan_at is not None and t >= self.nan_at - 1e-12) else self.gain * x
        if self.huge_at is not None and t >= self.huge_at - 1e-12:
            u = 1e300  # finite, but drives an FMU's state to overflow
        self._out = {"u_r": u, "u_l": -u}
        self.step_times.append(1e-4)

    def get_outputs(self):
        return dict(self._out)

    def terminate(self):
        self.terminated = True


class Counter:
    """A continuous component whose output ``n`` counts its steps and ``t`` is its time."""

    sampled = False
    inputs = ("u",)
    outputs = ("n", "t")

    def __init__(self):
        self.n = 0
        self.t = 0.0
        self.u_seen: list[float] = []
        self._u = 0.0

    def initialize(self, t0, step):
        self.t = t0

    def set_inputs(self, values):
        self._u = values.get("u", self._u)

    def do_step(self, t, h):
        self.u_seen.append(self._u)
        self.n += 1
        self.t = t + h

    def get_outputs(self):
        return {"n": float(self.n), "t": self.t}

    def terminate(self):
        pass


class Typed:
    """A sampled component exchanging every bus kind: it counts its steps (integer),
    says whether the count is even (boolean) and names it (string); its inputs echo."""

    sampled = True
    inputs = ("n_in", "flag_in", "text_in")
    outputs = ("n", "even", "label", "n_echo", "flag_echo", "text_echo")
    optional_inputs = inputs
    kinds = {"n": "integer", "even": "boolean", "label": "string", "n_in": "integer",
             "flag_in": "boolean", "text_in": "string", "n_echo": "integer",
             "flag_echo": "boolean", "text_echo": "string"}

    def __init__(self):
        self.k = 0
        self._in = {"n_in": 0, "flag_in": False, "text_in": ""}

    def initialize(self, t0, step):
        self.k = 0

    def set_inputs(self, values):
        self._in.update(values)

    def do_step(self, t, h):
        self.k += 1

    def get_outputs(self):
        return {"n": self.k, "even": self.k % 2 == 0, "label": f"k={self.k}",
                "n_echo": self._in["n_in"], "flag_echo": self._in["flag_in"],
                "text_echo": self._in["text_in"]}

    def terminate(self):
        pass


class Stuck:
    """A sampled source of ``u_r`` whose step never returns once ``t >= at`` (s): pure
    Python, so only a process-level stop can end it."""

    sampled = True
    inputs = ()
    outputs = ("u_r",)

    def __init__(self, at: float = 0.5):
        self.at = at

    def initialize(self, t0, step):
        pass

    def set_inputs(self, values):
        pass

    def do_step(self, t, h):
        while t >= self.at - 1e-12:
            pass

    def get_outputs(self):
        return {"u_r": 1.0}

    def terminate(self):
        pass


class Busy:
    """A sampled component whose step takes ``hold_s`` seconds of wall time and reports
    when it ran: outputs ``start`` and ``end`` (``time.monotonic()`` at the step's start
    and end, a clock shared by every process of the machine), ``y = gain * (u + t)``.
    Used to see that steps of components in their own processes run at the same time."""

    sampled = True
    inputs = ("u",)
    outputs = ("y", "start", "end")
    optional_inputs = ("u",)

    def __init__(self, gain: float = 1.0, hold_s: float = 0.0):
        self.gain = gain
        self.hold_s = hold_s
        self.u = 0.0
        self.out = {"y": 0.0, "start": 0.0, "end": 0.0}
        self.step_times: list[float] = []
        self.events: list[dict] = []

    def initialize(self, t0, step):
        self.events.append({"time": t0, "kind": "busy_ready", "message": "initialised"})

    def set_inputs(self, values):
        self.u = float(values.get("u", self.u))

    def do_step(self, t, h):
        import time

        start = time.monotonic()
        if self.hold_s > 0:
            time.sleep(self.hold_s)
        self.out = {"y": self.gain * (self.u + t), "start": start, "end": time.monotonic()}
        self.step_times.append(self.out["end"] - start)

    def get_outputs(self):
        return dict(self.out)

    def set_parameters(self, values):
        self.gain = float(values.get("gain", self.gain))

    def terminate(self):
        pass


class Dies:
    """A sampled source of ``u_r`` that ends its own process at ``t >= at`` (s):
    ``how`` is ``"exit"`` (``os._exit(3)``), ``"segfault"`` (SIGSEGV to itself) or
    ``"raise"`` (a ValueError)."""

    sampled = True
    inputs = ()
    outputs = ("u_r",)

    def __init__(self, at: float = 0.5, how: str = "exit"):
        if how not in ("exit", "segfault", "raise"):
            raise ValueError(f"how must be 'exit', 'segfault' or 'raise', got {how!r}")
        self.at, self.how = at, how

    def initialize(self, t0, step):
        pass

    def set_inputs(self, values):
        pass

    def do_step(self, t, h):
        import os
        import signal

        if t >= self.at - 1e-12:
            if self.how == "exit":
                os._exit(3)
            if self.how == "segfault":
                os.kill(os.getpid(), signal.SIGSEGV)
            raise ValueError(f"Dies was asked to fail at t = {self.at}")

    def get_outputs(self):
        return {"u_r": 1.0}

    def terminate(self):
        pass


class Exits(Stuck):
    """A sampled source of ``u_r`` that raises ``SystemExit(code)`` once ``t >= at`` (s),
    as a component calling ``sys.exit()`` would."""

    def __init__(self, at: float = 0.5, code: int = 0):
        super().__init__(at)
        self.code, self.t = code, 0.0

    def do_step(self, t, h):
        if t >= self.at - 1e-12:
            raise SystemExit(self.code)
        self.t = t + h

    def get_outputs(self):
        return {"u_r": self.t}


class SlowStart:
    """A sampled source of ``u_r`` whose initialisation writes the file ``marker`` and then
    takes ``hold_s`` seconds, so that a test can stop a run while it is initialising."""

    sampled = True
    inputs = ()
    outputs = ("u_r",)

    def __init__(self, marker: str, hold_s: float = 60.0):
        self.marker, self.hold_s = marker, hold_s

    def initialize(self, t0, step):
        import time
        from pathlib import Path

        Path(self.marker).write_text("initialising\n")
        time.sleep(self.hold_s)

    def set_inputs(self, values):
        pass

    def do_step(self, t, h):
        pass

    def get_outputs(self):
        return {"u_r": 1.0}

    def terminate(self):
        pass
