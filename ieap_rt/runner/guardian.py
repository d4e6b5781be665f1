"""The guardian: a process outside the run's process group that brings the output to 0 V when the
loop stops beating without a clean end.

The loop and the supervisor end every run they can at 0 V themselves (watchdogs, signals, a dead
peer). What they cannot handle is their own death or stall: ``kill -9`` of the whole process group,
the OOM killer, a loop hung in a driver call, a SIGSTOPped loop. The guardian covers those:

- it is forked by the supervisor before the loop is forked (so before the backend arms), and calls
  ``setsid()`` at once: its own session and process group, so a signal or a kill to the run's group
  does not reach it;
- it prepares the backend's emergency stop (``Backend.prepare_emergency_stop``: the rig imports
  nidaqmx and loads NI-DAQmx here, which cost ~200 ms when done at the emergency) and then says it is
  ready (``H_GUARDIAN_READY``); the supervisor forks the loop only after that;
- it watches the loop's heartbeat in the ring's header (``H_BEAT``: CLOCK_MONOTONIC ns of the
  loop's last sample, one store per sample) and the loop process's state in ``/proc``;
- when the loop process is dead or dying (in the kernel's exit), stopped (``T``) or blocked (``S``/``D``) and has not beaten for
  ``watchdog.guardian_timeout_s``, or has burnt CPU without beating, before the loop reported a clean
  end (``H_SAFE``): it SIGKILLs the loop (so a stopped or hung loop can never write again), calls
  the prepared emergency stop (the rig: 0 V on the AO, amplifier output off), and records what
  it did, with the times the stop reported: the ``guardian`` attribute of the run file (through the
  writer if it is alive, else into the file itself, :func:`ieap_rt.datalog.amend.amend_run_file`)
  and the end reason if none was set;
- it exits when the loop ended cleanly (and the writer is done), or after it acted and recorded.

A loop that is runnable but gets no CPU (a loaded machine) is not hung: the guardian waits up to
:data:`STARVED_S` for it (a paced run's late watchdog covers that case from inside). Behind a
simulated plant (``Backend.simulated``) nothing physical is at stake, so a runnable loop is given
:data:`STARVED_S` even when the CPU it was charged says busy: a free-running loop on a loaded or
shared machine is stalled at any sample, and may be charged CPU it did not have (a loop that is
really hung busy still ends, after :data:`STARVED_S`).
Every catchable signal to the guardian itself is a safe stop of the run, as for the others.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

from ..datalog.amend import amend_run_file
from ..rt.backend import EmergencyStop, unprepared_emergency_stop
from ..rt.process import fork_child
from ..rt.realtime import apply_priority, guardian_priority
from ..rt.setup import Prepared
from ..shm.ring import (
    H_BEAT, H_GUARDIAN_READY, H_LOOP_PID, H_LOOP_STATE, H_SAFE, H_WRITER_STATE, Ring, STATE_DONE,
)
from ..shm.signals import stop_on_signals

__all__ = ["start_guardian", "wait_ready", "guardian_main", "Watch", "prepare_stop", "report_text", "POLL_S", "STARVED_S",
           "READY_S", "proc_state"]

POLL_S = 0.005  # how often the heartbeat is looked at
STARVED_S = 1.0  # a runnable loop that got no CPU for this long is treated as hung
WRITER_WAIT_S = 10.0  # how long to wait for a live writer to finish the file after acting
READY_S = 60.0  # how long the supervisor waits for the guardian to prepare (loading a vendor library)


PF_EXITING = 0x4  # the kernel's task flag (include/linux/sched.h): the process is in exit(), it runs no more code


def proc_state(pid: int) -> tuple[str, int, bool]:
    """(state letter, utime + stime in clock ticks, exiting) of a process; ('', 0, True) if it is gone.

    Exiting: killed or returning, it is in the kernel's exit and will never run user code again.
    After ``kill -9`` of a whole run this is seen within a millisecond, while the state letter stays
    ``R`` for tens of ms more as the kernel tears the process down (58 ms measured for the rig's loop
    on the stub), before it becomes ``Z``.
    """
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            rest = fh.read().rsplit(b")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return "", 0, True
    state = rest[0].decode()
    return state, int(rest[11]) + int(rest[12]), state in ("Z", "X") or bool(int(rest[6]) & PF_EXITING)


def _gone(pid: int) -> bool:
    return proc_state(pid)[2]


def start_guardian(prep: Prepared, ring: Ring, run_path: Path | None, writer_pid: int | None) -> int:
    """Fork the guardian (setup, before the loop is forked); returns its pid. Fork the loop only once
    :func:`wait_ready` said yes."""
    return fork_child(_guardian_process, prep, ring, run_path, writer_pid, os.getpid())


def wait_ready(ring: Ring, guardian_pid: int, timeout_s: float = READY_S) -> bool:
    """Setup, in the supervisor: wait until the guardian has prepared its stop and watches; False if it
    exited or took longer than ``timeout_s`` (it is then killed: a run never starts unguarded)."""
    t_end = time.monotonic() + timeout_s
    while not ring.header[H_GUARDIAN_READY]:
        try:
            done, _ = os.waitpid(guardian_pid, os.WNOHANG)
        except ChildProcessError:
            done = guardian_pid
        if done or time.monotonic() > t_end:
            try:
                os.kill(guardian_pid, 9)
                os.waitpid(guardian_pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
            return False
        time.sleep(0.002)
    return True


def prepare_stop(prep: Prepared) -> EmergencyStop:
    """Setup, in the guardian: the backend's prepared emergency stop; if preparing fails, a warning and
    the unprepared :meth:`~ieap_rt.rt.backend.Backend.emergency_stop` (slower, but a stop)."""
    cls, setup, options = prep.backend_cls, prep.backend_setup, prep.backend_options
    try:
        return cls.prepare_emergency_stop(setup, options)
    except Exception as exc:
        print(f"ieap-rt: warning: guardian: preparing the emergency stop of backend {cls.name!r} failed ({exc}); "
              "it will call emergency_stop unprepared", file=sys.stderr)
        return unprepared_emergency_stop(cls, setup, options)


def _guardian_process(prep: Prepared, ring: Ring, run_path: Path | None, writer_pid: int | None,
                      supervisor_pid: int) -> int:
    os.setsid()  # own session and process group: a kill of the run's group does not reach us
    try:  # nothing to say on a terminal that may be gone; the run file is where the record goes
        null = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1):
            os.dup2(null, fd)
        os.close(null)
    except OSError:
        pass
    stop_on_signals(ring)
    stop = prepare_stop(prep)
    apply_priority(guardian_priority(prep.cfg.realtime.priority, paced=prep.plan.pacing != "free"))
    ring.header[H_GUARDIAN_READY] = 1
    return guardian_main(prep, ring, run_path, writer_pid, supervisor_pid, stop=stop)


def guardian_main(prep: Prepared, ring: Ring, run_path: Path | None, writer_pid: int | None,
                  supervisor_pid: int, *, timeout_s: float | None = None, stop: EmergencyStop | None = None) -> int:
    """The guardian's watch; returns 0 after a clean end, 1 after it acted. ``stop``: the prepared
    emergency stop (default: prepared here)."""
    if stop is None:
        stop = prepare_stop(prep)
    h = ring.header
    timeout_ns = int((prep.cfg.watchdog.guardian_timeout_s if timeout_s is None else timeout_s) * 1e9)
    watch = Watch(timeout_ns, 1e9 / os.sysconf("SC_CLK_TCK"), patient=prep.backend_cls.simulated)
    while True:
        time.sleep(POLL_S)
        if h[H_SAFE]:
            _wait_writer(ring, writer_pid)
            return 0
        pid = int(h[H_LOOP_PID])
        if pid == 0:  # the loop has not started: nothing is armed; if the supervisor is gone, it never will
            if _gone(supervisor_pid):
                return 0
            continue
        # the beat first: the CPU counted from a look is then the CPU the loop had after that beat
        # (read the other way, a guardian preempted between the reads counts the loop's CPU before it)
        beat = int(h[H_BEAT])
        state, cpu, exiting = proc_state(pid)
        if h[H_SAFE]:  # the loop ended cleanly between the two reads (it says so before it exits)
            continue
        what = watch.look(state, cpu, exiting, beat, time.perf_counter_ns())
        if what is None:
            continue
        _act(prep, ring, pid, beat, what, run_path, writer_pid, stop)
        return 1


class Watch:
    """The guardian's verdict on the loop, one look at a time (the times are passed in: tests give their own).

    A look gives the loop process's /proc state, CPU ticks and exiting flag (:func:`proc_state`), the
    heartbeat and the time now (CLOCK_MONOTONIC ns). The CPU of a runnable loop is counted from the
    first look that saw its last heartbeat: a loop that has used ``timeout/2`` of CPU since then
    without beating (a sample takes ~50 us) is hung in a busy loop; one that got less is starved of CPU
    and waited for up to ``starved_ns``. /proc counts whole ticks, truncated, so d ticks read are more
    than d - 1 spent: that is what is compared. ``patient`` (a simulated plant): a runnable loop is
    waited for up to ``starved_ns``, busy or not. (Counting from the first stale look instead took the busy case
    to 95-119 ms after the last heartbeat on the rig stub.)
    """

    def __init__(self, timeout_ns: float, tick_ns: float, starved_ns: float = STARVED_S * 1e9, *,
                 patient: bool = False) -> None:
        self.timeout_ns = timeout_ns
        self.tick_ns = tick_ns
        self.starved_ns = starved_ns
        self.patient = patient
        self.seen: tuple[int, int] | None = None  # (beat, CPU ticks) at the first look that saw that beat

    def look(self, state: str, cpu: int, exiting: bool, beat: int, now_ns: int) -> str | None:
        """What is wrong with the loop, or None: nothing (yet)."""
        if exiting:
            return "loop process died"
        if beat <= 0:  # 0: configuring/arming (the output is at 0 V); -1: done sampling, at 0 V
            return None
        if self.seen is None or self.seen[0] != beat:
            self.seen = (beat, cpu)
        age = now_ns - beat
        if age <= self.timeout_ns:
            return None
        if state in ("T", "t"):
            return "loop stopped (SIGSTOP or a debugger)"
        if state in ("S", "D"):
            return "loop hung (blocked in a call)"
        # runnable: hung in a busy loop if it burns CPU without beating, else starved of CPU
        busy = (cpu - self.seen[1] - 1) * self.tick_ns >= self.timeout_ns / 2
        if busy and (not self.patient or age >= self.starved_ns):
            return "loop hung (running without beating)"
        if age >= self.starved_ns:
            return f"loop starved of CPU for {age / 1e9:.1f} s"
        return None


def report_text(what: str, backend: str, beat: int, t0: int, t1: int, events: Any, err: str = "") -> str:
    """The guardian's record (at most 250 characters): what it saw and did, and when (CLOCK_MONOTONIC ns:
    ``beat`` the last heartbeat, <= 0 if the loop had stopped sampling; ``t0``/``t1`` the stop's start
    and end; ``events`` the stop's own (event, ns) pairs, timed from the last heartbeat if there was
    one, else from ``t0``)."""
    origin = beat if beat > 0 else t0
    since = f"{(t1 - beat) / 1e6:.1f} ms after the last heartbeat" if beat > 0 else "after the loop's end"
    try:
        steps = ", ".join(f"{name} at {(t - origin) / 1e6:.1f} ms" for name, t in events)
    except (TypeError, ValueError):  # a stop that returned something else: its times are not known
        steps = ""
    if steps and beat <= 0:
        steps += " into the stop"
    return (f"{what}: killed the loop and called emergency_stop of backend {backend!r} {since} "
            f"({(t1 - t0) / 1e6:.1f} ms for the stop{'; ' + steps if steps else ''}){err}")[:250]


def _act(prep: Prepared, ring: Ring, pid: int, beat: int, what: str, run_path: Path | None,
         writer_pid: int | None, stop: EmergencyStop) -> None:
    h = ring.header
    t0 = time.perf_counter_ns()
    try:
        os.kill(pid, 9)  # a stopped or hung loop must never write again
    except (ProcessLookupError, PermissionError):
        pass
    err = ""
    events: Any = []
    try:
        events = stop()
    except BaseException as exc:  # the contract says never raises; say so if it did
        err = f"; emergency_stop raised {type(exc).__name__}: {exc}"
    t1 = time.perf_counter_ns()
    report = report_text(what, prep.backend_cls.name, beat, t0, t1, events, err)
    ring.set_guardian_report(report)
    if h[H_LOOP_STATE] != STATE_DONE:
        ring.set_reason(f"error:guardian: {what}")
        h[H_LOOP_STATE] = STATE_DONE
    h[H_SAFE] = 1
    if run_path is None:
        return
    writer_ok = _wait_writer(ring, writer_pid)
    try:  # the writer records the report when it finishes; if it is gone (killed), record it here
        amend_run_file(run_path, {"guardian": report, "end_reason": ring.reason() or f"error:guardian: {what}"},
                       only_missing=True)
    except Exception as exc:  # nothing more can be done; say it where someone may look
        print(f"ieap-rt: guardian: {exc} (writer finished: {writer_ok})", file=sys.stderr)


def _wait_writer(ring: Ring, writer_pid: int | None) -> bool:
    """Wait (boundedly) until the writer is done or gone; True if it finished the file."""
    if writer_pid is None:
        return False
    t_end = time.monotonic() + WRITER_WAIT_S
    while time.monotonic() < t_end:
        if ring.header[H_WRITER_STATE] == STATE_DONE:
            return True
        if _gone(writer_pid):
            return False
        time.sleep(POLL_S)
    return False
