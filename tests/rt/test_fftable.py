"""The feedforward table's two banks: a publication is taken whole, at a period boundary only; a held
free-running loop waits there for the publisher's answer (lockstep), boundedly, and a paced one never.

The loop is the generated one (ideal plant); what it played is its ``u_ff_v`` channel, checked
sample for sample against the tables published, and the boundary against the cycle index.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from ieap_rt.references import ReferenceConfig
from ieap_rt.rt.loop import END_FINISH, END_LEARNER, END_STOPPED, STOP_INTERRUPT, build_loop, run_plan
from ieap_rt.rt.process import reason_for
from ieap_rt.shm.fftable import W_ACTIVE, W_ANSWERED, W_NEXT, FFTable
from ieap_rt.shm.ring import CH, FLAG_WATCHDOG, H_BEAT, H_STOP, H_WRITE, Ring

from ._plans import IDEAL, make_plan, make_sim


def _ff_plan(n, ff, ref):
    from ieap_rt.references import build_reference

    r = build_reference(ref, 1e4)
    return make_plan("ipmc2", n=n, ref=ref, laser_range_m=None, ff=ff, shaped_head=list(r.head),
                     shaped_cycle=list(r.cycle))


def test_publish_writes_the_other_bank_and_waits_for_the_loop_to_take_the_last():
    t = FFTable([0.5], np.zeros(4))
    assert t.publish(np.arange(4.0))
    assert t.words[W_NEXT] == 1 and t.words[W_ACTIVE] == 0 and t.pending()
    np.testing.assert_array_equal(t.active_cycle(), np.zeros(4))  # the loop still plays bank 0
    assert not t.publish(np.ones(4), timeout_s=0.01)  # bank 1 is promised to the loop: not rewritten
    t.words[W_ACTIVE] = 1  # the loop took it
    np.testing.assert_array_equal(t.active_cycle(), np.arange(4.0))
    assert t.publish(np.full(4, 2.0), timeout_s=0.01) and t.words[W_NEXT] == 0


@pytest.mark.parametrize("bad", [np.zeros(3), np.array([0.0, np.nan, 0.0, 0.0])])
def test_a_cycle_of_the_wrong_length_or_not_finite_is_refused(bad):
    t = FFTable([], np.zeros(4))
    with pytest.raises(ValueError):
        t.publish(bad)
    assert not t.pending()


class _PublishingSim:
    """The ideal sim, publishing a cycle from within its read() at sample ``at`` (mid-period)."""

    def __init__(self, be, table, at, cycle):
        self.be, self.table, self.at, self.cycle, self.k = be, table, at, cycle, 0

    def read(self):
        if self.k == self.at:
            assert self.table.publish(self.cycle, timeout_s=0.0)
        self.k += 1
        return self.be.read()

    def __getattr__(self, name):
        return getattr(self.be, name)


def test_the_loop_switches_banks_only_where_the_cycle_wraps():
    period, head_n, n = 1000, 300, 4000
    ref = ReferenceConfig(kind="sine", amplitude_mm=0.2, frequency_hz=10.0, start_s=0.03)
    c0 = 0.1 * np.sin(2 * np.pi * np.arange(period) / period)
    c1 = 0.05 * np.cos(2 * np.pi * np.arange(period) / period)
    head = list(np.linspace(0.0, 0.01, head_n))
    ff = FFTable(head, c0)
    m, lab, plan = _ff_plan(n, ff, ref)
    at = head_n + period + 417  # mid-way through the second period
    be = _PublishingSim(make_sim(m, lab, **IDEAL), ff, at, c1)
    ring = Ring(n + 256)
    fn, src = build_loop(plan)
    end, k, *_ = run_plan(fn, plan, be, ring)
    assert end == END_FINISH and k == n
    got = ring.data[:n, CH["u_ff_v"]]
    boundary = head_n + 2 * period  # the first wrap after the publication
    want = np.concatenate([head, c0, c0, c1, c1])[:n]
    np.testing.assert_array_equal(got[:boundary], want[:boundary])
    np.testing.assert_array_equal(got[boundary:], want[boundary:])
    assert ff.active_bank == 1 and ff.periods == (n - head_n) // period
    np.testing.assert_array_equal(ff.active_cycle(), c1)


def test_a_publication_from_another_process_reaches_the_loop():
    """publish() in a forked child; the parent (the loop's side) sees the new bank whole."""
    t = FFTable([], np.zeros(2000))
    new = np.random.default_rng(3).normal(size=2000)
    pid = os.fork()
    if pid == 0:  # child: the learning process
        code = 0 if t.publish(new, timeout_s=5.0) else 1
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.WEXITSTATUS(status) == 0
    assert t.pending() and t.words[W_NEXT] == 1
    t.words[W_ACTIVE] = 1
    np.testing.assert_array_equal(t.active_cycle(), new)


# ---------------------------------------------------------------------------------------------------
# Lockstep: a held free-running loop waits at a period boundary for the publisher's answer
# ---------------------------------------------------------------------------------------------------

PERIOD, HEAD_N = 500, 200


class _SlowPublisher:
    """A publisher that only ever runs while the loop waits for it (the loop's injected ``sleep``): the
    slowest machine there is. It follows the protocol by hand: it answers period p once the ring holds
    the first sample of period p + 1, publishing ``cycle(p)`` first. The injected clock moves 1 us a
    call and by what the loop sleeps."""

    def __init__(self, table, ring, cycle):
        self.table, self.ring, self.cycle = table, ring, cycle
        self.now = 0
        self.answered = 0
        self.waits = []  # (sample the loop waits at, clock - heartbeat) per sleep

    def clock(self):
        self.now += 1_000
        return self.now

    def sleep(self, s):
        written = int(self.ring.header[H_WRITE])
        self.waits.append((written, int(self.ring.header[H_BEAT]) - self.now))  # 0: it beat just before
        self.now += int(s * 1e9)
        while (written - 1 - HEAD_N) // PERIOD > self.answered:
            assert self.table.publish(self.cycle(self.answered), timeout_s=0.0)
            self.answered += 1
            self.table.answered(self.answered)


def _held_run(n, *, pacing="free", publisher=None, **plan_kw):
    ref = ReferenceConfig(kind="sine", amplitude_mm=0.2, frequency_hz=20.0, start_s=0.02)  # 500 samples a cycle
    c0 = 0.1 * np.sin(2 * np.pi * np.arange(PERIOD) / PERIOD)
    ff = FFTable(list(np.linspace(0.0, 0.01, HEAD_N)), c0)
    m, lab, plan = _ff_plan(n, ff, ref)
    import dataclasses

    plan = dataclasses.replace(plan, pacing=pacing, **plan_kw)
    ring = Ring(n + 256)
    pub = (publisher or _SlowPublisher)(ff, ring, lambda p: c0 + 0.001 * (p + 1))
    ff.hold()
    fn, src = build_loop(plan)
    out = run_plan(fn, plan, make_sim(m, lab, **IDEAL), ring, clock=pub.clock, sleep=pub.sleep)
    return out, ring, pub, c0, src


def plan_ramp(n):
    """Samples of the end ramp of the plans here (make_plan's default ramp)."""
    ref = ReferenceConfig(kind="sine", amplitude_mm=0.2, frequency_hz=20.0, start_s=0.02)
    plan = _ff_plan(n, FFTable([0.0] * HEAD_N, np.zeros(PERIOD)), ref)[2]
    return plan.ramp_n if plan.end_ramp_n is None else plan.end_ramp_n


def test_a_held_free_running_loop_plays_the_answer_to_period_q_minus_2_in_period_q():
    n = HEAD_N + 8 * PERIOD + 100
    (end, k, *_), ring, pub, c0, _ = _held_run(n)
    assert end == END_FINISH and k == n
    got = ring.data[:n, CH["u_ff_v"]]
    for q in range(8):  # periods 0 and 1 play the first table; period q >= 2 the one answered for q - 2
        want = c0 if q < 2 else c0 + 0.001 * (q - 1)
        np.testing.assert_array_equal(got[HEAD_N + q * PERIOD:HEAD_N + (q + 1) * PERIOD], want)
    # it waited where each period from the second on starts (the slowest publisher answers only then),
    # beating: the heartbeat is the clock of that wait, so the guardian sees a live loop; not where period
    # 8 starts, within the run's end ramp (ending never waits)
    assert plan_ramp(n) < 100 + PERIOD
    starts = sorted({w for w, _ in pub.waits})
    assert starts == [HEAD_N + q * PERIOD for q in range(2, 8)]
    assert all(since_beat == 0 for _, since_beat in pub.waits)
    # the wait is not the sample's compute time
    assert ring.data[:n, CH["compute_ns"]].max() < 100_000


def test_a_publisher_that_never_answers_ends_the_run_safely_after_hold_s():
    class Silent(_SlowPublisher):
        slept = 0.0

        def sleep(self, s):
            self.now += int(s * 1e9)
            self.slept += s

    n = HEAD_N + 8 * PERIOD
    (end, k, trip_k, *_), ring, pub, _, _ = _held_run(n, publisher=Silent, hold_s=0.05, ramp_n=50)
    assert end == END_LEARNER and reason_for(end, 0, ring) == "error:learner-stalled"
    assert trip_k == HEAD_N + 2 * PERIOD  # at the first boundary that needs an answer
    u = ring.data[:k, CH["u_v"]]
    assert u[-1] == 0.0 and k == trip_k + 50 and np.all(ring.data[trip_k:k, CH["flags"]].astype(int) & FLAG_WATCHDOG)
    assert abs(pub.slept - 0.05) < 0.001  # it waited hold_s of the injected clock, then no more (the ramp does not wait)


def test_the_stop_word_ends_a_wait():
    class Stopper(_SlowPublisher):
        def sleep(self, s):
            self.now += int(s * 1e9)
            self.ring.header[H_STOP] = STOP_INTERRUPT

    (end, *_), *_ = _held_run(HEAD_N + 8 * PERIOD, publisher=Stopper)
    assert end == END_STOPPED


def test_an_unheld_or_released_table_never_waits_and_a_paced_loop_has_no_wait():
    n = HEAD_N + 6 * PERIOD

    class Releaser(_SlowPublisher):
        def clock(self):
            self.table.release()  # before the loop starts: as a learner that ended
            return super().clock()

        def sleep(self, s):
            raise AssertionError("waited for a released table")

    (end, k, *_), *_ = _held_run(n, publisher=Releaser)
    assert end == END_FINISH and k == n
    _, _, _, _, free_src = _held_run(HEAD_N + 1, publisher=Releaser)
    assert "hold_end" in free_src
    from ieap_rt.rt.loop import generate

    ref = ReferenceConfig(kind="sine", amplitude_mm=0.2, frequency_hz=20.0, start_s=0.02)
    _, _, paced = _ff_plan(n, FFTable([0.0] * HEAD_N, np.zeros(PERIOD)), ref)
    import dataclasses

    src = generate(dataclasses.replace(paced, pacing="clock"))
    assert "hold_end" not in src and f"ffw[{W_ANSWERED}]" not in src
