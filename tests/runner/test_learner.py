"""The learner against an independent simulation of a perturbed plant, period after period.

The truth is ``tests/runner/_periodic.py``: python-control's interconnection of a perturbed ZOH plant
and a PI, simulated by scipy's dlsim, writing a real ring as the loop does, its table switching only at
the cycle's wrap. The learner polls it as the supervisor does (several times a period), so its tables
arrive one period late, as in a run.
"""

from __future__ import annotations

import numpy as np
import pytest

from ieap_rt.design.learning import LearningFilter, design_learning, q_shape
from ieap_rt.models import Perturbation
from ieap_rt.runner import learner as LR
from ieap_rt.runner.learner import Learner
from ieap_rt.shm import ring as shm_ring
from ieap_rt.uncertainty import UncertaintySet

from ._periodic import DT, PeriodicRun, Table, closed_loop, pi_controller, plant, process_sensitivity

N = 1000  # a 1 Hz period at the harness's 1 kHz
AMP_M = 1e-3
#: the rig profile's mismatch: a corner of the default set (resonance -10 %, gain +20 %, ...)
RIG_LIKE = Perturbation(freq=0.9, gain=1.2, damping=0.7, slow_pole=0.8)


@pytest.fixture(scope="module")
def filt():
    K = pi_controller()
    perts = UncertaintySet(n_random=0).plants()  # the 16 vertices
    ps = [process_sensitivity(plant("ipmc2", p), K) for p in perts]
    d = design_learning(process_sensitivity(plant("ipmc2"), K), lambda f: np.array([P(f) for P in ps]),
                        nyquist_hz=0.5 / DT, resonance_hz=0.9 * 8.7, gamma=0.5)
    return d.filter(N, 1.0 / DT)


def _run(filt, *, pert=RIG_LIKE, noise_m=10e-6, u_max_v=np.inf, cap=4 * N):
    r = AMP_M * np.sin(2 * np.pi * np.arange(N) / N)
    ring = shm_ring.Ring(cap)
    table = Table(np.zeros(N))  # feedback alone to start with: learning does all of the feedforward
    run = PeriodicRun(closed_loop(plant("ipmc2", pert), pi_controller()), r, ring, table, u_max_v=u_max_v,
                      noise_m=noise_m)
    learner = Learner(ring, table, np.zeros(N), np.zeros(N), filt, 0, 0.5)
    return run, table, learner


def test_learning_converges_on_a_perturbed_plant(filt):
    run, table, learner = _run(filt)
    true_rms = [run.period(learner) for _ in range(18)]
    log = learner.log
    assert all(v == LR.LEARNED for v in log.verdict)
    # feedback alone (a PI) leaves ~60 % of the amplitude. Each learning step (every other period: the
    # tables arrive a period late) removes more than half of it, so from the 14th period on the laser's
    # noise (10 um) is all that is left of the error as measured, and the true error is below 0.8 %
    assert log.rms_m[1] > 0.3 * AMP_M
    assert all(log.rms_m[p + 2] < 0.6 * log.rms_m[p] for p in range(1, 8))
    assert max(log.rms_m[13:]) < 1.2 * 10e-6
    assert max(true_rms[13:]) < 8e-6
    # every period played a table the learner published (or the first one), identified by its samples
    assert log.table_id[:2] == [0, 0] and all(t > 0 for t in log.table_id[2:])
    assert len(table.published) == len(log.verdict)


def test_a_saturated_period_does_not_teach(filt):
    run, table, learner = _run(filt)
    for _ in range(6):
        run.period(learner)
    run.period(learner, saturate=True)  # period 6: one sample at the limit; period 5 is learned from meanwhile
    good, good_id = learner.log.good_table_v.copy(), learner.log.good_table_id
    assert learner.log.table_id[5] == good_id
    run.period(learner)  # period 6 is judged while 7 plays
    log = learner.log
    assert log.verdict[6] == LR.SATURATED
    assert log.gain[6] == pytest.approx(0.5 * LR.GAIN_CUT)
    np.testing.assert_array_equal(table.published[-1], good)  # back to the last good table
    for _ in range(10):
        run.period(learner)
    # period 7 played the table queued before the cut (learned with the old gain): superseded, it neither
    # teaches nor judges; periods 8 and 9 play the last good table, and both learning chains restart from it
    assert log.verdict[7] == LR.SUPERSEDED
    assert log.table_id[8] == log.table_id[9] == good_id
    assert log.verdict[8:] == [LR.LEARNED] * (len(log.verdict) - 8)
    assert log.gain[-1] == pytest.approx(0.5 * LR.GAIN_CUT)
    # and learning goes on with the smaller gain: each step removes about 1 - gain of the error
    assert all(log.rms_m[p + 2] < 0.85 * log.rms_m[p] for p in range(8, len(log.rms_m) - 2))


def _too_high_corner(corner_hz=12.0):
    """A filter that learns up to 12 Hz on ipmc2 (resonance 7.8 Hz on the perturbed plant): what the
    design refuses, because there |1 - gamma L P| > 1 for this plant and learning slowly diverges."""
    K = pi_controller()
    f = np.arange(N // 2 + 1) / (N * DT)
    q = q_shape(f, corner_hz)
    lv = np.zeros(f.size, complex)
    lv[q > 0] = 1.0 / process_sensitivity(plant("ipmc2"), K)(f[q > 0])
    return LearningFilter(N, 1.0 / DT, q, lv)


def test_a_table_whose_error_grew_is_undone(monkeypatch):
    filt = _too_high_corner()
    # unguarded, such learning diverges slowly (each step within a few per cent of the one before)
    monkeypatch.setattr(LR, "GROWTH_TOLERANCE", np.inf)
    monkeypatch.setattr(LR, "DRIFT_TOLERANCE", np.inf)
    run, _, learner = _run(filt)
    for _ in range(30):
        run.period(learner)
    free = np.array(learner.log.rms_m)
    assert free[-1] > 2.5 * free[8:].min()
    monkeypatch.undo()
    run, table, learner = _run(filt)
    for _ in range(30):
        run.period(learner)
    log = learner.log
    rms = np.array(log.rms_m)
    assert LR.GREW in log.verdict
    i = log.verdict.index(LR.GREW)
    assert log.gain[i] == pytest.approx(0.5 * LR.GAIN_CUT)
    # caught as a drift: above 1.5 x the best of the window, though each step was within 1.2 x its parent
    assert rms[i] > LR.DRIFT_TOLERANCE * rms[max(0, i - LR.WINDOW):i].min()
    # the last good table went back to the loop, and the error stays at the level it had reached
    assert log.verdict[:i] == [LR.LEARNED] * i
    j = max(0, i - LR.WINDOW) + int(np.argmin(rms[max(0, i - LR.WINDOW):i]))  # the bar's period
    assert log.table_id[i + 2] == log.table_id[i + 3] == log.table_id[j]
    assert rms[i + 2:].max() < 1.5 * rms[8:i].min()


def test_the_run_end_stops_learning(filt):
    run, table, learner = _run(filt)
    for _ in range(3):
        run.period(learner)
    # the end ramp of a completed run in the next period
    ring = run.ring
    n_pub = len(table.published)
    k = run.k
    run.period(None)
    idx = (k + np.arange(N // 2, N)) % ring.capacity
    ring.data[idx, shm_ring.CH["flags"]] = shm_ring.FLAG_ENDING
    learner.poll()
    assert learner.log.verdict[-1] == LR.NOT_USED and learner.done
    assert len(table.published) == n_pub


def test_rows_overwritten_before_they_were_read_are_lost(filt):
    run, table, learner = _run(filt, cap=2 * N)
    run.period(learner)
    run.period(learner)  # period 0 is learned from while 1 plays
    for _ in range(3):  # the supervisor stalls for three periods
        run.period(None)
    learner.poll()
    # periods 1-3 were overwritten (3: its first slot is the next the loop writes), 4 is still there
    assert learner.log.verdict == [LR.LEARNED, LR.LOST, LR.LOST, LR.LOST, LR.LEARNED]


def test_a_period_must_fit_the_ring_twice(filt):
    with pytest.raises(ValueError, match="does not fit"):
        Learner(shm_ring.Ring(N + 10), Table(np.zeros(N)), np.zeros(N), np.zeros(N), filt, 0, 0.5)


def test_the_curve_learned_takes_out_a_knees_harmonic_above_the_corner():
    """A 3.3 Hz sine on the rig-like plant behind a tanh knee (an independent sample-by-sample simulation,
    :class:`HammersteinRun`): its third harmonic, 10 Hz, is above the learning filter's corner (5.9 Hz),
    where the table learns nothing. With the curve learned the error keeps falling to well below what
    the table alone leaves, and c approaches the knee's cubic term 1 / (3 k^2)."""
    from ieap_rt.design.learning import design_curve

    from ._periodic import HammersteinRun

    n = 300
    K = pi_controller()
    G0 = plant("ipmc2")
    ps = [process_sensitivity(plant("ipmc2", p), K) for p in UncertaintySet(n_random=0).plants()]
    p_set = lambda f: np.array([P(f) for P in ps])  # noqa: E731
    design = design_learning(process_sensitivity(G0, K), p_set, nyquist_hz=0.5 / DT, resonance_hz=0.9 * 8.7, gamma=0.5)
    table_filter = design.filter(n, 1.0 / DT)
    assert 3 * (1.0 / (n * DT)) > design.corner_hz
    # the model's feedforward of the sine: G0's inverse at the fundamental
    g = complex(np.asarray(G0(np.exp(2j * np.pi * DT / (n * DT)))).ravel()[0])
    t = np.arange(n)
    r = AMP_M * np.sin(2 * np.pi * t / n)
    u0 = AMP_M / abs(g) * np.sin(2 * np.pi * t / n - np.angle(g))
    k = 1.5 * float(np.max(np.abs(u0)))
    curve, why = design_curve(design, p_set, table_filter, u0)
    assert curve is not None, why
    assert 0 < curve.contraction < 1
    true_rms = {}
    learners = {}
    for learn_curve in (True, False):
        ring = shm_ring.Ring(4 * n)
        table = Table(u0.copy())
        run = HammersteinRun(plant("ipmc2", RIG_LIKE), K, lambda x: k * np.tanh(x / k), r, ring, table, noise_m=2e-6)
        learner = Learner(ring, table, u0, u0, table_filter, 0, 0.5, curve=curve if learn_curve else None)
        true_rms[learn_curve] = [run.period(learner) for _ in range(60)]
        learners[learn_curve] = learner
    with_curve, table_only = (np.mean(true_rms[x][-10:]) for x in (True, False))
    assert table_only > 0.01 * AMP_M  # the knee's harmonic: the table alone leaves > 1 %
    assert with_curve < 0.4 * table_only
    assert all(v == LR.LEARNED for v in learners[True].log.verdict)
    c = learners[True].log.good_curve_c
    assert 0.5 < c * 3 * k * k < 2.0
    assert learners[False].log.good_curve_c == 0.0 and all(x == 0.0 for x in learners[False].log.curve_c)


def test_the_run_line_says_what_the_curve_did():
    """The run's learning line: the learned c, or why the curve was not learned."""
    from types import SimpleNamespace

    from ieap_rt.runner.run import _learning_line

    log = LR.LearningLog(verdict=[LR.LEARNED] * 3, gain=[0.5] * 3, rms_laser_m=[1e-5] * 3, good_curve_c=0.0412)
    prep = SimpleNamespace(reference=SimpleNamespace(definition={"amplitude_mm": 1.0}),
                           learning=SimpleNamespace(curve=object(), curve_note=""))
    assert _learning_line(log, prep) == "learning: 3 periods (3 learned), gain now 0.5, curve c 0.0412/V^2"
    prep.learning = SimpleNamespace(curve=None, curve_note="curve: not learned: the reference's cycle is not odd")
    assert _learning_line(log, prep) == ("learning: 3 periods (3 learned), gain now 0.5; the curve not learned: the "
                                         "reference's cycle is not odd")
    prep.learning = SimpleNamespace(curve=None, curve_note="")  # learning_curve: false
    assert _learning_line(log, prep) == "learning: 3 periods (3 learned), gain now 0.5"
