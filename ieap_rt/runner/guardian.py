"""The guardian: a process outside the run's process group that brings the output to 0 V when the
loop stops beating without a clean end.

The loop and the supervisor end every run they can at 0 V themselves (watchdogs, signals, a dead
peer). What they cannot handle is their own death or stall: ``kill -9`` of the whole process group,
the OOM killer, a loop hung in a driver call, a SIGSTOPped loop. The guardian covers those:

- it is forked by the supervisor before the loop is forked (so before the backend arms), and calls
  ``setsid()`` at once: its own session and process group, so a signal or a kill to the run's group
  does not reach it;
- it watches the loop's heartbeat in the ring's header (``H_BEAT``: CLOCK_MONOTONIC ns of the
  loop's last sample, one store per sample) and the loop process's state in ``/proc``;
- when the loop process is dead, stopped (``T``) or blocked (``S``/``D``) and has not beaten for
  ``watchdog.guardian_timeout_s``, or has burnt CPU without beating, before the loop reported a clean
  end (``H_SAFE``): it SIGKILLs the loop (so a stopped or hung loop can never write again), calls
  the backend's ``emergency_stop`` (the rig: 0 V on the AO, amplifier output off), and records what
  it did: the ``guardian`` attribute of the run file (through the writer if it is alive, else into
  the file itself, :func:`ieap_rt.datalog.amend.amend_run_file`) and the end reason if none was set;
- it exits when the loop ended cleanly (and the writer is done), or after it acted and recorded.

A loop that is runnable but gets no CPU (a loaded machine) is not hung: the guardian waits up to
:data:`STARVED_S` for it (a paced run's late watchdog covers that case from inside).
Every catchable signal to the guardian itself is a safe stop of the run, as for the others.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..datalog.amend import amend_run_file
from ..rt.process import fork_child
from ..rt.setup import Prepared
from ..shm import ring as R
from ..shm.signals import stop_on_signals

__all__ = ["start_guardian", "guardian_main", "POLL_S", "STARVED_S", "proc_state"]

POLL_S = 0.005  # how often the heartbeat is looked at
STARVED_S = 1.0  # a runnable loop that got no CPU for this long is treated as hung
WRITER_WAIT_S = 10.0  # how long to wait for a live writer to finish the file after acting


def proc_state(pid: int) -> tuple[str, int]:
    """(state letter, utime + stime in clock ticks) of a process; ('', 0) if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            rest = fh.read().rsplit(b")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return "", 0
    return rest[0].decode(), int(rest[11]) + int(rest[12])


def _gone(pid: int) -> bool:
    return proc_state(pid)[0] in ("", "Z", "X")


def start_guardian(prep: Prepared, ring: R.Ring, run_path: Path | None, writer_pid: int | None) -> int:
    """Fork the guardian (setup, before the loop is forked); returns its pid."""
    return fork_child(_guardian_process, prep, ring, run_path, writer_pid, os.getpid())


def _guardian_process(prep: Prepared, ring: R.Ring, run_path: Path | None, writer_pid: int | None,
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
    return guardian_main(prep, ring, run_path, writer_pid, supervisor_pid)


def guardian_main(prep: Prepared, ring: R.Ring, run_path: Path | None, writer_pid: int | None,
                  supervisor_pid: int, *, timeout_s: float | None = None) -> int:
    """The guardian's watch; returns 0 after a clean end, 1 after it acted."""
    h = ring.header
    timeout_ns = int((prep.cfg.watchdog.guardian_timeout_s if timeout_s is None else timeout_s) * 1e9)
    stale_cpu: tuple[int, int] | None = None  # (beat, CPU ticks) when the beat first went stale
    tick_ns = 1e9 / os.sysconf("SC_CLK_TCK")
    while True:
        time.sleep(POLL_S)
        if h[R.H_SAFE]:
            _wait_writer(ring, writer_pid)
            return 0
        pid = int(h[R.H_LOOP_PID])
        if pid == 0:  # the loop has not started: nothing is armed; if the supervisor is gone, it never will
            if _gone(supervisor_pid):
                return 0
            continue
        state, cpu = proc_state(pid)
        beat = int(h[R.H_BEAT])
        if h[R.H_SAFE]:  # the loop ended cleanly between the two reads
            continue
        if state in ("", "Z", "X"):
            what = "loop process died"
        elif beat <= 0:  # 0: configuring/arming (the output is at 0 V); -1: done sampling, at 0 V
            continue
        else:
            age = time.perf_counter_ns() - beat
            if age <= timeout_ns:
                stale_cpu = None
                continue
            if state in ("T", "t"):
                what = "loop stopped (SIGSTOP or a debugger)"
            elif state in ("S", "D"):
                what = "loop hung (blocked in a call)"
            else:  # runnable: hung in a busy loop if it burns CPU without beating, else starved of CPU
                if stale_cpu is None or stale_cpu[0] != beat:
                    stale_cpu = (beat, cpu)
                    continue
                if (cpu - stale_cpu[1]) * tick_ns >= timeout_ns:
                    what = "loop hung (running without beating)"
                elif age >= STARVED_S * 1e9:
                    what = f"loop starved of CPU for {age / 1e9:.1f} s"
                else:
                    continue
        _act(prep, ring, pid, beat, what, run_path, writer_pid)
        return 1


def _act(prep: Prepared, ring: R.Ring, pid: int, beat: int, what: str, run_path: Path | None,
         writer_pid: int | None) -> None:
    h = ring.header
    t0 = time.perf_counter_ns()
    try:
        os.kill(pid, 9)  # a stopped or hung loop must never write again
    except (ProcessLookupError, PermissionError):
        pass
    err = ""
    try:
        prep.backend_cls.emergency_stop(prep.backend_setup, prep.backend_options)
    except BaseException as exc:  # the contract says never raises; say so if it did
        err = f"; emergency_stop raised {type(exc).__name__}: {exc}"
    t1 = time.perf_counter_ns()
    since = f"{(t1 - beat) / 1e6:.1f} ms after the last heartbeat" if beat > 0 else "after the loop's end"
    report = (f"{what}: killed the loop and called emergency_stop of backend {prep.backend_cls.name!r} "
              f"{since} ({(t1 - t0) / 1e6:.1f} ms for the stop){err}")[:250]
    ring.set_guardian_report(report)
    if h[R.H_LOOP_STATE] != R.STATE_DONE:
        ring.set_reason(f"error:guardian: {what}")
        h[R.H_LOOP_STATE] = R.STATE_DONE
    h[R.H_SAFE] = 1
    if run_path is None:
        return
    writer_ok = _wait_writer(ring, writer_pid)
    try:  # the writer records the report when it finishes; if it is gone (killed), record it here
        amend_run_file(run_path, {"guardian": report, "end_reason": ring.reason() or f"error:guardian: {what}"},
                       only_missing=True)
    except Exception as exc:  # nothing more can be done; say it where someone may look
        print(f"ieap-rt: guardian: {exc} (writer finished: {writer_ok})", file=sys.stderr)


def _wait_writer(ring: R.Ring, writer_pid: int | None) -> bool:
    """Wait (boundedly) until the writer is done or gone; True if it finished the file."""
    if writer_pid is None:
        return False
    t_end = time.monotonic() + WRITER_WAIT_S
    while time.monotonic() < t_end:
        if ring.header[R.H_WRITER_STATE] == R.STATE_DONE:
            return True
        if _gone(writer_pid):
            return False
        time.sleep(POLL_S)
    return False
