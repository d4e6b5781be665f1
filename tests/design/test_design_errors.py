"""Bad input gives one-line DesignError / ArtifactError / ConfigError naming the cause; no traceback."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import control as ct
import numpy as np
import pytest

from ieap_rt.cli import main
from ieap_rt.design import ControllerArtifact, build_controller, load_artifact, save_artifact
from ieap_rt.design.controllers.weights import WeightConfig
from ieap_rt.design.controllers.hinf import reduce_controller, synthesize
from ieap_rt.design.controllers.weights import default_weights, weight_tf
from ieap_rt.errors import ArtifactError, ConfigError, DesignError
from ieap_rt.experiment_config import load_experiment
from ieap_rt.materials import load as load_material
from ieap_rt.models import actuation_tf


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    assert "\n" not in text and text
    return text


def _cfg(tmp_path: Path, body: str, name: str = "x.yaml"):
    p = tmp_path / name
    p.write_text(body)
    return load_experiment(p)


def _G(material: str = "ipmc2") -> ct.StateSpace:
    return ct.ss(actuation_tf(load_material(material), reduced=True))


def test_weight_with_a_pole_at_zero() -> None:
    with pytest.raises(DesignError) as ei:
        weight_tf(WeightConfig(m=2.0, wb_rad_s=30.0, a=0.0), "W_e")
    assert "pole at s = 0" in _one_line(ei.value) and "W_e" in str(ei.value)
    with pytest.raises(DesignError, match="imaginary axis"):
        weight_tf(WeightConfig(num=(1.0, 1.0), den=(1.0, 0.0)), "W_e")


def test_improper_weight() -> None:
    with pytest.raises(DesignError) as ei:
        weight_tf(WeightConfig(num=(1.0, 2.0, 3.0), den=(1.0, 5.0)), "W_u")
    assert "improper" in _one_line(ei.value)


def test_infeasible_synthesis_is_translated(tmp_path: Path) -> None:
    # a strictly proper W_u: D12 = 0, the H-infinity problem is singular (SB10AD refuses it)
    cfg = _cfg(
        tmp_path,
        "material: ipmc2\ncontroller:\n  type: hinf\n  hinf:\n    wu: {num: [1000.0], den: [1.0, 100.0]}\n",
    )
    with pytest.raises(DesignError) as ei:
        build_controller(cfg)
    assert "infeasible" in _one_line(ei.value) and "W_u is strictly proper" in str(ei.value)


def test_slycot_errors_are_translated(monkeypatch: pytest.MonkeyPatch) -> None:
    from slycot.exceptions import SlycotArithmeticError

    def fail(*_args, **_kw):
        raise SlycotArithmeticError("\nThe X-Riccati equation\nwas not solved successfully", 2)

    import slycot

    monkeypatch.setattr(slycot, "sb10ad", fail)  # the synthesis imports it from slycot where it runs
    we, wu = default_weights("ipmc2")
    with pytest.raises(DesignError) as ei:
        synthesize(_G(), weight_tf(we, "W_e"), weight_tf(wu, "W_u"))
    assert "infeasible" in _one_line(ei.value) and "X-Riccati" in str(ei.value)
    assert isinstance(ei.value.__cause__, SlycotArithmeticError)


def test_destabilizing_reduction_order() -> None:
    G = _G("ipmc3")
    we, wu = default_weights("ipmc3")
    res = synthesize(G, weight_tf(we, "W_e"), weight_tf(wu, "W_u"))
    with pytest.raises(DesignError) as ei:
        reduce_controller(G, res.K, 2)
    assert "order 2" in _one_line(ei.value) and "destabilizes" in str(ei.value)


def test_destabilizing_order_from_the_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("material: ipmc3\ncontroller: {type: hinf, hinf: {order: 2}}\n")
    assert main(["design", str(p), "--out", str(tmp_path / "k.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "destabilizes" in err and "Traceback" not in err


def test_unstable_discretization(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, "material: ipmc3\nrate_hz: 30\ncontroller: {type: hinf}\n")
    with pytest.raises(DesignError) as ei:
        build_controller(cfg)
    assert "unstable" in _one_line(ei.value) and "30 Hz" in str(ei.value)


@pytest.mark.parametrize(
    "body, key",
    [
        ("controller: {type: hinf, hinf: {we: {m: 2, wb_rad_s: 30}}}", "controller.hinf.we.a"),
        ("controller: {type: hinf, hinf: {we: {m: -1, wb_rad_s: 30, a: 1e-4}}}", "controller.hinf.we.m"),
        ("controller: {type: hinf, hinf: {order: 0}}", "controller.hinf.order"),
        ("controller: {type: pi, pi: {kp_v_per_m: 100}}", "controller.pi.ki_v_per_m_s"),
        ("controller: {type: pi, discretization: matched}", "controller.discretization"),
        ("controller: {type: file}", "controller.type"),
        ("controller: {type: pi, pi: {gm_min_db: -1}}", "controller.pi.gm_min_db"),
        ("controller: {type: pi, pi: {pm_min_deg: 95}}", "controller.pi.pm_min_deg"),
        ("controller: {type: pi, pi: {gm_min_db: .nan}}", "controller.pi.gm_min_db"),
        ("controller: {type: pi, pi: {pm_min_deg: fast}}", "controller.pi.pm_min_deg"),
        ("controller: {type: pi, pi: {gm_min: 6}}", "controller.pi.gm_min"),
        ("controller: {type: robust_structured}", "controller.robust_structured"),
        ("controller: {type: robust_structured, robust_structured: {k_v_per_m: 1}}", "controller.robust_structured"),
    ],
)
def test_config_errors(tmp_path: Path, body: str, key: str) -> None:
    with pytest.raises(ConfigError) as ei:
        _cfg(tmp_path, "material: ipmc2\n" + body + "\n")
    assert key in _one_line(ei.value)


def _art(**changes) -> ControllerArtifact:
    base = ControllerArtifact(
        A=np.array([[1.0]]), B=np.array([[0.1]]), C=np.array([[1.0]]), D=np.array([[50.0]]),
        L=np.array([[0.01]]), dt_s=1e-4, kind="pi", material="ipmc2", report="r",
    )
    return dataclasses.replace(base, **changes)


def test_artifact_round_trip_and_dt_check(tmp_path: Path) -> None:
    p = save_artifact(_art(), tmp_path / "a" / "b.npz")
    art = load_artifact(p, dt_s=1e-4)
    assert art.kind == "pi" and art.report == "r" and art.order == 1
    with pytest.raises(ArtifactError) as ei:
        load_artifact(p, dt_s=1e-3)
    assert "10000 Hz" in _one_line(ei.value) and "1000 Hz" in str(ei.value)


def _raw(tmp_path: Path, **arrays) -> Path:
    p = tmp_path / "raw.npz"
    base = dict(
        format=np.int64(1), A=np.eye(2) * 0.5, B=np.ones((2, 1)), C=np.ones((1, 2)), D=np.zeros((1, 1)),
        L=np.zeros((2, 1)), dt_s=np.float64(1e-4), kind=np.str_("hinf"), material=np.str_("ipmc2"),
        report=np.str_(""),
    )
    base.update(arrays)
    np.savez(p, **{k: v for k, v in base.items() if v is not None})
    return p


@pytest.mark.parametrize(
    "arrays, words",
    [
        (dict(B=np.ones((3, 1))), "B has shape (3, 1)"),
        (dict(C=np.ones((2, 2))), "C has shape"),
        (dict(A=np.array([[np.nan, 0], [0, 0.5]])), "non-finite"),
        (dict(A=np.eye(2) * 1.5), "unstable"),
        (dict(L=np.ones((2, 1)) * 5), "anti-windup"),
        (dict(L=None), "missing L"),
        (dict(format=np.int64(99)), "format 99"),
        (dict(kind=np.str_("lqr")), "kind"),
    ],
)
def test_bad_artifact_files(tmp_path: Path, arrays: dict, words: str) -> None:
    with pytest.raises(ArtifactError) as ei:
        load_artifact(_raw(tmp_path, **arrays))
    assert words in _one_line(ei.value)


def test_missing_and_unreadable_artifact(tmp_path: Path) -> None:
    with pytest.raises(ArtifactError, match="no such controller file"):
        load_artifact(tmp_path / "none.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ArtifactError) as ei:
        load_artifact(junk)
    _one_line(ei.value)


def test_file_controller_for_another_material(tmp_path: Path) -> None:
    save_artifact(_art(), tmp_path / "k.npz")
    cfg = _cfg(tmp_path, "material: cpc1\ncontroller: {type: pi, path: k.npz}\n")
    with pytest.raises(ArtifactError, match="designed for ipmc2"):
        build_controller(cfg)


def test_unwritable_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = tmp_path / "c.yaml"
    p.write_text("material: ipmc2\ncontroller: {type: pi, pi: {kp_v_per_m: 500, ki_v_per_m_s: 20000}}\n")
    assert main(["design", str(p), "--out", str(blocker / "sub" / "k.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write" in err


@pytest.mark.parametrize(
    "we, needle",
    [
        ("{bessel_order: 4, wb_rad_s: 40, m: 2, a: 1.0e-4}", "wh_rad_s"),
        ("{bessel_order: 9, wb_rad_s: 40, m: 2, a: 1.0e-4, wh_rad_s: 120}", "bessel_order"),
        ("{bessel_order: 4, wb_rad_s: 40, m: 2, a: 1.0e-4, wh_rad_s: 120, num: [1.0], den: [1.0]}", "not both"),
    ],
)
def test_bad_target_weight_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], we: str, needle: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(f"material: ipmc2\ncontroller: {{type: hinf, hinf: {{we: {we}}}}}\n")
    assert main(["design", str(p), "--out", str(tmp_path / "k.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "controller.hinf.we" in err and "Traceback" not in err


def test_margin_floor_nobody_can_meet(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, "material: ipmc2\ncontroller: {type: pi, pi: {gm_min_db: 40, pm_min_deg: 89}}\n")
    with pytest.raises(DesignError) as ei:
        build_controller(cfg)
    assert "GM >= 40 dB and PM >= 89 deg" in _one_line(ei.value)


def test_an_estimator_discretization_without_a_state_space_form_is_one_line(tmp_path, capsys, monkeypatch):
    """``matched`` exists for transfer functions only: the run refuses it naming the key (no traceback)."""
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "m.yaml"
    p.write_text("material: ipmc2\nfeedback: ieap\ncontroller: {type: pi}\n"
                 "estimator: {kind: inverse, discretization: matched}\nreference: {kind: step, amplitude_mm: 1.0, start_s: 0.05}\n"
                 "duration_s: 0.1\n")
    assert main(["run", str(p), "--sim"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "m.yaml: estimator.discretization: discretization 'matched' is not available" in err
