"""Per-sample overhead of the NI DAQ driver's hot path against nidaqmx-python's public API.

    python tools/bench_daq_hotpath.py [--json] [--samples N] [--block B]

Both run in this process against the stub NI-DAQmx library (``drivers/nidaqstub.c``, built here with
gcc into a temporary directory), its sample clock free-running (``NIDAQ_STUB_CLOCK=free``: a wait
returns at once), so what is timed is the cost of the calls, not the waiting:

- ``overhead_us``: the driver's wait + read + write, the three ctypes calls on the tasks' handles
  (``RigBackend.wait/read/write`` as the loop calls them);
- ``nidaqmx_api_us``: the same through nidaqmx-python's public API on the same two HWTSP tasks:
  ``AnalogMultiChannelReader.read_one_sample`` into a preallocated array and
  ``AnalogSingleChannelWriter.write_one_sample`` (the public API has no wait-for-next-sample-clock:
  its read waits for the sample itself, so this side makes two calls where the driver makes three);
- ``ratio``: nidaqmx_api p50 / overhead p50, both over all their samples;
- ``block_ratio_median`` (extra): the median over the blocks of that ratio block by block (each of our
  blocks against the public API's block beside it), with ``blocks`` and ``block`` their count and size.
  It is the steadier of the two when the machine changes speed within a run: the pooled p50 of each
  side is then the median of a mixture and ``ratio`` jumps (5.5x to 7.3x between two runs a minute apart).

The two sides are interleaved so that both see the same machine: after the same warm-up (5 000
iterations each, in blocks), they alternate in blocks of B iterations (default 2 000), in the order
ours-theirs, theirs-ours, ... so neither always runs first. On a shared machine whose speed drifts
within seconds, timing one side whole and then the other biased the ratio either way by up to 2x.
Each iteration is timed with ``time.perf_counter_ns`` (the clock's own cost, some 50 ns, is in
both); p50 and p99 over N iterations per side (default 100 000), the garbage collector off. The C
stub's own work, some 25 ns a sample (no system call on the free clock), is in both. Run it with
``nice`` on a shared machine; figures vary with the load.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import json
import shutil
import sys
import tempfile
import time

import numpy as np

WARMUP = 5000


def _percentiles(ns: np.ndarray) -> dict[str, float]:
    p50, p99 = np.percentile(ns, [50, 99]) / 1e3
    return {"p50": round(float(p50), 3), "p99": round(float(p99), 3)}


def _time_block(step, out: np.ndarray, start: int, n: int) -> None:
    clock = time.perf_counter_ns
    for k in range(start, start + n):
        t0 = clock()
        step()
        out[k] = clock() - t0


def time_interleaved(steps, samples: int, block: int) -> list[np.ndarray]:
    """Per-iteration times [ns] of each step, ``samples`` each, the steps alternating in blocks of
    ``block`` iterations (the order reversed every other round) after the same warm-up for each."""
    nblocks = -(-samples // block)
    outs = [np.zeros(nblocks * block, dtype=np.int64) for _ in steps]
    scratch = np.zeros(block, dtype=np.int64)
    for k in range(0, WARMUP, block):
        for step in steps:
            _time_block(step, scratch, 0, min(block, WARMUP - k))
    gc.collect()
    gc.disable()
    try:
        for b in range(nblocks):
            order = range(len(steps)) if b % 2 == 0 else reversed(range(len(steps)))
            for i in order:
                _time_block(steps[i], outs[i], b * block, block)
    finally:
        gc.enable()
    return outs


def summarize(ours: np.ndarray, theirs: np.ndarray, block: int) -> dict:
    """The JSON result: both sides' p50 and p99 [us], the ratio of the p50s and its block-by-block median."""
    over, api = _percentiles(ours), _percentiles(theirs)
    per_block = np.median(theirs.reshape(-1, block), axis=1) / np.median(ours.reshape(-1, block), axis=1)
    return {"overhead_us": over, "nidaqmx_api_us": api, "ratio": round(api["p50"] / over["p50"], 2),
            "block_ratio_median": round(float(np.median(per_block)), 2), "blocks": len(per_block), "block": block}


def measure(samples: int, block: int = 2000) -> dict:
    """Build and load the stub, then time both paths, interleaved (in this process)."""
    from ieap_rt.drivers.nidaqstub import StubRig, gcc_missing
    from ieap_rt.rig import LabConfig
    from ieap_rt.rt.backend import BackendSetup, load_backend

    reason = gcc_missing()
    if reason:
        raise SystemExit(f"bench_daq_hotpath: {reason}")
    tmp = tempfile.mkdtemp(prefix="bench_daq_")
    atexit.register(shutil.rmtree, tmp, True)  # the stub's build and state file (the loaded library stays mapped)
    StubRig(tmp, clock="free", log=False).activate()  # no call log: only the calls are timed

    setup = BackendSetup(rate_hz=10_000.0, lab=LabConfig(), material=None, source="bench")
    be = load_backend("nidaq")(setup, {"warmup_iters": 0})
    be.configure()
    be.arm()
    wait, read, write = be.wait, be.read, be.write

    def driver_step() -> None:
        wait()
        read()
        write(0.0)

    try:
        from nidaqmx.stream_readers import AnalogMultiChannelReader
        from nidaqmx.stream_writers import AnalogSingleChannelWriter

        reader = AnalogMultiChannelReader(be.daq.ai.in_stream)
        writer = AnalogSingleChannelWriter(be.daq.ao.out_stream, auto_start=False)
        buf = np.zeros(len(setup.lab.ai_channels()))

        def api_step() -> None:
            reader.read_one_sample(buf, timeout=0.1)
            writer.write_one_sample(0.0, timeout=0.1)

        ours, theirs = time_interleaved([driver_step, api_step], samples, block)
    finally:
        be.safe_stop()
        be.close()
    return summarize(ours, theirs, block)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--samples", type=int, default=100_000, help="iterations per side (rounded up to whole blocks)")
    ap.add_argument("--block", type=int, default=2000, help="iterations per block of one side")
    args = ap.parse_args(argv)
    if args.samples < 1000:
        print("bench_daq_hotpath: --samples must be >= 1000", file=sys.stderr)
        return 2
    if not 100 <= args.block <= args.samples:
        print("bench_daq_hotpath: --block must be >= 100 and <= --samples", file=sys.stderr)
        return 2
    res = measure(args.samples, args.block)
    if args.json:
        print(json.dumps(res))
    else:
        o, a = res["overhead_us"], res["nidaqmx_api_us"]
        print(f"driver wait+read+write (ctypes): p50 {o['p50']:.2f} us, p99 {o['p99']:.2f} us")
        print(f"nidaqmx public read+write:       p50 {a['p50']:.2f} us, p99 {a['p99']:.2f} us")
        print(f"ratio (p50): {res['ratio']:.1f}x; median of {res['blocks']} blocks' ratios: "
              f"{res['block_ratio_median']:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
