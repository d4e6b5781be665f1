"""A long simulated run whose backend leaves evidence (a test helper run as a script, not a test).

``python _guarded_run.py OUT_DIR AO_FILE EVIDENCE_FILE`` runs configs/hinf_ipmc2.yaml for an hour,
free-running, through the runner (supervisor, writer, guardian, loop: the real processes). The
backend is the simulated plant plus two pieces of evidence a test can read from outside:

- AO_FILE: 8 bytes, the float64 of the last voltage commanded to the DAQ's AO (as a real AO holds its
  last value when the process that wrote it dies);
- EVIDENCE_FILE: one line per ``emergency_stop`` call: ``<pid> <sid> <CLOCK_MONOTONIC ns>``, and the
  AO set to 0.0, as the rig's emergency stop does.

Prints the run's end reason and exits with the run's exit code.
"""

from __future__ import annotations

import mmap
import os
import sys
import time
from pathlib import Path

from ieap_rt.drivers.sim import SimBackend
from ieap_rt.experiment_config import load_experiment
from ieap_rt.runner import prepare_run, run_experiment

REPO = Path(__file__).resolve().parents[2]


def _ao_map(path: str) -> mmap.mmap:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    os.ftruncate(fd, 8)
    m = mmap.mmap(fd, 8)
    os.close(fd)
    return m


class EvidenceSim(SimBackend):
    """The simulated plant whose AO value and emergency stops can be seen from another process."""

    def arm(self) -> None:
        super().arm()
        ao = memoryview(_ao_map(os.environ["IEAP_TEST_AO"])).cast("d")
        send = self.write

        def write(ao_v: float) -> None:
            ao[0] = ao_v
            send(ao_v)

        self.write = write  # type: ignore[method-assign]

    @classmethod
    def emergency_stop(cls, setup, options) -> None:
        memoryview(_ao_map(os.environ["IEAP_TEST_AO"])).cast("d")[0] = 0.0
        with open(os.environ["IEAP_TEST_EVIDENCE"], "a") as fh:
            fh.write(f"{os.getpid()} {os.getsid(0)} {time.perf_counter_ns()}\n")


def main() -> int:
    out, ao, evidence = sys.argv[1:4]
    os.environ["IEAP_TEST_AO"] = ao
    os.environ["IEAP_TEST_EVIDENCE"] = evidence
    exp = load_experiment(REPO / "configs" / "hinf_ipmc2.yaml").with_changes(duration_s=3600.0)
    prep = prepare_run(exp, sim=True, seed=3, realtime=False)
    prep.backend_cls = EvidenceSim
    print("started", flush=True)
    res = run_experiment(prep, out_dir=Path(out), live=False)
    print(res.reason, flush=True)
    return res.exit_code


if __name__ == "__main__":
    sys.exit(main())
