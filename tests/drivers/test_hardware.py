"""On the lab PC only (``IEAP_RT_HARDWARE=1``): the rig backend against the real NI-DAQmx and Kepco.

These use the shipped rig file as it is edited on that PC; elsewhere they are skipped with the reason.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.hardware


def test_rig_check_passes_on_the_lab_pc():
    p = subprocess.run([sys.executable, "-m", "ieap_rt.cli", "rig", "check", "--seconds", "5"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr


def test_a_short_run_on_the_rig_completes_at_0_v(tmp_path):
    p = subprocess.run([sys.executable, "-m", "ieap_rt.cli", "run", "configs/hinf_ipmc2.yaml", "--duration", "1",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
