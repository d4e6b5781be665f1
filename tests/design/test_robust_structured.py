"""The fixed-structure 2-DOF controller: its transfer functions against their closed forms, and the
design's step (prefilter outside the loop) against python-control's simulation of the same loop."""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np
import pytest
from scipy import signal

from ieap_rt.design.build import design
from ieap_rt.design.controllers.robust_structured import RobustStructuredConfig
from ieap_rt.design.controllers.robust_structured import feedback_tf, prefilter_tf
from ieap_rt.experiment_config import load_experiment
from ieap_rt.materials import load as load_material
from ieap_rt.models import actuation_tf

C = RobustStructuredConfig(k_v_per_m=2000.0, integral_zero_rad_s=20.0, zero_w_rad_s=50.0, zero_damping=0.12,
                     pole_rad_s=400.0, pole_w_rad_s=150.0, pole_damping=0.3, prefilter_order=3, prefilter_rad_s=60.0)


def test_feedback_is_its_formula() -> None:
    K = feedback_tf(C)
    for w in (0.3, 7.0, 50.0, 400.0, 5e3):
        s = 1j * w
        want = (2000.0 * (1 + 20.0 / s) * (s**2 / 50.0**2 + 2 * 0.12 * s / 50.0 + 1)
                / ((s / 400.0 + 1) * (s**2 / 150.0**2 + 2 * 0.3 * s / 150.0 + 1)))
        assert complex(K(s)) == pytest.approx(want, rel=1e-12)
    assert sorted(abs(p) for p in K.poles())[0] == 0.0  # integral action


def test_prefilter_is_the_bessel_lowpass() -> None:
    F = prefilter_tf(C)
    assert abs(complex(F(0j))) == pytest.approx(1.0, rel=1e-12)
    assert abs(complex(F(60.0j))) == pytest.approx(1 / np.sqrt(2), rel=1e-9)  # -3 dB at prefilter_rad_s
    b, a = signal.bessel(3, 60.0, analog=True, norm="mag")
    assert complex(F(25.0j)) == pytest.approx(np.polyval(b, 25.0j) / np.polyval(a, 25.0j), rel=1e-12)


def test_design_step_is_python_controls_two_dof_loop(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    fields = ", ".join(f"{k}: {v}" for k, v in vars(C).items())
    p.write_text(f"material: ipmc2\ncontroller: {{type: robust_structured, robust_structured: {{{fields}}}}}\n")
    res = design(load_experiment(p))
    y = res.evaluation.linear.y_m
    dt = 1e-4
    G = ct.c2d(ct.ss(actuation_tf(load_material("ipmc2"), reduced=True)), dt, "zoh")
    K = ct.c2d(ct.ss(feedback_tf(C)), dt, "tustin")
    F = ct.c2d(ct.ss(prefilter_tf(C)), dt, "tustin")
    loop = ct.feedback(G * K, 1) * F
    t = np.arange(y.size) * dt
    ref = ct.forced_response(loop, t, np.full(t.size, 1e-3)).outputs
    assert np.max(np.abs(y - ref)) < 1e-9 * 1e-3
    # the prefilter is what shapes the step: without it the same loop overshoots more
    bare = ct.forced_response(ct.feedback(G * K, 1), t, np.full(t.size, 1e-3)).outputs
    assert np.max(bare) > np.max(y)
    assert res.artifact.kind == "robust_structured" and res.artifact.order == 4


def test_the_artifact_carries_the_prefilter_the_loop_applies(tmp_path: Path) -> None:
    from ieap_rt.design import build_controller

    fields = ", ".join(f"{k}: {v}" for k, v in vars(C).items())
    p = tmp_path / "s.yaml"
    p.write_text(f"material: ipmc2\ncontroller: {{type: robust_structured, robust_structured: {{{fields}}}}}\n")
    art = build_controller(load_experiment(p))
    assert art.prefilter is not None and art.prefilter[0].shape == (3, 3)
    F = ct.c2d(ct.ss(prefilter_tf(C)), 1e-4, "tustin")
    Fa = ct.ss(*art.prefilter, 1e-4)
    for w in (1.0, 30.0, 200.0):
        z = np.exp(1j * w * 1e-4)
        assert complex(Fa(z)) == pytest.approx(complex(F(z)), rel=1e-9)
    one = fields.replace("prefilter_order: 3", "prefilter_order: 0").replace(", prefilter_rad_s: 60.0", "")
    p.write_text(f"material: ipmc2\ncontroller: {{type: robust_structured, robust_structured: {{{one}}}}}\n")
    art = build_controller(load_experiment(p))
    assert art.kind == "robust_structured" and art.order == 4 and "prefilter     none" in art.report
