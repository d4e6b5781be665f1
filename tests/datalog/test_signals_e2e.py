"""Any catchable signal, to any process of a run or to its whole group, is the same ordered safe stop.

Real ``ieap-rt run --sim`` processes, real signals; the run file is read back: its end reason names
the signal, its last rows are the ramp to 0 V flagged ``stopping``, and the exit code is 128 + the
signal's number.
"""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from ieap_rt.datalog import open_run
from ieap_rt.shm.ring import FLAG_STOPPING

from .test_run_e2e import _Run


def _target(r: _Run, who: str) -> list[int]:
    kids = r.children()
    writer = r.writer_pid()
    loop = [p for p in kids if p != writer]
    assert len(loop) == 1, kids
    return {"supervisor": [r.proc.pid], "writer": [writer], "loop": loop}[who]


@pytest.fixture
def run_in(tmp_path):
    runs: list[_Run] = []

    def start() -> _Run:
        runs.append(_Run(tmp_path / f"runs{len(runs)}"))
        return runs[-1]

    yield start
    for r in runs:
        r.kill_all()


@pytest.mark.parametrize("who,sig", [("group", signal.SIGTERM), ("group", signal.SIGHUP), ("loop", signal.SIGQUIT),
                                     ("writer", signal.SIGUSR1), ("supervisor", signal.SIGPIPE)])
def test_signal_anywhere_is_an_ordered_safe_stop(run_in, who, sig):
    r = run_in()
    r.wait_recording()
    if who == "group":
        os.killpg(r.proc.pid, sig)
    else:
        for pid in _target(r, who):
            os.kill(pid, sig)
    out, err = r.proc.communicate(timeout=60)
    reason = "interrupted" if sig == signal.SIGINT else f"interrupted:{signal.Signals(sig).name}"
    assert r.proc.returncode == 128 + sig, err
    assert f"run stopped: {reason} after" in err and "Traceback" not in err
    with open_run(r.path) as run:
        assert run.end_reason == reason
        u = run.array("u_v")
        flags = run.array("flags").astype(np.int64)
        stopping = np.flatnonzero(flags & FLAG_STOPPING)
        assert stopping.size > 0 and stopping[-1] == run.n_samples - 1, "the stop is recorded to the end"
        assert u[-1] == 0.0, "the last recorded command is 0 V"
        k = stopping[0]
        assert np.all(np.abs(np.diff(u[k - 1 :])) <= np.abs(u[k - 1]) / 50 + 1e-12), "a ramp, not a step"
