"""Recorder throughput, for the record (not a test): ``python3 -m tests.datalog.bench_writer``.

1. RunFileWriter.append alone, by block size (200 rows = one 20 ms drain at 10 kHz), flushing and
   fsyncing every 0.5 s as in a run; rows/s and the slowest append.
2. The writer process at a paced 10 kHz for 5 s: its CPU time as a share of one core.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from ieap_rt.datalog import RunFileWriter
from ieap_rt.datalog.writer import start_writer_process
from ieap_rt.shm.ring import H_WRITER_STATE, STATE_RUNNING, Ring

from ._synth import RATE_HZ, Producer, controller, expected, meta, wait_for


def bench_append(d: Path, block_rows: int, n_rows: int = 2_000_000) -> tuple[float, float]:
    data = expected(0, 65536)
    w = RunFileWriter(d / f"b{block_rows}.h5", meta(), controller(), None)
    worst = 0.0
    t0 = time.perf_counter()
    k = 0
    while k < n_rows:
        t1 = time.perf_counter()
        w.append(data[:block_rows])  # flushes and fsyncs itself every 0.5 s
        worst = max(worst, time.perf_counter() - t1)
        k += block_rows
    el = time.perf_counter() - t0
    w.finish("completed", 0.0, 0)
    return k / el, worst


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def bench_process(d: Path, seconds: float = 5.0) -> float:
    ring = Ring(int(20 * RATE_HZ))
    proc = start_writer_process(ring, d / "proc.h5", meta(), controller(), None, 0.5)
    wait_for(lambda: ring.header[H_WRITER_STATE] == STATE_RUNNING)
    prod = Producer(ring)
    prod.run_paced(0.5)
    c0, t0 = _cpu_s(proc.pid), time.monotonic()
    prod.run_paced(seconds)
    share = (_cpu_s(proc.pid) - c0) / (time.monotonic() - t0)
    prod.finish("completed")
    proc.join(30)
    return share


def main() -> None:
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_DIR")) as tmp:
        d = Path(tmp)
        for rows in (200, 4096, 65536):
            rate, worst = bench_append(d, rows)
            print(f"append {rows:>6}-row blocks: {rate:>12,.0f} rows/s = {rate / RATE_HZ:6.0f}x 10 kHz;"
                  f" slowest append (with its flush+fsync) {worst * 1e3:.1f} ms")
        share = bench_process(d)
        print(f"writer process at a paced 10 kHz: {share * 100:.1f} % of one core"
              f" (headroom ~{1 / max(share, 1e-9):.0f}x)")


if __name__ == "__main__":
    main()
