"""Recorder tests: the long ``slow`` ones run only when asked for.

pyproject's pytest options do not deselect ``slow`` by default, so tests here marked ``slow``
(a 2 h simulated run, forty kills) are skipped unless ``-m`` names ``slow`` or IEAP_RT_SLOW=1.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

_HERE = Path(__file__).parent


def pytest_collection_modifyitems(config, items):
    if os.environ.get("IEAP_RT_SLOW") == "1" or "slow" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with -m slow or IEAP_RT_SLOW=1")
    for item in items:
        if "slow" in item.keywords and _HERE in Path(str(item.fspath)).parents:
            item.add_marker(skip)
