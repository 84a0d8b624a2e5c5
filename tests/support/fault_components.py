"""Components that fail in chosen ways, for the reliability tests."""

from __future__ import annotations


class Faulty:
    """A sampled source of ``u_r``, ``u_l`` that misbehaves at ``at`` (s).

    ``how``: ``"raise"`` (a ZeroDivisionError from do_step), ``"init"`` (raise in
    initialize), ``"missing"`` (get_outputs lacks ``u_l``), ``"text"`` (an output that is
    not a number), ``"string_events"`` (keeps plain strings in ``events`` and runs fine).
    """

    sampled = True
    inputs: tuple[str, ...] = ()
    outputs = ("u_r", "u_l")

    def __init__(self, how: str = "raise", at: float = 0.0, u: float = 2.0) -> None:
        self.how, self.at, self.u = how, at, u
        self.t = 0.0
        self.events: list = []

    def initialize(self, t0, step):
        if self.how == "init":
            raise OSError("cannot open the device /dev/robot0")
        self.t = t0

    def set_inputs(self, values):
        pass

    def do_step(self, t, h):
        self.t = t
        if t >= self.at - 1e-12:
            if self.how == "raise":
                _ = 1 / 0
            if self.how == "string_events":
                self.events.append(f"note at t = {t:.2f}")

    def get_outputs(self):
        late = self.t >= self.at - 1e-12
        if late and self.how == "missing":
            return {"u_r": self.u}
        if late and self.how == "text":
            return {"u_r": "fast", "u_l": self.u}
        return {"u_r": self.u, "u_l": self.u}

    def terminate(self):
        pass
