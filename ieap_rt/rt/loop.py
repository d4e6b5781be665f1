"""The sample-by-sample loop, generated at setup as one straight-line Python function.

Per sample, in this order (docs/style.md's one-way data flow), one generator stage each (:data:`STAGES`)::

    pacing -> read/scale to SI -> estimate -> reference -> control (+ feedforward) -> limit to +-u_max
    -> watchdogs -> write -> state updates (estimator, controller with anti-windup) -> ring record

With the actuator's input curve N (``plan.input_curve``, :mod:`ieap_rt.inputcurve`) the command
is in N's output domain (the linear model's input v): the limiter clips it to +-N(u_max), the
write stage writes N^-1(v), and the anti-windup and the estimator see v, so the loop is the linear
one wherever N is the plant's; ``u_v`` records the voltage.

With a feedforward table (``plan.ff``, :mod:`ieap_rt.shm.fftable`) the reference stage also picks
u_ff[k] (its head once, then the cycle of the bank in use, switched only where the cycle index
wraps) and the shaped reference r_s[k] the table was built for: the error is r_s - y, and u_ff is
added to the controller's output before the limiter (two degrees of freedom; ``ref_m`` records
r_s, ``ref_raw_m`` the reference as configured, ``u_ff_v`` the feedforward).

The estimator and the controller are compiled into the function by the emitter of their kind
(:data:`ESTIMATORS`, :data:`CONTROLLERS`) as literal constants and local variables
(:mod:`ieap_rt.rt.kernel`): the loop allocates nothing, does no I/O, no logging and no formatting.
A literal that is not finite is refused at generation (:class:`~ieap_rt.errors.DesignError`
naming it). The source is registered with :mod:`linecache`, so a traceback from the loop shows its
line. The loop returns a status; exceptions escape only for bugs, and the caller
(:mod:`ieap_rt.rt.process`) then forces the output to 0 V.

Watchdogs (a trip ramps the command linearly to 0 V over ``ramp_s``, then the loop ends):

==================  =====================================================================
saturation          |u| at the limit for more than ``saturation_window`` samples in a row
late                ``late_max`` late samples in a row (paced runs)
estimate error      |estimate - laser| beyond ``watchdog.estimate_error_mm`` (optional)
range               the laser reads at or beyond its range
nonfinite           NaN or inf in an input, the estimate or the command
stop request        the supervisor's stop word in the ring header (SIGINT/SIGTERM, writer error)
recorder overrun    the writer fell a whole ring behind: stop rather than lose samples
supervisor died     the parent process is gone (checked every 1024 samples)
learner stalled     free-running and held in step: no answer from the learner for ``hold_s``
==================  =====================================================================

Lockstep (free pacing with a feedforward table only): a learner that holds the table
(:meth:`~ieap_rt.shm.fftable.FFTable.hold`) is waited for where a period q >= 2 starts, until it has
answered period q - 2 (the one-period latency), so that a free-running run learns the same on any
machine. The wait beats the heartbeat (the guardian sees a live loop), ends on the stop word or a
dead supervisor, and after ``hold_s`` trips ``error:learner-stalled``. It is not in the sample's
compute time. A paced loop never waits: its code has no such stage.

Anti-windup, the same as the design's limited simulation: x <- A x + B e + L (u_sat - u).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DesignError
from ..inputcurve import InputCurve
from ..shm import fftable as FF
from ..shm.ring import (
    CHANNELS, FLAG_ENDING, FLAG_LASER_RANGE, FLAG_LATE, FLAG_NONFINITE, FLAG_STOPPING, FLAG_WATCHDOG,
    H_BEAT, H_LATE, H_READ, H_STOP, H_WRITE, Ring,
)
from .kernel import Fragments, check_finite, compile_source, sparse_realization, ss_fragments

if TYPE_CHECKING:
    from ..shm.fftable import FFTable
    from .backend import Backend

__all__ = [
    "LoopPlan",
    "LoopGen",
    "STAGES",
    "ESTIMATORS",
    "CONTROLLERS",
    "generate",
    "build_loop",
    "loop_tables",
    "END_COMPLETED",
    "END_SATURATION",
    "END_LATE",
    "END_RANGE",
    "END_NONFINITE",
    "END_STOPPED",
    "END_OVERRUN",
    "END_PARENT",
    "END_FINISH",
    "END_ESTIMATE",
    "END_LEARNER",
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
END_FINISH = 8  # completed: the last end_ramp_n samples ramped the command to 0 V
END_ESTIMATE = 9
END_LEARNER = 10  # free-running, held in step: the learner did not answer within hold_s
END_REASONS = {
    END_COMPLETED: "completed",
    END_SATURATION: "watchdog:saturation",
    END_LATE: "watchdog:late",
    END_RANGE: "watchdog:range",
    END_NONFINITE: "watchdog:nan",
    END_STOPPED: "interrupted",
    END_OVERRUN: "error:recorder-overrun",
    END_PARENT: "error:supervisor-died",
    END_FINISH: "completed",
    END_ESTIMATE: "watchdog:estimate-error",
    END_LEARNER: "error:learner-stalled",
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
    spin_ns: int = 20_000  # the config's realtime.spin_us default
    late_ns: int = 50_000
    # the stages' emitters (ESTIMATORS, CONTROLLERS) and the estimator's inputs, as roles of LoopGen.var
    estimator_stage: str = "linear"
    est_inputs: tuple[str, ...] = ("sensor",)
    controller_stage: str = "ss"
    #: (F_A, F_B, F_C, F_D): a discrete reference prefilter r -> r_f (two degrees of freedom), or None
    prefilter: tuple | None = None
    #: samples of the ramp to 0 V that ends a completed run (the last of the n samples is 0 V);
    #: None: ramp_n, as a trip
    end_ramp_n: int | None = None
    est_error_max_m: float | None = None  # |estimate - laser| beyond this trips; None: no such watchdog
    #: the feedforward table (u_ff head and the shared two-bank cycle), or None: no feedforward
    ff: FFTable | None = None
    #: with ``ff``: the shaped reference r_s the error uses, head and cycle aligned with ref_head/ref_cycle
    shaped_head: list[float] | None = None
    shaped_cycle: list[float] | None = None
    #: free pacing with ``ff``: how long the loop waits at a period boundary for a learner that holds it
    #: in step before it trips (``error:learner-stalled``); the learner answers within one poll (5 ms)
    hold_s: float = 10.0
    #: the actuator's static input curve N (knots, N there; :mod:`ieap_rt.inputcurve`), or None: linear.
    #: With it the command is in N's output domain v: limited to +-N(u_max), written as N^-1(v)
    input_curve: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        if self.input_curve is not None and self.controller_stage == "open_loop":
            raise DesignError("loop plan: an open-loop command is a voltage: it takes no input curve")
        if self.ff is None:
            return
        if self.shaped_head is None or self.shaped_cycle is None:
            raise DesignError("loop plan: a feedforward table needs its shaped reference (shaped_head, shaped_cycle)")
        sizes = {len(self.ref_head), len(self.ff.head), len(self.shaped_head)}
        cycles = {len(self.ref_cycle), self.ff.n, len(self.shaped_cycle)}
        if len(sizes) != 1 or len(cycles) != 1:
            raise DesignError(f"loop plan: the reference, shaped reference and feedforward tables are not aligned "
                              f"(heads {sorted(sizes)}, cycles {sorted(cycles)})")
        if self.prefilter is not None:
            raise DesignError("loop plan: a feedforward table and a reference prefilter both shape the reference")


# ---------------------------------------------------------------------------------------------------
# The generator, by stage.
#
# Each stage is a function ``stage(g)`` that appends source lines to the generator ``g``: to
# ``g.init`` (before the loop), ``g.body`` (per sample, in stage order) and ``g.post`` (per sample,
# after the write: the state updates, emitted by the "state updates" stage in the order the stages
# queued them). Stages talk to each other only through ``g.var`` (role -> variable name of the
# generated code), ``g.finite`` (values the non-finite watchdog checks), ``g.checks`` (extra
# watchdog conditions) and ``g.record`` (ring channel -> expression, for channels whose value is not
# the default). A new estimator or controller kind is one entry in ESTIMATORS or CONTROLLERS.
# ---------------------------------------------------------------------------------------------------


class LoopGen:
    """The generated loop function under construction (setup only)."""

    def __init__(self, plan: LoopPlan):
        self.plan = plan
        self.init: list[str] = []
        self.body: list[str] = []
        self.post: list[str] = []
        self.start: list[str] = []  # the last lines before the loop (the first deadline)
        #: role -> variable of the generated code. Roles: laser, sensor, i_act (read/scale), est,
        #: fb (estimate), ref (what the error uses and ``ref_m`` records), ref_raw (the reference as
        #: sampled), u (the controller's command), u_applied (after the limiter and the watchdogs:
        #: the voltage the actuator gets; known from the write on).
        self.var: dict[str, str] = {"u_applied": "us"}  # assigned by the limiter, known after the write
        self.finite: list[str] = []
        #: extra watchdogs: (condition, end code); checked after the plant's own, before the stop word
        self.checks: list[tuple[str, int]] = []
        #: ring channel -> expression, overriding the default of :func:`stage_record`
        self.record: dict[str, str] = {}

    def lit(self, value: float, what: str) -> str:
        """A float literal of the generated code; a non-finite value is refused here, by name."""
        v = float(value)
        if not math.isfinite(v):
            raise DesignError(f"loop generation: {what} is {v!r}, not a finite number")
        return repr(v)

    def int_lit(self, value: float, what: str) -> str:
        """An integer literal (rounded), refused like :meth:`lit` when not finite."""
        return str(int(round(float(self.lit(value, what)))))

    def add_line(self, line: str, indent: int = 2) -> None:
        """One per-sample line (``indent`` levels inside the function)."""
        self.body.append("    " * indent + line)

    def source(self) -> str:
        head = ("def _loop(n, read, write, wait, pack, buf, hv, clock, sleep, head, cyc, getppid, ppid, off0, rowb,"
                " cap, ffh, ffb, ffw, rsh, rsc):")
        return "\n".join([head, *("    " + s for s in self.init + self.start), "    while True:", *self.body,
                          "    return mode, k, trip_k, late_total, stopword"]) + "\n"


#: A stage (or an estimator/controller kind's emitter): appends its lines to the generator.
Stage = Callable[[LoopGen], None]


def _state(what: str, prefix: str, sys: tuple, inputs: list[str], outputs: list[str], known: set[str],
           *, prune: bool = False) -> tuple[Fragments, np.ndarray]:
    """State-space fragments of ``sys`` (modal realization; ``prune``: without the blocks whose part
    of the output is rounding residue), refusing an output that feeds through an input not yet
    ``known`` when the output is computed. Returns (fragments, T)."""
    check_finite(what, **dict(zip("ABCD", sys)))
    A, B, C, D, T = sparse_realization(*sys, prune=prune)
    n = np.atleast_2d(A).shape[0] if np.size(A) else 0
    if (n and np.size(B) != n * len(inputs)) or np.size(D) != len(outputs) * len(inputs):
        raise DesignError(f"loop generation: {what}: B {np.shape(B)} / D {np.shape(D)} do not fit the inputs {inputs}")
    D = np.asarray(D, float).reshape(len(outputs), len(inputs))
    for j, name in enumerate(inputs):
        if name not in known and np.any(D[:, j] != 0.0):
            raise DesignError(f"loop generation: {what}: its output feeds through {name}, which is not known yet")
    return ss_fragments(prefix, A, B, C, D, inputs, outputs, what=what), T


def _emit_stage(g: LoopGen, registry: dict, kind: str, what: str) -> None:
    if kind not in registry:
        raise DesignError(f"loop generation: no emitter for {what} stage {kind!r} (known: {', '.join(registry)})")
    registry[kind](g)


# ---- pacing ----------------------------------------------------------------------------------------

def _late_count(g: LoopGen, condition: str) -> None:
    """Flag a late sample, count it (also in the ring header, for the live view) and keep the run of
    late samples in a row."""
    g.add_line(f"if {condition}:")
    g.add_line(f"late = {FLAG_LATE}", 3)
    g.add_line("late_run += 1", 3)
    g.add_line("late_total += 1", 3)
    g.add_line(f"hv[{H_LATE}] = late_total", 3)
    g.add_line("else:")
    g.add_line("late = 0", 3)
    g.add_line("late_run = 0", 3)


def _hold(g: LoopGen) -> None:
    """Free pacing with a feedforward table: where period q >= 2 starts (``jc == 0``, ``periods == q``),
    wait until the table's publisher has answered period q - 2 (module doc), beating; not while ending."""
    hold_ns = g.int_lit(float(g.lit(g.plan.hold_s, "hold_s")) * 1e9, "hold_s")
    g.init.append("stalled = 0")
    g.add_line(f"if jc == 0 and ffw[{FF.W_ANSWERED}] < periods - 1 and not mode:")
    g.add_line(f"hold_end = clock() + {hold_ns}", 3)
    g.add_line(f"while ffw[{FF.W_ANSWERED}] < periods - 1:", 3)
    g.add_line("t_start = clock()", 4)
    g.add_line(f"hv[{H_BEAT}] = t_start", 4)
    g.add_line(f"if hv[{H_STOP}] or getppid() != ppid:", 4)
    g.add_line("break", 5)
    g.add_line("if t_start > hold_end:", 4)
    g.add_line("stalled = 1", 5)
    g.add_line("break", 5)
    g.add_line("sleep(0.0002)", 4)
    g.checks.append(("stalled", END_LEARNER))


def stage_pacing(g: LoopGen) -> None:
    p = g.plan
    period_ns = g.int_lit(float(g.lit(p.dt_s, "dt_s")) * 1e9, "dt_s")
    g.init += ["late_run = 0", "late_total = 0", "lat = 0", "late = 0"]
    g.start.append(f"deadline = clock() + {period_ns}")
    if p.pacing == "clock":
        g.add_line("now = clock()")
        g.add_line("rem = deadline - now")
        g.add_line(f"if rem > {g.int_lit(p.spin_ns, 'spin_ns')}:")
        g.add_line(f"sleep((rem - {g.int_lit(p.spin_ns, 'spin_ns')}) * 1e-9)", 3)
        g.add_line("while clock() < deadline:")
        g.add_line("pass", 3)
        g.add_line("t_start = clock()")
        g.add_line("lat = t_start - deadline")
        g.add_line(f"deadline += {period_ns}")
        _late_count(g, f"lat > {g.int_lit(p.late_ns, 'late_ns')}")
    elif p.pacing == "hardware":
        # DAQmx reports only whether the sample is late (isLate); lateness_ns stays 0 on hardware
        _late_count(g, "wait()")
        g.add_line("t_start = clock()")
    elif p.pacing == "free":
        if p.ff is not None:
            _hold(g)
        g.add_line("t_start = clock()")
    else:
        raise DesignError(f"loop generation: unknown pacing {p.pacing!r}")


# ---- read and scale to SI --------------------------------------------------------------------------

def stage_read(g: LoopGen) -> None:
    p = g.plan
    g.add_line("raw = read()")

    def scaled(raw: str, scale: float, what: str) -> str:
        return raw if scale == 1.0 else f"{raw} * {g.lit(scale, what)}"

    off = float(g.lit(p.laser_offset_v, "laser_offset_v"))
    g.add_line("laser_m = " + scaled("raw[0]" if off == 0.0 else f"(raw[0] - {off!r})", 1.0 / p.laser_v_per_m, "1/laser_v_per_m"))
    g.add_line("sensor_a = " + scaled("raw[1]", 1.0 / p.sensor_v_per_a, "1/sensor_v_per_a"))
    g.add_line("i_act = " + scaled("raw[2]", 1.0 / p.imon_v_per_a, "1/imon_v_per_a"))
    g.var.update(laser="laser_m", sensor="sensor_a", i_act="i_act")
    g.finite += ["laser_m", "sensor_a", "i_act"]


# ---- estimate (kinds) ------------------------------------------------------------------------------

MEASURED = ("laser", "sensor", "i_act")  # roles known when the estimate is computed


def estimator_linear(g: LoopGen) -> None:
    """A discrete linear estimator ``plan.est`` with inputs ``plan.est_inputs`` (roles): its output is
    computed from the measured inputs (a feedthrough of a later one, e.g. the applied voltage, is
    refused), its state updated after the write, when the applied voltage is known."""
    p = g.plan
    inputs = [g.var.get(role, role) for role in p.est_inputs]
    known = {g.var[r] for r in MEASURED if r in g.var}
    frags, _T = _state("estimator", "xq", p.est, inputs, ["est"], known, prune=True)
    g.init += frags.init
    for line in frags.output:
        g.add_line(line)
    g.post += frags.update


ESTIMATORS: dict[str, Stage] = {"linear": estimator_linear}


def stage_estimate(g: LoopGen) -> None:
    _emit_stage(g, ESTIMATORS, g.plan.estimator_stage, "estimator")
    g.var["est"] = "est"
    g.finite.append("est")
    if g.plan.est_error_max_m is not None:
        lim = float(g.plan.est_error_max_m)
        d = f"{g.var['est']} - {g.var['laser']}"
        g.checks.append((f"{d} > {g.lit(lim, 'est_error_max_m')} or {d} < {g.lit(-lim, 'est_error_max_m')}",
                         END_ESTIMATE))
    g.var["fb"] = "laser_m" if g.plan.feedback == "laser" else "est"
    g.add_line(f"fb = {g.var['fb']}")
    g.var["fb"] = "fb"


# ---- reference -------------------------------------------------------------------------------------

def stage_reference(g: LoopGen) -> None:
    """The sampled reference: the head once, then the cycle repeated (no allocation, no modulo).

    With feedforward, the same indices pick u_ff and the shaped reference r_s; where the cycle
    index wraps the loop takes a cycle published meanwhile (:mod:`ieap_rt.shm.fftable`) and counts
    the period."""
    ff = g.plan.ff is not None
    g.init += ["nh = len(head)", "ncyc = len(cyc)", "jc = 0"]
    if ff:
        g.init += [f"bank = ffw[{FF.W_ACTIVE}]", "boff = bank * ncyc", "periods = 0"]
    g.add_line("if k < nh:")
    g.add_line("r = head[k]", 3)
    if ff:
        g.add_line("rs = rsh[k]", 3)
        g.add_line("ff = ffh[k]", 3)
    g.add_line("else:")
    if ff:
        g.add_line("if jc == 0:", 3)  # a period boundary (and the cycle's first sample): a new cycle may start here
        g.add_line(f"if ffw[{FF.W_NEXT}] != bank:", 4)
        g.add_line(f"bank = ffw[{FF.W_NEXT}]", 5)
        g.add_line("boff = bank * ncyc", 5)
        g.add_line(f"ffw[{FF.W_ACTIVE}] = bank", 5)
        g.add_line("r = cyc[jc]", 3)
        g.add_line("rs = rsc[jc]", 3)
        g.add_line("ff = ffb[boff + jc]", 3)
    else:
        g.add_line("r = cyc[jc]", 3)
    g.add_line("jc += 1", 3)
    g.add_line("if jc == ncyc:", 3)
    g.add_line("jc = 0", 4)
    if ff:
        g.add_line("periods += 1", 4)
        g.add_line(f"ffw[{FF.W_PERIODS}] = periods", 4)
    g.var.update(ref="rs" if ff else "r", ref_raw="r")
    if ff:
        g.var["ff"] = "ff"
        g.finite.append("ff")
    if g.plan.prefilter is not None:
        # two degrees of freedom: the error uses r_f = F r (recorded as ref_m), r is ref_raw_m
        frags, _T = _state("prefilter", "xf", g.plan.prefilter, ["r"], ["rf"], {"r"})
        g.init += frags.init
        for line in frags.output:
            g.add_line(line)
        g.post += frags.update
        g.var["ref"] = "rf"


# ---- control (kinds) -------------------------------------------------------------------------------

def controller_ss(g: LoopGen) -> None:
    """A discrete state-space controller on the error ``ref - fb``, with back-calculation anti-windup
    x <- A x + B e + L (u_sat - u) when the command was limited."""
    p = g.plan
    check_finite("controller", L=p.ctrl_L)
    ctl, T = _state("controller", "xc", p.ctrl, ["e"], ["u"], {"e"})
    # the anti-windup gain in the new coordinates: x_old = T x_new, so L_new = T^-1 L_old
    Lc = np.linalg.solve(T, np.asarray(p.ctrl_L, float).reshape(-1, 1)) if T.size else p.ctrl_L
    g.add_line(f"e = {g.var['ref']} - {g.var['fb']}")
    g.init += ctl.init
    for line in ctl.output:
        g.add_line(line)
    nc = len(ctl.states)
    if nc:
        g.post += ctl.update
        terms = [(i, g.lit(Lc[i, 0], f"controller: anti-windup L[{i}]")) for i in range(nc) if float(Lc[i, 0]) != 0.0]
        if terms:
            g.post.append("if flags & 1:")
            g.post.append(f"    d = {g.var['u_applied']} - u")
            g.post += [f"    xc{i} += {c} * d" for i, c in terms]


def controller_open_loop(g: LoopGen) -> None:
    """Open loop (:mod:`ieap_rt.design.controllers.openloop`): the command is the sampled reference itself, a
    voltage; no feedback, no states. The limiter and every watchdog stay as in closed loop.
    ``ref_m`` (and ``ref_raw_m``) record NaN: there is no position reference, and the run's
    tracking statistics skip NaN."""
    g.add_line(f"u = {g.var['ref_raw']}")
    g.init.append("no_ref = float('nan')")
    g.record["ref_m"] = g.record["ref_raw_m"] = "no_ref"


CONTROLLERS: dict[str, Stage] = {"ss": controller_ss, "open_loop": controller_open_loop}


def stage_control(g: LoopGen) -> None:
    """The controller kind's command, plus u_ff before the limiter when there is a feedforward
    table (the anti-windup then acts on the excess of the sum: the same contract as without)."""
    _emit_stage(g, CONTROLLERS, g.plan.controller_stage, "controller")
    if "ff" in g.var:
        if g.plan.controller_stage == "open_loop":
            raise DesignError("loop generation: an open-loop command takes no feedforward")
        g.add_line(f"u = u + {g.var['ff']}")
    else:
        g.init.append("ff = 0.0")
        g.var["ff"] = "ff"
    g.var["u"] = "u"
    g.finite.append("u")


# ---- limit (never silently: flagged, counted, watched) ---------------------------------------------

def _curve(g: LoopGen) -> InputCurve | None:

    c = g.plan.input_curve
    return None if c is None else InputCurve(tuple(c[0]), tuple(c[1]))


def stage_limit(g: LoopGen) -> None:
    """|u| <= u_max; with an input curve the command is v (the linear model's input) and the limit
    N(u_max): the voltage N^-1(v) is then within u_max (the write stage)."""
    c = _curve(g)
    lim = float(g.plan.u_max_v) if c is None else c.linear_limit(g.plan.u_max_v)
    umax = g.lit(lim, "u_max_v")
    mumax = g.lit(-lim, "u_max_v")
    g.init.append("satrun = 0")
    g.add_line("flags = late")
    g.add_line(f"if u > {umax}:")
    g.add_line(f"us = {umax}", 3)
    g.add_line("flags |= 1", 3)
    g.add_line("satrun += 1", 3)
    g.add_line(f"elif u < {mumax}:")
    g.add_line(f"us = {mumax}", 3)
    g.add_line("flags |= 1", 3)
    g.add_line("satrun += 1", 3)
    g.add_line("else:")
    g.add_line("us = u", 3)
    g.add_line("satrun = 0", 3)


# ---- watchdogs -------------------------------------------------------------------------------------

def stage_watchdogs(g: LoopGen) -> None:
    """The first condition that holds trips: the plant's (non-finite, saturation, range, late, then
    the stages' own ``g.checks``), then the run's (stop word, recorder overrun, supervisor died)."""
    p = g.plan
    ramp = max(int(g.int_lit(p.ramp_n, "ramp_n")), 1)
    end_ramp = _end_ramp(g)
    g.init += ["k = 0", "mode = 0", "stopword = 0", "ramp_left = 0", "ramp_inv = 1.0", "u_hold = 0.0", "u_prev = 0.0",
               "trip_k = -1", f"safe_until = cap - {max(ramp, end_ramp) + 1}"]
    conds: list[tuple[str, int, list[str]]] = []  # after the non-finite check: (condition, end code, lines)
    conds.append((f"satrun > {g.int_lit(p.sat_window, 'sat_window')}", END_SATURATION, []))
    if p.laser_range_m is not None:
        rng = float(p.laser_range_m)
        conds.append((f"laser_m >= {g.lit(rng, 'laser_range_m')} or laser_m <= {g.lit(-rng, 'laser_range_m')}",
                      END_RANGE, []))
    if p.pacing != "free":
        conds.append((f"late_run >= {g.int_lit(p.late_max, 'late_max')}", END_LATE, []))
    conds += [(c, m, []) for c, m in g.checks]
    conds.append((f"hv[{H_STOP}]", END_STOPPED, [f"stopword = hv[{H_STOP}]"]))
    # recorder overrun: trip while the ring still has room for the whole ramp (reserve), so that no
    # record the writer has not consumed is ever overwritten, whatever ends the run
    conds.append(("k >= safe_until", 0, [f"safe_until = hv[{H_READ}] + cap - {max(ramp, end_ramp) + 1}",
                                          "if k >= safe_until:",
                                          f"    mode = {END_OVERRUN}"]))
    conds.append(("not (k & 1023) and getppid() != ppid", END_PARENT, []))
    g.add_line("if not mode:")
    g.add_line(f"s = {' + '.join(g.finite)}", 3)
    g.add_line("if s - s:", 3)  # NaN or inf anywhere: s - s is NaN (truthy); finite: 0.0
    g.add_line(f"mode = {END_NONFINITE}", 4)
    for cond, mode, extra in conds:
        g.add_line(f"elif {cond}:", 3)
        if mode:
            g.add_line(f"mode = {mode}", 4)
        for line in extra:
            g.add_line(line, 4)
    g.add_line("if mode:", 3)
    g.add_line("trip_k = k", 4)
    _start_ramp(g, ramp, "ramp", 4)
    g.add_line(f"if mode == {END_NONFINITE}:", 4)
    g.add_line("u_hold = u_prev", 5)
    g.add_line("else:", 4)
    g.add_line("u_hold = us", 5)
    g.add_line("if mode:")
    g.add_line(f"if mode == {END_FINISH}:", 3)
    g.add_line(f"flags |= {FLAG_ENDING}", 4)
    g.add_line(f"elif mode == {END_STOPPED}:", 3)
    g.add_line(f"flags |= {FLAG_STOPPING}", 4)
    g.add_line("else:", 3)
    g.add_line(f"flags |= {FLAG_WATCHDOG}", 4)
    g.add_line(f"if mode == {END_NONFINITE}:", 3)
    g.add_line(f"flags |= {FLAG_NONFINITE}", 4)
    g.add_line(f"elif mode == {END_RANGE}:", 3)
    g.add_line(f"flags |= {FLAG_LASER_RANGE}", 4)
    g.add_line("ramp_left -= 1", 3)
    g.add_line("us = u_hold * ramp_left * ramp_inv", 3)


def _start_ramp(g: LoopGen, n: int, name: str, indent: int) -> None:
    """The lines that start the ramp to 0 V over ``n`` samples (a trip's and a completed run's end
    alike; the command falls as ``u_hold * ramp_left / n``); ``name``: the literal's in the source."""
    g.add_line(f"ramp_left = {n}", indent)
    g.add_line(f"ramp_inv = {g.lit(1.0 / n, name)}", indent)


def _end_ramp(g: LoopGen) -> int:
    p = g.plan
    return max(int(g.int_lit(p.ramp_n if p.end_ramp_n is None else p.end_ramp_n, "end_ramp_n")), 1)


# ---- write, as early as possible -------------------------------------------------------------------

def stage_write(g: LoopGen) -> None:
    """The voltage out: ``us``, or with an input curve N^-1(us) (piecewise linear: one comparison
    per segment, no table look-up, nothing allocated; ``u_v`` records the voltage, the estimator and
    the anti-windup keep ``us``, the linear model's input)."""
    c = _curve(g)
    out = "us"
    if c is not None:
        v, n = c.points
        slope = c.slopes
        g.add_line("ua = us if us >= 0.0 else -us")
        for i in range(1, v.size):
            kw = "if" if i == 1 else "elif"
            g.add_line(f"{kw} ua < {g.lit(n[i], 'input curve')}:")
            g.add_line(f"uv = {g.lit(v[i - 1], 'input curve')} + (ua - {g.lit(n[i - 1], 'input curve')}) * "
                       f"{g.lit(1.0 / slope[i - 1], 'input curve')}", 3)
        g.add_line("else:")
        g.add_line(f"uv = {g.lit(v[-1], 'input curve')} + (ua - {g.lit(n[-1], 'input curve')}) * "
                   f"{g.lit(1.0 / slope[-1], 'input curve')}", 3)
        g.add_line("if us < 0.0:")
        g.add_line("uv = -uv", 3)
        out = "uv"
    g.var["u_volts"] = out
    g.add_line(f"write({out} * {g.lit(1.0 / g.plan.amp_v_per_v, '1/amp_v_per_v')})")


# ---- heartbeat, for the guardian ---------------------------------------------------------------------

def stage_heartbeat(g: LoopGen) -> None:
    """One store per sample: the sample's start time (CLOCK_MONOTONIC ns) into the ring header, which
    the guardian process (:mod:`ieap_rt.runner.guardian`) watches from outside the run's process group."""
    g.add_line(f"hv[{H_BEAT}] = t_start")


# ---- state updates (queued by the stages above, in their order) ------------------------------------

def stage_state_updates(g: LoopGen) -> None:
    for line in g.post:
        g.add_line(line)


# ---- record, and the loop's bookkeeping -------------------------------------------------------------

def stage_record(g: LoopGen) -> None:
    """One ring row per sample, every channel of :data:`ring.CHANNELS` in order."""
    v = g.var
    default = {
        "t_s": f"k * {g.lit(g.plan.dt_s, 'dt_s')}", "ref_m": v["ref"], "ref_raw_m": v["ref_raw"], "laser_m": v["laser"],
        "sensor_a": v["sensor"], "est_m": v["est"], "fb_m": v["fb"], "u_v": v.get("u_volts", v["u_applied"]), "u_ff_v": v["ff"],
        "i_act_a": v["i_act"],
        "flags": "flags", "compute_ns": "t_end - t_start", "lateness_ns": "lat",
    }
    values = []
    for ch in CHANNELS:
        expr = g.record.get(ch, default.get(ch))
        if expr is None:
            raise DesignError(f"loop generation: no stage gives the ring channel {ch!r} a value")
        values.append(expr)
    g.init += ["off = off0", "end = off0 + cap * rowb"]
    g.add_line("t_end = clock()")
    g.add_line(f"pack(buf, off, {', '.join(values)})")
    g.add_line("k += 1")
    g.add_line(f"hv[{H_WRITE}] = k")
    g.add_line("off += rowb")
    g.add_line("if off >= end:")
    g.add_line("off = off0", 3)
    g.add_line("u_prev = us")
    # a completed run ramps to 0 V like a trip, within its n samples: the last one recorded is 0 V
    end_ramp = _end_ramp(g)
    g.init.append(f"ramp_at = n - {end_ramp} if n > {end_ramp} else 1")
    g.add_line("if mode:")
    g.add_line("if ramp_left <= 0:", 3)
    g.add_line("break", 4)
    g.add_line("elif k >= ramp_at:")
    g.add_line(f"mode = {END_FINISH}", 3)
    _start_ramp(g, end_ramp, "end_ramp", 3)
    g.add_line("u_hold = us", 3)


#: The stages, in the order of a sample (docs/style.md's one-way data flow).
STAGES: tuple[Stage, ...] = (
    stage_pacing,
    stage_read,
    stage_estimate,
    stage_reference,
    stage_control,
    stage_limit,
    stage_watchdogs,
    stage_write,
    stage_heartbeat,
    stage_state_updates,
    stage_record,
)


def generate(plan: LoopPlan, stages: tuple[Stage, ...] = STAGES) -> str:
    """The loop's source (setup)."""
    g = LoopGen(plan)
    for stage in stages:
        stage(g)
    return g.source()


def build_loop(plan: LoopPlan) -> tuple[Callable[..., LoopEnd], str]:
    """Compile the loop of ``plan``; returns ``(function, source)`` (setup).

    The function's signature is ``_loop(n, read, write, wait, pack, buf, hv, clock, sleep, head, cyc,
    getppid, ppid, off0, rowb, cap, ffh, ffb, ffw, rsh, rsc) -> (end_code, samples, trip_sample, late_total,
    stop_word)`` (the last five: the feedforward table's head, banks and words, the shaped reference's
    head and cycle; unused without feedforward). Its
    source is registered with :mod:`linecache`, so a traceback from the loop shows the line.
    """
    src = generate(plan)
    fn = compile_source(src, "_loop", {}, "<ieap_rt loop>")
    return fn, src


Tables = tuple[list[float], list[float], list[float] | None, list[float] | None]


def loop_tables(plan: LoopPlan) -> Tables:
    """The reference tables (and the shaped reference's) as the loop's own lists (setup: before the
    heartbeat)."""
    return (list(plan.ref_head), list(plan.ref_cycle),
            None if plan.shaped_head is None else list(plan.shaped_head),
            None if plan.shaped_cycle is None else list(plan.shaped_cycle))


def run_plan(
    fn: Callable[..., LoopEnd],
    plan: LoopPlan,
    backend: Backend,
    ring: Ring,
    *,
    clock: Callable[[], int] = time.perf_counter_ns,
    sleep: Callable[[float], None] = time.sleep,
    getppid: Callable[[], int] | None = None,
    ppid: int | None = None,
    tables: Tables | None = None,
) -> LoopEnd:
    """Run a compiled loop against a backend and a ring (in the calling process).

    ``clock`` and ``sleep`` are injectable for tests of the pacing logic. ``tables``: the reference
    tables as the loop's own lists (:func:`loop_tables`), made before the heartbeat starts (a copy
    of millions of samples costs more CPU than the guardian gives a loop between two beats); None:
    copied here. Returns the loop's tuple.
    """
    import os

    getppid = getppid or os.getppid
    ppid = os.getppid() if ppid is None else ppid
    ff = plan.ff
    head, cycle, shaped_head, shaped_cycle = loop_tables(plan) if tables is None else tables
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
        head,
        cycle,
        getppid,
        ppid,
        ring.data_offset,
        ring.row_bytes,
        ring.capacity,
        None if ff is None else ff.head,
        None if ff is None else ff.banks,
        None if ff is None else ff.words,
        shaped_head,
        shaped_cycle,
    )

