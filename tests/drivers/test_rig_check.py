"""`ieap-rt rig check` against the stub NI-DAQmx and an emulated Kepco (as CI runs it)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

from ._bop import BopEmulator

REPO = Path(__file__).resolve().parents[2]


def _check(env, *args):
    return subprocess.run([sys.executable, "-m", "ieap_rt.cli", "rig", "check", *args], env=env,
                          capture_output=True, text=True, timeout=120)


def test_rig_check_with_loopback_and_kepco_passes(stub_rig, tmp_path):
    stub_rig.loopback = "ao0:ai4"
    with BopEmulator() as bop:
        rig = yaml.safe_load((REPO / "configs" / "rig" / "lab.yaml").read_text())
        rig["kepco_port"] = bop.port
        path = tmp_path / "rig.yaml"
        path.write_text(yaml.safe_dump(rig))
        p = _check(stub_rig.env(), "--rig", str(path), "--loopback", "--seconds", "0.5")
        assert bop.output_history == [False] and bop.state["output"] is False, "the check never switches it on"
    assert p.returncode == 0, p.stdout + p.stderr
    out = p.stdout
    assert "device Dev1: PCIe-6343 (simulated), 32 AI (ai0 .. ai31), 4 AO (ao0 .. ao3), AI ranges +-0.2, +-1, +-5, +-10 V" in out
    assert "ai_laser: Dev1/ai0 differential +-10 V: ok" in out and "ao: Dev1/ao0 +-10 V: ok" in out
    assert f"kepco {bop.port}: {bop.idn}\n" in out
    assert f"kepco {bop.port}: interface BIT 4886 (the rig file's kepco_interface: BIT 4886): ok" in out
    assert (f"kepco {bop.port}: BIT dialect: current clamp +2.000 A by CURR (limit channel, BIT 4886 manual §4.1.1.1; "
            "read back), off = the card's OUTP OFF (no OUTP:MODE), reference analog input + card at 0 V, output off: ok"
            in out)
    assert bop.clamp_a == 2.0 and bop.escapes == 1
    assert "loopback ao0 +1.000 V -> ai4 +1.0000 V: ok" in out and "loopback ao0 -1.000 V -> ai4 -1.0000 V: ok" in out
    assert "paced loop 0.5 s at 10000 Hz, 0 V out: 5000 samples, late " in out and "jitter" in out
    assert "to measure: laser_v_per_m: 400 (the Omron Z4M-S40 preset, unverified)" in out
    assert "to measure: amplifier_gain_v_per_v: 2 (" in out and "to measure: sensor_amp_gain_v_per_a: 2e+10" in out
    assert out.rstrip().endswith("rig check: ok")
    assert stub_rig.state().ao_v(0) == 0.0


def test_rig_check_fails_a_loopback_without_its_wire(stub_rig):
    p = _check(stub_rig.env(), "--loopback", "ai5", "--seconds", "0.1")
    assert p.returncode == 1
    assert "loopback ao0 +1.000 V -> ai5 +0.0000 V: FAIL" in p.stdout
    assert p.stdout.rstrip().endswith("rig check: 1 step(s) FAILED")


def test_rig_check_names_a_missing_device(stub_rig):
    stub_rig.devices = "Dev2:PCIe-6343"
    p = _check(stub_rig.env(), "--seconds", "0.1")
    assert p.returncode == 1
    assert "device Dev2: PCIe-6343 (simulated)" in p.stdout and "FAIL: NI-DAQmx has no device 'Dev1' (devices: Dev2)" in p.stdout
    assert "--sim" not in p.stdout


def test_rig_check_without_ni_daqmx_is_one_line():
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LD_LIBRARY_PATH", "NIDAQ_STUB"))}
    p = _check(env, "--seconds", "0.1")
    assert p.returncode == 2
    assert p.stderr.strip().startswith("ieap-rt: error: NI-DAQmx is not installed on this machine")
    assert p.stderr.strip().count("\n") == 0
    assert "--sim" not in p.stderr, "rig check takes no --sim: it says only what to install"


def test_rig_check_refuses_a_wired_loopback_input(stub_rig):
    p = _check(stub_rig.env(), "--loopback", "ai0")
    assert p.returncode == 2 and "--loopback: ai0 is wired in" in p.stderr
