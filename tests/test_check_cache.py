"""The result cache of ``ieap-rt check`` (ieap_rt.checkcache): a passing experiment's check is
answered again from its entry, a change of anything that decides the answer misses, a damaged entry
is checked again in full (never a traceback), and a refusal is never kept. Whether the full check
ran is observed by counting the calls of ``checkcmd.describe`` that ``check`` makes."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ieap_rt import checkcache, checkcmd
from ieap_rt.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
CONFIG = (REPO / "configs" / "pi_ipmc2.yaml").read_text()


@pytest.fixture(autouse=True)
def settled(monkeypatch: pytest.MonkeyPatch) -> None:
    """Files written by a test before a check count as settled (SETTLE_S is tested on its own)."""
    monkeypatch.setattr(checkcache, "SETTLE_S", 0.0)


@pytest.fixture()
def full(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The list grows by the path of each check that ran in full."""
    ran: list[str] = []
    real = checkcmd.describe

    def counted(path, rec=None):
        ran.append(str(path))
        return real(path, rec)

    monkeypatch.setattr(checkcmd, "describe", counted)
    return ran


@pytest.fixture()
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory holding pi_ipmc2.yaml (the session's design cache serves its controller)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("IEAP_RT_CONTROLLER_DIR", str(tmp_path / "controllers"))
    (tmp_path / "pi_ipmc2.yaml").write_text(CONFIG)
    return tmp_path


def _check(capsys, path: str = "pi_ipmc2.yaml") -> str:
    assert checkcmd.check(path) == 0
    return capsys.readouterr().out


def _entry(path: str = "pi_ipmc2.yaml") -> Path:
    where = checkcache._entry_path(path, Path(path).read_bytes())
    assert where is not None and where.is_file()
    return where


def test_a_passing_check_is_answered_from_its_entry(work: Path, full: list[str], capsys) -> None:
    first = _check(capsys)
    again = _check(capsys)
    assert len(full) == 1 and again == first and "experiment 'pi_ipmc2'" in again


def _write_material(work: Path, comment: str = "") -> None:
    (work / "m.yaml").write_text((REPO / "configs" / "materials" / "ipmc2.yaml").read_text() + comment)
    (work / "pi_ipmc2.yaml").write_text(CONFIG.replace("material: ipmc2", "material: m.yaml"))


def _write_rig(work: Path, comment: str = "") -> None:
    (work / "r.yaml").write_text((REPO / "configs" / "rig" / "lab.yaml").read_text() + comment)
    (work / "pi_ipmc2.yaml").write_text(CONFIG + "rig: r.yaml\n")


def _write_controller(work: Path, note: str = "") -> None:
    from ieap_rt.design.artifact import save_artifact
    from ieap_rt.design.build import obtain_controller
    from ieap_rt.experiment_config import load_experiment

    (work / "pi_ipmc2.yaml").write_text(CONFIG)
    art, _ = obtain_controller(load_experiment(work / "pi_ipmc2.yaml"), save=False)
    save_artifact(dataclasses.replace(art, report=art.report + note), work / "ctl.npz")
    (work / "pi_ipmc2.yaml").write_text(CONFIG.replace("controller: {type: pi,", "controller: {type: pi, path: ctl.npz,"))


def _write_run_artifact(work: Path) -> None:
    from ieap_rt.design.artifact import save_artifact
    from ieap_rt.design.build import default_artifact_path, obtain_controller
    from ieap_rt.experiment_config import load_experiment

    exp = load_experiment(work / "pi_ipmc2.yaml")
    art, _ = obtain_controller(exp, save=False)
    save_artifact(art, default_artifact_path(exp.cfg))


#: each input: (set it up before the first check, change it before the second)
CHANGES = {
    "config bytes": (lambda w: None, lambda w: (w / "pi_ipmc2.yaml").write_text(CONFIG + "# a comment\n")),
    "material file": (_write_material, lambda w: _write_material(w, "# a comment\n")),
    "rig file": (_write_rig, lambda w: _write_rig(w, "# a comment\n")),
    "controller file": (_write_controller, lambda w: _write_controller(w, "another")),
    "the artifact a run would load": (lambda w: None, _write_run_artifact),
    "IEAP_RT_ environment": (lambda w: None, lambda w: os.environ.__setitem__("IEAP_RT_SOMETHING", "1")),
}


@pytest.mark.parametrize("what", sorted(CHANGES))
def test_a_changed_input_misses(work: Path, full: list[str], capsys, monkeypatch: pytest.MonkeyPatch,
                                what: str) -> None:
    monkeypatch.delenv("IEAP_RT_SOMETHING", raising=False)
    before, change = CHANGES[what]
    before(work)
    _check(capsys)
    _check(capsys)
    assert len(full) == 1
    change(work)
    _check(capsys)
    assert len(full) == 2, f"{what}: the changed check was answered from the old entry"
    _check(capsys)
    assert len(full) == 2  # and kept anew


@pytest.mark.parametrize("part", ["_libs", "_plugins", "_machine", "_code_roots"])
def test_the_code_libraries_plugins_and_machine_are_in_the_key(work: Path, full: list[str], capsys,
                                                               monkeypatch: pytest.MonkeyPatch, part: str) -> None:
    _check(capsys)
    real = getattr(checkcache, part)
    if part == "_code_roots":  # one more source file, then changed
        extra = work / "src"
        extra.mkdir()
        (extra / "x.py").write_text("A = 1\n")
        monkeypatch.setattr(checkcache, part, lambda: [*real(), extra])
        _check(capsys)
        n = len(full)
        (extra / "x.py").write_text("A = 2\n")
    else:
        monkeypatch.setattr(checkcache, part, lambda: real() + " changed")
        n = len(full)
    _check(capsys)
    assert len(full) == n + 1


def test_the_plugins_and_the_machine_are_asked_on_every_check(work: Path, full: list[str], capsys,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[str] = []
    for part in ("_plugins", "_machine"):
        real = getattr(checkcache, part)
        monkeypatch.setattr(checkcache, part, lambda real=real, part=part: asked.append(part) or real())
    _check(capsys)
    asked.clear()
    _check(capsys)
    assert len(full) == 1 and sorted(asked) == ["_machine", "_plugins"]


def test_the_path_as_given_and_the_working_directory_are_in_the_key(work: Path, full: list[str], capsys,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    _check(capsys)
    _check(capsys, "./pi_ipmc2.yaml")
    assert len(full) == 2
    other = work / "other"
    other.mkdir()
    (other / "pi_ipmc2.yaml").write_text(CONFIG)
    monkeypatch.chdir(other)
    _check(capsys)
    assert len(full) == 3


def _spoil(where: Path, how: str) -> None:
    text = where.read_text()
    entry = json.loads(text)
    if how == "truncated":
        where.write_text(text[: len(text) // 2])
    elif how == "garbage":
        where.write_bytes(b"\x00\xff not json" * 20)
    elif how == "not_an_entry":
        where.write_text(json.dumps([1, 2, 3]))
    elif how == "summary_edited":  # its digest no longer matches
        entry["body"]["summary"] = "configs/x.yaml: all is well"
        where.write_text(json.dumps(entry))
    else:  # self-consistent, but a listed file's digest is not the file's / the key is another's
        body = entry["body"]
        if how == "file_digest":
            body["files"] = [[f, "0" * 64] for f, _ in body["files"]]
        else:
            body["key"] = "0" * 64
        entry["sha256"] = checkcache.hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
        where.write_text(json.dumps(entry))


@pytest.mark.parametrize("how", ["truncated", "garbage", "not_an_entry", "summary_edited", "file_digest", "other_key"])
def test_a_damaged_entry_is_checked_again(work: Path, full: list[str], capsys, how: str) -> None:
    first = _check(capsys)
    _spoil(_entry(), how)
    assert _check(capsys) == first
    assert len(full) == 2
    assert _check(capsys) == first  # the entry was rewritten whole
    assert len(full) == 2


def test_a_refusal_is_never_kept(work: Path, full: list[str], capsys) -> None:
    (work / "pi_ipmc2.yaml").write_text(CONFIG.replace("amplitude_mm: 1.0", "amplitude_mm: 50.0"))
    for _ in range(2):
        with pytest.raises(ConfigError):
            checkcmd.check("pi_ipmc2.yaml")
    assert len(full) == 2
    assert not list(work.glob("**/check-*.json"))


def test_no_entry_without_a_cache_or_for_other_configs(work: Path, full: list[str], capsys,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    material = str(REPO / "configs" / "materials" / "ipmc2.yaml")
    _check(capsys, material)
    _check(capsys, material)
    assert len(full) == 2  # a material's check is not kept (only an experiment's)
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", "")
    _check(capsys)
    _check(capsys)
    assert len(full) == 4


def test_a_check_that_read_through_a_c_library_is_not_kept(work: Path, full: list[str], capsys,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """h5py opens a learned table (feedforward.initial_table) in C, unseen by the audit events: a
    check during which it was imported keeps nothing (one before it, in the same process, does not
    count: the check then says whether it read a table)."""
    real = checkcmd.describe  # the counting wrapper

    def importing(path, rec=None):
        monkeypatch.setitem(sys.modules, "h5py_like", object())
        return real(path, rec)

    monkeypatch.setattr(checkcache, "_UNSEEN_READERS", ("h5py_like",))
    monkeypatch.setattr(checkcmd, "describe", importing)
    for _ in range(2):
        _check(capsys)
        del sys.modules["h5py_like"]
    assert len(full) == 2
    monkeypatch.setattr(checkcmd, "describe", real)
    monkeypatch.setitem(sys.modules, "h5py_like", object())
    _check(capsys)  # imported before this check, which read no table: kept
    _check(capsys)
    assert len(full) == 3


def test_a_file_modified_since_the_check_started_keeps_nothing(work: Path, full: list[str], capsys,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """A file written while (or just before) the check read it may not be the one it read: its
    answer is not kept until the file has settled (mtimes set by hand: no sleeping)."""
    monkeypatch.setattr(checkcache, "SETTLE_S", 2.0)
    _check(capsys)
    _check(capsys)
    assert len(full) == 2  # the config was written just now
    past = checkcache.time.time() - 10
    os.utime(work / "pi_ipmc2.yaml", (past, past))
    _check(capsys)
    _check(capsys)
    assert len(full) == 3
    real = checkcmd.describe  # the counting wrapper

    def touching(path, rec=None):  # the material changes while the check runs
        out = real(path, rec)
        (work / "m.yaml").write_text((REPO / "configs" / "materials" / "ipmc2.yaml").read_text() + "# edited\n")
        return out

    _write_material(work)
    for f in ("m.yaml", "pi_ipmc2.yaml"):
        os.utime(work / f, (past, past))
    monkeypatch.setattr(checkcmd, "describe", touching)
    _check(capsys)
    where = checkcache._entry_path("pi_ipmc2.yaml", (work / "pi_ipmc2.yaml").read_bytes())
    assert where is not None and not where.exists()


def test_a_hit_imports_neither_numpy_nor_yaml(tmp_path: Path) -> None:
    """The observable form of a hit in a fresh interpreter: the check's setup never ran."""
    (tmp_path / "pi_ipmc2.yaml").write_text(CONFIG)
    past = checkcache.time.time() - 10
    os.utime(tmp_path / "pi_ipmc2.yaml", (past, past))
    code = ("import sys\nfrom ieap_rt import cli\nrc = cli.main(sys.argv[1:])\n"
            "print('MODULES', ' '.join(sorted(sys.modules)))\nsys.exit(rc or 0)\n")
    outs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", code, "check", "pi_ipmc2.yaml"], capture_output=True, text=True,
                             cwd=tmp_path, timeout=300)
        assert out.returncode == 0, out.stderr
        outs.append(out.stdout.rsplit("MODULES ", 1))
    assert outs[0][0] == outs[1][0]
    assert "numpy" in outs[0][1].split()
    loaded = set(outs[1][1].split())
    assert not {"numpy", "yaml", "ieap_rt.experiment_config"} & loaded


def test_the_shipped_configs_are_listed_and_code_libraries_and_caches_are_not(tmp_path: Path,
                                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """A shipped material or rig file lies beside the package's code (configs/, installed as
    ieap_rt.configs): it decides the answer and is listed; code, the libraries' own files and the
    caches are not."""
    import site

    from ieap_rt import materials

    monkeypatch.setenv("IEAP_RT_CACHE_DIR", str(tmp_path / "cache"))
    shipped = str((materials.path_of("ipmc2")).resolve())
    lib = os.path.join(site.getsitepackages()[0], "matplotlib", "mpl-data", "matplotlibrc")
    rec = checkcache.Recorder()
    rec.opened |= {shipped, str(tmp_path / "m.yaml"), checkcmd.__file__, lib, "/proc/meminfo",
                   str(tmp_path / "cache" / "ff-0.npz"), os.path.join(os.path.dirname(shipped), "__init__.pyc")}
    rec.probe(tmp_path / "runs" / "controllers" / "absent.npz")
    assert checkcache.dependencies(rec) == sorted([shipped, str(tmp_path / "m.yaml"),
                                                   str(tmp_path / "runs" / "controllers" / "absent.npz")])


def test_the_plugin_fingerprint_follows_every_entry_points_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A driver installed, re-declared or removed on sys.path changes the key (the full check then
    looks the plugins up through importlib.metadata)."""
    site_dir = tmp_path / "site"
    dist = site_dir / "ieap_rt_thirdparty-1.0.dist-info"
    dist.mkdir(parents=True)
    monkeypatch.setattr(sys, "path", [*sys.path, str(site_dir)])
    before = checkcache._plugins()
    (dist / "entry_points.txt").write_text("[ieap_rt.drivers]\nthird = third.backend:Backend\n")
    declared = checkcache._plugins()
    (dist / "entry_points.txt").write_text("[ieap_rt.drivers]\nthird = third.other:Backend\n")
    redeclared = checkcache._plugins()
    (dist / "entry_points.txt").unlink()
    dist.rmdir()
    gone = checkcache._plugins()
    assert len({before, declared, redeclared}) == 3 and gone != declared
    assert checkcache._plugins() == gone  # the same installs: the same fingerprint
