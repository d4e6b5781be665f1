"""tools/same_behaviour.py: a commit equals itself; a changed value is found where it is, with its size."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "same_behaviour.py"


@pytest.fixture(scope="module")
def sb():
    spec = importlib.util.spec_from_file_location("same_behaviour", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class _Tree:
    """What _diff_h5 asks of a tree: its paths made neutral."""

    def __init__(self, root: str) -> None:
        self.root = root

    def neutral(self, text: str) -> str:
        return text.replace(self.root, "<tree>")


def _run_file(path: Path, u: np.ndarray, source: str, compute: np.ndarray) -> Path:
    with h5py.File(path, "w") as f:
        s = f.create_group("samples")
        s["u_v"] = u
        s["flags"] = np.zeros(u.size, np.uint32)
        s["compute_ns"] = compute
        f.attrs["config_yaml"] = f"name: x\nsource: {source}/configs/x.yaml\nrealtime: {{priority: 80}}\n"
        f.attrs["start_utc"] = source
    return path


def test_run_files_compared_array_by_array(sb, tmp_path):
    u = np.linspace(-1.0, 2.0, 1000)
    a = _run_file(tmp_path / "a.h5", u, "/old", np.arange(1000))
    same, skipped = sb._diff_h5(a, _run_file(tmp_path / "b.h5", u.copy(), "/new", np.arange(1000)[::-1].copy()),
                                _Tree("/old"), _Tree("/new"))
    assert same == [] and "/samples/compute_ns" in skipped and "@start_utc" in skipped

    v = u.copy()
    v[700] += 1e-3
    w = u * (1 + 1e-13)
    diffs, _ = sb._diff_h5(a, _run_file(tmp_path / "c.h5", v, "/new", np.arange(1000)), _Tree("/old"), _Tree("/new"))
    (line,) = diffs
    assert line.startswith("/samples/u_v: 1 of 1000 values differ, first at 700, max |diff| 0.001") and not sb._numerics(line)
    diffs, _ = sb._diff_h5(a, _run_file(tmp_path / "d.h5", w, "/new", np.arange(1000)), _Tree("/old"), _Tree("/new"))
    assert len(diffs) == 1 and sb._numerics(diffs[0])


def test_json_differences_by_path_and_known_ones_marked(sb):
    out: list[str] = []
    sb._diff_json({"a": {"b": [1.0, 2.0]}, "c": "x", "d": 1.0},
                  {"a": {"b": [1.0, 2.5]}, "c": "y", "d": 1.0 + 1e-12, "e": 0}, "r", out)
    assert out[0].startswith("r.a.b[1]: 2.0 -> 2.5 (rel 2.0e-01)") and "r.c: 'x' -> 'y'" in out
    assert "r.e: only in HEAD" in out and any(d.startswith("r.d:") for d in out)
    res = {"run": out}
    sb._mark(res, known=["r.c"])
    tags = {d.split(":")[0]: d.rsplit(" ", 1)[-1] for d in res["run"]}
    assert tags["r.c"] == "[known]" and tags["r.d"] == "[numerics]" and not res["run"][0].endswith("]")


@pytest.mark.slow
def test_a_commit_behaves_as_itself(tmp_path):
    """End to end on the materials (check and model: seconds): worktrees, the import check, the verdict."""
    p = subprocess.run([sys.executable, str(TOOL), "HEAD", "HEAD", "--configs", "materials/ipmc2", "rig/lab",
                        "--scratch", str(tmp_path), "--json", str(tmp_path / "out.json")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "materials/ipmc2: identical (compared: check, model)" in p.stdout
    assert json.loads((tmp_path / "out.json").read_text())["results"]["rig/lab"] == {"check": []}


def test_a_commit_that_is_none_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, str(TOOL), "no-such-commit", "--scratch", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0 and "no-such-commit: not a commit" in p.stderr
