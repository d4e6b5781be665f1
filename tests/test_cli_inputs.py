"""Bad command-line values and surroundings: one line naming the option, exit 2, nothing run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ieap_rt.cli import main

REPO = Path(__file__).resolve().parents[1]
CFG = str(REPO / "configs" / "hinf_ipmc2.yaml")


@pytest.mark.parametrize("args,key", [
    (["--seed", "-1"], "argument --seed: must be an integer from 0"),
    (["--seed", str(2**64)], "argument --seed: must be an integer from 0"),
    (["--seed", str(2**63)], "argument --seed: must be an integer from 0"),
    (["--seed", "1.5"], "argument --seed: expected an integer"),
    (["--out", ""], "--out: an empty path"),
    (["--out", "  "], "--out: an empty path"),
    (["--duration", "1e400"], "argument --duration: must be a finite number"),
    (["--duration", "nan"], "argument --duration: must be a finite number"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--view-port", "9999"], "--view-port without --view: no page is served"),  # a flag with no effect
    (["--view-host", "0.0.0.0"], "--view-host without --view"),
    (["--no-record", "--out", "x"], "--out with --no-record"),
])
def test_bad_run_option_is_one_line_and_exit_2(args, key, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["run", CFG, "--sim", *args]
    code = _exit_code(argv) if key.startswith(("argument", "unrecognized")) else main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("ieap-rt: error: ") and key in err, err
    assert not (tmp_path / "runs").exists(), "nothing ran"


def _exit_code(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as e:
        main(argv)
    return int(e.value.code)


def _shell(cmd: str, tmp_path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120, cwd=tmp_path)


def test_a_run_into_a_closed_pipe_runs_nothing_and_says_so(tmp_path):
    p = _shell(f"{sys.executable} -m ieap_rt.cli run {CFG} --sim --duration 0.2 | true; exit ${{PIPESTATUS[0]}}",
               tmp_path)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == "ieap-rt: error: stdout: closed (broken pipe): nothing was run"
    assert not list(tmp_path.glob("runs/*.h5"))


def test_a_run_with_stdout_closed_runs_nothing_and_says_so(tmp_path):
    p = _shell(f"{sys.executable} -m ieap_rt.cli run {CFG} --sim --duration 0.2 >&-", tmp_path)
    assert p.returncode == 2 and p.stderr.strip() == "ieap-rt: error: stdout: closed: nothing was run"


BOMB = ("backend:\n  options:\n    a: &a [x,x,x,x,x,x,x,x,x,x]\n    b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a,*a]\n"
        "    c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b,*b]\n    d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c,*c]\n"
        "    e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d,*d]\n    f: [*e,*e,*e,*e,*e,*e,*e,*e,*e,*e]\n")


@pytest.mark.parametrize("extra,key", [
    (BOMB, "an alias bomb"),
    ("x: &x [*x]\n", "a recursive alias"),
    ("duration_s: 1" + "0" * 400 + "\n", "duration_s: must be a finite number, got an integer of 401 digits"),
    ("realtime: {cpu: " + "9" * 30 + "}\n", "realtime.cpu: must be an integer of at most 2**63-1"),
    ("name: \"a\\0b\"\n", "name: must not contain a NUL byte"),
    ("name: ../../x\n", "name: '../../x' is a path, not a name"),
    ("name: " + "n" * 300 + "\n", "name: a name of 300 characters is too long"),
    ("record: {ring_s: 1.0e12}\n", "record.ring_s: "),
    ("duration_s: 1.0e300\n", "duration_s: 1e+300 s at 10000 Hz is more than"),
    ("reference: {kind: sine, frequency_hz: 5000}\n", "reference.frequency_hz: 5000 Hz is at or too near the Nyquist"),
    ("reference: {kind: sine, frequency_hz: 3000}\n", "reference.frequency_hz: 3000 Hz cannot be played"),
    ("reference: {kind: sine, frequency_hz: 0.001}\n", "reference.frequency_hz: 0.001 Hz is far below"),
    ("reference: {kind: step, amplitude_mm: 1000}\n", "reference.amplitude_mm: a reference of 1000 mm is at or beyond"),
    ("reference: {kind: step, amplitude_mm: 9}\n", "reference.amplitude_mm: 9 mm cannot be reached"),
    ("controller: {type: hinf, hinf: {we: {m: 1.000001, wb_rad_s: 1.0e-6, a: 1.0e-12}}}\n",
     "controller.hinf.we: W_e has a pole on the imaginary axis"),
])
def test_check_refuses_each_bad_input_class_in_one_line(extra, key, tmp_path, capsys):
    base = "material: ipmc2\n" + ("" if extra.startswith("controller") else "controller: {type: hinf}\n")
    p = tmp_path / "bad.yaml"
    p.write_text(base + extra)
    code = main(["check", str(p)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith(f"ieap-rt: error: {p}: ") and key in err, err


@pytest.mark.parametrize("path,kind", [("/dev/zero", "a character device"), ("/dev/urandom", "a character device")])
def test_check_never_reads_a_device(path, kind, capsys):
    assert main(["check", path]) == 2
    assert capsys.readouterr().err == f"ieap-rt: error: {path}: is {kind}, expected a YAML file\n"


def test_check_never_waits_on_a_fifo(tmp_path, capsys):
    fifo = tmp_path / "cfg.yaml"
    os.mkfifo(fifo)
    assert main(["check", str(fifo)]) == 2
    assert "is a FIFO (named pipe)" in capsys.readouterr().err


def test_a_material_whose_model_is_singular_names_the_key(tmp_path, capsys):
    text = (REPO / "configs" / "materials" / "ipmc3.yaml").read_text()
    lines = [("surface_resistance_ohm: 1.0e300" if ln.startswith("surface_resistance_ohm:") else ln)
             for ln in text.splitlines()]
    p = tmp_path / "mat.yaml"
    p.write_text("\n".join(lines) + "\n")
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{p}: surface_resistance_ohm: 1e+300 makes the model unusable" in err, err
