"""Where the loop runs: ``realtime.cpu`` resolved to a CPU, the run's other processes kept off it,
and the loop process's CPUs given back when it leaves real-time mode."""

from __future__ import annotations

import os

import pytest

from ieap_rt.config import ConfigError, parse
from ieap_rt.experiment_config import RealtimeConfig
from ieap_rt.rt.realtime import enter_realtime, guardian_priority, keep_off_cpu, leave_realtime, loop_cpu


def test_a_paced_run_puts_its_loop_on_the_last_cpu_of_two_or_more():
    assert loop_cpu("auto", paced=True, allowed={0, 1}) == 1
    assert loop_cpu("auto", paced=True, allowed={0, 2, 3}) == 3
    assert loop_cpu("auto", paced=True, allowed={2}) is None  # one CPU: nothing to keep off it
    assert loop_cpu("auto", paced=False, allowed={0, 1}) is None  # free-running: not pinned
    assert loop_cpu(0, paced=True, allowed={0, 1}) == 0  # a number is that CPU, paced or not
    assert loop_cpu(0, paced=False, allowed={0, 1}) == 0
    assert loop_cpu(None, paced=True, allowed={0, 1}) is None


def test_the_defaults_ask_a_paced_loop_for_fifo_on_its_own_cpu():
    rt = RealtimeConfig()
    assert rt.priority == 80 and rt.cpu == "auto"
    assert parse(RealtimeConfig, {"cpu": None, "priority": None}) == RealtimeConfig(cpu=None, priority=None)
    assert parse(RealtimeConfig, {"cpu": 1}).cpu == 1
    with pytest.raises(ConfigError, match=r"realtime\.cpu: must be >= 0, got -1"):
        parse(RealtimeConfig, {"cpu": -1}, path="realtime")
    with pytest.raises(ConfigError, match=r"realtime\.cpu: expected an integer or one of 'auto' or null, got 'last'"):
        parse(RealtimeConfig, {"cpu": "last"}, path="realtime")


def test_the_guardian_watches_one_priority_above_a_paced_loop():
    assert guardian_priority(80, paced=True) == 81
    assert guardian_priority(99, paced=True) == 99  # the highest there is: a tie, never below the loop
    assert guardian_priority(None, paced=True) is None  # a loop at normal scheduling: so is its guardian
    assert guardian_priority(80, paced=False) is None  # a free-running loop has no FIFO priority


needs_two = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs a process allowed 2 or more CPUs")


@needs_two
def test_the_supervisor_moves_off_the_loops_cpu_and_back():
    before = os.sched_getaffinity(0)
    cpu = max(before)
    try:
        restore = keep_off_cpu(cpu)
        assert restore == before
        assert os.sched_getaffinity(0) == before - {cpu}
    finally:
        os.sched_setaffinity(0, before)
    assert keep_off_cpu(None) is None
    assert keep_off_cpu(10_000) is None  # not a CPU it may use: nothing changes (the loop warns)
    assert os.sched_getaffinity(0) == before


@needs_two
def test_the_loop_process_gets_its_cpus_back_when_it_leaves_real_time_mode():
    before = os.sched_getaffinity(0)
    cpu = max(before)
    try:
        enter_realtime(None, cpu, False, False)
        assert os.sched_getaffinity(0) == {cpu}
    finally:
        leave_realtime()
    assert os.sched_getaffinity(0) == before
