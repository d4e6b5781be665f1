"""Per-sample overhead of the NI DAQ driver's hot path against nidaqmx-python's public API.

    python tools/bench_daq_hotpath.py [--json] [--samples N]

Both run in this process against the stub NI-DAQmx library (``drivers/nidaqstub.c``, built here with
gcc into a temporary directory), its sample clock free-running (``NIDAQ_STUB_CLOCK=free``: a wait
returns at once), so what is timed is the cost of the calls, not the waiting:

- ``overhead_us``: the driver's wait + read + write, the three ctypes calls on the tasks' handles
  (``RigBackend.wait/read/write`` as the loop calls them);
- ``nidaqmx_api_us``: the same through nidaqmx-python's public API on the same two HWTSP tasks:
  ``AnalogMultiChannelReader.read_one_sample`` into a preallocated array and
  ``AnalogSingleChannelWriter.write_one_sample`` (the public API has no wait-for-next-sample-clock:
  its read waits for the sample itself, so this side makes two calls where the driver makes three);
- ``ratio``: nidaqmx_api p50 / overhead p50.

Each iteration is timed with ``time.perf_counter_ns``; p50 and p99 over N iterations (default 100 000)
after 5 000 of warm-up. The C stub's own work (a few ns) is in both. Run it with ``nice`` on a shared
machine; figures vary with the load.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import tempfile
import time

import numpy as np


def _percentiles(ns: np.ndarray) -> dict[str, float]:
    p50, p99 = np.percentile(ns, [50, 99]) / 1e3
    return {"p50": round(float(p50), 3), "p99": round(float(p99), 3)}


def _time_loop(step, n: int) -> np.ndarray:
    clock = time.perf_counter_ns
    out = np.zeros(n, dtype=np.int64)
    for _ in range(5000):
        step()
    gc.collect()
    gc.disable()
    try:
        for k in range(n):
            t0 = clock()
            step()
            out[k] = clock() - t0
    finally:
        gc.enable()
    return out


def measure(samples: int) -> dict:
    """Build and load the stub, then time both paths (in this process)."""
    from ieap_rt.drivers.nidaqstub import StubRig, gcc_missing
    from ieap_rt.rig import LabConfig
    from ieap_rt.rt.backend import BackendSetup, load_backend

    reason = gcc_missing()
    if reason:
        raise SystemExit(f"bench_daq_hotpath: {reason}")
    tmp = tempfile.mkdtemp(prefix="bench_daq_")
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
        ours = _time_loop(driver_step, samples)
        from nidaqmx.stream_readers import AnalogMultiChannelReader
        from nidaqmx.stream_writers import AnalogSingleChannelWriter

        reader = AnalogMultiChannelReader(be.daq.ai.in_stream)
        writer = AnalogSingleChannelWriter(be.daq.ao.out_stream, auto_start=False)
        buf = np.zeros(len(setup.lab.ai_channels()))

        def api_step() -> None:
            reader.read_one_sample(buf, timeout=0.1)
            writer.write_one_sample(0.0, timeout=0.1)

        theirs = _time_loop(api_step, samples)
    finally:
        be.safe_stop()
        be.close()
    over, api = _percentiles(ours), _percentiles(theirs)
    return {"overhead_us": over, "nidaqmx_api_us": api, "ratio": round(api["p50"] / over["p50"], 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--samples", type=int, default=100_000)
    args = ap.parse_args(argv)
    if args.samples < 1000:
        print("bench_daq_hotpath: --samples must be >= 1000", file=sys.stderr)
        return 2
    res = measure(args.samples)
    if args.json:
        print(json.dumps(res))
    else:
        o, a = res["overhead_us"], res["nidaqmx_api_us"]
        print(f"driver wait+read+write (ctypes): p50 {o['p50']:.2f} us, p99 {o['p99']:.2f} us")
        print(f"nidaqmx public read+write:       p50 {a['p50']:.2f} us, p99 {a['p99']:.2f} us")
        print(f"ratio (p50): {res['ratio']:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
