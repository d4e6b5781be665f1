"""The generated loop allocates nothing per sample: the most it has allocated at any moment of a whole
run, beyond what it holds from its first samples, stays at a few int objects (``tests/rt/_alloc.py``).

A transient allocation made and freed in every sample shows in tracemalloc's peak, not in a
difference of snapshots, so the run is measured by its peak; the same measure is shown to catch a
loop that allocates and frees a buffer per sample.
"""

from __future__ import annotations

import sys
import tracemalloc

import pytest

from ieap_rt.references import ReferenceConfig
from ieap_rt.rt.kernel import compile_source
from ieap_rt.rt.loop import END_FINISH, STAGES, LoopGen, build_loop, generate, run_plan
from ieap_rt.shm.ring import Ring

from ._alloc import STEP_BYTES_MAX
from ._plans import IDEAL, make_plan, make_sim

N = 6000


def _peak_over_run(fn, plan, be, ring) -> int:
    """Peak bytes allocated at once during a run, above what was in use at its start."""
    tracemalloc.start()
    try:
        start, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        end, k, *_ = run_plan(fn, plan, be, ring)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert end == END_FINISH and k == plan.n_samples
    return peak - start


def _setup(curve=None):
    ref = ReferenceConfig(kind="sine", amplitude_mm=0.3, frequency_hz=2.0, start_s=0.0)
    m, lab, plan = make_plan("ipmc2", feedback="ieap", n=N, ref=ref, laser_range_m=None, input_curve=curve)
    return m, lab, plan


def _run_args_bytes(plan) -> int:
    """What run_plan itself allocates once at the start: its copies of the reference tables."""
    return sys.getsizeof(list(plan.ref_head)) + sys.getsizeof(list(plan.ref_cycle))


#: an input curve (docs/tracking.md): the loop then writes N^-1 of its command, segment by segment
CURVE = ((0.05, 0.1, 0.2, 0.4), (0.05, 0.095, 0.17, 0.3))


@pytest.mark.parametrize("curve", [None, CURVE])
def test_the_generated_loop_allocates_nothing_per_sample(curve):
    m, lab, plan = _setup(curve)
    assert ("uv =" in generate(plan)) == (curve is not None)
    fn, _ = build_loop(plan)
    run_plan(fn, plan, make_sim(m, lab, **IDEAL), Ring(N + 256))  # warm-up: free lists and caches filled
    peak = _peak_over_run(fn, plan, make_sim(m, lab, **IDEAL), Ring(N + 256))
    assert peak <= _run_args_bytes(plan) + 16 * STEP_BYTES_MAX


def test_the_measure_catches_a_loop_that_allocates_and_frees_per_sample():
    m, lab, plan = _setup()

    def stage_scratch(g: LoopGen) -> None:  # a defect: a scratch buffer per sample, freed at once
        g.add_line("scratch = bytearray(65536)")
        g.add_line("scratch = None")

    src = generate(plan, (*STAGES[:-1], stage_scratch, STAGES[-1]))
    fn = compile_source(src, "_loop", {}, "<ieap_rt loop under test>")
    run_plan(fn, plan, make_sim(m, lab, **IDEAL), Ring(N + 256))
    peak = _peak_over_run(fn, plan, make_sim(m, lab, **IDEAL), Ring(N + 256))
    assert peak >= 65536


def test_a_free_running_loop_with_a_held_feedforward_table_allocates_nothing_per_sample():
    """The lockstep check at every period boundary (a publisher always ahead: the loop never waits)."""
    import numpy as np

    from ieap_rt.references import build_reference
    from ieap_rt.shm.fftable import W_ANSWERED, FFTable

    ref = ReferenceConfig(kind="sine", amplitude_mm=0.3, frequency_hz=20.0, start_s=0.0)  # 30 periods in the run
    r = build_reference(ref, 1e4)
    ff = FFTable([0.0] * len(r.head), 0.1 * np.sin(2 * np.pi * np.arange(len(r.cycle)) / len(r.cycle)))
    m, lab, plan = make_plan("ipmc2", n=N, ref=ref, laser_range_m=None, ff=ff, shaped_head=list(r.head),
                             shaped_cycle=list(r.cycle))
    assert plan.pacing == "free"
    ff.hold()
    ff.words[W_ANSWERED] = 1000  # answered ahead
    fn, src = build_loop(plan)
    assert "hold_end" in src
    run_plan(fn, plan, make_sim(m, lab, **IDEAL), Ring(N + 256))
    peak = _peak_over_run(fn, plan, make_sim(m, lab, **IDEAL), Ring(N + 256))
    extra = sys.getsizeof(list(r.head)) + sys.getsizeof(list(r.cycle))  # run_plan's shaped-table copies
    assert peak <= _run_args_bytes(plan) + extra + 16 * STEP_BYTES_MAX
