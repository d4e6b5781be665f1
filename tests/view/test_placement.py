"""Where a paced run's processes run while its page is open, read from /proc as ``taskset -p`` shows
it: the loop alone on its CPU (``realtime.cpu: auto``: the last one), the supervisor, the writer, the
page's server and the guardian on the others; the loop at SCHED_FIFO 80 and the guardian one above it."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from .conftest import ROOT, finish, start
from .test_stop_e2e import wait_running

pytestmark = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs a process allowed 2 or more CPUs")


def _children(pid: int) -> list[int]:
    kids = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            raw = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        if int(raw[raw.rindex(")") + 2:].split()[1]) == pid:  # field 4: the parent
            kids.append(int(d))
    return kids


def test_a_paced_runs_loop_has_its_cpu_to_itself(tmp_path):
    cfg = tmp_path / "hinf_ipmc2.yaml"  # the late watchdog out of reach: a loaded machine must not end it first
    cfg.write_text((ROOT / "configs/hinf_ipmc2.yaml").read_text() + "\nwatchdog: {late_max: 100000000}\n")
    proc, url, printed = start(["run", str(cfg), "--sim", "--realtime", "--duration", "600", "--out",
                                str(tmp_path / "runs"), "--view", "--view-port", "0"])
    try:
        wait_running(url, 0.2)
        masks = {p: os.sched_getaffinity(p) for p in [proc.pid] + _children(proc.pid)}
        sched = {p: (os.sched_getscheduler(p), os.sched_getparam(p).sched_priority) for p in masks}
        guardians = [p for p in masks if p != proc.pid and os.getsid(p) == p]  # the guardian has a session of its own
    finally:
        proc.send_signal(signal.SIGINT)
        code, rest = finish(proc)
    cpu = max(os.sched_getaffinity(0))
    loops = [p for p, m in masks.items() if m == {cpu}]
    assert len(masks) == 5, masks  # the supervisor and what it forked: writer, page's server, guardian, loop
    assert len(loops) == 1, masks
    assert all(cpu not in m for p, m in masks.items() if p != loops[0]), masks
    assert "interrupted" in printed + rest, printed + rest
    if sched[loops[0]] == (os.SCHED_FIFO, 80):  # where FIFO is permitted (root, CAP_SYS_NICE, ulimit -r)
        # the guardian one priority above the loop: neither a loop hung busy nor a loaded CPU delays its watch
        assert len(guardians) == 1 and sched[guardians[0]] == (os.SCHED_FIFO, 81), (sched, guardians)
        others = [p for p in masks if p not in (loops[0], guardians[0])]
        assert all(sched[p] == (os.SCHED_OTHER, 0) for p in others), sched
