"""The shipped configs design, and the saved artifacts reproduce the reported figures when the loop
is rebuilt and simulated independently (python-control's interconnection; the limit closed sample by
sample, tests/loop_truth.py)."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest
from loop_truth import limited_response, open_limit

from ieap_rt.cli import main
from ieap_rt.design import build_controller, load_artifact, save_artifact
from ieap_rt.design.build import design
from ieap_rt.experiment_config import load_experiment
from ieap_rt.metrics import step_metrics
from ieap_rt.materials import load as load_material
from ieap_rt.models import actuation_tf

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
NAMES = [f"{k}_{m}" for k in ("pi", "hinf") for m in ("cpc1", "ipmc2", "ipmc3")] + ["hinf_ipmc2_fast"]


@functools.lru_cache(maxsize=None)
def _designed(name: str):
    exp = load_experiment(CONFIGS / f"{name}.yaml")
    return exp.cfg, design(exp)


def _independent_loop(art, material: str) -> ct.StateSpace:
    """r -> [y, u] of the artifact with the ZOH model, built by python-control."""
    G = ct.ss(actuation_tf(load_material(material), reduced=True))
    Gd = ct.c2d(G, art.dt_s, "zoh")
    K = ct.ss(art.A, art.B, art.C, art.D, art.dt_s)
    K = ct.ss(K, inputs="e", outputs="u")
    Gd = ct.ss(Gd, inputs="u", outputs="y")
    err = ct.summing_junction(inputs=["r", "-y"], outputs="e", dt=art.dt_s)
    return ct.interconnect([K, Gd, err], inputs="r", outputs=["y", "u"])


def _limited_loop(art, material: str, u_max: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The artifact in python-control's loop with the ZOH model, the limit closed sample by sample."""
    Gd = ct.c2d(ct.ss(actuation_tf(load_material(material), reduced=True)), art.dt_s, "zoh")
    sys = open_limit(Gd, (art.A, art.B, art.C, art.D), art.dt_s, L=art.L, pre=art.prefilter_ss(),
                     outputs=("y", "u_sat"))
    out = limited_response([sys], np.full(n, 1e-3), u_max)[:, 0]
    return out[:, 1], out[:, 2]


@pytest.mark.parametrize("name", NAMES)
def test_artifact_reproduces_reported_step(name: str, tmp_path: Path) -> None:
    cfg, res = _designed(name)
    path = save_artifact(res.artifact, tmp_path / f"{name}.npz")
    art = load_artifact(path, dt_s=cfg.dt_s)
    assert art.A.shape == (art.order, art.order) and art.L.shape == (art.order, 1)
    assert max(abs(np.linalg.eigvals(art.A - art.L @ art.C))) < 1
    lin = res.evaluation.linear
    T = lin.t_s[-1]
    t = np.arange(int(round(T / art.dt_s)) + 1) * art.dt_s
    out = ct.forced_response(_independent_loop(art, cfg.material), t, np.full(t.size, 1e-3)).outputs
    m = step_metrics(t, out[0], 1e-3)
    got = lin.metrics.as_dict()
    for key, val in m.as_dict().items():
        if val is None:
            assert got[key] is None, key
        else:
            assert got[key] == pytest.approx(val, rel=1e-6, abs=1e-9), key
    assert lin.u_peak_v == pytest.approx(np.max(np.abs(out[1])), rel=1e-6)


@pytest.mark.parametrize("name", ["hinf_cpc1", "pi_ipmc2", "hinf_ipmc3"])
def test_limited_response_follows_the_antiwindup_contract(name: str) -> None:
    cfg, res = _designed(name)
    lim = res.evaluation.limited
    n = min(lim.t_s.size, 6000)
    y, u = _limited_loop(res.artifact, cfg.material, cfg.u_max_v, n)
    assert np.max(np.abs(u)) <= cfg.u_max_v
    np.testing.assert_allclose(y, lim.y_m[:n], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(u, lim.u_v[:n], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
def test_targets_hinf_faster_than_pi(material: str) -> None:
    # the robust defaults' targets are worst-case ones (tests/design/test_robust_defaults.py); on the
    # model they are still faster than PI, with little overshoot and a small controller
    _, h = _designed(f"hinf_{material}")
    _, p = _designed(f"pi_{material}")
    mh, mp = h.evaluation.limited.metrics, p.evaluation.limited.metrics
    assert mh.ts_s <= 0.20
    assert mh.po_pct <= 15.0
    assert mh.ts_s < mp.ts_s
    assert h.artifact.order <= 5


def test_fast_option_meets_issue_3s_nominal_targets() -> None:
    _, h = _designed("hinf_ipmc2_fast")
    m = h.evaluation.linear.metrics
    assert m.ts_s <= 0.10 and m.po_pct <= 15.0 and h.artifact.order == 5 and h.artifact.kind == "hinf"


def test_report_names_the_limit_where_the_model_cannot_keep_it() -> None:
    _, res = _designed("hinf_cpc1")
    assert res.evaluation.linear.u_peak_v > 3.5
    assert "does NOT stay" in res.artifact.report
    for name in ("hinf_ipmc2", "hinf_ipmc3", "hinf_ipmc2_fast"):  # the model allows 1 mm within 3.5 V
        _, ok = _designed(name)
        assert ok.evaluation.linear.u_peak_v <= 3.5, name
        assert "stays within the limit" in ok.artifact.report, name
        # the limit never engages, so the limited response is the linear one
        assert ok.evaluation.limited.metrics.ts_s == pytest.approx(ok.evaluation.linear.metrics.ts_s)


def test_build_controller_loads_a_file_config(tmp_path: Path) -> None:
    cfg, res = _designed("hinf_ipmc2_fast")
    save_artifact(res.artifact, tmp_path / "k.npz")
    f = tmp_path / "file.yaml"
    f.write_text("material: ipmc2\ncontroller: {type: hinf, path: k.npz}\n")
    art = build_controller(load_experiment(f))
    np.testing.assert_array_equal(art.A, res.artifact.A)
    assert art.kind == "hinf" and art.material == "ipmc2" and "Table 3" in art.report


def test_cli_json_matches_the_artifact(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sub" / "k.npz"
    assert main(["design", str(CONFIGS / "hinf_ipmc2_fast.yaml"), "--out", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"controller", "material", "order", "gamma", "step", "u_peak_v", "robust", "artifact"}
    assert set(d["step"]) == {"td_s", "tr_s", "tp_s", "po_pct", "ts_s"}
    rob = _designed("hinf_ipmc2_fast")[1].evaluation.robust
    assert d["robust"]["n_plants"] == rob.n_plants == 216
    assert d["robust"]["stable_fraction"] == rob.stable_fraction
    assert d["robust"]["worst_gm_db"] == pytest.approx(rob.worst_gm_db)
    assert {"worst_ts_s", "worst_po_pct", "worst_pm_deg"} <= set(d["robust"])
    assert d["controller"] == "hinf" and d["material"] == "ipmc2" and d["order"] == 5
    assert d["gamma"] > 0 and math.isfinite(d["u_peak_v"]) and d["artifact"] == str(out)
    art = load_artifact(out)
    assert d["step"]["ts_s"] == pytest.approx(_designed("hinf_ipmc2_fast")[1].evaluation.linear.metrics.ts_s)
    assert "paper Table 3" in art.report and "artifact" in art.report and "robustness: 216 plants" in art.report


def test_cli_text_report_and_default_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("IEAP_RT_CONTROLLER_DIR")  # the default: runs/controllers under the working directory
    assert main(["design", str(CONFIGS / "pi_ipmc2.yaml")]) == 0
    text = capsys.readouterr().out
    assert (tmp_path / "runs" / "controllers" / "pi_ipmc2.npz").is_file()
    for word in ("PI", "kp =", "margins", "bandwidth", "paper Table 3", "limited", "anti-windup"):
        assert word in text
