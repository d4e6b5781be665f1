"""Every catchable signal to any process of a run is a safe stop: it sets the ring's stop word.

The loop (which sees the word within one sample, ramps to 0 V and ends), the writer, the
supervisor and the guardian all install the same handler, so a signal to any one of them or to the
whole process group gives the same ordered stop: loop ramps to 0 V and ends, the writer finishes the
file with ``end_reason`` ``interrupted`` (SIGINT) or ``interrupted:SIGNAME``, and ``ieap-rt run``
exits with 128 + the signal's number (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP, ...).

Covered: every signal whose default action would end or stop the process, except the synchronous
faults (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGTRAP, SIGSYS: a crash of that process, which
the supervisor and the guardian handle as a death) and the uncatchable SIGKILL and SIGSTOP (the
guardian's business). Signals whose default is to do nothing (SIGCHLD, SIGCONT, SIGURG, SIGWINCH)
are left alone.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

from .ring import H_STOP, STOP_SIGNAL, Ring

__all__ = ["SAFE_STOP_SIGNALS", "stop_on_signals", "restore"]

_FAULTS = {"SIGSEGV", "SIGBUS", "SIGFPE", "SIGILL", "SIGABRT", "SIGTRAP", "SIGSYS", "SIGKILL", "SIGSTOP"}
_HARMLESS = {"SIGCHLD", "SIGCONT", "SIGURG", "SIGWINCH"}


def _safe_stop_signals() -> tuple[int, ...]:
    out = []
    for sig in sorted(signal.valid_signals()):
        try:
            name = signal.Signals(sig).name
        except ValueError:  # a real-time signal without a name: default action terminates
            name = f"SIG{int(sig)}"
        if name not in _FAULTS and name not in _HARMLESS:
            out.append(int(sig))
    return tuple(out)


#: The signals that mean "stop the run safely" (SIGHUP, SIGINT, SIGQUIT, SIGTERM, SIGUSR1/2,
#: SIGPIPE, SIGALRM, SIGTSTP, SIGTTIN, SIGTTOU, SIGXCPU, SIGXFSZ, ..., the real-time signals).
SAFE_STOP_SIGNALS: tuple[int, ...] = _safe_stop_signals()


def stop_on_signals(ring: Ring, then: Callable[[int], None] | None = None) -> dict[int, Any]:
    """Install the safe-stop handler for every signal of :data:`SAFE_STOP_SIGNALS`.

    The handler only stores into shared memory (the stop word ``128 + signum``, unless a stop was
    already asked for: the first cause wins), then calls ``then(signum)`` if given. Returns the old
    handlers, for :func:`restore`.
    """
    header = ring.header

    def _handle(signum: int, frame: object) -> None:
        if not header[H_STOP]:
            header[H_STOP] = STOP_SIGNAL + signum
        if then is not None:
            then(signum)

    old = {}
    for sig in SAFE_STOP_SIGNALS:
        try:
            old[sig] = signal.signal(sig, _handle)
        except (OSError, ValueError):  # reserved by the C library on this system
            continue
    return old


def restore(old: dict[int, Any]) -> None:
    """Put back the handlers :func:`stop_on_signals` replaced."""
    for sig, handler in old.items():
        try:
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        except (OSError, ValueError, TypeError):
            continue
