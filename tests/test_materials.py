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
    fields = {f.name for f in dataclasses.fields(m)} - {"name", "description", "source", "input_curve_v",
                                                       "input_curve_n_v"}  # optional: the input curve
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


def test_a_material_is_checked_once_per_content(tmp_path, monkeypatch):
    """models.load_material parses and checks a file once however often a command asks for it, and
    again as soon as its content changes (even to a text of the same length)."""
    from ieap_rt import models

    calls = []
    real = models.material_problem
    monkeypatch.setattr(models, "material_problem", lambda m: calls.append(m.name) or real(m))
    text = materials.path_of("ipmc2").read_text()
    p = tmp_path / "m.yaml"
    p.write_text(text)
    first = models.load_material(p)
    assert models.load_material(str(p)) is first and calls == ["ipmc2"]
    p.write_text(text.replace("name: ipmc2", "name: ipmc9"))
    again = models.load_material(p)
    assert again.name == "ipmc9" and calls == ["ipmc2", "ipmc9"]
