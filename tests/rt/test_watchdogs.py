"""Every way out of the loop ramps or forces the actuator to 0 V and says why.

The loop runs in-process here (``loop_main`` is the body of the loop process) against a spy
around the real simulated plant, which records every value written to the amplifier.
"""

from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest

from ieap_rt.references import ReferenceConfig
from ieap_rt.shm import ring as shm_ring
from ieap_rt.shm.signals import SAFE_STOP_SIGNALS, restore
from ieap_rt.rt.loop import (END_LATE, END_NONFINITE, END_OVERRUN, END_PARENT, END_RANGE, END_SATURATION,
                             END_FINISH, END_STOPPED, STOP_INTERRUPT, STOP_TERMINATE, STOP_WRITER, build_loop, run_plan)
from ieap_rt.rt.process import loop_main, reason_for

from ._plans import IDEAL, make_plan, make_sim

RAMP = 100


class Spy:
    """Wraps a sim backend: records writes, optional fault injection at sample ``at``."""

    hardware_clock = False

    def __init__(self, inner, at=None, fault=None, ring=None):
        self.inner = inner
        self.writes = []
        self.k = 0
        self.at = at
        self.fault = fault
        self.ring = ring
        self.safe_stops = 0
        self._bad = [0.0, 0.0, 0.0]

    def wait(self):
        return False

    def read(self):
        raw = self.inner.read()
        if self.at is not None and self.k >= self.at:
            if self.fault == "nan":
                self._bad[:] = [raw[0], math.nan, raw[2]]
                return self._bad
            if self.fault == "inf":
                self._bad[:] = [math.inf, raw[1], raw[2]]
                return self._bad
            if self.fault == "raise" and self.k == self.at:
                raise OSError("simulated DAQ read failure")
            if self.fault in ("sigint", "sigterm", "writer") and self.k == self.at:
                self.ring.header[shm_ring.H_STOP] = {"sigint": STOP_INTERRUPT, "sigterm": STOP_TERMINATE,
                                              "writer": STOP_WRITER}[self.fault]
        return raw

    def write(self, ao):
        self.writes.append(ao)
        self.k += 1
        self.inner.write(ao)

    def safe_stop(self):
        self.safe_stops += 1
        self.writes.append(0.0)
        self.inner.safe_stop()


def _run(plan, spy, ring, **kw):
    fn, _ = build_loop(plan)
    return run_plan(fn, plan, spy, ring, **kw)


def _assert_ramp(ring, k_end, trip_k, ramp=RAMP):
    rec = ring.data[:k_end]
    u = rec[:, shm_ring.CH["u_v"]]
    assert u[-1] == 0.0
    tail = u[trip_k:]
    assert len(tail) == ramp, "ramp lasts exactly ramp_s"
    assert np.all(np.abs(tail[1:]) <= np.abs(tail[:-1]) + 1e-15), "monotone towards 0 V"
    assert np.all(rec[trip_k:, shm_ring.CH["flags"]].astype(int) & (shm_ring.FLAG_WATCHDOG | shm_ring.FLAG_STOPPING))


def test_saturation_trips_after_window_and_ramps_to_zero():
    m, lab, plan = make_plan("ipmc2", n=20000, ref=ReferenceConfig(kind="step", amplitude_mm=5.0, start_s=0.0),
                             sat_window=500, laser_range_m=None)
    ring = shm_ring.Ring(30000)
    spy = Spy(make_sim(m, lab, **IDEAL))
    end, k, trip_k, *_ = _run(plan, spy, ring)
    assert end == END_SATURATION
    flags = ring.data[:trip_k + 1, shm_ring.CH["flags"]].astype(int)
    run = 0
    for f in flags[::-1]:  # the saturated run that tripped is longer than the window
        if not f & shm_ring.FLAG_SATURATED:
            break
        run += 1
    assert run == 501
    _assert_ramp(ring, k, trip_k)
    assert spy.writes[-1] == 0.0


def test_laser_out_of_range_trips():
    m, lab, plan = make_plan("ipmc2", n=5000)
    ring = shm_ring.Ring(8000)
    spy = Spy(make_sim(m, lab, **dict(IDEAL, initial_position_m=0.0105)))
    end, k, trip_k, *_ = _run(plan, spy, ring)
    assert end == END_RANGE and trip_k == 0
    assert ring.data[0, shm_ring.CH["flags"]].astype(int) & shm_ring.FLAG_LASER_RANGE
    _assert_ramp(ring, k, trip_k)


@pytest.mark.parametrize("fault", ["nan", "inf"])
def test_nonfinite_input_trips_and_ramps_from_last_finite_command(fault):
    m, lab, plan = make_plan("ipmc2", n=5000, feedback="ieap" if fault == "nan" else "laser")
    ring = shm_ring.Ring(8000)
    spy = Spy(make_sim(m, lab, **IDEAL), at=1000, fault=fault)
    end, k, trip_k, *_ = _run(plan, spy, ring)
    assert end == END_NONFINITE and trip_k == 1000
    u = ring.data[:k, shm_ring.CH["u_v"]]
    assert np.all(np.isfinite(u)), "a NaN never reaches the amplifier"
    assert abs(u[trip_k] - u[trip_k - 1] * (RAMP - 1) / RAMP) < 1e-12
    _assert_ramp(ring, k, trip_k)


def test_late_samples_in_a_row_trip_with_injected_clock():
    """Pacing on an injected clock: a 10 ms stall makes 50+ samples late in a row."""
    m, lab, plan = make_plan("ipmc2", n=5000, pacing="clock", late_max=50, spin_ns=60_000)
    ring = shm_ring.Ring(8000)
    spy = Spy(make_sim(m, lab, **IDEAL))
    now = [0]
    slept = []

    def clock():
        now[0] += 1_000  # each call costs 1 us
        if spy.k == 2000 and not slept.count("stall"):
            slept.append("stall")
            now[0] += 10_000_000
        return now[0]

    def sleep(s):
        slept.append(s)
        now[0] += int(s * 1e9)

    end, k, trip_k, late_total, _ = _run(plan, spy, ring, clock=clock, sleep=sleep)
    assert end == END_LATE
    lat = ring.data[:k, shm_ring.CH["lateness_ns"]]
    assert np.all(lat[:2000] < 50_000), "on time before the stall: the pacer sleeps then spins"
    assert any(isinstance(s, float) for s in slept), "it slept rather than spinning the whole period"
    first = int(np.argmax(lat > 50_000))
    assert 1999 <= first <= 2001
    assert trip_k == first + 49, "the 50th late sample in a row trips"
    assert late_total == int(np.sum(lat > 50_000)) >= 50  # the ramp's samples are late too, and counted
    _assert_ramp(ring, k, trip_k)


def test_pacing_keeps_absolute_deadlines():
    """No drift: sample k starts at t0 + k * period however long each sample took."""
    m, lab, plan = make_plan("ipmc2", n=3000, pacing="clock")
    ring = shm_ring.Ring(4000)
    spy = Spy(make_sim(m, lab, **IDEAL))
    now = [0]

    def clock():
        now[0] += 3_000 if spy.k % 7 == 0 else 700
        return now[0]

    def sleep(s):
        now[0] += int(s * 1e9) + 5_000  # sleeps overshoot by 5 us

    _run(plan, spy, ring, clock=clock, sleep=sleep)
    lat = ring.data[:3000, shm_ring.CH["lateness_ns"]]
    assert np.all(lat >= 0) and np.all(lat <= 2 * 3_000), "late by at most two clock reads, never by accumulated drift"
    assert ring.header[shm_ring.H_WRITE] == 3000


@pytest.mark.parametrize("fault,word,reason", [("sigint", STOP_INTERRUPT, "interrupted"),
                                               ("sigterm", STOP_TERMINATE, "interrupted:SIGTERM"),
                                               ("writer", STOP_WRITER, "error:recorder: disk full")])
def test_stop_word_stops_safely(fault, word, reason):
    m, lab, plan = make_plan("ipmc2", n=8000)
    ring = shm_ring.Ring(10000)
    spy = Spy(make_sim(m, lab, **IDEAL), at=3000, fault=fault, ring=ring)
    if fault == "writer":
        ring.set_writer_error("disk full")
    end, k, trip_k, _, stopword = _run(plan, spy, ring)
    assert end == END_STOPPED and stopword == word and trip_k == 3000
    assert reason_for(end, stopword, ring) == reason
    assert np.all(ring.data[trip_k:k, shm_ring.CH["flags"]].astype(int) & shm_ring.FLAG_STOPPING)
    _assert_ramp(ring, k, trip_k)


def test_recorder_overrun_stops_instead_of_overwriting():
    m, lab, plan = make_plan("ipmc2", n=50000)
    ring = shm_ring.Ring(1024)  # nobody consumes
    spy = Spy(make_sim(m, lab, **IDEAL))
    end, k, trip_k, *_ = _run(plan, spy, ring)
    assert end == END_OVERRUN
    assert trip_k == 1024 - RAMP - 1, "trips while the ramp still fits in the ring"
    assert k == trip_k + RAMP <= 1024
    rows = ring.consume()
    assert rows.shape[0] == k
    t = rows[:, shm_ring.CH["t_s"]]
    assert np.array_equal(t, np.arange(k) * 1e-4), "every record once, in order: nothing overwritten"
    _assert_ramp(ring, k, trip_k)
    assert spy.writes[-1] == 0.0


def test_slow_reader_that_keeps_up_eventually_never_trips():
    """A writer that drains late but within the ring's capacity costs nothing."""
    m, lab, plan = make_plan("ipmc2", n=6000)
    ring = shm_ring.Ring(1024)
    spy = Spy(make_sim(m, lab, **IDEAL))
    seen = []

    class Draining(Spy):
        def write(self, ao):
            super().write(ao)
            if self.k % 800 == 0:  # drain in big, late blocks (800 of 1024 - reserve 101)
                seen.append(ring.consume())

    d = Draining(spy.inner)
    end, k, *_ = _run(plan, d, ring)
    seen.append(ring.consume())
    assert end == END_FINISH and k == 6000
    t = np.concatenate([b[:, shm_ring.CH["t_s"]] for b in seen])
    assert np.array_equal(t, np.arange(6000) * 1e-4)


def test_supervisor_death_is_noticed():
    m, lab, plan = make_plan("ipmc2", n=50000)
    ring = shm_ring.Ring(60000)
    spy = Spy(make_sim(m, lab, **IDEAL))
    calls = [0]

    def getppid():
        calls[0] += 1
        return 12345 if calls[0] < 5 else 1  # re-parented to init after the 4th check

    end, k, trip_k, *_ = _run(plan, spy, ring, getppid=getppid, ppid=12345)
    assert end == END_PARENT
    assert trip_k == 4 * 1024
    _assert_ramp(ring, k, trip_k)


def _prep(plan, spy_factory):
    """A minimal Prepared-like object for loop_main."""
    from types import SimpleNamespace

    from ieap_rt.experiment_config import RealtimeConfig

    return SimpleNamespace(plan=plan, backend_cls=spy_factory, backend_setup=None, backend_options=None,
                           # normal scheduling, not pinned: these loops run inside pytest's process
                           cfg=SimpleNamespace(realtime=RealtimeConfig(priority=None, cpu=None)), loop_cpu=None)


def _loop_main(plan, m, lab, ring=None, **spy_kw):
    """Run loop_main (the loop process's body) in-process with a spy backend; restore the signals."""
    ring = ring or shm_ring.Ring(plan.n_samples + 1000)
    made = []

    class Factory(Spy):
        def __init__(self, setup, options):
            super().__init__(make_sim(m, lab, **IDEAL), **spy_kw)
            made.append(self)

        def configure(self):
            pass

        def arm(self):
            pass

        def close(self):
            pass

    old = {sig: signal.getsignal(sig) for sig in SAFE_STOP_SIGNALS}  # loop_main installs its handlers
    try:
        status = loop_main(_prep(plan, Factory), ring, os.getppid())
    finally:
        restore(old)
    return status, ring, made[0]


def test_exception_in_the_loop_forces_zero_volts_and_one_line_reason():
    m, lab, plan = make_plan("ipmc2", n=5000)
    status, ring, spy = _loop_main(plan, m, lab, at=1500, fault="raise")
    assert status == 1
    assert ring.reason() == "error:OSError: simulated DAQ read failure"
    assert ring.header[shm_ring.H_LOOP_STATE] == shm_ring.STATE_DONE
    assert spy.safe_stops >= 1 and spy.writes[-1] == 0.0


def test_completed_run_ramps_to_zero_volts_and_records_it():
    """Completion ramps like a trip (ramp_n samples, flagged ``ending``) within the n samples; the
    last recorded command is the 0 V the actuator is left at, and no trip time is recorded."""
    m, lab, plan = make_plan("ipmc2", n=3000)
    status, ring, spy = _loop_main(plan, m, lab)
    assert status == 0 and ring.reason() == "completed"
    assert spy.writes[-1] == 0.0 and spy.safe_stops == 1
    nr = plan.ramp_n
    hold = spy.writes[-nr - 2]  # the last closed-loop command (safe_stop's 0 V is the very last write)
    assert abs(hold) > 0.01, "it was driving the actuator before the end"
    np.testing.assert_allclose(spy.writes[-nr - 1:-1], hold * np.arange(nr - 1, -1, -1) / nr, rtol=1e-12, atol=1e-15)
    rec = ring.data[:3000]
    assert rec[-1, shm_ring.CH["u_v"]] == 0.0 and int(ring.header[shm_ring.H_WRITE]) == 3000
    flags = rec[:, shm_ring.CH["flags"]].astype(int)
    assert np.all(flags[-nr:] & shm_ring.FLAG_ENDING) and not np.any(flags[:-nr] & shm_ring.FLAG_ENDING)
    assert int(ring.header[shm_ring.H_TRIP_SAMPLE]) == -1


def test_the_reference_tables_are_copied_before_the_heartbeat_starts(monkeypatch):
    """Copying a table of millions of samples costs more CPU than the guardian gives a loop between
    two beats (watchdog.guardian_timeout_s / 2): a 1e7-sample random table was killed as a hung loop
    before its first sample. The copy is made while the heartbeat is still unset, and the loop runs
    on that copy."""
    import ieap_rt.rt.process as process

    m, lab, plan = make_plan("ipmc2", n=2000)
    ring = shm_ring.Ring(plan.n_samples + 1000)
    beats_at_copy: list[int] = []
    handed: list[object] = []
    real_tables, real_run = process.loop_tables, process.run_plan

    def tables(p):
        beats_at_copy.append(int(ring.header[shm_ring.H_BEAT]))
        return real_tables(p)

    def run(*args, **kw):
        handed.append(kw.get("tables"))
        return real_run(*args, **kw)

    monkeypatch.setattr(process, "loop_tables", tables)
    monkeypatch.setattr(process, "run_plan", run)
    ring.header[shm_ring.H_BEAT] = 0
    status, _, _ = _loop_main(plan, m, lab, ring=ring)
    assert status == 0 and ring.reason() == "completed"
    assert beats_at_copy == [0], "the tables were copied after the heartbeat started"
    assert handed and handed[0] is not None, "the loop was not handed the copy made before the beat"
