"""The shipped campaign files: the paper's matrix, and the quick one with the same matrix."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from ieap_rt.campaign.config import load_campaign
from ieap_rt.checkcmd import describe

CAMPAIGNS = Path(__file__).resolve().parents[2] / "configs" / "campaigns"


def test_paper_campaign_is_the_papers_matrix() -> None:
    camp, runs = load_campaign(CAMPAIGNS / "paper.yaml")
    learning = [r for r in runs if r.cfg.feedforward.learning]
    short = [r for r in runs if "long" not in r.reference_name and not r.cfg.feedforward.learning]
    long = [r for r in runs if "long" in r.reference_name]
    assert len(short) == 3 * 2 * 2 * 8 == 96
    # and the H-inf laser sines of ipmc2 and ipmc3 again, learning across periods (30 s, as the paper's)
    assert sorted((r.material, r.controller, r.feedback, r.cfg.reference.frequency_hz, r.duration_s) for r in learning) == [
        (m, "hinf", "laser", f, 30.0) for m in ("ipmc2", "ipmc3") for f in (0.5, 1.0, 2.0, 3.0)]
    assert all(r.label.endswith("_feedforward.learning=True") for r in learning)
    assert Counter((r.material, r.controller, r.feedback) for r in short) == {
        (m, c, f): 8 for m in ("cpc1", "ipmc2", "ipmc3") for c in ("pi", "hinf") for f in ("laser", "ieap")}
    # Table 6: H-inf only, 1 Hz 1 mm, 2 h with the laser, 30 min with IEAP feedback
    assert sorted((r.material, r.feedback, r.duration_s) for r in long) == sorted(
        [(m, "laser", 7200.0) for m in ("cpc1", "ipmc2", "ipmc3")] + [(m, "ieap", 1800.0) for m in ("cpc1", "ipmc2", "ipmc3")])
    assert all(r.controller == "hinf" and r.cfg.reference.frequency_hz == 1.0 for r in long)
    steps = [r for r in short if r.cfg.reference.kind == "step"]
    assert {(r.duration_s, r.cfg.reference.amplitude_mm, r.cfg.reference.start_s) for r in steps} == {(15.0, 1.0, 0.5)}
    sines = {r.cfg.reference.frequency_hz for r in short if r.cfg.reference.kind == "sine"}
    assert sines == {0.5, 1.0, 2.0, 3.0}
    rnd = [r.cfg.reference for r in short if r.cfg.reference.kind == "random"]
    assert {ref.band_hz for ref in rnd} == {(0.1, 2.0), (0.1, 3.0), (0.1, 4.0)}
    assert len({ref.seed for ref in rnd}) == 1  # the same signals for every sample set
    # each run starts from the shipped config of its controller and material
    assert {r.design_name for r in runs if r not in learning} == {
        f"{c}_{m}" for c in ("pi", "hinf") for m in ("cpc1", "ipmc2", "ipmc3")}
    # the learning runs' controller is the same (designed again under the axis' own cache name)
    hinf = {r.material: r.cfg.controller for r in short if r.controller == "hinf"}
    assert all(r.cfg.controller == hinf[r.material] for r in learning)


def test_quick_campaign_has_the_same_matrix_shorter() -> None:
    _, paper = load_campaign(CAMPAIGNS / "paper.yaml")
    _, quick = load_campaign(CAMPAIGNS / "quick.yaml")
    key = lambda r: (r.material, r.controller, r.feedback, r.cfg.reference.kind, r.cfg.reference.frequency_hz,  # noqa: E731
                     r.cfg.reference.band_hz if r.cfg.reference.kind == "random" else None)
    short = lambda runs: sorted(key(r) for r in runs if "long" not in r.reference_name)  # noqa: E731
    assert short(quick) == short(paper)
    assert sum(r.duration_s for r in quick) < sum(r.duration_s for r in paper) / 20


@pytest.mark.parametrize("name", ["paper.yaml", "quick.yaml"])
def test_check_validates_a_campaign(name: str) -> None:
    text = describe(CAMPAIGNS / name)
    assert f"campaign '{name[:-5]}': 110 runs in " in text and "every run config validates" in text


def test_estimators_campaign_is_a_further_axis() -> None:
    _, runs = load_campaign(CAMPAIGNS / "estimators.yaml")
    assert len(runs) == 3 * 2 * 3 * 2
    assert {r.cfg.estimator.kind for r in runs} == {"inverse", "observer"}
    assert all(r.feedback == "ieap" for r in runs)
    assert {r.label for r in runs if r.material == "ipmc2" and r.controller == "hinf" and r.reference_name == "step"} == {
        "hinf_ipmc2_ieap_step_estimator.kind=inverse", "hinf_ipmc2_ieap_step_estimator.kind=observer"}
