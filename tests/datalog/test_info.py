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


def _lines(path):
    out = io.StringIO()
    info_command(str(path), out=out)
    return {line[:13].strip(): line[13:] for line in out.getvalue().splitlines()}


def test_feedforward_and_learning_are_summarized(tmp_path):
    """The feedforward attribute (how its table was built) and the /learning group (docs/runfile.md)."""
    import json

    from ieap_rt.datalog.learned import write_learning
    from ieap_rt.runner.learner import VERDICTS

    ff = {"method": "u_ff = W r advanced", "order": 4, "delay_s": 0.0122, "peak_v": 2.687, "need_v": 2.459}
    path = tmp_path / "r.h5"
    w = RunFileWriter(path, meta(feedforward=json.dumps(ff)), controller(), None)
    w.append(expected(0, 20_000))
    w.finish("completed", 1.9999, 0)
    lines = _lines(path)
    assert lines["feedforward"] == "on: Bessel order 4, preview 12.2 ms, table peak 2.687 V (the reference needs 2.459 V)"
    assert "learning" not in lines  # no /learning group: no line

    rms = np.linspace(5e-5, 1.5e-5, 14)
    rms[12] = 1.9e-5
    verdict = np.array([0] * 12 + [1, 3])  # 12 learned, 1 grew, 1 not used
    legend = ", ".join(f"{c}={name}" for c, name in VERDICTS.items())
    write_learning(path, {"table_v": np.zeros(100), "start_sample": np.arange(14) * 100, "rms_m": rms,
                          "rms_laser_m": rms, "verdict": verdict, "gain": [0.5] * 12 + [0.25, 0.25],
                          "table_id": np.arange(14)}, {"verdicts": legend, "key": {}})
    lines = _lines(path)
    names = {c: n for c, n in VERDICTS.items()}
    assert lines["learning"] == (
        f"14 periods (12 {names[0]}, 1 {names[1]}, 1 {names[3]}), gain now 0.25; ref - laser per period from the "
        f"10th: mean {rms[9:].mean() * 1e3:.4f} mm, worst {rms[9:].max() * 1e3:.4f} mm")
    # with the curve learned (its line recorded), its c
    write_learning(path, {"table_v": np.zeros(100), "verdict": verdict, "gain": [0.5] * 14},
                   {"verdicts": legend, "key": {}, "good_curve_c": 0.04883, "curve": "curve: u = v + c (1 - Q)[v^3] ..."})
    assert _lines(path)["learning"] == f"14 periods (12 {names[0]}, 1 {names[1]}, 1 {names[3]}), gain now 0.5, curve c 0.04883/V^2"
    write_learning(path, {"table_v": np.zeros(100), "verdict": verdict, "gain": [0.5] * 14},
                   {"verdicts": legend, "key": {}, "good_curve_c": 0.0, "curve": "curve: not learned: ..."})
    assert "curve" not in _lines(path)["learning"]


def test_feedforward_off_and_absent(tmp_path):
    import json

    for attrs, want in (({"feedforward": json.dumps({"enabled": False})}, "off"), ({}, "- (not recorded)")):
        path = tmp_path / f"r{len(attrs)}.h5"
        w = RunFileWriter(path, meta(**attrs), controller(), None)
        w.append(expected(0, 1000))
        w.finish("completed", 0.0999, 0)
        assert _lines(path)["feedforward"] == want


def test_a_crafted_learning_group_is_one_line_not_a_traceback(tmp_path):
    import h5py

    path = tmp_path / "r.h5"
    w = RunFileWriter(path, meta(), controller(), None)
    w.append(expected(0, 1000))
    w.finish("completed", 0.0999, 0)
    with h5py.File(path, "a") as f:
        g = f.create_group("learning")
        g["verdict"] = np.array([b"x", b"y"])
        g["gain"] = 0.5
    assert _lines(path)["learning"] == "- (the /learning group is unreadable)"
    with h5py.File(path, "a") as f:  # a group where a dataset belongs: the same line (it was an internal TypeError)
        del f["learning"]["verdict"]
        f["learning"].create_group("verdict")
    assert _lines(path)["learning"] == "- (the /learning group is unreadable)"
