"""A campaign never destroys or adopts what is not its own, and stops as it says: ``--resume`` adopts
only run files made from the same config and seed, another campaign's directory is refused, one
campaign at a time holds ``--out`` (a lock naming its holder), bad options are one line before
anything runs, and a signal stops the run in progress safely (recorded with that signal), writes
the report of what ran and exits 128 + the signal's number."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ieap_rt.campaign.command import LOCK
from ieap_rt.cli import main
from ieap_rt.datalog import open_run
from ieap_rt.errors import DriverError

BASE = """\
material: ipmc2
controller: {type: pi}
feedback: laser
"""


def _campaign(name: str = "g", d1: float = 1.0, d2: float = 1.0, seed: int = 1, ref_name: str = "a") -> str:
    return f"""\
name: {name}
base: base.yaml
seed: {seed}
matrix:
  - feedbacks: [laser]
    references:
      {ref_name}: {{duration_s: {d1}, reference: {{kind: step, amplitude_mm: 0.5, start_s: 0.1}}}}
      b: {{duration_s: {d2}, reference: {{kind: step, amplitude_mm: 0.4, start_s: 0.1}}}}
"""


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("guards")
    (d / "base.yaml").write_text(BASE)
    (d / "g.yaml").write_text(_campaign())
    return d


def _cli(work: Path, capsys, *args: str) -> tuple[int, str, str]:
    mp = pytest.MonkeyPatch()
    mp.chdir(work)
    try:
        code = main(list(args))
    except SystemExit as exc:  # argparse's refusals
        code = int(exc.code or 0)
    finally:
        mp.undo()
    out, err = capsys.readouterr()
    return code, out, err


def _files(d: Path) -> dict[Path, tuple[int, bytes | None]]:
    return {p: (p.stat().st_mtime_ns, p.read_bytes() if p.stat().st_size < 1 << 16 else None)
            for p in d.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def ran(work: Path) -> Path:
    mp = pytest.MonkeyPatch()
    mp.chdir(work)
    try:
        assert main(["campaign", "g.yaml", "--sim", "--jobs", "2", "--out", "out"]) == 0
    finally:
        mp.undo()
    return work / "out"


@pytest.mark.parametrize("args,words", [
    (["--sim", "--profile", "bogus"], ["--profile", "bogus"]),
    (["--profile", "rig"], ["--profile", "--sim"]),
    (["--sim", "--resume", "--force"], ["--resume", "--force"]),
    (["--sim", "--out", ""], ["--out"]),
    (["--jobs", "2"], ["--jobs", "--sim"]),  # on the rig the runs go one at a time: no effect
])
def test_bad_options_are_one_line_before_anything_runs(work, capsys, args, words) -> None:
    code, out, err = _cli(work, capsys, "campaign", "g.yaml", *args)
    assert code == 2 and err.count("\n") == 1 and all(w in err for w in words), err
    assert not (work / "runs" / "campaigns" / "g").exists() and "runs" not in out


def test_a_rig_campaign_without_the_rig_is_one_line_before_any_run(work, capsys, monkeypatch) -> None:
    """Without NI-DAQmx every run would be "setup-failed" and the campaign exit 0: refused once, first."""
    from ieap_rt.drivers.nidaq import RigBackend

    def missing(cls, setup, options):
        raise DriverError("backend nidaq: NI-DAQmx is not installed on this machine, or run with --sim")

    monkeypatch.setattr(RigBackend, "preflight", classmethod(missing))
    code, out, err = _cli(work, capsys, "campaign", "g.yaml", "--out", "rig-out")
    assert code == 2 and err.count("\n") == 1 and "NI-DAQmx" in err, err
    assert not (work / "rig-out").exists() and "runs" not in out


def test_a_bogus_plant_profile_in_the_file_is_one_line(work, capsys) -> None:
    (work / "p.yaml").write_text(_campaign("p").replace("seed: 1", "seed: 1\nplant_profile: rigg"))
    code, _, err = _cli(work, capsys, "campaign", "p.yaml", "--sim", "--out", "p-out")
    assert code == 2 and err.count("\n") == 1 and "p.yaml" in err and "rigg" in err, err
    assert not (work / "p-out").exists()


@pytest.mark.parametrize("axis, words", [
    ("name: [x, y]", ["axes.name", "label"]),
    ("record.out_dir: [x]", ["axes.record.out_dir", "--out"]),
    ("duration_s: [2, 3]", ["axes.duration_s", "references' duration_s"]),
    ("feedback: [ieap]", ["axes.feedback", "feedbacks"]),  # the block has feedbacks
    ("reference: [constant]", ["axes.reference", "references"]),
    ("estimator: [{kind: observer}]", ["axes.estimator", "not a single value"]),  # (was exit 3 after the runs)
    ("estimator.leak_hz: [[0.1, 0.2]]", ["axes.estimator.leak_hz", "not a single value"]),
])
def test_an_axis_without_effect_is_refused_at_load(work, capsys, axis, words) -> None:
    """A further axis the block's own axes (or the campaign) set after it changes no run."""
    (work / "ax.yaml").write_text(_campaign("ax") + f"    axes:\n      {axis}\n")
    code, _, err = _cli(work, capsys, "campaign", "ax.yaml", "--sim", "--out", "ax-out")
    assert code == 2 and err.count("\n") == 1 and "ax.yaml" in err and all(w in err for w in words), err
    assert not (work / "ax-out").exists()


def test_a_feedforward_axis_over_an_entrys_feedforward_and_a_pause_beyond_a_day_are_refused(work, capsys) -> None:
    text = _campaign("ff").replace("start_s: 0.1}}", "start_s: 0.1}, feedforward: {accept_saturation: true}}", 1)
    assert "accept_saturation" in text
    (work / "ff.yaml").write_text(text + "    axes:\n      feedforward: [false]\n")
    code, _, err = _cli(work, capsys, "campaign", "ff.yaml", "--sim", "--out", "ff-out")
    assert code == 2 and err.count("\n") == 1 and "axes.feedforward" in err and "reference entry" in err, err
    (work / "pz.yaml").write_text(_campaign("pz").replace("seed: 1", "seed: 1\npause_s: 1.0e+308"))
    code, _, err = _cli(work, capsys, "campaign", "pz.yaml", "--sim", "--out", "pz-out")
    assert code == 2 and err.count("\n") == 1 and "pause_s" in err, err
    assert not (work / "ff-out").exists() and not (work / "pz-out").exists()


@pytest.mark.parametrize(("record", "key"), [("{enabled: false}", "record.enabled"),
                                             ("{out_dir: elsewhere}", "record.out_dir"),
                                             ("{out_dir: runs}", "record.out_dir")])  # written at its default
def test_a_base_whose_record_section_has_no_effect_is_refused(work, capsys, record, key) -> None:
    """A campaign records every run under its --out: a base that says record.enabled: false, or names
    another directory for its run files, is refused, not ignored."""
    (work / "norec.yaml").write_text(BASE + f"record: {record}\n")
    (work / "nr.yaml").write_text(_campaign("nr").replace("base: base.yaml", "base: norec.yaml"))
    code, _, err = _cli(work, capsys, "campaign", "nr.yaml", "--sim", "--out", "nr-out")
    assert code == 2 and err.count("\n") == 1 and key in err and "norec.yaml" in err, err
    assert not (work / "nr-out").exists() and not (work / "elsewhere").exists()


@pytest.mark.parametrize("which", ["label", "name"])
def test_names_too_long_for_a_file_are_refused_at_load(work, capsys, which) -> None:
    long = "x" * 300
    text = _campaign(ref_name=long) if which == "label" else _campaign(name=long)
    (work / "long.yaml").write_text(text)
    code, _, err = _cli(work, capsys, "campaign", "long.yaml", "--sim", "--out", "long-out")
    assert code == 2 and err.count("\n") == 1 and "too long" in err and "long.yaml" in err, err
    assert not (work / "long-out").exists()


def test_another_campaigns_directory_is_refused_even_with_resume_or_force(work, ran, capsys) -> None:
    (work / "other.yaml").write_text(_campaign("other"))
    before = _files(ran)
    for flag in ("--resume", "--force", None):
        code, _, err = _cli(work, capsys, "campaign", "other.yaml", "--sim", "--out", "out", *([flag] if flag else []))
        assert code == 2 and err.count("\n") == 1 and "belongs to campaign 'g'" in err, err
    assert _files(ran) == before


def test_a_second_campaign_on_one_out_is_refused_naming_the_holder(work, ran, capsys) -> None:
    fd = os.open(ran / LOCK, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.ftruncate(fd, 0)
        os.write(fd, b"campaign g, pid 4242 on labpc, since 2026-12-18T06:00:00Z\n")
        before = _files(ran)
        code, _, err = _cli(work, capsys, "campaign", "g.yaml", "--sim", "--out", "out", "--resume")
        assert code == 2 and err.count("\n") == 1 and "in use" in err and "pid 4242 on labpc" in err, err
        assert _files(ran) == before
    finally:
        os.close(fd)


def test_resume_adopts_only_runs_made_from_the_same_config(work, ran, capsys) -> None:
    first = {r["label"]: r for r in json.loads((ran / "campaign.json").read_text())["runs"]}
    # run b's duration changes: its 1 s file must not stand in for the 1.5 s run; run a is the same
    (work / "g.yaml").write_text(_campaign(d2=1.5))
    try:
        code, _, err = _cli(work, capsys, "campaign", "g.yaml", "--sim", "--out", "out", "--resume")
        assert code == 0, err
        runs = {r["label"]: r for r in json.loads((ran / "campaign.json").read_text())["runs"]}
        a, b = runs["pi_ipmc2_laser_a"], runs["pi_ipmc2_laser_b"]
        assert a["resumed"] and a["file"] == first["pi_ipmc2_laser_a"]["file"]
        assert not b["resumed"] and b["file"] != first["pi_ipmc2_laser_b"]["file"]
        assert any("another config" in n for n in b["setup_notes"]), b["setup_notes"]
        with open_run(b["file"]) as r:
            assert r.n_samples == 15_000
        # a new seed is another simulated run too
        (work / "g.yaml").write_text(_campaign(d2=1.5, seed=2))
        code, _, err = _cli(work, capsys, "campaign", "g.yaml", "--sim", "--out", "out", "--resume", "--only", "*_a")
        assert code == 0, err
        (a2,) = json.loads((ran / "campaign.json").read_text())["runs"]
        assert not a2["resumed"] and a2["file"] != a["file"]
    finally:
        (work / "g.yaml").write_text(_campaign())


SIG_CAMPAIGN = """\
name: s
base: base.yaml
matrix:
  - feedbacks: [laser]
    references:
      long: {duration_s: 600, reference: {kind: step, amplitude_mm: 0.5, start_s: 0.1}}
      next: {duration_s: 1, reference: {kind: step, amplitude_mm: 0.4, start_s: 0.1}}
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_stops_the_run_safely_records_it_and_exits_with_its_code(work, tmp_path, sig) -> None:
    (work / "s.yaml").write_text(SIG_CAMPAIGN)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ieap_rt.cli", "campaign", "s.yaml", "--sim", "--jobs", "1",
                             "--out", str(out)], cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        t_end = time.monotonic() + 180
        while True:  # until the long run records
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < t_end, "the run did not start recording"
            files = list((out / "runs").glob("*/*.h5"))
            if files and files[0].stat().st_size > 200_000:
                break
            time.sleep(0.2)
        proc.send_signal(sig)  # to the campaign only: it passes the signal on
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + sig, err
    name = signal.Signals(sig).name
    assert f"stopped by {name}" in err, err
    want = "interrupted" if sig == signal.SIGINT else f"interrupted:{name}"
    runs = {r["label"]: r for r in json.loads((out / "campaign.json").read_text())["runs"]}
    long, nxt = runs["pi_ipmc2_laser_long"], runs["pi_ipmc2_laser_next"]
    assert long["status"] == "done" and long["end_reason"] == want, long
    assert nxt["status"] == "not-run" and name in nxt["reason"], nxt
    with open_run(long["file"]) as r:
        assert r.end_reason == want and r.n_samples < 600 * 10_000
        assert np.asarray(r["u_v"][r.n_samples - 1 :])[0] == 0.0  # stopped at 0 V
    assert (out / "report.md").is_file()


def test_an_unreachable_reference_is_refused_before_any_run(work, capsys) -> None:
    """A reference whose steady state needs more than u_max_v by the model (a 5 mm step on ipmc2: ~11.7 V
    for the level, level / G(0)) is refused by `campaign` as by `check` and `run`: one line naming the
    run and the voltage, exit 2, nothing run (it was that run 'setup-failed', the others ran, exit 0)."""
    text = _campaign("un").replace("amplitude_mm: 0.4", "amplitude_mm: 5.0")
    (work / "un.yaml").write_text(text)
    code, _, err = _cli(work, capsys, "campaign", "un.yaml", "--sim", "--out", "un-out")
    assert code == 2 and err.count("\n") == 1, err
    assert "run pi_ipmc2_laser_b" in err and "5 mm step needs" in err and "beyond u_max_v (3.5 V)" in err, err
    assert not (work / "un-out").exists()
    code, _, err = _cli(work, capsys, "check", "un.yaml")
    assert code == 2 and "run pi_ipmc2_laser_b" in err, err
    (work / "un_ok.yaml").write_text(text.replace("start_s: 0.1}}\n\"\"\"", "").replace(
        "amplitude_mm: 5.0, start_s: 0.1}}", "amplitude_mm: 5.0, start_s: 0.1}, feedforward: {accept_saturation: true}}"))
    assert "accept_saturation" in (work / "un_ok.yaml").read_text()
    code, _, err = _cli(work, capsys, "check", "un_ok.yaml")
    assert code == 0, err
