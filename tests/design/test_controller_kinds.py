"""The controller-kind registry and the two-degree-of-freedom artifact."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ieap_rt.design import controllers as kinds
from ieap_rt.design.artifact import load_artifact, save_artifact
from ieap_rt.design.build import design
from ieap_rt.design.discretize import DiscreteSS
from ieap_rt.design.controllers.pi import PIConfig, design_pi
from ieap_rt.errors import ConfigError
from ieap_rt.experiment_config import load_experiment


def _cfg(tmp_path, text):
    f = tmp_path / "x.yaml"
    f.write_text("material: ipmc2\nreference: {kind: step, amplitude_mm: 1.0}\n" + text)
    return load_experiment(f)


def test_unknown_kind_is_a_config_error_naming_the_known_ones(tmp_path):
    with pytest.raises(ConfigError, match=r"x.yaml: controller.type: unknown controller kind 'pii'; known: .*hinf.*open_loop.*pi.* \(did you mean 'pi'\?\)"):
        _cfg(tmp_path, "controller: {type: pii}\n")
    with pytest.raises(ConfigError, match=r"x.yaml: controller.options: unknown key"):
        _cfg(tmp_path, "controller: {type: pi, options: {x: 1}}\n")
    with pytest.raises(ConfigError, match=r"x.yaml: controller.hinf: a section of controller kind 'hinf', but type is 'pi'"):
        _cfg(tmp_path, "controller: {type: pi, hinf: {order: 4}}\n")
    with pytest.raises(ConfigError, match=r"x.yaml: controller.type: unknown controller kind 'file'.*give its kind as type"):
        _cfg(tmp_path, "controller: {type: file, path: k.npz}\n")
    assert set(kinds.kind_names()) >= {"pi", "hinf", "open_loop"}
    assert kinds.get_kind("hinf").title.startswith("H-infinity")


@pytest.fixture
def pi2dof():
    """A test kind registered at run time: the PI with a first-order prefilter (tau from its options)."""
    from dataclasses import dataclass

    from ieap_rt.config import param

    @dataclass(frozen=True, kw_only=True)
    class Opts:
        tau_s: float = param(0.05, gt=0, unit="s")

    def design_2dof(cfg, m, G):
        tau = cfg.controller.section.tau_s
        gains = PIConfig(kp_v_per_m=600.0, ki_v_per_m_s=9000.0)
        kd = design_pi(dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, section=gains)), m, G)
        a = math.exp(-cfg.dt_s / tau)
        F = DiscreteSS(np.array([[a]]), np.array([[1.0]]), np.array([[1 - a]]), np.array([[0.0]]), cfg.dt_s)
        return kinds.KindDesign(Kd=kd.Kd, L=kd.L, aw_text=kd.aw_text, details=kd.details, prefilter=F)

    kinds.register(kinds.ControllerKind(name="pi2dof", title="PI with a prefilter", design=design_2dof,
                                        schema=Opts))
    yield
    kinds.KINDS.unregister("pi2dof")


def test_a_registered_kind_with_a_prefilter_designs_evaluates_and_round_trips(tmp_path, pi2dof):
    gains = "pi: {kp_v_per_m: 600, ki_v_per_m_s: 9000}"
    with pytest.raises(ConfigError, match=r"x.yaml: controller.pi2dof.tau_s: must be > 0"):
        _cfg(tmp_path, "controller: {type: pi2dof, pi2dof: {tau_s: -1}}\n")
    res = design(_cfg(tmp_path, "controller: {type: pi2dof, pi2dof: {tau_s: 0.1}}\n"))
    one = design(_cfg(tmp_path, f"controller: {{type: pi, {gains}}}\n"))
    art = res.artifact
    assert art.kind == "pi2dof" and art.prefilter is not None and "prefilter     order 1" in art.report
    np.testing.assert_array_equal(art.A, one.artifact.A)  # the same feedback part
    # the prefilter (tau 0.1 s) delays the reference: the evaluated step is the 2-DOF one
    assert res.evaluation.linear.metrics.td_s > one.evaluation.linear.metrics.td_s + 0.05
    assert res.evaluation.robust is not None and res.evaluation.robust.n_plants == 216
    p = save_artifact(art, tmp_path / "k.npz")
    back = load_artifact(p)
    for x, y in zip(back.prefilter, art.prefilter):
        np.testing.assert_array_equal(x, y)


def test_format_1_artifacts_stay_readable(tmp_path):
    z = np.zeros
    np.savez(tmp_path / "old.npz", format=np.int64(1), A=z((1, 1)), B=np.ones((1, 1)), C=np.ones((1, 1)),
             D=np.ones((1, 1)), L=np.full((1, 1), 0.01), dt_s=np.float64(1e-4), kind=np.str_("pi"),
             material=np.str_("ipmc2"), report=np.str_("old"))
    art = load_artifact(tmp_path / "old.npz")
    assert art.prefilter is None and art.kind == "pi" and art.report == "old"
    np.savez(tmp_path / "half.npz", format=np.int64(2), A=z((1, 1)), B=np.ones((1, 1)), C=np.ones((1, 1)),
             D=np.ones((1, 1)), L=np.full((1, 1), 0.01), dt_s=np.float64(1e-4), kind=np.str_("pi"),
             material=np.str_("ipmc2"), report=np.str_(""), F_A=z((1, 1)))
    from ieap_rt.errors import ArtifactError

    with pytest.raises(ArtifactError, match="a prefilter needs all of F_A, F_B, F_C, F_D"):
        load_artifact(tmp_path / "half.npz")
