"""``ieap-rt info RUN.h5``."""

from __future__ import annotations

import io
import math

import numpy as np

from ieap_rt.cli import main
from ieap_rt.datalog import RunFileWriter
from ieap_rt.datalog.info import info_command
from ieap_rt.shm.ring import CH, FLAG_LATE

from ._synth import controller, expected, meta


def _run_file(path, n=20_000, finish=True):
    w = RunFileWriter(path, meta(), controller(), None)
    w.append(expected(0, n))
    if finish:
        w.finish("watchdog:saturation", (n - 1) / 1e4, 42)
    else:
        w.close()
    return expected(0, n)


def test_summary_lines(tmp_path):
    exp = _run_file(tmp_path / "r.h5")
    out = io.StringIO()
    assert info_command(str(tmp_path / "r.h5"), out=out) == 0
    text = out.getvalue()
    lines = {line[:13].strip(): line[13:] for line in text.splitlines()}  # 13-column labels
    assert len(text.splitlines()) <= 20
    assert lines["config"] == "hinf_ipmc2" and lines["material"] == "ipmc2"
    assert lines["controller"] == "hinf" and lines["feedback"] == "laser"
    assert lines["duration"] == "2.000 s" and lines["samples"] == "20000"
    assert lines["end reason"].startswith("watchdog:saturation")
    assert lines["late samples"] == "42"
    rms_mm = math.sqrt(np.mean((exp[:, CH["ref_m"]] - exp[:, CH["laser_m"]]) ** 2)) * 1e3
    assert lines["RMS error"] == f"{rms_mm:.4f} mm (ref - laser)"
    assert lines["peak |u|"] == f"{np.abs(exp[:, CH['u_v']]).max():.3f} V"


def test_unfinished_run_says_so(tmp_path):
    exp = _run_file(tmp_path / "r.h5", finish=False)
    out = io.StringIO()
    info_command(str(tmp_path / "r.h5"), out=out)
    text = out.getvalue()
    assert "absent: the run did not finish" in text
    n_late = int(np.count_nonzero(exp[:, CH["flags"]].astype(int) & FLAG_LATE))
    assert f"absent ({n_late} samples flagged late)" in text


def test_cli_bad_path_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "t.h5").write_text("hello")
    for bad in (tmp_path / "missing.h5", tmp_path / "t.h5", tmp_path):
        assert main(["info", str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("ieap-rt: error: ") and str(bad) in err


def test_cli_prints_summary(tmp_path, capsys):
    _run_file(tmp_path / "r.h5")
    assert main(["info", str(tmp_path / "r.h5")]) == 0
    assert "watchdog:saturation" in capsys.readouterr().out
