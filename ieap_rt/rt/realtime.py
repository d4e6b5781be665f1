"""OS real-time options for the loop process: GC off, timer slack, SCHED_FIFO, affinity, mlockall.

Each option warns (one line on stderr) and goes on where the OS does not permit it. Note that a
spinning SCHED_FIFO task is stalled ~50 ms every second by RT throttling (docs/domain.md §6): the
loop therefore sleeps to shortly before each deadline and spins only the last ``spin_us``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys

__all__ = ["apply_priority", "enter_realtime", "guardian_priority", "leave_realtime", "keep_off_cpu", "loop_cpu"]

_PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: the CPUs this process could use before :func:`enter_realtime` pinned it (restored by :func:`leave_realtime`)
_before: set[int] | None = None


def _libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None


def _warn(msg: str) -> None:
    print(f"ieap-rt: warning: {msg}", file=sys.stderr)


def enter_realtime(priority: int | None, cpu: int | None, mlockall: bool, paced: bool) -> None:
    """Setup, in the loop process just before the loop: freeze and disable the GC, and apply options."""
    gc.collect()
    gc.freeze()
    gc.disable()
    libc = _libc()
    if paced and libc is not None:
        libc.prctl(_PR_SET_TIMERSLACK, 1000, 0, 0, 0)  # 1 us: time.sleep then wakes within a few us
    global _before
    if cpu is not None:
        try:
            _before = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as exc:
            _warn(f"cannot pin the loop to CPU {cpu}: {exc}; going on unpinned")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, PermissionError) as exc:
            _warn(f"cannot set SCHED_FIFO priority {priority}: {exc}; going on with normal scheduling")
    if mlockall:
        if libc is None or libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            err = ctypes.get_errno() if libc is not None else 0
            _warn(f"mlockall failed: {os.strerror(err) if err else 'no libc'}; going on unlocked")


def guardian_priority(loop_priority: int | None, paced: bool) -> int | None:
    """The guardian's SCHED_FIFO priority: one above a paced loop's (capped at 99), so that a loop that
    hangs busy at its own priority, or a loaded CPU, cannot delay the watch that brings the actuator to
    0 V; None (normal scheduling) where the loop has none. The guardian sleeps between looks, so it
    takes the CPU only for a look. Applied with :func:`apply_priority`."""
    if not paced or loop_priority is None:
        return None
    return min(loop_priority + 1, 99)


def apply_priority(priority: int | None) -> bool:
    """SCHED_FIFO ``priority`` for this process; False where not permitted or None (said once by the
    loop, which asks for the same right)."""
    if priority is None:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, PermissionError):
        return False
    return True


def leave_realtime() -> None:
    """Teardown: normal scheduling, the CPUs of before and GC again."""
    global _before
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
    if _before is not None:
        try:
            os.sched_setaffinity(0, _before)
        except OSError:
            pass
        _before = None
    gc.enable()
    gc.unfreeze()


def loop_cpu(cpu: int | str | None, paced: bool, allowed: set[int] | None = None) -> int | None:
    """Setup: the CPU the loop is pinned to. An integer is that CPU; ``"auto"``: in a paced run, the
    last of the CPUs this process may use (``allowed``, default: its affinity) when there are 2 or more
    (the kernel's housekeeping and interrupts favour CPU 0), else None: no pinning.
    """
    if cpu is None or isinstance(cpu, int):
        return cpu
    if not paced:
        return None
    if allowed is None:
        try:
            allowed = os.sched_getaffinity(0)
        except OSError:
            return None
    return max(allowed) if len(allowed) >= 2 else None


def keep_off_cpu(cpu: int | None) -> set[int] | None:
    """Setup, in the supervisor before it forks the run's processes: with the loop to be pinned to ``cpu``,
    move this process (and so the writer, the live page's server and the guardian it forks) to the other CPUs
    it may use, so that none of them takes the loop's CPU (the loop pins itself in :func:`enter_realtime`).
    Returns the CPUs to restore afterwards (None: nothing was changed: no ``cpu``, a single CPU, or
    ``cpu`` not among the ones allowed, which :func:`enter_realtime` warns about).
    """
    if cpu is None:
        return None
    try:
        allowed = os.sched_getaffinity(0)
    except OSError:
        return None
    others = allowed - {cpu}
    if cpu not in allowed or not others:
        return None
    try:
        os.sched_setaffinity(0, others)
    except OSError:
        return None
    return allowed
