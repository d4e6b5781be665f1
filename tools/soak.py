#!/usr/bin/env python3
"""Memory soak of a long simulated run: RSS of every process of the run, sampled while it runs.

    python3 tools/soak.py configs/hinf_ipmc2.yaml --duration 7200 --out /tmp/soak

Starts ``ieap-rt run CONFIG --sim --no-realtime --duration S --out DIR``, samples the RSS of the
supervisor and its children (loop, writer) from /proc every few seconds, and prints the growth of
each from its first sample after start-up to the end, with the run file's size against the raw
size of its samples.
"""

from __future__ import annotations

import argparse
import glob
import os
import subprocess
import sys
import time


def rss_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(x) for x in fh.read().split()]
    except OSError:
        return []


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--duration", type=float, default=7200.0)
    ap.add_argument("--out", default="/tmp/ieap-soak")
    ap.add_argument("--every", type=float, default=5.0)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    t0 = time.time()
    proc = subprocess.Popen([sys.executable, "-m", "ieap_rt.cli", "run", a.config, "--sim", "--no-realtime",
                             "--duration", str(a.duration), "--out", a.out])
    series: dict[int, list[int]] = {}
    while proc.poll() is None:
        time.sleep(a.every)
        for pid in [proc.pid, *children(proc.pid)]:
            kb = rss_kb(pid)
            if kb:
                series.setdefault(pid, []).append(kb)
    wall = time.time() - t0
    print(f"run exit {proc.returncode}, wall {wall:.0f} s for {a.duration:g} s simulated")
    for pid, s in series.items():
        role = "supervisor" if pid == proc.pid else "child"
        first = s[min(2, len(s) - 1)]  # after start-up
        print(f"  pid {pid} ({role}): RSS {first / 1024:.1f} -> {s[-1] / 1024:.1f} MB "
              f"(max {max(s) / 1024:.1f} MB, growth {(s[-1] - first) / 1024:+.1f} MB, {len(s)} samples)")
    files = sorted(glob.glob(os.path.join(a.out, "*.h5")), key=os.path.getmtime)
    if files:
        size = os.path.getsize(files[-1])
        raw = a.duration * 10_000 * (8 * 8 + 4 + 8 + 8)  # 8 float64 + flags uint32 + 2 int64 per sample
        print(f"  run file {files[-1]}: {size / 1e6:.1f} MB, raw samples {raw / 1e6:.1f} MB ({size / raw:.4f} x)")
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
