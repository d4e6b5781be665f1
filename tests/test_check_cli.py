"""``ieap-rt check``: exit 0 with a 1-2 line summary, or exit 2 with one line on stderr."""

from __future__ import annotations

import shutil
import sys
import subprocess
from pathlib import Path

import pytest

from ieap_rt import cli

REPO = Path(__file__).resolve().parents[1]
MATERIALS = ("cpc1", "ipmc2", "ipmc3")
GOOD = (REPO / "configs" / "materials" / "ipmc2.yaml").read_text()


@pytest.mark.parametrize("name", MATERIALS)
def test_check_shipped_material(name, capsys):
    path = REPO / "configs" / "materials" / f"{name}.yaml"
    assert cli.main(["check", str(path)]) == 0
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    assert 1 <= len(lines) <= 2
    assert f"material '{name}'" in out and str(path) in out
    assert err == ""


BAD = {
    "missing key": GOOD.replace("damping_ratio:", "# damping_ratio:"),
    "unknown key": GOOD.replace("damping_ratio:", "dampng_ratio:"),
    "wrong type": GOOD.replace("thickness_m:                353e-6", 'thickness_m: "thin"'),
    "nan": GOOD.replace("natural_frequency_hz:       8.7", "natural_frequency_hz: .nan"),
    "non-positive": GOOD.replace("inertia_kg_m2:              1.71e-07", "inertia_kg_m2: -1.71e-07"),
    "empty": "",
    "list": "- 1\n- 2\n",
    "tab": "a:\n\t- 1\n",
    "duplicate": GOOD + "name: again\n",
    "unhashable key": "? [a, b]\n: 1\n",
    "binary": b"\x00\x01\x02\xff\xfe\xfd" * 50,
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_check_bad_config_is_one_stderr_line_exit_2(tmp_path, capsys, case):
    content = BAD[case]
    path = tmp_path / "bad.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        assert content != GOOD
        path.write_text(content)
    assert cli.main(["check", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"ieap-rt: error: {path}: ")
    assert "Traceback" not in err


def test_check_missing_file(tmp_path, capsys):
    assert cli.main(["check", str(tmp_path / "nope.yaml")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "no such file" in err


def _console_script() -> str:
    exe = shutil.which("ieap-rt")
    assert exe, "the ieap-rt console script is not on PATH: install the project (pip install -e .)"
    return exe


def test_console_script_check_good_and_bad(tmp_path):
    exe = _console_script()
    good = subprocess.run([exe, "check", str(REPO / "configs" / "materials" / "ipmc2.yaml")],
                          capture_output=True, text=True, timeout=120)
    assert good.returncode == 0, good.stderr
    assert 1 <= len(good.stdout.strip().splitlines()) <= 2 and "ipmc2" in good.stdout
    bad_path = tmp_path / "bad.yaml"
    bad_path.write_text(GOOD.replace("damping_ratio:", "dampng_ratio:"))
    bad = subprocess.run([exe, "check", str(bad_path)], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert bad.stdout == ""
    assert len(bad.stderr.splitlines()) == 1 and "Traceback" not in bad.stderr
    assert "dampng_ratio: unknown key (did you mean 'damping_ratio'?)" in bad.stderr


@pytest.mark.parametrize("name", ["pi_cpc1", "pi_ipmc2", "pi_ipmc3", "hinf_cpc1", "hinf_ipmc2", "hinf_ipmc3"])
def test_check_shipped_experiment(name, capsys):
    assert cli.main(["check", f"configs/{name}.yaml"]) == 0
    out = capsys.readouterr().out
    assert f"experiment {name!r}" in out and "10000 Hz" in out and "3.5 V" in out


def test_check_validates_the_sim_section_through_the_plugin(tmp_path, capsys):
    p = tmp_path / "x.yaml"
    p.write_text("material: ipmc2\ncontroller: {type: pi}\nsim: {sensor_drift: 1.0e-14}\n")
    assert cli.main(["check", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"ieap-rt: error: {p}: sim.sensor_drift: unknown key (did you mean 'sensor_drift_a_per_sqrt_s'?)"


HEAVY = ("control", "slycot", "matplotlib", "h5py")
#: what an experiment's check may import: the run's setup designs its controller (python-control; its
#: plotting module comes with it)
RUN_SETUP = ("control", "slycot", "matplotlib")


@pytest.mark.parametrize("args, also, allowed", [
    (["check", str(REPO / "configs" / "hinf_ipmc2.yaml")], (), RUN_SETUP),
    (["check", str(REPO / "configs" / "pi_cpc1.yaml")], (), RUN_SETUP),
    (["check", str(REPO / "configs" / "campaigns" / "quick.yaml")], (), ()),
    (["check", str(REPO / "configs" / "materials" / "ipmc3.yaml")], ("scipy.signal",), ()),
    (["--help"], ("scipy", "numpy"), ()),
])
def test_check_and_help_import_no_heavy_library(args, also, allowed):
    """check and --help answer without python-control, slycot, matplotlib or h5py (python-control
    alone costs ~1 s to import: docs/performance.md); a material's check and --help need no
    scipy.signal either. An experiment's check runs the run's setup up to the loop (its design
    included, so that it refuses what run refuses): that one needs python-control, never h5py.
    The modules a command imports, in a fresh interpreter."""
    code = ("import sys\nfrom ieap_rt import cli\ntry:\n    rc = cli.main(sys.argv[1:])\nexcept SystemExit as e:\n"
            "    rc = e.code\nprint('MODULES', ' '.join(sorted(sys.modules)))\nsys.exit(rc or 0)\n")
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stderr
    loaded = set(out.stdout.rsplit("MODULES ", 1)[1].split())
    heavy = [m for m in (*HEAVY, *also) if m in loaded and m not in allowed]
    assert not heavy, heavy


@pytest.mark.parametrize("name, also", [("hinf_ipmc2", ("scipy",)), ("pi_cpc1", ("scipy",)),
                                         ("hinf_ipmc2_ieap", ("scipy",)), ("hinf_ipmc3_observer", ("scipy.signal",))])
def test_a_cached_experiment_check_imports_no_design_library(tmp_path, name, also):
    """The second check of an experiment takes its controller from the design cache
    (ieap_rt.design.cache; its result cache, ieap_rt.checkcache, emptied) and imports none of python-control, slycot, matplotlib or h5py: the setup
    that remains (estimator, loop checks, feedforward tables) is numpy, and scipy.linalg for the
    observer's Riccati equation only."""
    import os

    code = ("import sys\nfrom ieap_rt import cli\nrc = cli.main(sys.argv[1:])\n"
            "print('MODULES', ' '.join(sorted(sys.modules)))\nsys.exit(rc or 0)\n")
    env = {**os.environ, "IEAP_RT_CACHE_DIR": str(tmp_path / "cache")}
    config = REPO / "configs" / f"{name}.yaml"
    if name == "hinf_ipmc2_ieap":  # IEAP feedback through the inverse estimator: the hold-time note's path
        config = tmp_path / f"{name}.yaml"
        config.write_text((REPO / "configs" / "hinf_ipmc2.yaml").read_text().replace(
            "feedback: laser", "feedback: ieap\nestimator: {kind: inverse}"))
    args = [sys.executable, "-c", code, "check", str(config)]
    for _ in range(2):
        for entry in (tmp_path / "cache").glob("check-*.json"):  # the check's result cache: the setup runs
            entry.unlink()
        out = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
        assert out.returncode == 0, out.stderr
    loaded = set(out.stdout.rsplit("MODULES ", 1)[1].split())
    assert not [m for m in (*HEAVY, *also) if m in loaded]
