"""Random FMI call sequences against a model of the FMI 2.0 co-simulation state machine.

A hypothesis ``RuleBasedStateMachine`` in this process keeps the model (which state the
instance is in, its time and parameters, the saved FMU states) and sends every call to a
child process that owns the real FMU instance and answers with the returned status and
the messages the FMU logged. So the FMU's replies are checked against the standard, and
a crash of the FMU ends the child, not the test run (the test then fails).

Checked for every call: the status is what the model expects (fmi2OK or fmi2Error);
every fmi2Error comes with a logged "logStatusError" message naming the call; no
successful call logs an error; restoring a saved state restores its outputs exactly.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import pytest
from hypothesis import HealthCheck, event, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    Bundle,
    RuleBasedStateMachine,
    consumes,
    invariant,
    precondition,
    rule,
)
from wmr_fmus.plant_table import table

OK, ERROR = 0, 3
INSTANTIATED, INIT, STEP, TERMINATED, FAILED = ("instantiated", "init", "stepComplete",
                                                "terminated", "error")
# A few parameters, fixed and tunable, with and without bounds; values from the table.
TABLE = table()
DEFAULTS = {n: TABLE.parameter(n).start
            for n in ("r", "b", "m_c", "R_a", "L_a", "h_max", "eps_sgn", "x0")}
MUST_BE_POSITIVE = {n for n in DEFAULTS if TABLE.parameter(n).bound == "> 0"}
OUTPUTS = ["x", "y", "theta", "v", "omega", "i_r", "i_l", "w_r", "w_l"]

# The child: executes one JSON command per stdin line on one FMU instance and prints one
# JSON reply per line. States are kept in a dict under integer ids.
CHILD = textwrap.dedent(r'''
    import json, math, sys, tempfile, zipfile
    from fmpy import calloc, free, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    fmu_path = sys.argv[1]
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tempfile.mkdtemp(prefix="wmr-child-")
    import atexit, shutil
    atexit.register(shutil.rmtree, unzip, True)
    zipfile.ZipFile(fmu_path).extractall(unzip)
    messages = []

    def logger(env, name, status, category, message):
        messages.append([int(status), (category or b"").decode(),
                         (message or b"").decode("utf-8", "replace")])

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    fmu, states, next_id = None, {}, [0]

    def drop():
        global fmu
        if fmu is not None:
            for s in states.values():
                fmu.freeFMUstate(s)
            states.clear()
            fmu.freeInstance()
            fmu = None

    def new_state(s):
        next_id[0] += 1
        states[next_id[0]] = s
        return next_id[0]

    def run(cmd):
        global fmu
        op = cmd["op"]
        if op == "instantiate":
            drop()
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="WMR",
                            instanceName="machine")
            fmu.instantiate(callbacks=cb)
        elif op == "free":
            drop()
        elif op == "setup":
            fmu.setupExperiment(startTime=0.0)
        elif op == "enter":
            fmu.enterInitializationMode()
        elif op == "exit":
            fmu.exitInitializationMode()
        elif op == "terminate":
            fmu.terminate()
        elif op == "reset":
            fmu.reset()
        elif op == "step":
            fmu.doStep(cmd["t"], cmd["h"])
        elif op == "set":
            fmu.setReal([vr[cmd["name"]]], [cmd["value"]])
        elif op == "get":
            return fmu.getReal([vr[n] for n in cmd["names"]])
        elif op == "get_state":
            return new_state(fmu.getFMUstate())
        elif op == "set_state":
            fmu.setFMUstate(states[cmd["id"]])
        elif op == "free_state":
            fmu.freeFMUstate(states.pop(cmd["id"]))
        elif op == "roundtrip_state":
            blob = fmu.serializeFMUstate(states[cmd["id"]])
            return new_state(fmu.deSerializeFMUstate(blob))
        return None

    for line in sys.stdin:
        cmd = json.loads(line)
        del messages[:]
        status, value = 0, None
        try:
            value = run(cmd)
        except FMICallException as exc:
            status = exc.status
        print("REPLY " + json.dumps({"status": status, "value": value, "messages": messages}),
              flush=True)
''')


class Child:
    """The child process holding the FMU, spoken to by JSON lines."""

    def __init__(self, fmu_path) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", CHILD, str(fmu_path)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1,
                                     env={**os.environ})

    def call(self, **cmd) -> dict:
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        while True:
            line = self.proc.stdout.readline()
            if not line:
                code = self.proc.wait(timeout=10)
                pytest.fail(f"the FMU process died (exit {code}) on {cmd}:\n"
                            f"{self.proc.stderr.read()[-3000:]}")
            if line.startswith("REPLY "):
                return json.loads(line[6:])

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=10)
        self.proc.stderr.close()
        self.proc.stdout.close()


def params_valid(params: dict) -> bool:
    return all(v > 0 for k, v in params.items() if k in MUST_BE_POSITIVE) and params["L_a"] >= 0


@pytest.fixture(scope="module")
def child(wmr_fmu):
    c = Child(wmr_fmu)
    yield c
    c.close()
    assert c.proc.returncode == 0


PARAM_VALUES = st.sampled_from([0.15, 0.3, 1.0] * 3 + [0.0, -1.0, math.nan, math.inf])
INPUT_VALUES = st.sampled_from([0.0, 3.92, -12.0, 12.0, 1e3, math.nan, -math.inf])


def make_machine(child: Child):
    class FMIStateMachine(RuleBasedStateMachine):
        saved = Bundle("saved")

        def __init__(self) -> None:
            super().__init__()
            self.child = child
            self.reset_model()
            self.expect(self.child.call(op="instantiate"), OK, "fmi2Instantiate")

        def reset_model(self) -> None:
            self.state, self.t, self.params = INSTANTIATED, 0.0, dict(DEFAULTS)

        def expect(self, reply: dict, status: int, call: str) -> None:
            errors = [m for m in reply["messages"] if m[0] >= ERROR]
            event(f"{call} -> {'error' if status == ERROR else 'ok'}")  # coverage statistics
            assert reply["status"] == status, (
                f"{call} in model state {self.state}: expected status {status}, got "
                f"{reply['status']}; messages {reply['messages']}")
            if status == ERROR:
                assert errors, f"{call} returned fmi2Error without a logged message"
                assert any(call in m[2] and m[1] == "logStatusError" for m in errors), errors
                self.state = FAILED
            else:
                assert not errors, f"{call} succeeded but logged errors: {errors}"

        def send(self, allowed: bool, call: str, **cmd) -> dict:
            reply = self.child.call(**cmd)
            self.expect(reply, OK if allowed else ERROR, call)
            return reply

        # The two "happy path" rules below keep the random walk from spending all its time
        # in the error state: without them few sequences ever reach a successful doStep.
        @precondition(lambda self: self.state == INSTANTIATED)
        @rule()
        def initialize(self):
            self.setup()
            self.enter()
            self.exit()
            if self.state == STEP:
                self.do_step(0.02, 0.0)

        @precondition(lambda self: self.state == STEP)
        @rule(n=st.integers(1, 5), h=st.sampled_from([0.02, 0.013, 0.05]),
              u=st.sampled_from([0.0, 3.92, -12.0, 12.0]), then_terminate=st.booleans())
        def run_steps(self, n, h, u, then_terminate):
            self.set_input("u_r", u)
            for _ in range(n):
                self.do_step(h, 0.0)
            if then_terminate:
                self.terminate()

        def setup(self):
            self.send(self.state == INSTANTIATED, "fmi2SetupExperiment", op="setup")

        def enter(self):
            ok = self.state == INSTANTIATED
            self.send(ok, "fmi2EnterInitializationMode", op="enter")
            if ok:
                self.state = INIT

        def exit(self):
            ok = self.state == INIT and params_valid(self.params)
            self.send(ok, "fmi2ExitInitializationMode", op="exit")
            if ok:
                self.state = STEP

        def do_step(self, h, off):
            ok = self.state == STEP and off == 0.0 and h > 0
            reply = self.child.call(op="step", t=self.t + off, h=h)
            if ok and reply["status"] == ERROR and any(
                    "became non-finite" in m[2] for m in reply["messages"]):
                # Odd parameter mixes (m_c = 0.15 kg, r = 1 m, ...) with large voltages can
                # make explicit RK4 diverge; refusing such a step is the specified outcome.
                ok = False
            self.expect(reply, OK if ok else ERROR, "fmi2DoStep")
            if ok:
                self.t += h

        # After initialization only tunable parameters can be written (fmi_call's
        # late_parameter covers a fixed one), so this rule waits for the states where
        # writes can succeed.
        @precondition(lambda self: self.state in (INSTANTIATED, INIT, STEP))
        @rule(name=st.sampled_from(sorted(DEFAULTS)), value=PARAM_VALUES)
        def set_parameter(self, name, value):
            self.write_parameter(name, value)

        def write_parameter(self, name, value):
            # Before initialization ends any finite value is taken (checked at the end);
            # afterwards only a tunable parameter, and only a value within its bound.
            ok = (self.state in (INSTANTIATED, INIT) and math.isfinite(value)) or (
                self.state == STEP and TABLE.parameter(name).tunable
                and TABLE.check(name, value) is None)
            self.send(ok, "fmi2SetReal", op="set", name=name, value=value)
            if ok:
                self.params[name] = value

        @rule(name=st.sampled_from(["u_r", "u_l", "tau_d_v", "tau_d_w"]), value=INPUT_VALUES)
        def set_input(self, name, value):
            ok = self.state in (INSTANTIATED, INIT, STEP) and math.isfinite(value)
            self.send(ok, "fmi2SetReal", op="set", name=name, value=value)

        def set_output(self):
            self.send(False, "fmi2SetReal", op="set", name="x", value=1.0)

        # One rule for the calls whose order matters, so that an out-of-order call is as
        # likely as any other rule and not many times more likely.
        @rule(call=st.sampled_from(["setup", "enter", "exit", "terminate", "set_output",
                                    "step", "late_parameter"]),
              h=st.sampled_from([0.02, 0.02, 0.05, 0.001, 0.0, -0.02, math.nan]),
              off=st.sampled_from([0.0, 0.0, 0.0, 0.5, -0.02]))
        def fmi_call(self, call, h, off):
            if call == "step":
                self.do_step(h, off)
            elif call == "late_parameter":
                self.write_parameter("x0", 0.2)
            else:
                getattr(self, call)()

        @rule()
        def get_outputs(self):
            ok = self.state in (INIT, STEP, TERMINATED, FAILED)
            self.send(ok, "fmi2GetReal", op="get", names=OUTPUTS)

        def terminate(self):
            ok = self.state == STEP
            self.send(ok, "fmi2Terminate", op="terminate")
            if ok:
                self.state = TERMINATED

        @rule()
        def reset(self):
            self.send(True, "fmi2Reset", op="reset")
            self.reset_model()

        @rule(target=saved)
        def get_state(self):
            ok = self.state != FAILED
            reply = self.send(ok, "fmi2GetFMUstate", op="get_state")
            if not ok:
                return None
            outputs = None
            if self.state in (INIT, STEP, TERMINATED):
                outputs = self.child.call(op="get", names=OUTPUTS)["value"]
            return (reply["value"], self.state, self.t, dict(self.params), outputs)

        @rule(snap=saved)
        def set_state(self, snap):
            if snap is None:
                return
            sid, state, t, params, outputs = snap
            self.send(True, "fmi2SetFMUstate", op="set_state", id=sid)
            self.state, self.t, self.params = state, t, dict(params)
            if outputs is not None:
                assert self.child.call(op="get", names=OUTPUTS)["value"] == outputs

        @rule(target=saved, snap=saved)
        def serialize_round_trip(self, snap):
            if snap is None:
                return None
            reply = self.send(True, "fmi2SerializeFMUstate", op="roundtrip_state", id=snap[0])
            return (reply["value"], *snap[1:])

        @rule(snap=consumes(saved))
        def free_state(self, snap):
            if snap is not None:
                self.send(True, "fmi2FreeFMUstate", op="free_state", id=snap[0])

        @invariant()
        def child_alive(self):
            assert self.child.proc.poll() is None

        def teardown(self):
            self.child.call(op="free")

    return FMIStateMachine


def test_random_fmi_call_sequences(child):
    machine = make_machine(child)
    machine.TestCase.settings = settings(
        max_examples=100, stateful_step_count=50, deadline=None, derandomize=True, database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    machine.TestCase().runTest()
