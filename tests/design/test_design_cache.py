"""The design cache (ieap_rt.design.cache): a cached controller is the one a fresh design gives, any
change of what the design is made from misses the cache, and a damaged entry is re-made (never a
traceback). The truth for "fresh" is ``build.design`` called directly, which never reads the cache."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ieap_rt.design import cache
from ieap_rt.design.build import design, obtain_controller
from ieap_rt.experiment_config import load_experiment

from .cache_damage import FILE_DAMAGE
from .cache_damage import damage as spoil

ROOT = Path(__file__).resolve().parents[2]

BASE = """\
material: {material}
feedback: laser
controller: {{type: pi, pi: {{gm_min_db: {gm}, pm_min_deg: 45}}}}
reference: {{kind: step, amplitude_mm: 1.0, start_s: 0.5}}
duration_s: 2
rate_hz: {rate}
u_max_v: {umax}
"""


@pytest.fixture()
def where(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh cache directory and a working directory without runs/controllers."""
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("IEAP_RT_CONTROLLER_DIR")  # the default, runs/controllers under the working directory
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return tmp_path


def _cfg(d: Path, name: str = "c", *, material: str = "ipmc2", gm: float = 8, rate: float = 10000,
         umax: float = 3.5):
    p = d / f"{name}.yaml"
    p.write_text(BASE.format(material=material, gm=gm, rate=rate, umax=umax))
    return load_experiment(p)


def _matrices(art) -> list[np.ndarray]:
    return [art.A, art.B, art.C, art.D, art.L]


def _entries(where: Path) -> list[Path]:
    return sorted(p for p in (where / "cache").glob("*.npz") if not p.name.startswith("ff-"))  # controllers only


def test_a_cached_design_is_the_fresh_one(where: Path) -> None:
    cfg = _cfg(where)
    first, origin1 = obtain_controller(cfg, save=False)
    assert origin1.startswith("designed now")
    assert len(_entries(where)) == 1
    again, origin2 = obtain_controller(cfg, save=False)
    assert origin2.startswith("loaded from the design cache")
    fresh = design(cfg, artifact_path=Path("runs") / "controllers" / "c.npz").artifact
    for got, want in zip(_matrices(again), _matrices(fresh)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    assert (again.kind, again.material, again.dt_s, again.design_key) == (fresh.kind, fresh.material, fresh.dt_s,
                                                                          fresh.design_key)
    assert again.report == fresh.report
    assert not Path("runs").exists()  # check's setup (save=False) writes nothing but the cache


def test_every_input_of_the_design_changes_the_key(where: Path) -> None:
    mat = (ROOT / "configs" / "materials" / "ipmc2.yaml").read_text()
    (where / "m_same.yaml").write_text(mat)
    (where / "m_other.yaml").write_text(mat.replace("damping_ratio:              0.1 ",
                                                    "damping_ratio:              0.11"))
    assert "0.11" in (where / "m_other.yaml").read_text()
    base = cache.cache_key(_cfg(where, material="m_same.yaml"))
    assert cache.cache_key(_cfg(where, "c2", material="m_same.yaml")) != base  # the name is in the report
    assert cache.cache_key(_cfg(where, material="m_same.yaml")) == base
    for changed in (_cfg(where, material="m_other.yaml"), _cfg(where, material="m_same.yaml", gm=9),
                    _cfg(where, material="m_same.yaml", rate=5000), _cfg(where, material="m_same.yaml", umax=3.0)):
        assert cache.design_key(changed) != cache.design_key(_cfg(where, material="m_same.yaml"))
        assert cache.cache_key(changed) != base


def test_a_changed_input_is_designed_again(where: Path) -> None:
    obtain_controller(_cfg(where), save=False)
    art, origin = obtain_controller(_cfg(where, gm=9), save=False)
    assert origin.startswith("designed now")
    assert len(_entries(where)) == 2
    fresh = design(_cfg(where, gm=9), artifact_path=Path("runs") / "controllers" / "c.npz").artifact
    np.testing.assert_allclose(art.A, fresh.A, rtol=1e-12, atol=0)


def test_the_code_is_in_the_key(where: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = _cfg(where)
    key = cache.design_key(cfg)
    monkeypatch.setattr(cache, "_code_digest", lambda: b"another version of the code")
    assert cache.design_key(cfg) != key


@pytest.mark.parametrize("damage", [*FILE_DAMAGE, "other_valid_artifact"])
def test_a_damaged_entry_is_made_again(where: Path, damage: str) -> None:
    cfg = _cfg(where)
    first, _ = obtain_controller(cfg, save=False)
    (npz,) = _entries(where)
    if damage in FILE_DAMAGE:
        spoil(npz, damage)
    else:  # a valid artifact of another design under this entry's name: only its digest tells
        other, _ = obtain_controller(_cfg(where, gm=9), save=False)
        from ieap_rt.design.artifact import save_artifact

        save_artifact(other, npz)
    art, origin = obtain_controller(cfg, save=False)
    assert origin.startswith("designed now")
    for got, want in zip(_matrices(art), _matrices(first)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    again, origin = obtain_controller(cfg, save=False)  # the entry was rewritten whole
    assert origin.startswith("loaded from the design cache")


def test_no_cache_when_the_directory_is_empty_or_unwritable(where: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", "")
    cfg = _cfg(where)
    assert cache.cache_dir() is None
    _, origin = obtain_controller(cfg, save=False)
    _, origin = obtain_controller(cfg, save=False)
    assert origin.startswith("designed now")
    blocker = where / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", str(blocker / "sub"))  # cannot be created: the command goes on
    _, origin = obtain_controller(cfg, save=False)
    assert origin.startswith("designed now")
