"""Amending a run file whose writer was killed: HDF5's own checksum is the truth for lookup3."""

from __future__ import annotations

import os
import signal
import time

import h5py
import pytest

from ieap_rt.datalog import RunFileWriter, open_run
from ieap_rt.datalog.amend import amend_run_file, clear_open_flags, lookup3
from ieap_rt.errors import RecorderError

from ._synth import expected, meta


def test_lookup3_is_the_checksum_hdf5_wrote(tmp_path):
    for i in range(3):
        p = tmp_path / f"f{i}.h5"
        with h5py.File(p, "w", libver="latest") as f:
            f.attrs["x"] = "y" * i
        sb = p.read_bytes()[:48]
        assert sb[8] == 3 and lookup3(sb[:44]) == int.from_bytes(sb[44:48], "little")


def test_a_file_left_by_a_killed_writer_is_amended_and_keeps_its_samples(tmp_path):
    p = tmp_path / "run.h5"
    pid = os.fork()
    if pid == 0:  # the writer, killed while the file is open under SWMR
        try:
            rf = RunFileWriter(p, meta(), None, None, flush_s=0.05)
            rf.append(expected(0, 1500))
            rf.flush()
            time.sleep(60)
        finally:
            os._exit(1)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            with open_run(p) as run:
                if run.n_samples == 1500:
                    break
        except RecorderError:
            pass
        time.sleep(0.02)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    with pytest.raises(OSError):  # what HDF5 says without the amendment
        h5py.File(p, "r+")
    amend_run_file(p, {"guardian": "did things", "end_reason": "error:guardian: test"})
    with open_run(p) as run:
        assert run.end_reason == "error:guardian: test" and run.meta["guardian"] == "did things"
        assert run.n_samples == 1500
    assert clear_open_flags(p) is False  # closed cleanly by the amendment
    amend_run_file(p, {"end_reason": "other"}, only_missing=True)
    with open_run(p) as run:
        assert run.end_reason == "error:guardian: test"


def test_a_file_that_is_not_a_run_file_is_one_line(tmp_path):
    p = tmp_path / "x.h5"
    p.write_bytes(b"not hdf5 at all" * 10)
    with pytest.raises(RecorderError, match="superblock"):
        amend_run_file(p, {"a": "b"})
