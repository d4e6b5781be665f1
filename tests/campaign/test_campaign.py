"""``ieap-rt campaign`` for real: simulated runs in parallel processes, a run aborted by the watchdog,
a run that fails at setup, the report and campaign.json, --resume and --force, and bad inputs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from ieap_rt.cli import main
from ieap_rt.datalog import open_run

BASE = """\
material: ipmc2
controller: {type: pi}
feedback: laser
watchdog: {saturation_window_s: 0.3}
"""
CAMPAIGN = """\
name: t
base: base.yaml
matrix:
  - feedbacks: [laser]
    references:
      big_step: {duration_s: 2, reference: {kind: step, amplitude_mm: 5.0, start_s: 0.1}, feedforward: {accept_saturation: true}}
      sine_1hz: {duration_s: 1.2, reference: {kind: sine, amplitude_mm: 0.5, frequency_hz: 1.0, start_s: 0}}
  - controllers: [pi]
    axes: {controller.path: [missing.npz]}
    references:
      step: {duration_s: 1, reference: {kind: step}}
"""


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A directory with the campaign files; also the working directory of the campaign's commands."""
    d = tmp_path_factory.mktemp("campaign")
    (d / "base.yaml").write_text(BASE)
    (d / "t.yaml").write_text(CAMPAIGN)
    return d


@pytest.fixture(scope="module")
def ran(work: Path):
    """The campaign, run once for the module."""
    mp = pytest.MonkeyPatch()
    mp.chdir(work)
    try:
        code = main(["campaign", "t.yaml", "--sim", "--jobs", "2", "--out", "out"])
    finally:
        mp.undo()
    return code, work / "out"


def _cli(work: Path, capsys, *args: str) -> tuple[int, str, str]:
    mp = pytest.MonkeyPatch()
    mp.chdir(work)
    try:
        code = main(list(args))
    finally:
        mp.undo()
    out, err = capsys.readouterr()
    return code, out, err


def test_campaign_writes_its_report_with_a_setup_failure_and_an_aborted_run(ran) -> None:
    code, out = ran
    assert code == 0
    data = json.loads((out / "campaign.json").read_text())
    runs = {r["label"]: r for r in data["runs"]}
    assert set(runs) == {"pi_ipmc2_laser_big_step", "pi_ipmc2_laser_sine_1hz",
                         "pi_ipmc2_laser_step_controller.path=missing.npz"}
    failed = runs["pi_ipmc2_laser_step_controller.path=missing.npz"]
    assert failed["status"] == "setup-failed" and "missing.npz" in failed["reason"]
    big = runs["pi_ipmc2_laser_big_step"]
    assert big["end_reason"] == "watchdog:saturation" and big["kind"] == "step"
    with open_run(big["file"]) as r:  # the abort time is the watchdog's trip, as the file says
        assert big["metrics"]["aborted_at_s"] == pytest.approx(r.meta["trip_t_s"], abs=1e-4)
    assert big["marks"]["ts_s"] == "b" and big["metrics"]["ts_s"] is None
    sine = runs["pi_ipmc2_laser_sine_1hz"]
    assert sine["end_reason"] == "completed" and sine["metrics"]["amplitude_pct"] > 50
    assert sine["plant_profile"]
    md = (out / "report.md").read_text()
    assert "### Table 2" in md and "### Table 4 — sine tracking, 1 Hz" in md
    # ours beside the paper's: PI / laser / #2 in Table 4 at 1 Hz is 113 % amplitude, -4.70 deg
    row = next(line for line in md.splitlines() if line.startswith("| PI | laser | amplitude"))
    assert "(113)" in row
    assert "aborted at" in md and "setup failed" in md and "missing.npz" in md
    assert "simulated plant, profile" in md
    assert (out / "figures" / "fig10_step_error.png").stat().st_size > 1000


def test_report_of_a_run_aborted_by_the_watchdog(ran, work, capsys) -> None:
    _, out = ran
    f = next((out / "runs" / "pi_ipmc2_laser_big_step").glob("*.h5"))
    code, text, _ = _cli(work, capsys, "report", str(f), "--json")
    assert code == 0
    (obj,) = json.loads(text)
    assert obj["run"] == str(f) and obj["kind"] == "step" and obj["end_reason"] == "watchdog:saturation"
    assert list(obj["metrics"])[:5] == ["td_s", "tr_s", "tp_s", "po_pct", "ts_s"]
    with open_run(f) as r:
        trip = r.meta["trip_t_s"]
    assert obj["metrics"]["aborted_at_s"] == pytest.approx(trip, abs=1e-4)
    code, text, _ = _cli(work, capsys, "report", str(f), "--out", str(work / "rep"))
    assert code == 0 and f"aborted at {trip:.3g} s (watchdog:saturation)" in text


def test_an_earlier_campaign_is_never_overwritten_without_resume_or_force(ran, work, capsys) -> None:
    _, out = ran
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    code, _, err = _cli(work, capsys, "campaign", "t.yaml", "--sim", "--out", "out")
    assert code == 2 and err.count("\n") == 1 and "--resume" in err and "--force" in err
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before
    # --resume: the finished runs are not run again (their files stay the only ones), the report is rewritten
    code, _, _ = _cli(work, capsys, "campaign", "t.yaml", "--sim", "--out", "out", "--resume")
    assert code == 0
    assert len(list((out / "runs" / "pi_ipmc2_laser_sine_1hz").glob("*.h5"))) == 1
    data = json.loads((out / "campaign.json").read_text())
    assert {r["label"]: r["resumed"] for r in data["runs"]}["pi_ipmc2_laser_sine_1hz"] is True


BAD = [
    ("matrix: []", "t.yaml: matrix: empty: no experiment to run"),
    ("matrix: [{materials: [ipmc9], references: {s: {duration_s: 1, reference: {kind: step}}}}]",
     "t.yaml: matrix[0].materials: unknown material 'ipmc9'"),
    ("matrix: [{controllers: [lqg], references: {s: {duration_s: 1, reference: {kind: step}}}}]",
     "t.yaml: matrix[0].controllers: unknown controller 'lqg'"),
    ("matrix: [{references: {}}]", "t.yaml: matrix[0].references: empty"),
    ("matrix: [{references: {s: {duration_s: 1, reference: {kind: stp}}}}]",
     "t.yaml: matrix[0].references.s.reference.kind: unknown reference kind 'stp'"),
    ("matrix: [{axes: {u_max_v: [99]}, references: {s: {duration_s: 1, reference: {kind: step}}}}]",
     "t.yaml: matrix[0]: run s/u_max_v=99: ../base.yaml: u_max_v: must be <= 20 V, got 99"),
    ("matrix: [{materials: [ipmc2, ipmc2], references: {s: {duration_s: 1, reference: {kind: step}}}}]",
     "is also in matrix[0]: labels must be unique"),
]


@pytest.mark.parametrize("matrix, message", BAD)
def test_bad_campaigns_are_one_line_and_exit_2(work, capsys, matrix: str, message: str) -> None:
    (work / "bad").mkdir(exist_ok=True)
    (work / "bad" / "t.yaml").write_text(f"base: ../base.yaml\n{matrix}\n")
    code, out, err = _cli(work / "bad", capsys, "campaign", "t.yaml", "--sim", "--out", "o")
    assert code == 2, err
    assert err.startswith("ieap-rt: error: ") and err.count("\n") == 1
    assert message in err
    assert not (work / "bad" / "o").exists()


@pytest.mark.parametrize("what", ["directory", "not-a-run", "missing"])
def test_report_refuses_what_is_not_a_run_file(work, capsys, what: str) -> None:
    path = {"directory": work, "not-a-run": work / "base.yaml", "missing": work / "nope.h5"}[what]
    code, _, err = _cli(work, capsys, "report", str(path))
    assert code == 2 and err.startswith("ieap-rt: error: ") and err.count("\n") == 1


def test_no_nan_in_campaign_json(ran) -> None:
    _, out = ran
    text = (out / "campaign.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    for r in json.loads(text)["runs"]:
        for v in r["metrics"].values():
            assert not (isinstance(v, float) and not math.isfinite(v))


def test_rig_runs_go_one_after_another_with_the_pause(ran, work, capsys) -> None:
    """Without --sim the runs are paced and serial, ``pause_s`` apart (the sim plugin named as the rig's
    backend stands in for the rig: the same path, paced by the clock); ``--jobs`` there has no effect, so it is refused."""
    d = work / "rig"  # in the module's working directory: its cached PI design is reused
    d.mkdir()
    (d / "base.yaml").write_text(BASE + "backend: {driver: sim}\n")
    (d / "r.yaml").write_text(
        "base: base.yaml\npause_s: 0.6\nmatrix:\n  - controllers: [pi]\n    axes: {controller.path: [a.npz]}\n"
        "    references: {s: {duration_s: 0.2, reference: {kind: step, start_s: 0.05}}}\n"
        "  - references:\n      one: {duration_s: 0.2, reference: {kind: step, amplitude_mm: 0.2, start_s: 0.05}}\n"
        "      two: {duration_s: 0.2, reference: {kind: step, amplitude_mm: 0.3, start_s: 0.05}}\n")
    code, out, err = _cli(work, capsys, "campaign", "rig/r.yaml", "--out", "rig/o", "--jobs", "4")
    assert code == 2 and "--jobs 4: only with --sim" in err and not (d / "o").exists()  # no effect on the rig
    code, out, _ = _cli(work, capsys, "campaign", "rig/r.yaml", "--out", "rig/o")
    assert code == 0 and "on the rig, one at a time, 0.6 s pause" in out
    runs = json.loads((d / "o" / "campaign.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["setup-failed", "done", "done"]
    (a, b) = runs[1:]
    assert b["started_unix"] >= a["ended_unix"] + 0.6 - 0.05  # serial, with the pause between
    assert "the rig" in (d / "o" / "report.md").read_text()


def test_report_on_a_file_cut_short_by_a_kill(ran, work, capsys, tmp_path) -> None:
    """A file without its end attributes (what a kill leaves: samples up to the last flush) reports
    what it holds, as unfinished."""
    import shutil

    import h5py

    _, out = ran
    src = next((out / "runs" / "pi_ipmc2_laser_sine_1hz").glob("*.h5"))
    f = tmp_path / "killed.h5"
    shutil.copy(src, f)
    with h5py.File(f, "r+") as h:
        for k in ("end_reason", "end_t_s", "late_samples", "trip_t_s"):
            if k in h.attrs:
                del h.attrs[k]
        n = h["samples/t_s"].shape[0]
        for name in h["samples"]:
            h["samples"][name].resize((n - 1000,))  # the last 0.1 s never reached the disk
    code, text, _ = _cli(work, capsys, "report", str(f), "--json")
    assert code == 0
    (obj,) = json.loads(text)
    assert obj["end_reason"] is None and obj["kind"] == "sine"
    assert obj["metrics"]["aborted_at_s"] == pytest.approx((n - 1000) / 10_000.0)
    assert obj["metrics"]["amplitude_pct"] > 50
    code, text, _ = _cli(work, capsys, "report", str(f), "--out", str(tmp_path / "r"))
    assert "unfinished (no end reason: killed?)" in text


def test_force_replaces_an_earlier_campaign(ran, work, capsys) -> None:
    _, out = ran
    other = work / "forced"
    shutil_copy = __import__("shutil").copytree
    shutil_copy(out, other)
    stale = other / "runs" / "stale_label"
    stale.mkdir()
    code, _, _ = _cli(work, capsys, "campaign", "t.yaml", "--sim", "--out", "forced", "--force",
                      "--only", "*_sine_1hz")
    assert code == 0
    assert not stale.exists()  # the earlier campaign's run files are gone
    data = json.loads((other / "campaign.json").read_text())
    assert [r["label"] for r in data["runs"]] == ["pi_ipmc2_laser_sine_1hz"] and not data["runs"][0]["resumed"]


def test_resume_runs_again_what_was_interrupted(ran, tmp_path) -> None:
    """A run file that ended 'interrupted' (Ctrl-C) is not a result: --resume runs it again; a watchdog's
    stop is a result (the material's behaviour) and is kept."""
    import shutil

    import h5py

    from ieap_rt.campaign.runner import finished_file

    _, out = ran
    for label, reason, kept in (("a", "interrupted", False), ("b", "watchdog:saturation", True),
                                ("c", "error:recorder: disk full", False), ("d", "completed", True)):
        d = tmp_path / "runs" / label
        d.mkdir(parents=True)
        f = d / "x.h5"
        shutil.copy(next((out / "runs" / "pi_ipmc2_laser_sine_1hz").glob("*.h5")), f)
        with h5py.File(f, "r+") as h:
            h.attrs["end_reason"] = reason
        assert (finished_file(tmp_path, label) == f) is kept, reason


def test_the_report_says_which_sample_sets_ran_on_which_plant() -> None:
    from types import SimpleNamespace as NS

    from ieap_rt.campaign.tables import plant_profiles

    def item(material, plant):
        return NS(run=NS(material=material)), (None if plant is None else NS(plant_profile=plant))

    rig1, rig2 = "rig (mismatch freq 0.9 gain 0.8)", "rig (mismatch freq 0.9 gain 1.2)"
    items = [item("cpc1", rig1), item("ipmc3", rig2), item("configs/ipmc2.yaml", rig2), item("ipmc2", None)]
    assert plant_profiles(items) == [f"{rig1} for cpc1", f"{rig2} for ipmc2, ipmc3"]
    assert plant_profiles(items[1:]) == [rig2]  # one plant: nothing to tell apart


def test_a_reference_entrys_learning_is_named_in_its_tables(work, capsys) -> None:
    """A reference entry may hold a feedforward section (docs/tracking.md); one that learns across periods
    is captioned as the learning axis is (`..., feedforward.learning = True`): its figures were shown as
    if the model's feedforward alone gave them."""
    d = work / "entry_learns"
    d.mkdir()
    (d / "base.yaml").write_text(BASE)
    (d / "c.yaml").write_text(
        "base: base.yaml\nmatrix:\n  - references:\n"
        "      s: {duration_s: 2.2, reference: {kind: sine, amplitude_mm: 0.5, frequency_hz: 3.0, start_s: 0.0},"
        " feedforward: {learning: true}}\n"
        "      t: {duration_s: 0.4, reference: {kind: sine, amplitude_mm: 0.5, frequency_hz: 3.0, start_s: 0.0}}\n")
    code, _, err = _cli(work, capsys, "campaign", "entry_learns/c.yaml", "--sim", "--out", "entry_learns/o")
    assert code == 0, err
    md = (d / "o" / "report.md").read_text()
    assert "(`s`, feedforward.learning = True)" in md and "(`t`)" in md, md
