"""The loop process: configure the backend, run the compiled loop, and always end at 0 V.

Forked by the supervisor (:mod:`ieap_rt.runner.run`) after setup, so it inherits the compiled loop,
the plan and the shared ring without pickling. SIGINT is ignored here (the supervisor turns a
Ctrl-C into the ring's stop word, so all processes stop in order); SIGTERM sets the stop word
directly. Every way out — completion, a watchdog, a stop, an exception — passes through
``backend.safe_stop()``.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ..errors import DriverError, IeapError
from ..shm.ring import (
    CH, H_BEAT, H_EXIT_CODE, H_LATE, H_LOOP_PID, H_LOOP_STATE, H_SAFE, H_TRIP_SAMPLE, H_WRITE, Ring,
    STATE_DONE, STATE_RUNNING, stop_reason,
)
from ..shm.signals import stop_on_signals
from .loop import END_REASONS, END_STOPPED, STOP_WRITER, build_loop, loop_tables, run_plan
from .realtime import enter_realtime, leave_realtime

if TYPE_CHECKING:
    from .setup import Prepared

__all__ = ["loop_main", "reason_for", "fork_child", "ramp_to_zero"]


def ramp_to_zero(backend: Any, ring: Ring, prep: Prepared) -> int:
    """After a fault of the backend's input (``DriverError.output_ok``): ramp the output from the
    last recorded command to 0 V over ``watchdog.ramp_s`` through ``write``, paced by ``wait`` while
    that works (else by the clock). Stops at the first failing write; returns the samples written.
    """
    k = int(ring.header[H_WRITE])
    if k <= 0:
        return 0
    u_last = float(ring.peek(k - 1, k)[0, CH["u_v"]])
    ao_last = u_last / prep.plan.amp_v_per_v
    n = max(1, prep.plan.ramp_n)
    paced_by_wait = bool(getattr(backend, "hardware_clock", False))
    dt = prep.plan.dt_s
    written = 0
    for j in range(1, n + 1):
        if paced_by_wait:
            try:
                backend.wait()
            except Exception:
                paced_by_wait = False
        if not paced_by_wait:
            time.sleep(dt)
        try:
            backend.write(ao_last * (n - j) / n)
        except Exception:
            break
        written += 1
    return written


def reason_for(end_code: int, stopword: int, ring: Ring) -> str:
    """The run file's end_reason for the loop's return values."""
    if end_code == END_STOPPED and stopword == STOP_WRITER:
        return ring.writer_end_reason()
    if end_code == END_STOPPED:
        return stop_reason(stopword)
    return END_REASONS.get(end_code, f"error:unknown-end-{end_code}")


def loop_main(prep: Prepared, ring: Ring, parent_pid: int, built: tuple[Callable[..., Any], str] | None = None) -> int:
    """Body of the loop process; returns its exit status (the reason is in the ring).

    ``built``: the loop's code as :func:`~ieap_rt.rt.loop.build_loop` returned it before the fork
    (the supervisor compiles it while the writer starts); None: built here."""
    ring.header[H_LOOP_PID] = os.getpid()
    stop_on_signals(ring)  # any signal: the stop word, seen by the loop within one sample
    backend = None
    status = 1
    try:
        fn, _src = built if built is not None else build_loop(prep.plan)
        backend = prep.backend_cls(prep.backend_setup, prep.backend_options)
        backend.configure()
        rt = prep.cfg.realtime
        paced = prep.plan.pacing != "free"
        # real-time mode before arm(): once arm() starts a hardware clock, every period counts
        enter_realtime(rt.priority if paced else None, prep.loop_cpu, rt.mlockall and paced, paced)
        tables = loop_tables(prep.plan)
        try:
            backend.arm()
            ring.header[H_BEAT] = time.perf_counter_ns()  # the guardian watches the heartbeat from now on
            ring.header[H_LOOP_STATE] = STATE_RUNNING
            try:
                end_code, samples, trip_k, late_total, stopword = run_plan(fn, prep.plan, backend, ring,
                                                                           ppid=parent_pid, tables=tables)
            except DriverError as exc:
                if exc.output_ok:  # the input failed, the output works: ramp to 0 V, then safe_stop
                    ramp_to_zero(backend, ring, prep)
                raise
            finally:
                ring.header[H_BEAT] = -1  # done sampling: the guardian now waits for the clean end
                backend.safe_stop()
        finally:
            leave_realtime()
        ring.header[H_LATE] = late_total
        ring.header[H_TRIP_SAMPLE] = trip_k
        ring.set_reason(reason_for(end_code, stopword, ring))
        status = 0
    except BaseException as exc:  # any exception: 0 V first, then say why in one line
        if backend is not None:
            backend.safe_stop()
        label = "driver" if isinstance(exc, DriverError) else type(exc).__name__
        if not isinstance(exc, IeapError) and os.environ.get("IEAP_RT_DEBUG"):
            traceback.print_exc(file=sys.stderr)  # the reason below is the one line users see
        ring.set_reason(f"error:{label}: {exc}".replace("\n", " ")[:250])
        status = 1
    finally:
        if backend is not None:
            try:
                backend.close()
            except Exception:
                pass
        ring.header[H_EXIT_CODE] = status
        ring.header[H_SAFE] = 1  # safe_stop is done (or the output was never armed): a clean end
        ring.header[H_LOOP_STATE] = STATE_DONE
    return status


def fork_child(target: Callable[..., int | None], *args: Any) -> int:
    """Fork a child that runs ``target(*args)`` and exits with its status (never returns in the child)."""
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # child
        code = 1
        try:
            code = int(target(*args) or 0)
        except BaseException:
            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    return pid

