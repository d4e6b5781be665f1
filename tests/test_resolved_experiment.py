"""A command resolves its config once: the material file is read and checked once per command
(``check`` and ``run --sim`` alike, a campaign for all its runs, whatever spelling of the file's path
each uses), and the resolved experiment (config and material) is what setup and design take."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest

from ieap_rt import materials, models
from ieap_rt.cli import main
from ieap_rt.experiment_config import load_experiment

REPO = Path(__file__).resolve().parents[1]


def _config(tmp_path: Path) -> Path:
    # a material of its own content (a description no other test has), so no earlier read is reused
    text = (REPO / "configs" / "materials" / "ipmc2.yaml").read_text()
    (tmp_path / "m.yaml").write_text(text + f"\n# {uuid.uuid4().hex}\n")
    p = tmp_path / "x.yaml"
    p.write_text("material: m.yaml\nduration_s: 0.5\nreference: {kind: step, amplitude_mm: 0.5, start_s: 0.1}\n"
                 "controller: {type: pi, pi: {kp_v_per_m: 600, ki_v_per_m_s: 9000}}\n")
    return p


@pytest.fixture
def reads(monkeypatch):
    """How often the material file is opened (models.load_material reads it to know its content),
    parsed (materials.load) and checked (models.material_problem)."""
    count = {"opened": 0, "read": 0, "checked": 0}
    load, problem, load_material = materials.load, models.material_problem, models.load_material

    def counted_load_material(*a, **k):
        count["opened"] += 1
        return load_material(*a, **k)

    def counted_load(*a, **k):
        count["read"] += 1
        return load(*a, **k)

    def counted_problem(*a, **k):
        count["checked"] += 1
        return problem(*a, **k)

    monkeypatch.setattr(models, "load_material", counted_load_material)
    monkeypatch.setattr(materials, "load", counted_load)
    monkeypatch.setattr(models, "material_problem", counted_problem)
    return count


@pytest.mark.parametrize("argv", [["check"], ["run", "--sim", "--seed", "1"]])
def test_the_material_is_read_and_checked_once_per_command(argv, tmp_path, monkeypatch, reads, capsys):
    monkeypatch.chdir(tmp_path)
    cfg = _config(tmp_path)
    try:
        code = main([argv[0], str(cfg), *argv[1:]])
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    assert code == 0, (out, err)
    assert reads == {"opened": 1, "read": 1, "checked": 1}


def test_the_resolved_experiment_holds_its_material_and_kinds(tmp_path, reads):
    exp = load_experiment(_config(tmp_path))
    assert exp.material.name == "ipmc2" and exp.lab is exp.cfg.lab
    assert exp.with_changes(duration_s=0.4).material is exp.material  # an override keeps it
    assert exp.replace(name="other").material is exp.material
    assert exp.controller_kind.name == "pi" and exp.estimator_kind.name == "inverse"
    assert exp.reference_kind.holds_level
    assert reads == {"opened": 1, "read": 1, "checked": 1}


def test_a_campaign_reads_each_material_once(reads, capsys):
    """Checking a campaign resolves every run's config; a material file is read once for all of them."""
    from ieap_rt.campaign.config import load_campaign

    path = REPO / "configs" / "campaigns" / "quick.yaml"
    _camp, runs = load_campaign(path)
    names = {r.cfg.material for r in runs}
    assert len(runs) > len(names)  # several runs share a material
    for key in reads:
        reads[key] = 0
    assert main(["check", str(path)]) == 0
    assert reads["opened"] == len(names), capsys.readouterr()


def test_one_file_spelled_two_ways_is_read_once(tmp_path, reads, capsys):
    """A campaign whose base names its material by one path and a block by another (``sub/../m.yaml``
    and ``m.yaml``; a shipped name and the shipped file's path) reads and checks each file once."""
    _config(tmp_path)  # m.yaml, of its own content
    (tmp_path / "sub").mkdir()
    (tmp_path / "base.yaml").write_text("material: sub/../m.yaml\ncontroller: {type: pi, pi: {kp_v_per_m: 600, "
                                        "ki_v_per_m_s: 9000}}\n")
    shipped = REPO / "configs" / "materials" / "cpc1.yaml"
    step = "{duration_s: 1, reference: {kind: step, amplitude_mm: 0.5, start_s: 0.1}}"
    (tmp_path / "c.yaml").write_text(
        "name: spellings\nbase: base.yaml\nmatrix:\n"
        f"  - references: {{a: {step}}}\n"
        f"  - materials: [m.yaml]\n    references: {{b: {step}}}\n"
        f"  - materials: [cpc1]\n    references: {{c: {step}}}\n"
        f"  - materials: [{shipped}]\n    references: {{d: {step}}}\n")
    for key in reads:
        reads[key] = 0
    assert main(["check", str(tmp_path / "c.yaml")]) == 0, capsys.readouterr()
    assert reads["opened"] == 2, capsys.readouterr()  # m.yaml and cpc1.yaml, once each
