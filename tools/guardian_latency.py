"""How long the guardian takes to bring the output to 0 V after the loop stops beating.

    python3 tools/guardian_latency.py [--repeat N] [--backend sim|nidaq|both]

For each case (kill -9 of the whole run's group, kill -9 of the loop alone, SIGSTOP of the loop; on
the rig also a loop hung in the stub's wait, asleep or busy: faults ``hang@N``/``spin@N``) it starts a run through the runner in its own session, waits until the actuator is driven, does the
deed, and reports median and worst of N:

- ``sim``: the simulated plant with the evidence backend of tests/runner/_guarded_run.py (its
  emergency_stop writes a CLOCK_MONOTONIC timestamp): kill -> emergency_stop;
- ``nidaq``: ``ieap-rt run`` on the rig backend against the gcc-built stub NI-DAQmx library and the
  emulated Kepco BOP on a pty (the set-up of tests/drivers/test_rig_e2e.py). Measured from outside
  the guardian: the stub's state says when (CLOCK_MONOTONIC) the AO went from its last nonzero value
  to 0 V and when that last nonzero value was written (the loop's last sample, i.e. its last
  heartbeat); the emulated BOP says when OUTP OFF arrived. Reported: last heartbeat -> AO at 0 V,
  kill -> AO at 0 V, kill -> Kepco OUTP OFF received; and the guardian's own record of the last run.

Needs gcc for the stub. Times are wall times on this machine: note its load (``uptime``) with them.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the test helpers, imported as pytest imports them

from drivers._bop import BopEmulator  # noqa: E402
from drivers.test_rig_e2e import _experiment  # noqa: E402
from runner.test_guardian import Guarded, _attrs_or_none, wait_for  # noqa: E402

from ieap_rt.drivers.nidaqstub import StubRig, build  # noqa: E402

CASES = ("kill -9 group", "kill -9 loop", "SIGSTOP loop")
HUNG = {"loop hung, asleep": "hang", "loop hung, busy": "spin"}  # the rig only: the stub's wait never returns
HANG_AT = 5_000  # the stub's sample (0.5 s at 10 kHz) at which its wait hangs: the output is driven (saturated),
#                 the saturation watchdog (~1 s) has not yet ended the run
RECORDS: dict[str, str] = {}  # the guardian's own record (run file attribute) of the last rig run of each case


def _deed(case: str, r: Guarded, roles: dict[str, int]) -> int:
    """Do it; returns CLOCK_MONOTONIC ns just before."""
    t0 = time.perf_counter_ns()
    if case == "kill -9 group":
        os.killpg(r.proc.pid, signal.SIGKILL)
    elif case == "kill -9 loop":
        os.kill(roles["loop"], signal.SIGKILL)
    else:
        os.kill(roles["loop"], signal.SIGSTOP)
    return t0


def one_sim(case: str, tmp: Path) -> dict[str, float]:
    r = Guarded(tmp)
    r.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        r.wait_driving()
        roles = r.roles()
        t0 = _deed(case, r, roles)
        stops = wait_for(lambda: r.guardian_stops(roles["guardian"]), timeout_s=30, what="emergency_stop")
        return {"kill -> emergency_stop": (stops[0][2] - t0) / 1e6}
    finally:
        r.cleanup()


def one_rig(case: str, tmp: Path, stub_dir: Path) -> dict[str, float]:
    stub = StubRig(stub_dir, work=tmp, log=False)  # no call log: 10^4 lines a second would load the disk
    stub.ai = "ai0=-0.1"  # the laser reads -0.25 mm: the controller drives the output
    if case in HUNG:
        stub.faults = f"{HUNG[case]}@{HANG_AT}"
    with BopEmulator() as bop:
        # 60 s; a loaded machine must not trip the late watchdog before the deed
        cfg = _experiment(tmp, kepco_port=bop.port, duration_s=60.0, late_max=10**9)
        r = Guarded(tmp, argv=[sys.executable, "-m", "ieap_rt.cli", "run", str(cfg), "--out", str(tmp / "runs")],
                    env=stub.env(), cwd=tmp, ao_v=lambda: stub.state().ao_v(0) if stub.state_path.exists() else 0.0)
        try:
            if case in HUNG:  # no deed to time from: from the last heartbeat (the loop's last AO write) only
                st = wait_for(lambda: stub.state_path.exists() and (s := stub.state()).ao_zeroed_ns > 0 and s,
                              timeout_s=120, what="the AO at 0 V")
                off = wait_for(lambda: [t for on, t in zip(bop.output_history[2:], bop.output_ns[2:]) if not on],
                               timeout_s=30, what="the Kepco's OUTP OFF")  # [2:]: after OFF at setup, ON at arm
                r.path = wait_for(lambda: next(iter(r.out.glob("*.h5")), None), timeout_s=30, what="the run file")
                attrs = wait_for(lambda: (a := _attrs_or_none(r)) and "guardian" in a and a, timeout_s=60,
                                 what=lambda: f"the guardian's record in the run file ({_attrs_or_none(r)})")
                RECORDS[case] = attrs["guardian"]
                return {"last heartbeat -> AO 0 V": (st.ao_zeroed_ns - st.ao_zeroed_prev_ns) / 1e6,
                        "last heartbeat -> OUTP OFF": (off[0] - st.ao_zeroed_prev_ns) / 1e6}
            r.wait_driving()
            roles = r.roles()
            n_off = len(bop.output_history)
            t0 = _deed(case, r, roles)
            st = wait_for(lambda: (s := stub.state()).ao_zeroed_ns > t0 and s, timeout_s=30, what="the AO at 0 V")
            off = wait_for(lambda: [t for on, t in zip(bop.output_history[n_off:], bop.output_ns[n_off:]) if not on],
                           timeout_s=30, what="the Kepco's OUTP OFF")
            who = "guardian" if st.ao_zeroed_pid == roles["guardian"] else f"pid {st.ao_zeroed_pid}"
            if who != "guardian":
                print(f"  ({case}: the 0 V came from {who}, not the guardian)")
            attrs = wait_for(lambda: (a := _attrs_or_none(r)) and "guardian" in a and a, timeout_s=60,
                             what="the guardian's record in the run file")
            RECORDS[case] = attrs["guardian"]
            return {"last heartbeat -> AO 0 V": (st.ao_zeroed_ns - st.ao_zeroed_prev_ns) / 1e6,
                    "kill -> AO 0 V": (st.ao_zeroed_ns - t0) / 1e6,
                    "kill -> Kepco OUTP OFF": (off[0] - t0) / 1e6}
        finally:
            r.cleanup()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--backend", choices=("sim", "nidaq", "both"), default="both")
    args = ap.parse_args()
    n = args.repeat
    backends = ("sim", "nidaq") if args.backend == "both" else (args.backend,)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}, {os.cpu_count()} CPUs; "
          f"guardian timeout 40 ms, poll 5 ms; n = {n}")
    with tempfile.TemporaryDirectory() as stub_dir:
        if "nidaq" in backends:
            build(stub_dir)
        for backend in backends:
            for case in CASES + (tuple(HUNG) if backend == "nidaq" else ()):
                got: dict[str, list[float]] = {}
                for _ in range(n):
                    with tempfile.TemporaryDirectory() as d:
                        res = one_sim(case, Path(d)) if backend == "sim" else one_rig(case, Path(d), Path(stub_dir))
                    for k, v in res.items():
                        got.setdefault(k, []).append(v)
                for k, ms in got.items():
                    print(f"{backend:5s} {case:14s}: {k:26s} median {statistics.median(ms):6.1f} ms, "
                          f"worst {max(ms):6.1f} ms")
                if backend == "nidaq":
                    print(f"      the guardian's record of the last: {RECORDS.get(case, '(none)')}")


if __name__ == "__main__":
    main()
