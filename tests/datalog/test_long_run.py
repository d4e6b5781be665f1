"""Bounded resources: the writer's memory stays flat and the file stays near the raw size.

Samples are pushed as fast as the writer takes them (the producer waits for room, as a loop never
would, so no overrun): 5 simulated minutes in the default suite, 2 hours (72 M samples, 6 GB) in
the ``slow`` one. Throughput is printed, not asserted.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from ieap_rt.datalog import open_run
from ieap_rt.datalog.runfile import ROW_BYTES
from ieap_rt.datalog.writer import start_writer_process
from ieap_rt.shm.ring import H_READ, H_WRITER_STATE, STATE_RUNNING, Ring

from ._synth import RATE_HZ, Producer, check_rows, controller, meta, rss_bytes, wait_for

MB = 1 << 20


def _long_run(tmp_path, sim_seconds):
    n_total = int(sim_seconds * RATE_HZ)
    ring = Ring(int(20 * RATE_HZ))  # record.ring_s default: 20 s
    path = tmp_path / "long.h5"
    proc = start_writer_process(ring, path, meta(), controller(), None, 0.5)
    wait_for(lambda: ring.header[H_WRITER_STATE] == STATE_RUNNING, what="the writer to start")
    prod = Producer(ring)
    rss = []
    t0 = time.monotonic()
    step = max(n_total // 200, 100_000)
    while prod.k < n_total:
        prod.push_wait(min(n_total, prod.k + step))
        rss.append((prod.k, rss_bytes(proc.pid)))
    wait_for(lambda: ring.header[H_READ] == n_total, timeout_s=120, what="the writer to drain")
    elapsed = time.monotonic() - t0
    prod.finish("completed")
    proc.join(120)
    assert proc.exitcode == 0
    warm = [r for k, r in rss if k >= n_total // 10]
    growth = max(warm) - warm[0]
    size = os.path.getsize(path)
    raw = n_total * ROW_BYTES
    print(
        f"\n{sim_seconds:.0f} s of samples ({n_total} rows) in {elapsed:.1f} s: {n_total / elapsed:,.0f} rows/s"
        f" ({n_total / elapsed / RATE_HZ:.0f}x real time, producer included);"
        f" writer RSS {warm[0] / MB:.1f} -> {max(warm) / MB:.1f} MB (growth {growth / MB:.2f} MB);"
        f" file {size / MB:.1f} MB = {size / raw:.4f} x raw ({ROW_BYTES} B/sample)"
    )
    assert growth < 20 * MB
    assert raw <= size < raw * 1.01 + 2 * MB
    with open_run(path) as run:
        assert run.n_samples == n_total and run.end_reason == "completed"
        check_rows(run, 0, 100_000)
        check_rows(run, n_total - 100_000, n_total)
        rng = np.random.default_rng(1)
        for k in rng.integers(0, n_total - 10_000, size=5):
            check_rows(run, int(k), int(k) + 10_000)
        # the time channel is contiguous end to end, read block by block
        expected_k = 0
        for block in run["t_s"].blocks(1 << 22):
            np.testing.assert_array_equal(block, np.arange(expected_k, expected_k + len(block)) / RATE_HZ)
            expected_k += len(block)
    path.unlink()


def test_five_minutes_flat_memory_and_raw_size(tmp_path):
    _long_run(tmp_path, 300.0)


@pytest.mark.slow
def test_two_hours_flat_memory_and_raw_size(tmp_path):
    _long_run(tmp_path, 7200.0)
