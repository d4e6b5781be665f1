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

__all__ = ["enter_realtime", "leave_realtime"]

_PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2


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
    if cpu is not None:
        try:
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


def leave_realtime() -> None:
    """Teardown: normal scheduling and GC again."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
    gc.enable()
    gc.unfreeze()
