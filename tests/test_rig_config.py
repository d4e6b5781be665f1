"""The rig file: one place for the wiring and the scales, validated in one line, overridable per value."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ieap_rt.errors import ConfigError
from ieap_rt.experiment_config import LabConfig, load_experiment
from ieap_rt.rig import AMPLIFIERS, LASER_PRESETS, load_lab

REPO = Path(__file__).resolve().parents[1]
RIG = REPO / "configs" / "rig" / "lab.yaml"


def test_shipped_rig_file_is_the_documented_defaults():
    assert load_lab("lab") == LabConfig()
    assert load_lab(RIG) == LabConfig()


def test_every_shipped_experiment_uses_the_rig_file():
    for path in sorted((REPO / "configs").glob("*.yaml")):
        cfg = load_experiment(path).cfg
        assert cfg.rig == "lab" and cfg.lab == load_lab("lab"), path


def test_laser_preset_fills_what_the_rig_file_leaves_out():
    z4m = LabConfig()
    assert (z4m.laser_v_per_m, z4m.laser_offset_v, z4m.laser_range_m, z4m.laser_resolution_m) == (400.0, 0.0, 10e-3, 40e-6)
    sick = LabConfig(laser="sick_od2_p250w150u0")
    assert sick.laser_v_per_m == LASER_PRESETS["sick_od2_p250w150u0"].v_per_m
    assert LabConfig(laser_v_per_m=380.0).laser_v_per_m == 380.0
    assert not any(p.verified for p in LASER_PRESETS.values()), "no preset figure here is measured yet"
    assert AMPLIFIERS["kepco_bop_20_10mc"].rating_v == 20.0 and AMPLIFIERS["kepco_bop_20_10mc"].rating_a == 10.0


def _experiment(tmp_path: Path, lab: dict | None = None, rig: str | None = None) -> Path:
    data = {"material": "ipmc2", "controller": {"type": "hinf"}}
    if lab is not None:
        data["lab"] = lab
    if rig is not None:
        data["rig"] = rig
    p = tmp_path / "exp.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_an_experiment_overrides_single_values(tmp_path):
    cfg = load_experiment(_experiment(tmp_path, {"laser_offset_v": 0.12, "ai_laser": {"range_v": 5.0}})).cfg
    assert cfg.lab.laser_offset_v == 0.12
    assert cfg.lab.ai_laser.range_v == 5.0 and cfg.lab.ai_laser.channel == "ai0", "the rest of the section stays"
    assert cfg.lab.device == "Dev1"


def test_a_rig_file_next_to_the_experiment(tmp_path):
    rig = yaml.safe_load(RIG.read_text())
    rig["device"] = "PXI1Slot2"
    (tmp_path / "my_rig.yaml").write_text(yaml.safe_dump(rig))
    assert load_experiment(_experiment(tmp_path, rig="my_rig.yaml")).lab.device == "PXI1Slot2"


@pytest.mark.parametrize("change,message", [
    ({"ai_sensor": {"channel": "ai40"}}, "ai_sensor.channel: expected ai0 .. ai31 (PCIe-6343), got 'ai40'"),
    ({"ai_sensor": {"channel": "ai9"}}, "ai_sensor.channel: ai9 is the negative input of a differential pair"),
    ({"ai_i_mon": {"channel": "ai0"}}, "ai_i_mon.channel: ai0 is already wired to ai_laser"),
    ({"ai_laser": {"range_v": 2.0}}, "ai_laser.range_v: must be one of the X Series ranges"),
    ({"ai_laser": {"range_v": 1.0}}, "laser_v_per_m: laser range does not fit the ADC range (4 V > 1 V)"),
    ({"amplifier_limit_v": 25.0}, "amplifier_limit_v: must be <= the Kepco BOP 20-10MC's rating of 20 V, got 25"),
    ({"amplifier_current_limit_a": 12.0}, "amplifier_current_limit_a: must be <= the Kepco BOP 20-10MC's rating of 10 A"),
    ({"ao": {"channel": "ao7"}}, "ao.channel: expected ao0 .. ao3"),
    ({"laser": "omron_z4m_s4"}, ("laser: expected one of 'omron_z4m_s40', 'sick_od2_p250w150u0', got 'omron_z4m_s4' "
                                 "(did you mean 'omron_z4m_s40'?)")),
    ({"kepco_baud": 0}, "kepco_baud: must be >= 300"),
    ({"devise": "Dev1"}, "devise: unknown key (did you mean 'device'?)"),
])
def test_rig_file_errors_are_one_line_naming_file_and_key(tmp_path, change, message):
    rig = yaml.safe_load(RIG.read_text())
    for key, value in change.items():
        if isinstance(value, dict):
            rig[key].update(value)
        else:
            rig[key] = value
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    with pytest.raises(ConfigError) as err:
        load_lab(path)
    text = str(err.value)
    assert text.startswith(f"{path}: {message}"), text
    assert "\n" not in text


def test_an_override_error_names_the_experiment_and_lab(tmp_path):
    exp = _experiment(tmp_path, {"amplifier_limit_v": 30.0})
    with pytest.raises(ConfigError, match=rf"^{exp}: lab.amplifier_limit_v: must be <= the Kepco"):
        load_experiment(exp)
    exp = _experiment(tmp_path, {"laser_v_per_n": 1.0})
    with pytest.raises(ConfigError, match=rf"^{exp}: lab.laser_v_per_n: unknown key \(did you mean 'laser_v_per_m'\?\)"):
        load_experiment(exp)
    exp = _experiment(tmp_path, rig="nowhere.yaml")
    with pytest.raises(ConfigError, match=r"nowhere.yaml: no such file"):
        load_experiment(exp)
    exp = _experiment(tmp_path, rig="lab2")
    with pytest.raises(ConfigError, match=r"rig 'lab2': no such shipped rig file \(shipped: lab\)"):
        load_experiment(exp)


def test_u_max_is_checked_against_the_rig_after_the_overrides(tmp_path):
    exp = _experiment(tmp_path, {"amplifier_limit_v": 3.0})
    with pytest.raises(ConfigError, match=rf"^{exp}: u_max_v: must be <= lab.amplifier_limit_v \(3 V\)"):
        load_experiment(exp)


def test_check_command_checks_a_rig_file(tmp_path):
    p = subprocess.run([sys.executable, "-m", "ieap_rt.cli", "check", str(RIG)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"{RIG}: rig: Dev1, ao0 -> Kepco BOP 20-10MC")
    assert "laser ai0 differential +-10 V" in p.stdout and "unverified figures" in p.stdout
    bad = tmp_path / "rig.yaml"
    bad.write_text(RIG.read_text().replace("amplifier_limit_v: 20.0", "amplifier_limit_v: 40.0"))
    p = subprocess.run([sys.executable, "-m", "ieap_rt.cli", "check", str(bad)], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip() == (f"ieap-rt: error: {bad}: amplifier_limit_v: must be <= the Kepco BOP 20-10MC's "
                                "rating of 20 V, got 40")


def test_the_rig_backends_options_are_checked_in_one_line(tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text("material: ipmc2\ncontroller: {type: hinf}\n"
                   "backend: {driver: nidaq, options: {late_errors_to_warning: true}}\n")
    for args in (["check", str(exp)], ["run", str(exp), "--no-record"]):
        p = subprocess.run([sys.executable, "-m", "ieap_rt.cli", *args], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2
        assert p.stderr.strip() == (f"ieap-rt: error: {exp}: backend.options.late_errors_to_warning: unknown key "
                                    "(did you mean 'late_errors_to_warnings'?)"), args
