"""Files are never destroyed and never hang a reader: damaged and crafted run files are one line."""

from __future__ import annotations

import os
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from ieap_rt.cli import main
from ieap_rt.datalog import RunFileWriter
from ieap_rt.design.artifact import ControllerArtifact, check_target, save_artifact
from ieap_rt.errors import ArtifactError

from ._synth import controller, expected, meta

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def run_file(tmp_path):
    p = tmp_path / "run.h5"
    rf = RunFileWriter(p, meta(), controller(), None, flush_s=0.05)
    rf.append(expected(0, 40_000))
    rf.finish("completed", 3.9999, 0)
    return p


def _info(path, capsys) -> tuple[int, str]:
    t0 = time.monotonic()
    code = main(["info", str(path)])
    assert time.monotonic() - t0 < 60, "a hang guard, not a timing test"
    return code, capsys.readouterr().err


@pytest.mark.parametrize("keep", [4096, 20_000, 200_000])
def test_a_truncated_run_file_is_one_line_and_exit_2(run_file, keep, capsys):
    with open(run_file, "r+b") as fh:
        fh.truncate(keep)
    code, err = _info(run_file, capsys)
    assert code == 2 and err.count("\n") == 1 and str(run_file) in err, err


@pytest.mark.parametrize("key,value", [("rate_hz", "fast"), ("rate_hz", -1.0), ("late_samples", np.arange(3)),
                                       ("end_reason", 7), ("material", np.zeros(2)), ("seed", "x")])
def test_crafted_attributes_are_one_line(run_file, key, value, capsys):
    with h5py.File(run_file, "r+") as f:
        f.attrs[key] = value
    code, err = _info(run_file, capsys)
    assert code == 2 and err.count("\n") == 1 and f"attribute {key}" in err, err


def test_a_rate_beyond_any_config_is_one_line_for_report_too(run_file, capsys, tmp_path):
    """rate_hz 1e308 (finite, > 0) overflowed report's sample counts (exit 3): refused as crafted."""
    with h5py.File(run_file, "r+") as f:
        f.attrs["rate_hz"] = 1e308
    for argv in (["info", str(run_file)], ["report", str(run_file), "--out", str(tmp_path / "rep")]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "attribute rate_hz" in err and "<= 100000" in err, err
    assert not (tmp_path / "rep").exists() or not list((tmp_path / "rep").iterdir())


def test_a_crafted_dataset_is_one_line(run_file, capsys):
    with h5py.File(run_file, "r+") as f:
        del f["samples/u_v"]
        f["samples/u_v"] = np.zeros((3, 3))
    code, err = _info(run_file, capsys)
    assert code == 2 and "samples/u_v" in err and err.count("\n") == 1, err


def _artifact() -> ControllerArtifact:
    return ControllerArtifact(A=np.array([[0.5]]), B=np.array([[1.0]]), C=np.array([[1.0]]), D=np.array([[0.0]]),
                              L=np.zeros((1, 1)), dt_s=1e-4, kind="pi", material="ipmc2", report="")


def test_design_out_never_replaces_a_device_or_a_fifo(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "elsewhere.npz")
    for target, kind in ((fifo, "a FIFO"), (tmp_path, "a directory"), (link, "a symbolic link")):
        with pytest.raises(ArtifactError, match=kind):
            save_artifact(_artifact(), target)
    assert fifo.is_fifo() and link.is_symlink() and not (tmp_path / "elsewhere.npz").exists()
    with pytest.raises(ArtifactError, match="a character device"):
        check_target("/dev/null")
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")
    out = save_artifact(_artifact(), tmp_path / "new.npz")  # a new path, and then a regular file: fine
    save_artifact(_artifact(), out)
    assert out.is_file() and not list(tmp_path.glob(".*.tmp"))


def test_design_out_never_replaces_a_file_that_is_not_an_artifact(tmp_path, capsys):
    """`design cfg.yaml --out cfg.yaml` (or a material, a CSV) is refused before the design, the file kept."""
    cfg = tmp_path / "c.yaml"
    text = (REPO / "configs" / "pi_ipmc2.yaml").read_text()
    cfg.write_text(text)
    code = main(["design", str(cfg), "--out", str(cfg)])
    err = capsys.readouterr().err
    assert code == 2 and "not a controller artifact" in err and err.count("\n") == 1, err
    assert cfg.read_text() == text
    with pytest.raises(ArtifactError, match="not a controller artifact"):
        save_artifact(_artifact(), cfg)
    assert cfg.read_text() == text


def test_design_command_refuses_before_designing(tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    code = main(["design", str(REPO / "configs" / "pi_ipmc2.yaml"), "--out", str(fifo)])
    err = capsys.readouterr().err
    assert code == 2 and "a FIFO, not a regular file" in err and err.count("\n") == 1
    assert fifo.is_fifo()
