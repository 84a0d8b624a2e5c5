"""A run stopped while it initialises says so, and a child whose parent stopped reading
ends without a traceback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from cli_runner import start_command

SLOW_START = """\
name = "slow_start"

[simulation]
stop_time = 1.0
base_step = 0.1

[components.slow]
type = "probe_components:SlowStart"
step = 0.1
parameters = {{ marker = "{marker}" }}
"""


@pytest.mark.parametrize("supervise", ["1", "0"])
def test_sigterm_during_initialisation_writes_an_interrupted_run(tmp_path, supervise):
    """SIGTERM while a component initialises: exit 130 and a metrics.json that says the
    run was interrupted (it kept the placeholder's "the run has not ended yet", with and
    without the supervisor)."""
    marker = tmp_path / "initialising"
    scen = tmp_path / "slow.toml"
    scen.write_text(SLOW_START.format(marker=marker.as_posix()))
    out = tmp_path / "out"
    env = {**os.environ, "WMR_COSIM_SUPERVISE": supervise}
    proc = start_command("run", str(scen), "--no-plots", "--out", str(out), env=env)
    try:
        deadline = time.monotonic() + 120
        while not marker.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the component never started initialising"
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and "note" not in metrics
    assert "interrupted" in metrics["error"]
    assert [e["kind"] for e in metrics["events"]] == ["interrupted"]


@pytest.mark.parametrize("module", ["wmr_cosim.hosting.fmi.host_child",
                                    "wmr_cosim.hosting.python_host_child"])
def test_a_child_whose_parent_stopped_reading_ends_quietly(module):
    """A parent that was interrupted closes its end of the reply pipe: the child's reply
    meets a broken pipe, and it ends without printing a traceback to the user's
    terminal."""
    from wmr_cosim.hosting.fmi.protocol import CALL, HEAD

    req_r, req_w = os.pipe()
    rep_r, rep_w = os.pipe()
    proc = subprocess.Popen([sys.executable, "-m", module, str(req_r), str(rep_w),
                             str(os.getpid())], pass_fds=(req_r, rep_w),
                            stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(req_r)
    os.close(rep_w)
    os.close(rep_r)  # nobody reads the replies any more
    payload = json.dumps({"m": "no_such_call", "a": []}).encode()
    os.write(req_w, HEAD.pack(len(payload), CALL) + payload)
    os.close(req_w)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and b"Traceback" not in err, err.decode()
