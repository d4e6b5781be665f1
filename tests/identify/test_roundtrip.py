"""The round trip identify -> design -> run on the simulated rig (tools/identify_roundtrip.py).

``--quick`` (8 frequencies of 10 s) takes ~30 s here: slow. The full one is the README's figure.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("IEAP_RT_SLOW") != "1", reason="slow: run with IEAP_RT_SLOW=1")
def test_quick_round_trip_passes(tmp_path):
    p = subprocess.run([sys.executable, str(REPO / "tools" / "identify_roundtrip.py"), "--quick", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "round trip: PASS" in p.stdout
    assert (tmp_path / "ipmc2_fitted.yaml").is_file() and (tmp_path / "ipmc2_fitted.png").is_file()
