"""A reference whose steady state needs more than u_max_v by the model is refused before the run.

The voltage named is the model's own: |r| / |G(j w)| of the reduced actuation model (a closed form
from python-control's frequency response, not the table code's), one line, exit 2, at `check` and
at `run`; `feedforward: {accept_saturation: true}` lets the run go.
"""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from ieap_rt import materials
from ieap_rt.models import actuation_tf


def ieap(*args, **kw):
    return subprocess.run([sys.executable, "-m", "ieap_rt.cli", *args], capture_output=True, text=True,
                          timeout=300, **kw)


def _config(tmp_path, extra=""):
    p = tmp_path / "fast.yaml"
    p.write_text("material: cpc1\ncontroller: {type: pi}\nduration_s: 1\n"
                 "reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 3.0, start_s: 0.0}\n" + extra)
    return p


@pytest.mark.parametrize("command", [["check"], ["run", "--sim", "--no-record"]])
def test_a_reference_beyond_u_max_is_refused_in_one_line_naming_the_voltage(tmp_path, command):
    p = ieap(command[0], str(_config(tmp_path)), *command[1:], cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert "1 mm sine at 3 Hz" in lines[0] and "u_max_v (3.5 V)" in lines[0] and "accept_saturation" in lines[0]
    need = float(re.search(r"needs ([0-9.]+) V", lines[0]).group(1))
    G = actuation_tf(materials.load("cpc1"), reduced=True)
    want = 1e-3 / abs(complex(G(2j * np.pi * 3.0)))  # the steady state of a 1 mm sine: |r| / |G|
    assert need == pytest.approx(want, rel=0.01)
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").rglob("*.h5"))


def test_accepting_saturation_lets_it_run(tmp_path):
    cfg = _config(tmp_path, "feedforward: {accept_saturation: true}\nwatchdog: {saturation_window_s: 5}\n")
    assert ieap("check", str(cfg), cwd=tmp_path).returncode == 0
    p = ieap("run", str(cfg), "--sim", "--no-record", cwd=tmp_path)
    assert p.returncode == 0, p.stderr


def test_the_input_curve_counts(tmp_path):
    """With the material's input curve N the model asks for N(V): a 1 mm sine at 3 Hz on ipmc3 needs
    1.93 V linearly (within 3.5 V) but N^-1(1.93 V) through a strong knee (beyond 3.5 V): refused,
    naming that voltage (the closed form of this piecewise-linear N's inverse)."""
    from ieap_rt.materials import path_of

    knots, values = (0.5, 1.0, 2.0, 3.5), (0.5, 0.9, 1.4, 1.8)
    mat = tmp_path / "ipmc3_knee.yaml"
    mat.write_text(path_of("ipmc3").read_text() + f"input_curve_v: {list(knots)}\ninput_curve_n_v: {list(values)}\n")
    cfg = tmp_path / "knee.yaml"
    body = ("controller: {type: pi}\nduration_s: 1\n"
            "reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 3.0, start_s: 0.0}\n")
    cfg.write_text(f"material: {mat}\n" + body)
    p = ieap("check", str(cfg), cwd=tmp_path)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    need = float(re.search(r"needs ([0-9.]+) V", p.stderr).group(1))
    G = actuation_tf(materials.load("ipmc3"), reduced=True)
    v = 1e-3 / abs(complex(G(2j * np.pi * 3.0)))  # what the linear model needs
    assert v < 3.5
    want = knots[-1] + (v - values[-1]) * (knots[-1] - knots[-2]) / (values[-1] - values[-2])
    assert need == pytest.approx(want, rel=0.01)
    # the same reference on the linear material: reachable
    cfg.write_text("material: ipmc3\n" + body)
    assert ieap("check", str(cfg), cwd=tmp_path).returncode == 0


def test_without_feedforward_the_model_steady_state_is_refused_and_accepting_it_is_allowed(tmp_path):
    """With `feedforward: {enabled: false}` the feedback must find the steady state's voltage: the
    same refusal, and its advice (`accept_saturation: true`) is a key that then has an effect."""
    off = _config(tmp_path, "feedforward: {enabled: false}\n")
    p = ieap("check", str(off), cwd=tmp_path)
    assert p.returncode == 2 and "accept_saturation" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    accepted = _config(tmp_path, "feedforward: {enabled: false, accept_saturation: true}\n"
                                 "watchdog: {saturation_window_s: 5}\n")
    p = ieap("check", str(accepted), cwd=tmp_path)
    assert p.returncode == 0, p.stderr


def test_a_shaping_delay_below_one_loop_period_is_refused_not_named_as_a_voltage(tmp_path):
    """feedforward.delay_s below the loop's period puts Q's corner beyond Nyquist, where W = Q/G turns the
    table's rounding into any voltage: a 1 mm sine at 1 Hz on ipmc2 was refused as needing 1.96e+08 V.
    Refused in one line naming the key; at one loop period the need is the model's |r| / |G(j w)|."""
    body = ("material: ipmc2\ncontroller: {type: pi}\nduration_s: 1\n"
            "reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}\n")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(body + "feedforward: {delay_s: 1.0e-9}\n")
    p = ieap("check", str(cfg), cwd=tmp_path)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "feedforward.delay_s: 1e-09 s is shorter than one loop period" in p.stderr and " V by the model" not in p.stderr
    from ieap_rt.design.feedforward import FeedforwardConfig, reachability
    from ieap_rt.references import ReferenceConfig, build_reference

    G = actuation_tf(materials.load("ipmc2"), reduced=True)
    ref = build_reference(ReferenceConfig(kind="sine", amplitude_mm=1.0, frequency_hz=1.0, start_s=0.0), 1e4)
    need = reachability(G, ref, 1e-4, FeedforwardConfig(delay_s=1e-4))
    assert need == pytest.approx(1e-3 / abs(complex(G(2j * np.pi * 1.0))), rel=1e-3)
    # the default 5 ms is not refused at a loop slower than 200 Hz: it is one loop period there
    slow = tmp_path / "slow.yaml"
    slow.write_text(body + "rate_hz: 100\n")
    p = ieap("check", str(slow), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
