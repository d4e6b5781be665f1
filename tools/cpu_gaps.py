"""What the machine takes from a real-time task that asks for nothing: a pure user-mode spin at SCHED_FIFO,
pinned to one CPU, reading the clock; every gap between two readings is time the CPU was taken from it
(an interrupt, or the hypervisor running another vCPU: no normal task can preempt it, it never sleeps).

    python3 tools/cpu_gaps.py [--cpu 1] [--priority 80] [--rounds 8] [--spin-s 0.4]

Spins ``--spin-s`` then sleeps 0.6 s, ``--rounds`` times: 0.4 s stays under RT throttling's 0.95 s a
second, so the throttle is not what it measures; ``--spin-s 3 --rounds 1`` shows the throttle. Needs root or CAP_SYS_NICE (SCHED_FIFO). Prints the gaps above 20 us
and above 1 ms, their total, and the CPU's steal time (/proc/stat) over the same seconds.
"""

from __future__ import annotations

import argparse
import os
import time


def _steal_ticks(cpu: int) -> int:
    with open("/proc/stat") as f:
        for line in f:
            if line.startswith(f"cpu{cpu} "):
                return int(line.split()[8])
    return 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", type=int, default=max(os.sched_getaffinity(0)))
    ap.add_argument("--priority", type=int, default=80)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--spin-s", type=float, default=0.4)
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
    clock = time.perf_counter_ns
    small, big, total = 0, [], 0
    steal0 = _steal_ticks(args.cpu)
    for _ in range(args.rounds):
        t_end = clock() + int(args.spin_s * 1e9)
        last = clock()
        while last < t_end:
            now = clock()
            gap = now - last
            if gap > 20_000:
                total += gap
                if gap > 1_000_000:
                    big.append(gap / 1e6)
                else:
                    small += 1
            last = now
        time.sleep(0.6)
    steal_ms = (_steal_ticks(args.cpu) - steal0) * 1000 / os.sysconf("SC_CLK_TCK")
    spun = args.spin_s * args.rounds
    print(f"CPU {args.cpu}, SCHED_FIFO {args.priority}, {spun:.1f} s spun: {small} gaps of 20 us-1 ms "
          f"({small / spun:.0f}/s), {len(big)} of more than 1 ms (ms: {', '.join(f'{b:.1f}' for b in big) or '-'}); "
          f"{total / 1e6:.0f} ms taken in all ({100 * total / 1e9 / spun:.1f} %); steal time of the CPU meanwhile "
          f"{steal_ms:.0f} ms; load average {' '.join(open('/proc/loadavg').read().split()[:3])}")


if __name__ == "__main__":
    main()
