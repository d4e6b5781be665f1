"""Material parameter sets: the shipped files hold Table 1 in SI units; loading by name and path."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from ieap_rt import materials
from ieap_rt.errors import ConfigError

MATERIALS = ("cpc1", "ipmc2", "ipmc3")
REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", MATERIALS)
def test_every_table1_value_round_trips_in_si(name, table1_si):
    m = materials.load(name)
    assert m.name == name
    expected = table1_si[name]
    fields = {f.name for f in dataclasses.fields(m)} - {"name", "description", "source"}
    assert fields == set(expected), "Material fields and Table 1 disagree"
    for key, value in expected.items():
        assert getattr(m, key) == pytest.approx(value, rel=1e-12), key
        assert isinstance(getattr(m, key), float), key


@pytest.mark.parametrize("name", MATERIALS)
def test_derived_properties(name, table1_si):
    m = materials.load(name)
    assert m.half_thickness_m == pytest.approx(table1_si[name]["thickness_m"] / 2, rel=1e-15)
    assert m.temperature_k == pytest.approx(table1_si[name]["room_temperature_c"] + 273.15, rel=1e-15)


def test_shipped_lists_the_three_materials():
    assert set(MATERIALS) <= set(materials.shipped())


def test_load_by_path_str_and_path(tmp_path, table1_si):
    dst = tmp_path / "my_sample.yaml"
    shutil.copy(REPO / "configs" / "materials" / "ipmc2.yaml", dst)
    by_str = materials.load(str(dst))
    by_path = materials.load(dst)
    assert by_str == by_path == materials.load("ipmc2")
    assert by_path.thickness_m == pytest.approx(table1_si["ipmc2"]["thickness_m"])


def test_load_by_relative_path(tmp_path, monkeypatch):
    (tmp_path / "mat").mkdir()
    shutil.copy(REPO / "configs" / "materials" / "cpc1.yaml", tmp_path / "mat" / "cpc1.yaml")
    monkeypatch.chdir(tmp_path)
    assert materials.load("mat/cpc1.yaml") == materials.load("cpc1")


def test_material_is_frozen():
    m = materials.load("ipmc2")
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.thickness_m = 1.0  # type: ignore[misc]


def test_replace_returns_a_changed_copy():
    m = materials.load("ipmc2")
    m2 = m.replace(damping_ratio=0.2)
    assert m2.damping_ratio == 0.2 and m.damping_ratio == 0.1


def test_unknown_name_is_one_line_config_error():
    with pytest.raises(ConfigError) as exc:
        materials.load("ipmc9")
    msg = str(exc.value)
    assert "\n" not in msg and "ipmc9" in msg and "cpc1" in msg
