"""The supervisor's watch of the run's other processes (real ``ieap-rt run --sim`` subprocesses):
a writer that is stopped (SIGSTOP) or killed, or a guardian that is killed, never leaves a run
waiting for ever, unguarded, or with a file without its end reason."""

from __future__ import annotations

import os
import signal
import time

from pathlib import Path

import numpy as np
import pytest
import yaml

from ieap_rt.datalog import open_run

from datalog.test_run_e2e import CFG, _check_samples, _Run  # tests/ is on sys.path (rootdir-relative packages)


@pytest.fixture
def long_run(tmp_path):
    runs: list[_Run] = []

    def start(duration_s: float = 600.0, config: str | Path = CFG) -> _Run:
        runs.append(_Run(tmp_path / f"runs{len(runs)}", duration_s, config))
        return runs[-1]

    yield start
    for r in runs:  # never leave a run behind
        r.kill_all()


def _guardian(r) -> int:
    """The guardian: the supervisor's child in a session of its own."""
    with open(f"/proc/{r.proc.pid}/task/{r.proc.pid}/children") as fh:
        kids = [int(p) for p in fh.read().split()]
    (g,) = [p for p in kids if os.getsid(p) != r.proc.pid]
    return g


def test_a_sigstopped_writer_is_killed_after_a_bounded_wait_and_the_file_gets_its_end_reason(long_run, tmp_path) -> None:
    # shorter than the ring (the loop completes into it while the writer is stopped), and long enough that a
    # free-running run is still writing when the test looks for its writer: 15 s in the shipped 20 s ring
    # ran in ~0.5 s on an idle 2-core VM and had ended by then (a fresh clone's CI failed so); 120 s in a
    # 130 s ring runs for ~3 s
    cfg = yaml.safe_load(Path(CFG).read_text())
    cfg["record"] = {**cfg.get("record", {}), "ring_s": 130.0}
    config = tmp_path / "hinf_ipmc2.yaml"
    config.write_text(yaml.safe_dump(cfg))
    r = long_run(120.0, config)
    r.wait_recording()
    writer = r.writer_pid()
    os.kill(writer, signal.SIGSTOP)  # the loop runs on into the ring (20 s), completes, the writer never drains it
    out, err = r.proc.communicate(timeout=120)  # a hang here is the defect
    assert r.proc.returncode == 1, err
    assert "writer process stopped (SIGSTOP)" in err and err.count("\n") == 1, err
    with open_run(r.path) as run:
        assert run.end_reason.startswith("error:recorder: writer process stopped (SIGSTOP)"), run.end_reason
        _check_samples(run)  # what it flushed before it stopped, contiguous


def test_kill_9_of_the_guardian_stops_the_run_safely_and_says_so(long_run) -> None:
    r = long_run()
    r.wait_recording()
    os.kill(_guardian(r), signal.SIGKILL)
    t0 = time.monotonic()
    out, err = r.proc.communicate(timeout=60)
    assert r.proc.returncode == 1, err
    assert "error:guardian-died" in err, err
    with open_run(r.path) as run:
        assert run.end_reason == "error:guardian-died"
        assert np.asarray(run["u_v"][run.n_samples - 1 :])[0] == 0.0  # ramped to 0 V
        assert run.n_samples < 600 * 10_000
        _check_samples(run)
    assert time.monotonic() - t0 < 60, "a hang guard, not a timing test"
