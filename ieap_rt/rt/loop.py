"""The sample-by-sample loop, generated at setup as one straight-line Python function.

Per sample, in this order (STYLE.md's one-way data flow)::

    [pace] -> backend.read -> scale to SI -> estimator output -> reference -> error -> controller
    -> limit to +-u_max -> watchdogs -> backend.write -> state updates (anti-windup) -> ring record

The controller, the estimator and the reference are compiled into the function as literal
constants and local variables (:mod:`ieap_rt.rt.kernel`): the loop allocates nothing, does no I/O,
no logging and no formatting. It returns a status; exceptions escape only for bugs, and the caller
(:mod:`ieap_rt.rt.process`) then forces the output to 0 V.

Watchdogs (a trip ramps the command linearly to 0 V over ``ramp_s``, then the loop ends):

==================  =====================================================================
saturation          |u| at the limit for more than ``saturation_window`` samples in a row
late                ``late_max`` late samples in a row (paced runs)
range               the laser reads at or beyond its range
nonfinite           NaN or inf in an input, the estimate or the command
stop request        the supervisor's stop word in the ring header (SIGINT/SIGTERM, writer error)
recorder overrun    the writer fell a whole ring behind: stop rather than lose samples
supervisor died     the parent process is gone (checked every 1024 samples)
==================  =====================================================================

Anti-windup, the same as the design's limited simulation: x <- A x + B e + L (u_sat - u).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..shm import ring as R
from .kernel import compile_source, sparse_realization, ss_fragments

if TYPE_CHECKING:
    from .backend import Backend

__all__ = [
    "LoopPlan",
    "build_loop",
    "END_COMPLETED",
    "END_SATURATION",
    "END_LATE",
    "END_RANGE",
    "END_NONFINITE",
    "END_STOPPED",
    "END_OVERRUN",
    "END_PARENT",
    "END_REASONS",
    "STOP_INTERRUPT",
    "STOP_WRITER",
    "STOP_TERMINATE",
    "run_plan",
]

END_COMPLETED = 0
END_SATURATION = 1
END_LATE = 2
END_RANGE = 3
END_NONFINITE = 4
END_STOPPED = 5  # the stop word's value is returned as well
END_OVERRUN = 6
END_PARENT = 7
END_REASONS = {
    END_COMPLETED: "completed",
    END_SATURATION: "watchdog:saturation",
    END_LATE: "watchdog:late",
    END_RANGE: "watchdog:range",
    END_NONFINITE: "watchdog:nan",
    END_STOPPED: "interrupted",
    END_OVERRUN: "error:recorder-overrun",
    END_PARENT: "error:supervisor-died",
}

from ..shm.ring import STOP_INTERRUPT, STOP_TERMINATE, STOP_WRITER  # noqa: E402 - re-exported for the loop's users

#: What the generated loop returns: (end code, samples, trip sample or -1, late samples, stop word).
LoopEnd = tuple[int, int, int, int, int]


@dataclass(frozen=True)
class LoopPlan:
    """Everything the generated loop needs, built at setup.

    Matrices are discrete-time at ``dt_s``. The controller's input is the tracking error [m] and its
    output the actuator voltage [V]; the estimator's input is the sensor current [A] and its output
    the tip position [m].
    """

    dt_s: float
    n_samples: int
    feedback: str  # "laser" | "ieap"
    u_max_v: float
    ctrl: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    ctrl_L: np.ndarray
    est: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    ref_head: list[float]
    ref_cycle: list[float]
    # scaling (LabConfig)
    laser_offset_v: float
    laser_v_per_m: float
    sensor_v_per_a: float
    imon_v_per_a: float
    amp_v_per_v: float
    # watchdogs
    sat_window: int
    late_max: int
    ramp_n: int
    laser_range_m: float | None  # None: no range watchdog
    # pacing: "free" | "clock" | "hardware"
    pacing: str = "free"
    spin_ns: int = 60_000
    late_ns: int = 50_000


def _late_count(a: Callable[[str], None], condition: str) -> None:
    """Lines that flag a late sample, count it (also in the ring header, for the live view) and
    keep the run of late samples in a row."""
    a(f"        if {condition}:")
    a(f"            late = {R.FLAG_LATE}")
    a("            late_run += 1")
    a("            late_total += 1")
    a(f"            hv[{R.H_LATE}] = late_total")
    a("        else:")
    a("            late = 0")
    a("            late_run = 0")


def _generate(plan: LoopPlan) -> str:
    Ac, Bc, Cc, Dc, T = sparse_realization(*plan.ctrl)
    # the anti-windup gain in the new coordinates: x_old = T x_new, so L_new = T^-1 L_old
    Lc = np.linalg.solve(T, np.asarray(plan.ctrl_L, float).reshape(-1, 1)) if T.size else plan.ctrl_L
    Ae, Be, Ce, De, _ = sparse_realization(*plan.est)
    ctl = ss_fragments("xc", Ac, Bc, Cc, Dc, ["e"], ["u"])
    est = ss_fragments("xq", Ae, Be, Ce, De, ["sensor_a"], ["est"])
    nc = len(ctl.states)
    period_ns = int(round(plan.dt_s * 1e9))
    L: list[str] = []
    a = L.append
    a("def _loop(n, read, write, wait, pack, buf, hv, clock, sleep, head, cyc, getppid, ppid, off0, rowb, cap):")
    for line in ctl.init + est.init:
        a("    " + line)
    a("    k = 0")
    a("    mode = 0")
    a("    stopword = 0")
    a("    ramp_left = 0")
    a("    u_hold = 0.0")
    a("    u_prev = 0.0")
    a("    trip_k = -1")
    a("    satrun = 0")
    a("    late_run = 0")
    a("    late_total = 0")
    a("    lat = 0")
    a("    late = 0")
    a("    off = off0")
    a("    end = off0 + cap * rowb")
    a(f"    safe_until = cap - {max(plan.ramp_n, 1) + 1}")
    a("    nh = len(head)")
    a("    ncyc = len(cyc)")
    a("    jc = 0")
    a(f"    deadline = clock() + {period_ns}")
    a("    while True:")
    # ---- pacing
    if plan.pacing == "clock":
        a("        now = clock()")
        a("        rem = deadline - now")
        a(f"        if rem > {plan.spin_ns}:")
        a(f"            sleep((rem - {plan.spin_ns}) * 1e-9)")
        a("        while clock() < deadline:")
        a("            pass")
        a("        t_start = clock()")
        a("        lat = t_start - deadline")
        a(f"        deadline += {period_ns}")
        _late_count(a, f"lat > {plan.late_ns}")
    elif plan.pacing == "hardware":
        # DAQmx reports only whether the sample is late (isLate); lateness_ns stays 0 on hardware
        _late_count(a, "wait()")
        a("        t_start = clock()")
    else:
        a("        t_start = clock()")
    # ---- read and scale
    a("        raw = read()")
    a(f"        laser_m = (raw[0] - {plan.laser_offset_v!r}) * {1.0 / plan.laser_v_per_m!r}")
    a(f"        sensor_a = raw[1] * {1.0 / plan.sensor_v_per_a!r}")
    a(f"        i_act = raw[2] * {1.0 / plan.imon_v_per_a!r}")
    # ---- estimate, reference, error, controller
    for line in est.output:
        a("        " + line)
    a("        fb = laser_m" if plan.feedback == "laser" else "        fb = est")
    a("        if k < nh:")
    a("            r = head[k]")
    a("        else:")
    a("            r = cyc[jc]")
    a("            jc += 1")
    a("            if jc == ncyc:")
    a("                jc = 0")
    a("        e = r - fb")
    for line in ctl.output:
        a("        " + line)
    # ---- limit (never silently: flagged, counted, watched)
    umax = float(plan.u_max_v)
    a("        flags = late")
    a(f"        if u > {umax!r}:")
    a(f"            us = {umax!r}")
    a("            flags |= 1")
    a("            satrun += 1")
    a(f"        elif u < {-umax!r}:")
    a(f"            us = {-umax!r}")
    a("            flags |= 1")
    a("            satrun += 1")
    a("        else:")
    a("            us = u")
    a("            satrun = 0")
    # ---- watchdogs
    a("        if not mode:")
    a("            s = laser_m + sensor_a + est + u + i_act")
    a("            if s - s:")  # NaN or inf anywhere: s - s is NaN (truthy); finite: 0.0
    a(f"                mode = {END_NONFINITE}")
    a(f"            elif satrun > {plan.sat_window}:")
    a(f"                mode = {END_SATURATION}")
    if plan.laser_range_m is not None:
        rng = float(plan.laser_range_m)
        a(f"            elif laser_m >= {rng!r} or laser_m <= {-rng!r}:")
        a(f"                mode = {END_RANGE}")
    if plan.pacing != "free":
        a(f"            elif late_run >= {plan.late_max}:")
        a(f"                mode = {END_LATE}")
    a(f"            elif hv[{R.H_STOP}]:")
    a(f"                mode = {END_STOPPED}")
    a(f"                stopword = hv[{R.H_STOP}]")
    # recorder overrun: trip while the ring still has room for the whole ramp (reserve), so that no
    # record the writer has not consumed is ever overwritten, whatever ends the run
    a("            elif k >= safe_until:")
    a(f"                safe_until = hv[{R.H_READ}] + cap - {max(plan.ramp_n, 1) + 1}")
    a("                if k >= safe_until:")
    a(f"                    mode = {END_OVERRUN}")
    a("            elif not (k & 1023) and getppid() != ppid:")
    a(f"                mode = {END_PARENT}")
    a("            if mode:")
    a("                trip_k = k")
    a(f"                ramp_left = {max(plan.ramp_n, 1)}")
    a(f"                if mode == {END_NONFINITE}:")
    a("                    u_hold = u_prev")
    a("                else:")
    a("                    u_hold = us")
    a("        if mode:")
    a(f"            flags |= {R.FLAG_STOPPING} if mode == {END_STOPPED} else {R.FLAG_WATCHDOG}")
    a(f"            if mode == {END_NONFINITE}:")
    a(f"                flags |= {R.FLAG_NONFINITE}")
    a(f"            elif mode == {END_RANGE}:")
    a(f"                flags |= {R.FLAG_LASER_RANGE}")
    a("            ramp_left -= 1")
    a(f"            us = u_hold * ramp_left * {1.0 / max(plan.ramp_n, 1)!r}")
    # ---- write as early as possible
    a(f"        write(us * {1.0 / plan.amp_v_per_v!r})")
    # ---- state updates
    for line in est.update:
        a("        " + line)
    if nc:
        for line in ctl.update:
            a("        " + line)
        a("        if flags & 1:")
        a("            d = us - u")
        for i in range(nc):
            if float(Lc[i, 0]) != 0.0:
                a(f"            xc{i} += {float(Lc[i, 0])!r} * d")
    # ---- record
    a("        t_end = clock()")
    a(f"        pack(buf, off, k * {plan.dt_s!r}, r, laser_m, sensor_a, est, fb, us, i_act, flags, t_end - t_start, lat)")
    a("        k += 1")
    a(f"        hv[{R.H_WRITE}] = k")
    a("        off += rowb")
    a("        if off >= end:")
    a("            off = off0")
    a("        u_prev = us")
    a("        if mode:")
    a("            if ramp_left <= 0:")
    a("                break")
    a("        elif k >= n:")
    a("            break")
    a("    return mode, k, trip_k, late_total, stopword")
    return "\n".join(L) + "\n"


def build_loop(plan: LoopPlan) -> tuple[Callable[..., LoopEnd], str]:
    """Compile the loop of ``plan``; returns ``(function, source)`` (setup).

    The function's signature is ``_loop(n, read, write, wait, pack, buf, hv, clock, sleep, head, cyc,
    getppid, ppid, off0, rowb, cap) -> (end_code, samples, trip_sample, late_total, stop_word)``.
    """
    src = _generate(plan)
    fn = compile_source(src, "_loop", {}, "<ieap_rt loop>")
    return fn, src


def run_plan(
    fn: Callable[..., LoopEnd],
    plan: LoopPlan,
    backend: Backend,
    ring: R.Ring,
    *,
    clock: Callable[[], int] = time.perf_counter_ns,
    sleep: Callable[[float], None] = time.sleep,
    getppid: Callable[[], int] | None = None,
    ppid: int | None = None,
) -> LoopEnd:
    """Run a compiled loop against a backend and a ring (in the calling process).

    ``clock`` and ``sleep`` are injectable for tests of the pacing logic. Returns the loop's tuple.
    """
    import os

    getppid = getppid or os.getppid
    ppid = os.getppid() if ppid is None else ppid
    return fn(
        plan.n_samples,
        backend.read,
        backend.write,
        backend.wait,
        ring.row_struct.pack_into,
        ring.buf,
        ring.hdr_view,
        clock,
        sleep,
        list(plan.ref_head),
        list(plan.ref_cycle),
        getppid,
        ppid,
        ring.data_offset,
        ring.row_bytes,
        ring.capacity,
    )

