"""Bad command-line values and surroundings: one line naming the option, exit 2, nothing run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ieap_rt.cli import main

REPO = Path(__file__).resolve().parents[1]
CFG = str(REPO / "configs" / "hinf_ipmc2.yaml")


@pytest.mark.parametrize("args,key", [
    (["--seed", "-1"], "--seed: must be an integer from 0"),
    (["--seed", str(2**64)], "--seed: must be an integer from 0"),
    (["--seed", str(2**63)], "--seed: must be an integer from 0"),
    (["--seed", "1.5"], "argument --seed: invalid int value"),
    (["--out", ""], "--out: an empty path"),
    (["--out", "  "], "--out: an empty path"),
    (["--duration", "1e400"], "--duration: must be a finite number"),
    (["--bogus"], "unrecognized arguments: --bogus"),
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
