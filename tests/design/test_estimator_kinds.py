"""The estimator-kind registry: a kind is one module (schema, builder, flags) and one registration."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from ieap_rt import materials
from ieap_rt.config import dump_yaml, param
from ieap_rt.design import estimators
from ieap_rt.design.estimators.inverse import InverseConfig, inverse_estimator
from ieap_rt.errors import ConfigError
from ieap_rt.experiment_config import load_experiment

DT = 1e-4


@dataclass(frozen=True, kw_only=True)
class SlowConfig:
    corner_hz: float = param(0.05, gt=0, le=1.0, unit="Hz", doc="the leak's corner")


def _slow(material, dt_s, cfg: SlowConfig, *, limit_s=None):
    return inverse_estimator(material, dt_s, InverseConfig(leak_hz=cfg.corner_hz))


@pytest.fixture
def slow():
    """A kind registered at run time: the inverse with its own key for the leak."""
    estimators.register(estimators.EstimatorKind("slow", SlowConfig, _slow, forgets_level=lambda c: c.corner_hz))
    yield
    estimators.KINDS.unregister("slow")


def _cfg(tmp_path, estimator: str, feedback: str = "ieap"):
    f = tmp_path / "x.yaml"
    f.write_text(f"material: ipmc2\nfeedback: {feedback}\ncontroller: {{type: pi, pi: {{kp_v_per_m: 600, "
                 f"ki_v_per_m_s: 9000}}}}\nreference: {{kind: constant, amplitude_mm: 0.5}}\nestimator: {estimator}\n")
    return load_experiment(f).cfg


def test_a_registered_kind_parses_its_own_keys_and_builds(tmp_path, slow):
    cfg = _cfg(tmp_path, "{kind: slow, corner_hz: 0.1}")
    assert cfg.estimator.section == SlowConfig(corner_hz=0.1) and cfg.estimator.corner_hz == 0.1
    est = estimators.build_estimator(materials.load("ipmc2"), DT, cfg.estimator)
    want = inverse_estimator(materials.load("ipmc2"), DT, InverseConfig(leak_hz=0.1))
    for x, y in zip(est.abcd, want.abcd):
        np.testing.assert_array_equal(x, y)
    assert "corner_hz: 0.1" in dump_yaml(cfg.estimator)  # the run file records its key beside the others'
    with pytest.raises(ConfigError, match=r"x.yaml: estimator.corner_hz: only the slow estimator uses it "
                                          r"\(kind is 'inverse'\): set kind: slow, or remove it"):
        _cfg(tmp_path, "{kind: inverse, corner_hz: 0.1}")
    with pytest.raises(ConfigError, match=r"x.yaml: estimator.corner_hz: must be <= 1 Hz, got 5"):
        _cfg(tmp_path, "{kind: slow, corner_hz: 5}")


def test_unknown_kind_and_key_are_one_line_and_the_feedback_picks_a_null_kind(tmp_path):
    with pytest.raises(ConfigError, match=r"x.yaml: estimator.kind: must be one of inverse, observer, got 'slow'"):
        _cfg(tmp_path, "{kind: slow}")
    with pytest.raises(ConfigError, match=r"x.yaml: estimator.leek_hz: unknown key \(did you mean 'leak_hz'\?\)"):
        _cfg(tmp_path, "{leek_hz: 0.1}")
    assert _cfg(tmp_path, "{}").estimator.kind == "observer"
    assert _cfg(tmp_path, "{leak_hz: 0.05}", feedback="laser").estimator.section == InverseConfig(leak_hz=0.05)
    with pytest.raises(ConfigError, match=r"x.yaml: estimator.leak_hz: only the inverse estimator uses it"):
        _cfg(tmp_path, "{leak_hz: 0.05}")  # IEAP feedback: the observer


def test_a_chosen_value_replaces_its_kinds_key(tmp_path):
    cfg = _cfg(tmp_path, "{kind: observer}")
    assert cfg.estimator.with_values(model_noise_v_per_sqrt_hz=0.01).model_noise_v_per_sqrt_hz == 0.01
    assert cfg.estimator.model_noise_v_per_sqrt_hz is None


def test_the_section_parses_alike_at_the_top_and_nested():
    from ieap_rt.config import parse
    from ieap_rt.errors import ConfigError as Err

    top = parse(estimators.EstimatorConfig, {"kind": "inverse", "leak_hz": 0.1}, source="s", path="estimator")
    assert top == estimators.EstimatorConfig.of("inverse", leak_hz=0.1) and top.leak_hz == 0.1
    with pytest.raises(Err, match=r"^--leak-hz: leak_hz: must be <= 1 Hz, got 5$"):
        parse(estimators.EstimatorConfig, {"leak_hz": 5}, source="--leak-hz")
