"""How long the guardian takes to bring the output to 0 V after the loop stops beating.

    python3 tools/guardian_latency.py [--repeat N]

For each case (kill -9 of the whole run's group, kill -9 of the loop alone, SIGSTOP of the loop) it
starts a simulated run through the runner (the backend of tests/runner/_guarded_run.py, whose
emergency_stop writes a CLOCK_MONOTONIC timestamp), waits until the actuator is driven, does the
deed, and reports the time from the kill to the guardian's emergency_stop: median and worst of N.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import signal
import statistics
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("_gt", REPO / "tests" / "runner" / "test_guardian.py")
assert _spec is not None and _spec.loader is not None
_gt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_gt)


def one(case: str, tmp: Path) -> float:
    r = _gt.Guarded(tmp)
    r.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        r.wait_driving()
        roles = r.roles()
        t0 = time.perf_counter_ns()
        if case == "kill -9 group":
            os.killpg(r.proc.pid, signal.SIGKILL)
        elif case == "kill -9 loop":
            os.kill(roles["loop"], signal.SIGKILL)
        else:
            os.kill(roles["loop"], signal.SIGSTOP)
        stops = _gt.wait_for(lambda: r.guardian_stops(roles["guardian"]), timeout_s=30, what="emergency_stop")
        return (stops[0][2] - t0) / 1e6
    finally:
        r.cleanup()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    n = ap.parse_args().repeat
    for case in ("kill -9 group", "kill -9 loop", "SIGSTOP loop"):
        ms = []
        for _ in range(n):
            with tempfile.TemporaryDirectory() as d:
                ms.append(one(case, Path(d)))
        print(f"{case:14s}: kill -> emergency_stop median {statistics.median(ms):6.1f} ms, worst {max(ms):6.1f} ms"
              f" (n = {n}; guardian timeout 40 ms, poll 5 ms)")


if __name__ == "__main__":
    main()
