"""Config loading: every bad input is one line naming the file, the key path and what was expected."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from ieap_rt import config, materials
from ieap_rt.config import FieldError, param
from ieap_rt.errors import ConfigError

GOOD = (Path(__file__).resolve().parents[1] / "configs" / "materials" / "ipmc2.yaml").read_text()


def with_value(key: str, raw: str | None, text: str = GOOD) -> str:
    """The shipped ipmc2 file with ``key``'s value replaced by the raw YAML text (None: line removed)."""
    pattern = re.compile(rf"^{key}:.*$", re.M)
    assert pattern.search(text), key
    return pattern.sub("" if raw is None else f"{key}: {raw}", text)


def write(tmp_path: Path, content: str | bytes, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return p


# (id, file content, substrings the single line must contain besides the file name)
BAD_CASES = [
    ("missing key", with_value("diffusivity_m2_s", None), ["diffusivity_m2_s", "missing", "expected a number"]),
    ("unknown key typo", GOOD.replace("damping_ratio:", "dampng_ratio:"),
     ["dampng_ratio", "unknown key", "did you mean 'damping_ratio'"]),
    ("string for a number", with_value("youngs_modulus_pa", '"154 MPa"'),
     ["youngs_modulus_pa", "expected a number", "154 MPa"]),
    ("bool for a number", with_value("thickness_m", "true"), ["thickness_m", "expected a number", "True"]),
    ("nan", with_value("natural_frequency_hz", ".nan"), ["natural_frequency_hz", "finite number", "nan"]),
    ("inf", with_value("inertia_kg_m2", ".inf"), ["inertia_kg_m2", "finite number", "inf"]),
    ("minus inf", with_value("inertia_kg_m2", "-.inf"), ["inertia_kg_m2", "finite number", "-inf"]),
    ("zero thickness", with_value("thickness_m", "0"), ["thickness_m", "must be > 0", "got 0"]),
    ("negative length", with_value("operational_length_m", "-2.53e-3"),
     ["operational_length_m", "must be > 0", "-0.00253"]),
    ("zero coupling", with_value("coupling_actuator_j_c", "0"), ["coupling_actuator_j_c", "must not be 0"]),
    ("damping >= 1", with_value("damping_ratio", "1.5"), ["damping_ratio", "must be < 1", "1.5"]),
    ("below absolute zero", with_value("room_temperature_c", "-300"), ["room_temperature_c", "> -273.15"]),
    ("list for a number", with_value("sensor_width_m", "[1, 2]"), ["sensor_width_m", "expected a number"]),
    ("number for a string", with_value("name", "12"), ["name", "expected a string", "12"]),
    ("empty file", "", ["empty", "expected a YAML mapping"]),
    ("only comments", "# nothing here\n\n", ["empty", "expected a YAML mapping"]),
    ("binary garbage", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe\x01garbage", ["not a text file", "expected a YAML"]),
    ("NUL character", "name: x\x00\n", ["not valid YAML", "unacceptable character"]),
    ("tab-indented broken YAML", "name: ipmc2\nthickness_m:\n\t- 353e-6\n", ["not valid YAML", "line 3", "\\t"]),
    ("unclosed bracket", "name: [ipmc2\n", ["not valid YAML"]),
    ("a list instead of a mapping", "- 353e-6\n- 154e6\n", ["expected a YAML mapping", "list"]),
    ("a scalar instead of a mapping", "just some text\n", ["expected a YAML mapping", "str"]),
    ("duplicate key", GOOD + "thickness_m: 1e-3\n", ["not valid YAML", "duplicate key 'thickness_m'"]),
    ("unhashable key", "[a, b]: 1\n", ["not valid YAML", "key"]),
    ("python tag", "name: !!python/object:os.system x\n", ["not valid YAML", "tag"]),
]


@pytest.mark.parametrize("content, needles", [c[1:] for c in BAD_CASES], ids=[c[0] for c in BAD_CASES])
def test_bad_input_is_one_line_with_file_key_and_expectation(tmp_path, content, needles):
    path = write(tmp_path, content)
    with pytest.raises(ConfigError) as exc:
        materials.load(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    for needle in needles:
        assert needle in msg, (needle, msg)


def test_missing_file_and_directory(tmp_path):
    for path, needle in ((tmp_path / "nope.yaml", "no such file"), (tmp_path, "is a directory")):
        with pytest.raises(ConfigError) as exc:
            config.read_yaml(path)
        msg = str(exc.value)
        assert "\n" not in msg and msg.startswith(f"{path}: ") and needle in msg


def test_exponent_without_dot_is_a_float(tmp_path):
    path = write(tmp_path, with_value("through_resistance_ohm_m", "1e-5"))
    assert config.read_yaml(path)["through_resistance_ohm_m"] == 1e-5
    m = materials.load(path)
    assert isinstance(m.through_resistance_ohm_m, float) and m.through_resistance_ohm_m == 1e-5
    # and the plain YAML 1.1 forms still mean what they mean
    data = config.read_yaml(write(tmp_path, "a: 1e6\nb: 12\nc: .5\nd: '1e-6'\ne: 1_000\n", "forms.yaml"))
    assert data == {"a": 1e6, "b": 12, "c": 0.5, "d": "1e-6", "e": 1000}
    assert isinstance(data["a"], float) and isinstance(data["b"], int)


def test_integer_for_a_float_is_accepted(tmp_path):
    m = materials.load(write(tmp_path, with_value("anion_concentration_mol_m3", "1068")))
    assert m.anion_concentration_mol_m3 == 1068.0 and isinstance(m.anion_concentration_mol_m3, float)


# a small schema with a nested section, to check key paths, choices and cross-field validation


@dataclass(frozen=True, kw_only=True)
class _Weight:
    m: float = param(gt=1)
    wb_hz: float = param(gt=0, unit="Hz")


@dataclass(frozen=True, kw_only=True)
class _Ctl:
    type: str = param()
    we: _Weight = param()
    order: int = param(5, ge=1)

    def validate(self) -> None:
        if self.we.wb_hz > 100:
            raise FieldError("we.wb_hz", f"must be <= 100 Hz, got {self.we.wb_hz:g}")


@pytest.mark.parametrize(
    "data, expected",
    [
        ({"type": "hinf", "we": {"m": 0.5, "wb_hz": 1}}, "x.yaml: controller.we.m: must be > 1, got 0.5"),
        ({"type": "hinf", "we": {"m": 2}}, "x.yaml: controller.we.wb_hz: missing (expected a number, > 0, Hz)"),
        ({"type": "hinf", "we": {"m": 2, "wb_hz": 1, "mm": 1}}, "x.yaml: controller.we.mm: unknown key (did you mean 'm'?)"),
        ({"type": "hinf", "we": {"m": 2, "wb_hz": 200}}, "x.yaml: controller.we.wb_hz: must be <= 100 Hz, got 200"),
        ({"type": "hinf", "we": 3}, "x.yaml: controller.we: expected a mapping (section), got 3"),
        ({"type": "hinf", "we": {"m": 2, "wb_hz": 1}, "order": 2.5}, "x.yaml: controller.order: expected an integer, got 2.5"),
    ],
)
def test_nested_key_paths(data, expected):
    with pytest.raises(ConfigError) as exc:
        config.parse(_Ctl, data, source="x.yaml", path="controller")
    assert str(exc.value) == expected


def test_parse_and_dump_round_trip(tmp_path):
    m = materials.load("ipmc2")
    path = write(tmp_path, config.dump_yaml(m), "dumped.yaml")
    assert materials.load(path) == m
