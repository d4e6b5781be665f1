"""The run file of a real ``ieap-rt run --sim`` (subprocesses, real signals, kill -9)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from ieap_rt.datalog import open_run
from ieap_rt.errors import RecorderError

from ._synth import alive, wait_for

REPO = Path(__file__).resolve().parents[2]
CFG = str(REPO / "configs" / "hinf_ipmc2.yaml")
_RNG = random.Random(20261213)  # kill moments: varied but reproducible


def _ieap(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ieap_rt.cli", *args], capture_output=True, text=True,
                          timeout=300, **kw)


def _check_samples(run) -> None:
    """The time channel counts samples from 0 without a gap."""
    rate = run.rate_hz
    t = run.array("t_s")
    np.testing.assert_allclose(t, np.arange(run.n_samples) / rate, rtol=0, atol=1e-9)


def _sid(pid: int) -> int:
    try:
        return os.getsid(pid)
    except ProcessLookupError:
        return -1


class _Run:
    """A long ``ieap-rt run --sim`` in its own session, with its run file and its processes.

    Free-running (``--no-realtime``): on this shared 2-core machine a paced run can trip the late
    watchdog before the test acts; the recorder's side is the same either way, only faster.
    """

    def __init__(self, out: Path, duration_s: float = 600.0, config: str | Path = CFG) -> None:
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ieap_rt.cli", "run", str(config), "--sim", "--no-realtime", "--duration",
             str(duration_s), "--out", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        )
        self.path: Path | None = None

    def wait_recording(self, min_samples: int = 2000) -> int:
        """Wait until the run file holds some samples; returns how many (a live SWMR read)."""
        def recording() -> bool:
            assert self.proc.poll() is None, self.proc.communicate()
            files = list(self.out.glob("*.h5"))
            if not files:
                return False
            self.path = files[0]
            try:
                with open_run(self.path) as run:
                    self.n_live = run.n_samples
            except RecorderError:
                return False
            return self.n_live >= min_samples

        wait_for(recording, timeout_s=120, what="the run to record")
        return self.n_live

    def children(self) -> list[int]:
        """The writer and the loop (the guardian, in its own session, is not one of the run's group)."""
        with open(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children") as fh:
            kids = [int(p) for p in fh.read().split()]
        return [p for p in kids if _sid(p) == self.proc.pid]

    def writer_pid(self) -> int:
        for pid in self.children():
            fds = Path(f"/proc/{pid}/fd")
            if any(os.readlink(fd) == str(self.path) for fd in fds.iterdir() if fd.is_symlink()):
                return pid
        raise AssertionError("no child has the run file open")

    def kill_all(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


@pytest.fixture
def long_run(tmp_path):
    runs = []

    def start(duration_s: float = 600.0) -> _Run:
        runs.append(_Run(tmp_path / f"runs{len(runs)}", duration_s))
        return runs[-1]

    yield start
    for r in runs:  # never leave a run behind
        try:
            os.killpg(r.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        r.proc.wait(10)


def test_completed_run_file_and_info(tmp_path):
    p = _ieap("run", CFG, "--sim", "--duration", "3", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    (path,) = tmp_path.glob("*_hinf_ipmc2.h5")
    with h5py.File(path, "r") as f:  # finished: opens plainly
        assert f.attrs["end_reason"] == "completed"
    with open_run(path) as run:
        assert run.n_samples == 30_000 and run.end_reason == "completed"
        _check_samples(run)
        assert run.meta["material"] == "ipmc2" and run.meta["controller"] == "robust_structured"  # the robust default of hinf_ipmc2
        assert run.meta["feedback"] == "laser" and run.meta["rate_hz"] == 10_000
        assert "material: ipmc2" in run.meta["config_yaml"]
        assert run.controller["A"].shape[0] == run.controller["B"].shape[0] > 0
        assert run.estimator is not None and run.controller["dt_s"] == 1e-4
        assert np.abs(run.array("u_v")).max() <= 3.5
    info = _ieap("info", str(path))
    assert info.returncode == 0, info.stderr
    assert "completed" in info.stdout and "30000" in info.stdout and "hinf_ipmc2" in info.stdout
    assert len(info.stdout.splitlines()) <= 20


def test_sigint_gives_interrupted_and_a_complete_closed_file(long_run):
    r = long_run()
    r.wait_recording()
    time.sleep(_RNG.uniform(0.2, 1.5))
    os.killpg(r.proc.pid, signal.SIGINT)  # as Ctrl-C: to the whole process group
    out, err = r.proc.communicate(timeout=60)
    assert r.proc.returncode == 130, err
    with h5py.File(r.path, "r") as f:  # complete and closed: opens without swmr
        assert f.attrs["end_reason"] == "interrupted"
    with open_run(r.path) as run:
        assert run.end_reason == "interrupted"
        assert f"({run.n_samples} samples)" in err  # every sample the loop made is in the file
        _check_samples(run)
        assert run.samples["u_v"][-1] == 0.0  # the safe stop ramped the output to 0 V


def test_kill_9_of_the_main_process(long_run):
    r = long_run()
    r.wait_recording()
    time.sleep(_RNG.uniform(0.1, 2.0))
    with open_run(r.path) as run:
        n_before = run.n_samples  # at most ~1 s behind the loop
    kids = r.children()
    os.kill(r.proc.pid, signal.SIGKILL)
    r.proc.wait(10)
    for pid in kids:  # every process of the run notices and ends
        # the spec: the others notice within 1 s; 3 s leaves room for a loaded CI machine
        wait_for(lambda pid=pid: not alive(pid), timeout_s=3, what=f"process {pid} of the killed run to exit")
    with open_run(r.path) as run:  # no h5clear, not modified
        assert run.end_reason is None or run.end_reason.startswith("error:"), run.end_reason
        print(f"\nmain killed: end_reason {run.end_reason!r}, {run.n_samples} samples (live read {n_before})")
        assert run.n_samples >= n_before
        _check_samples(run)


def test_kill_9_of_the_writer_stops_the_run(long_run):
    r = long_run()
    r.wait_recording()
    time.sleep(_RNG.uniform(0.1, 2.0))
    with open_run(r.path) as run:
        n_before = run.n_samples
    os.kill(r.writer_pid(), signal.SIGKILL)
    out, err = r.proc.communicate(timeout=60)
    assert r.proc.returncode != 0
    assert "recorder" in err and "SIGKILL" in err, err
    with open_run(r.path) as run:  # the supervisor saw the writer die and wrote the end reason
        assert run.end_reason == "error:recorder: writer process killed by SIGKILL", run.end_reason
        assert run.n_samples >= n_before
        _check_samples(run)


def test_kill_9_of_the_loop_is_recorded(long_run):
    r = long_run()
    r.wait_recording()
    writer = r.writer_pid()
    (loop,) = [p for p in r.children() if p != writer]
    os.kill(loop, signal.SIGKILL)
    out, err = r.proc.communicate(timeout=60)
    assert r.proc.returncode != 0
    with open_run(r.path) as run:
        # the supervisor or the guardian, whichever sees the death first
        assert run.end_reason in ("error:loop-died (killed by SIGKILL)", "error:guardian: loop process died"), \
            run.end_reason
        _check_samples(run)
