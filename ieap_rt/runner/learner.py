"""The learner: a learning step after each period of a periodic reference, outside the loop's process.

The supervisor (:mod:`ieap_rt.runner.run`) calls :meth:`Learner.poll` from its poll loop (every
50 ms). The loop does not notice: it only reads the feedforward table's next-bank word where its
cycle wraps (:mod:`ieap_rt.shm.fftable`), and this process reads the ring's rows (never writes
them). Per completed period p (the samples [head + p n, head + (p + 1) n)):

1. copy the period's rows out of the ring, and check afterwards that the loop had not yet reused the
   first of them (``write_count - k0 < capacity``): a period overwritten meanwhile is ``lost``;
2. its error e = ``ref_raw_m - fb_m`` (the reference as configured minus what the loop fed back: the
   laser, or the estimate with IEAP feedback; ``ref_raw_m - laser_m`` with ``feedforward.learn_from:
   laser``), the feedforward played (``u_ff_v``), the flags. The
   reference, not the shaped one the feedback follows (``ref_m``): the shaping's own lag (a Bessel of up
   to tens of ms when a start needs it: 1.6 % of a 3 Hz sine at 30 ms) is an error learning removes;
   the learning dynamics are the same (e = e_0 - P d whichever reference e_0 holds);
3. decide (the verdict recorded per period, :data:`VERDICTS`):

   - a period with a stop, a watchdog or the run's end ramp in it teaches nothing (``not used``),
     and learning ends;
   - a period that reached the voltage limit (``FLAG_SATURATED``) does not teach; nor does a new
     table's first period whose RMS error grew: beyond :data:`GROWTH_TOLERANCE` x that of the period
     it was learned from (a step that made it worse), or beyond :data:`DRIFT_TOLERANCE` x the lowest
     of the last :data:`WINDOW` periods that taught (a slow divergence, each step within the first
     bar), each plus :data:`RMS_FLOOR_M`. The last good table is the one that gave that lowest RMS. If
     the period played a new table, the last good table is published again
     and the learning gain is cut by :data:`GAIN_CUT`; the table already queued behind the failed one
     (learned with the old gain) is ``superseded``: its period teaches nothing and judges nothing, so
     that both learning chains (below) start again from the last good table. Learning stops
     (``frozen``) once the gain is below :data:`GAIN_FLOOR` x its start;
   - otherwise a new table becomes the last good one, and the next correction
     d = Q (d_p + gamma L e_p) (:class:`~ieap_rt.design.learning.LearningFilter`) is published:
     the loop plays u0 + d from the next period boundary after the publication on.

With the one-period latency the even and the odd periods are two learning chains, a period apart
in their progress; a revert restarts both from the last good table.

The table a period played is identified by its samples (``u_ff_v`` holds them exactly), so a
learning step always builds on what was played, however late the learner was.

Lockstep (``lockstep=True``: a free-running loop, which runs as fast as the CPU allows). The learner
holds the loop (:meth:`~ieap_rt.shm.fftable.FFTable.hold`): the loop waits where period q starts
until period q - 2 is answered. The learner answers period p (``answered(p + 1)``, after its
publication) once the loop has recorded the first sample of period p + 1, so that the loop has
taken the publication answered before: a publication never finds the previous one waiting
(``late``), and every period is taught or judged exactly once. The verdicts and the tables then
depend on the samples only, not on when the supervisor polls: the same seed learns the same tables
on any machine. Once learning ends (``done``), or fails, the loop is released.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..design.learning import (
    CurveStep, LearningDesign, LearningFilter, design_curve, design_learning,
    process_sensitivities,
)
from ..errors import ConfigError, DesignError, RecorderError
from ..shm.ring import (
    CH, FLAG_ENDING, FLAG_NONFINITE, FLAG_SATURATED, FLAG_STOPPING, FLAG_WATCHDOG, H_WRITE, Ring,
)

if TYPE_CHECKING:
    from ..rt.setup import Prepared

__all__ = ["Learner", "LearningLog", "LearningSetup", "prepare_learning", "learning_key", "record_learning", "VERDICTS",
           "GROWTH_TOLERANCE", "DRIFT_TOLERANCE", "RMS_FLOOR_M", "GAIN_CUT", "GAIN_FLOOR", "WINDOW"]

#: A new table whose period's RMS error is more than this factor above that of the period it was learned
#: from does not teach. 1.2: the per-period RMS of a converged run moves by a few per cent with the
#: laser's noise and its 40 um steps; a table that made things worse by a fifth is a failed step.
GROWTH_TOLERANCE = 1.2
#: ... nor one more than this factor above the lowest RMS of the last :data:`WINDOW` periods that taught:
#: a slow divergence (a few per cent per step, each within GROWTH_TOLERANCE) is caught once it passes
#: this, while the two chains of the one-period latency (a step apart in their progress: ~1 - gamma)
#: and a plant that changes over minutes (the back-relaxation, drift) pass.
DRIFT_TOLERANCE = 1.5
WINDOW = 20
#: Growth below this is no growth (the RMS of a period is compared plus this): a micrometre is a fortieth
#: of the laser's step; without it a converged noise-free simulation, its error 1e-8 of the amplitude,
#: would read rounding as growth.
RMS_FLOOR_M = 1e-6
#: The learning gain's cut after a period that did not teach.
GAIN_CUT = 0.5
#: Learning stops (the last good table stays) below this fraction of the starting gain: four cuts.
GAIN_FLOOR = 0.07

LEARNED, GREW, SATURATED, NOT_USED, LATE, LOST, FROZEN, SUPERSEDED = range(8)
#: verdict code -> what became of the period (the run file's ``/learning/verdict``)
VERDICTS = {
    LEARNED: "learned",  # its table is the last good one; a correction from it was published
    GREW: "grew",  # its new table's error grew: back to the last good table, gain cut
    SATURATED: "saturated",  # the voltage limit was reached: back to the last good table, gain cut
    NOT_USED: "not used",  # a stop, a watchdog or the end ramp in it (learning ends), or an initial table's first
    #                        period (the jump from the model's head to the table: a transient, not a period)
    LATE: "late",  # the learner came too late to publish from it (the previous table not yet taken)
    LOST: "lost",  # its rows were overwritten in the ring before the learner read them
    FROZEN: "frozen",  # the gain is below the floor: learning has stopped
    SUPERSEDED: "superseded",  # its table was learned before a failed one, with the gain since cut: not used
}

#: published tables the learner keeps to recognize in the ring (the loop plays one of the last two)
KEEP = 4

_ENDS = FLAG_WATCHDOG | FLAG_STOPPING | FLAG_ENDING | FLAG_NONFINITE


class Table(Protocol):
    """What the learner needs of the feedforward table (:class:`~ieap_rt.shm.fftable.FFTable`)."""

    n: int

    def publish(self, cycle: np.ndarray, timeout_s: float | None = None) -> bool: ...

    def hold(self) -> None: ...

    def answered(self, periods: int) -> None: ...

    def release(self) -> None: ...


@dataclass
class LearningLog:
    """What the learner did, per period, and the last good table (what the run file records)."""

    start_sample: list[int] = field(default_factory=list)
    rms_m: list[float] = field(default_factory=list)  # RMS of the error learned from (ref_raw_m - fb_m or - laser_m)
    rms_laser_m: list[float] = field(default_factory=list)  # RMS of ref_raw_m - laser_m (what a report shows)
    verdict: list[int] = field(default_factory=list)
    gain: list[float] = field(default_factory=list)  # the gain after the period
    table_id: list[int] = field(default_factory=list)  # the table the period played (0: the run's first)
    curve_c: list[float] = field(default_factory=list)  # the curve's c of the table the period played (nan: not known)
    good_table_v: np.ndarray = field(default_factory=lambda: np.zeros(0))
    good_table_id: int = 0
    good_curve_c: float = 0.0
    good_linear_v: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the good table before the curve
    published: int = 0

    def counts(self) -> dict[str, int]:
        return {name: self.verdict.count(code) for code, name in VERDICTS.items() if code in self.verdict}


@dataclass
class _Candidate:
    """A table the learner published: on trial in the first period it plays (``judged`` False).

    ``cycle`` is what the loop plays: the table ``v`` in the linear model's input domain (the one the table
    learning works in), predistorted by the curve's ``c``, ``v + c (1 - Q)[v^3]``
    (:meth:`~ieap_rt.design.learning.CurveStep.apply`; ``cycle`` is ``v`` without curve learning, c 0)."""

    id: int
    cycle: np.ndarray
    generation: int  # the gain's generation it was computed with
    v: np.ndarray = field(default_factory=lambda: np.zeros(0))
    c: float = 0.0
    parent_rms: float = math.inf  # the RMS error of the period it was learned from
    judged: bool = False


class Learner:
    """One learning step per completed period (see the module doc); not realtime.

    Parameters
    ----------
    ring
        The run's ring (read only).
    table
        The loop's feedforward table; its cycle (as the run starts) is the first good table.
    first_cycle
        That cycle [V] (the model's feedforward, or a table a run learned before).
    model_cycle
        The model's feedforward cycle u0 [V]: the learned correction is the table minus this.
    filt
        The learning filter on one period (``filt.n == table.n``).
    head_n
        Samples played before the first cycle (the reference's head).
    gain
        The starting learning gain gamma.
    position
        The ring channel of the position the error is taken from: ``fb_m`` (what the loop feeds back) or
        ``laser_m``.
    curve
        The curve's learning step (:func:`~ieap_rt.design.learning.design_curve`), or None: the table only.
    first_c, first_v
        The curve's c of ``first_cycle``, and the table in the linear model's domain it was made of (an
        initial table learned with a curve; None: ``first_cycle`` itself, c 0).
    skip_first
        The first period teaches nothing (``not used``): the run starts from an initial table, and the
        loop jumps to it from the model's head at that period's start.
    lockstep
        Hold the loop in step (a free-running run; see the module doc): the table is held from here on.
    """

    def __init__(self, ring: Ring, table: Table, first_cycle: np.ndarray, model_cycle: np.ndarray,
                 filt: LearningFilter, head_n: int, gain: float, *, skip_first: bool = False,
                 position: str = "fb_m", lockstep: bool = False, curve: CurveStep | None = None,
                 first_c: float = 0.0, first_v: np.ndarray | None = None) -> None:
        n = int(table.n)
        if filt.n != n or np.shape(first_cycle) != (n,) or np.shape(model_cycle) != (n,):
            raise ValueError(f"learner: the table, its cycles and the filter do not have the same period ({n})")
        if n > ring.capacity // 2:
            raise ValueError(f"learner: a period of {n} samples does not fit twice in a ring of {ring.capacity}")
        self.ring = ring
        self.table = table
        self.filt = filt
        self.n = n
        self.head_n = int(head_n)
        self.u0 = np.asarray(model_cycle, float).copy()
        self.gain0 = self.gain = float(gain)
        self.generation = 0
        self._next_id = 1
        self.curve = curve
        cycle = np.asarray(first_cycle, float).copy()
        v0 = cycle.copy() if first_v is None else np.asarray(first_v, float).copy()
        first = _Candidate(0, cycle, 0, judged=True, v=v0, c=float(first_c) if first_v is not None else 0.0)
        self._good = first
        #: (RMS error, table) of the last WINDOW periods that taught: the bar a new table is held to
        self._recent: deque[tuple[float, _Candidate]] = deque(maxlen=WINDOW)
        #: the tables the loop may play next or is playing: the good one and the last few published
        self._known: list[_Candidate] = [first]
        self._next_period = 0
        self.done = False
        self._skip = 1 if skip_first else 0
        self.position = position
        self.log = LearningLog(good_table_v=first.cycle.copy(), good_curve_c=first.c, good_linear_v=first.v.copy())
        self._c_newest = first.c
        self._ch = CH
        self.lockstep = bool(lockstep)
        if self.lockstep:
            table.hold()

    # ---------------------------------------------------------------- the supervisor's call
    def poll(self, final: bool = False) -> None:
        """Handle every period completed since the last call (the newest one learns; older ones, if
        the supervisor fell behind, are recorded as ``late``). In lockstep each period is handled once
        the loop has started the next one, and every one may learn; ``final``: the loop has ended,
        every completed period is handled."""
        if self.done:
            return
        written = int(self.ring.header[H_WRITE])
        if self.lockstep and not final:  # the first sample of period p + 1 is recorded: its boundary is passed
            written -= 1
        complete = (written - self.head_n) // self.n if written >= self.head_n else 0
        while self._next_period < complete and not self.done:
            p = self._next_period
            self._next_period += 1
            self._period(p, newest=self.lockstep or p == complete - 1)
            if self.lockstep:
                self.table.answered(p + 1)
        if self.done:
            self.release()

    def release(self) -> None:
        """Let the loop run on without waiting for this learner (it ended, or failed)."""
        if self.lockstep:
            self.table.release()

    # ---------------------------------------------------------------- one period
    def _period(self, p: int, newest: bool) -> None:
        ch = self._ch
        k0 = self.head_n + p * self.n
        rows = self.ring.peek(k0, k0 + self.n)
        intact = int(self.ring.header[H_WRITE]) - k0 < self.ring.capacity  # read after the copy
        if not intact:
            self._record(k0, math.nan, math.nan, LOST, None)
            return
        e = rows[:, ch["ref_raw_m"]] - rows[:, ch[self.position]]
        el = rows[:, ch["ref_raw_m"]] - rows[:, ch["laser_m"]]
        flags = rows[:, ch["flags"]].astype(np.int64)
        u = rows[:, ch["u_ff_v"]]
        rms = float(np.sqrt(np.mean(e * e)))
        rms_l = float(np.sqrt(np.mean(el * el)))
        played = next((c for c in self._known if np.array_equal(c.cycle, u)), None)
        if np.any(flags & _ENDS) or not math.isfinite(rms):
            self.done = True
            self._record(k0, rms, rms_l, NOT_USED, played)
            return
        if played is None or p < self._skip:  # a table this learner does not know, or the jump to the initial one
            self._record(k0, rms, rms_l, NOT_USED, played)
            return
        if played.generation < self.generation:  # learned before a failed table: superseded by the revert
            self._record(k0, rms, rms_l, SUPERSEDED, played)
            return
        saturated = bool(np.any(flags & FLAG_SATURATED))
        fresh = not played.judged  # its first period: the table is on trial
        best = min((r for r, _ in self._recent), default=math.inf)
        grew = fresh and (rms > GROWTH_TOLERANCE * played.parent_rms + RMS_FLOOR_M
                          or rms > DRIFT_TOLERANCE * best + RMS_FLOOR_M)
        played.judged = True
        if saturated or grew:
            if fresh:
                self.gain *= GAIN_CUT
                self.generation += 1
                self._good.generation = self.generation  # the revert starts the new gain's tables
                self._publish(self._good)  # back to the last good table
            self._record(k0, rms, rms_l, SATURATED if saturated else GREW, played)
            return
        self._recent.append((rms, played))
        good = min(self._recent, key=lambda x: x[0])[1]
        if good is not self._good:
            self._good = good
            self.log.good_table_v = good.cycle.copy()
            self.log.good_table_id = good.id
            self.log.good_curve_c = good.c
            self.log.good_linear_v = good.v.copy()
        if self.gain < GAIN_FLOOR * self.gain0:
            self._record(k0, rms, rms_l, FROZEN, played)
            return
        if not newest:
            self._record(k0, rms, rms_l, LATE, played)
            return
        # from any table judged good (a republished one too): every step contracts towards the same table
        d = self.filt.update(played.v - self.u0, e, self.gain)
        v = self.u0 + d
        # the curve's c is one number for both learning chains: the step from this period's error goes on the
        # newest c published (not the played one, a period older: the two chains would otherwise settle on
        # two values of c, each the other's wrap transient's answer)
        c = played.c if self.curve is None else self.curve.update(self._c_newest, played.v, e, self.gain / self.gain0)
        cycle = v if self.curve is None else self.curve.apply(v, c)
        cand = _Candidate(self._next_id, cycle, self.generation, v=v, c=c, parent_rms=rms)
        if self._publish(cand):
            self._next_id += 1
            self._record(k0, rms, rms_l, LEARNED, played)
        else:
            self._record(k0, rms, rms_l, LATE, played)

    def _publish(self, table: _Candidate) -> bool:
        """Hand the loop ``table`` unless the previous one is still waiting for its period boundary."""
        if not self.table.publish(table.cycle, timeout_s=0.0):
            return False
        self.log.published += 1
        self._c_newest = table.c
        # the loop plays the one before it until the next boundary: keep the last KEEP published, and the good one
        recent = [c for c in self._known if c.id != table.id][-(KEEP - 1):] + [table]
        self._known = recent if any(c is self._good for c in recent) else [self._good] + recent
        return True

    def _record(self, k0: int, rms: float, rms_l: float, verdict: int, played: _Candidate | None) -> None:
        log = self.log
        log.start_sample.append(k0)
        log.rms_m.append(rms)
        log.rms_laser_m.append(rms_l)
        log.verdict.append(verdict)
        log.gain.append(self.gain)
        log.table_id.append(-1 if played is None else played.id)
        log.curve_c.append(math.nan if played is None else played.c)


# ---------------------------------------------------------------------------------------------------
# Setup (the supervisor's, before the fork): the filter, the first table, what the table is valid for
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LearningSetup:
    """What a run's learner starts from (``learn`` False: an initial table only, nothing learned)."""

    learn: bool
    design: LearningDesign | None
    filt: LearningFilter | None
    model_cycle: np.ndarray  # the model's feedforward cycle u0 [V]
    first_cycle: np.ndarray  # what the cycle starts with: u0, or the initial table
    head_n: int
    key: dict[str, Any]
    seeded_from: str | None  # the initial table's run file
    curve: CurveStep | None = None  # the curve's learning step (None: the table only)
    curve_note: str = ""  # why the curve is not learned, where it could be
    first_c: float = 0.0  # the curve's c of the first cycle (an initial table's)
    first_v: np.ndarray | None = None  # and the table in the linear model's domain it was made of


#: material fields that do not enter its model (a file's own words)
_MATERIAL_TEXT = ("name", "description", "source")


def learning_key(prep: Prepared) -> dict[str, Any]:
    """What a learned table is valid for: the material (its name and every value of its model, the input
    curve included), the feedback, the reference (without the run's length), the rate and the period;
    the controller and estimator are compared by their matrices."""
    ref = {k: v for k, v in prep.reference.definition.items() if k != "n_samples"}
    assert prep.plan.ff is not None
    m = prep.material
    values = {f.name: list(v) if isinstance(v, tuple) else v
              for f in fields(m) if f.name not in _MATERIAL_TEXT for v in [getattr(m, f.name)]}
    return {"material": m.name, "material_values": values, "feedback": prep.cfg.feedback,
            "controller": str(prep.controller.kind),
            "estimator": prep.cfg.estimator.kind if prep.cfg.feedback == "ieap" else None, "reference": ref,
            "rate_hz": float(prep.cfg.rate_hz), "period_samples": int(prep.plan.ff.n)}


#: keys a learned table's file may lack (written before they were recorded): compared where present
_LATER_KEYS = ("material_values",)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        try:
            return abs(float(a) - float(b)) <= 1e-9 * max(1.0, abs(float(a)), abs(float(b)))
        except (TypeError, ValueError):
            return False
    return bool(a == b)


def _key_difference(theirs: dict[str, Any], ours: dict[str, Any]) -> str:
    """'' when the keys agree, else the first difference as 'NAME X (this run: Y)'."""
    for name, mine in ours.items():
        if name in _LATER_KEYS and name not in theirs:
            continue
        other = theirs.get(name)
        if isinstance(mine, dict) and isinstance(other, dict):
            for k in sorted(set(mine) | set(other)):
                if not _same(other.get(k), mine.get(k)):
                    return f"{name}.{k} {other.get(k)!r} (this run: {mine.get(k)!r})"
        elif not _same(other, mine):
            return f"{name} {other!r} (this run: {mine!r})"
    return ""


def _matrices_differ(theirs: dict[str, np.ndarray], ours: tuple) -> bool:
    return any(k not in theirs or np.shape(theirs[k]) != np.shape(m) or not np.allclose(theirs[k], m, rtol=1e-9,
                                                                                         atol=0.0)
               for k, m in zip("ABCD", ours))


def _initial_table(prep: Prepared, key: dict[str, Any]) -> tuple[np.ndarray, float, np.ndarray | None]:
    """The initial table of ``feedforward.initial_table``, refused in one line when it was learned for
    something else."""
    from ..datalog.learned import read_learned_table

    cfg = prep.cfg
    where = f"{cfg.source or 'config'}: feedforward.initial_table"
    try:
        lt = read_learned_table(str(cfg.feedforward.initial_table))
    except RecorderError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    diff = _key_difference(lt.key, key)
    if not diff:
        art = prep.controller
        if _matrices_differ(lt.controller, (art.A, art.B, art.C, art.D)):
            diff = "a different controller (its matrices differ)"
        elif cfg.feedback == "ieap" and _matrices_differ(lt.estimator, prep.estimator.abcd):
            diff = "a different estimator (its matrices differ)"
    if diff:
        raise ConfigError(f"{where}: {lt.path} was learned with {diff}; a learned table seeds only a run of the same "
                          "config")
    if lt.linear_v is None:
        return lt.table_v, 0.0, None
    lo, hi = CurveStep.bounds(lt.linear_v)
    # table_v = v + c B[v^3] with |B| <= 1 per harmonic (whatever the corner it was learned with): by Parseval
    # the two tables differ by at most |c| ||v^3 - mean||
    cube = lt.linear_v ** 3
    apart = float(np.linalg.norm(lt.table_v - lt.linear_v)) if lt.linear_v.shape == lt.table_v.shape else math.inf
    reach = abs(lt.curve_c) * float(np.linalg.norm(cube - cube.mean())) if math.isfinite(lt.curve_c) else math.inf
    if (lt.linear_v.shape != lt.table_v.shape or not (math.isfinite(lt.curve_c) and lo <= lt.curve_c <= hi)
            or not apart <= reach * (1 + 1e-9) + 1e-12 * float(np.linalg.norm(lt.table_v))):
        raise ConfigError(f"{where}: {lt.path}: its curve (c {lt.curve_c:g} per V^2, table_linear_v) does not go with its "
                          "table: the file is damaged")
    return lt.table_v, float(lt.curve_c), lt.linear_v


def prepare_learning(prep: Prepared) -> LearningSetup | None:
    """The learner's setup for a run whose config asks for learning or an initial table (None otherwise).

    The config's checks (a periodic reference that fits the ring, :mod:`ieap_rt.experiment_config`)
    have passed. Raises a one-line :class:`~ieap_rt.errors.DesignError` when no learning filter
    converges over the set, a :class:`~ieap_rt.errors.ConfigError` for an unusable initial table.
    """
    cfg = prep.cfg
    ff = cfg.feedforward
    table = prep.plan.ff
    if table is None or not (ff.learning or ff.initial_table):
        return None
    head_n = len(prep.plan.ref_head)
    ramp_n = prep.plan.ramp_n if prep.plan.end_ramp_n is None else prep.plan.end_ramp_n
    need_n = head_n + 3 * table.n + ramp_n  # learned from, the latency, played; the end ramp
    if ff.learning and prep.plan.n_samples < need_n:
        rate = cfg.rate_hz
        raise ConfigError(
            f"{cfg.source or 'config'}: feedforward.learning: a run of {prep.plan.n_samples / rate:g} s ends before a "
            f"learned table plays a whole period (the feedforward's head of {head_n / rate:.4g} s, a period learned "
            f"from, one of the update's latency, one played, the end ramp: {math.ceil(need_n / rate * 1e3) / 1e3:g} s); "
            "lengthen duration_s to at least that, or leave learning out")
    model = table.active_cycle()
    key = learning_key(prep)
    first, first_c, first_v = (model, 0.0, None) if not ff.initial_table else _initial_table(prep, key)
    design = filt = None
    curve: CurveStep | None = None
    curve_note = ""
    if ff.learning:
        art = prep.controller
        est = cfg.estimator
        relaxation = ((est.back_relaxation_fraction, est.back_relaxation_tau_s)
                      if est.back_relaxation_fraction > 0 else None)  # the config allows it only where modelled
        uset = cfg.controller.uncertainty
        try:
            p_model, p_set = process_sensitivities(
                prep.material, (art.A, art.B, art.C, art.D), np.asarray(art.L, float).reshape(-1, 1), prep.estimator.abcd,
                prep.plan.est_inputs, cfg.feedback, uset, cfg.dt_s, relaxation,
                output="y" if ff.learn_from == "laser" else "fb")
            design = design_learning(p_model, p_set, nyquist_hz=cfg.rate_hz / 2,
                                     resonance_hz=uset.freq[0] * prep.material.natural_frequency_hz,
                                     gamma=ff.learning_gain, corner_hz=ff.learning_corner_hz)
            filt = design.filter(table.n, cfg.rate_hz)
            if ff.learning_curve:
                curve, curve_note = design_curve(design, p_set, filt, model)
        except DesignError as exc:
            raise DesignError(f"{cfg.source or 'config'}: feedforward.{exc}") from None
        if first_v is not None and first_c != 0.0 and curve is None:
            # the learner would build on the table before the curve and play it without the curve: the curve's
            # harmonics gone in the first step (ipmc3 3 Hz: 1.5 -> 6.5 %, four `grew`, learning frozen)
            if not ff.learning_curve:
                why = "learning_curve is false"
                advice = "set learning_curve: true, or start from a run learned with learning_curve: false"
            else:
                why = curve_note.removeprefix("curve: not learned: ")
                advice = "start from a run learned without it, or play the table as it is (learning: false)"
            raise ConfigError(
                f"{cfg.source or 'config'}: feedforward.initial_table: {ff.initial_table} was learned with the actuator's "
                f"curve (c {first_c:.4g} per V^2), which this run does not learn ({why}): its first learned table would "
                f"drop the curve; {advice}")
    return LearningSetup(bool(ff.learning), design, filt, model, np.asarray(first, float), head_n, key,
                         str(ff.initial_table) if ff.initial_table else None, curve, curve_note, first_c, first_v)


def record_learning(log: LearningLog, setup: LearningSetup) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``/learning`` group's datasets and attributes (:mod:`ieap_rt.datalog.learned`)."""
    datasets = {"table_v": log.good_table_v, "start_sample": log.start_sample, "rms_m": log.rms_m,
                "rms_laser_m": log.rms_laser_m, "verdict": log.verdict, "gain": log.gain, "table_id": log.table_id,
                "curve_c": log.curve_c, "table_linear_v": log.good_linear_v}
    d = setup.design
    attrs: dict[str, Any] = {
        "key": setup.key, "verdicts": ", ".join(f"{c}={name}" for c, name in VERDICTS.items()),
        "good_table_id": int(log.good_table_id), "published": int(log.published),
        "first_gain": float(d.gamma) if d else math.nan, "corner_hz": float(d.corner_hz) if d else math.nan,
        "worst_contraction": d.worst_rho if d else math.nan, "filter": d.describe() if d else "",
        "initial_table": setup.seeded_from or "",
        "good_curve_c": float(log.good_curve_c),
        "curve": setup.curve.describe() if setup.curve else setup.curve_note,
    }
    return datasets, attrs
