"""The actuator's static input curve from an amplitude sweep (``identify sweep`` with
``amplitudes_v``, ``identify fit --curve``), against curves known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from scipy import integrate

from ieap_rt.cli import main
from ieap_rt.identify.curve import fit_curve, linearize_sweep
from ieap_rt.identify.sweepfile import SweepFile, SweepPoint, load_sweep
from ieap_rt.inputcurve import InputCurve, curve_of
from ieap_rt.models import load_material

AMPS = (0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)


def _df_quad(f, a: float) -> float:
    """The describing gain by adaptive quadrature (independent of the module's midpoint sums)."""
    val, _ = integrate.quad(lambda t: f(a * math.sin(t)) * math.sin(t), 0.0, math.pi / 2, limit=200)
    return 4.0 * val / (math.pi * a)


def _tanh(v):
    return 3.0 * np.tanh(np.asarray(v) / 3.0)


def _algebraic(v):  # a soft clip of another shape: V / sqrt(1 + (V/2.5)^2)
    v = np.asarray(v)
    return v / np.sqrt(1.0 + (v / 2.5) ** 2)


def _cubic(v):  # a hardening-free cubic knee, monotone on |V| <= 3.5 V
    v = np.asarray(v)
    return v - 0.018 * v ** 3


def _sweep(f, freqs=(0.5, 2.0)) -> SweepFile:
    """The sweep a Hammerstein plant f -> G gives: G(jw) DF(A) at each (frequency, amplitude)."""
    pts = []
    for fr in freqs:
        g = 4e-4 * np.exp(-1j * 0.3 * fr) / (1 + 0.2j * fr)  # any linear part: it cancels in the ratios
        for a in AMPS:
            r = g * _df_quad(lambda x: float(f(x)), a)
            pts.append(SweepPoint(frequency_hz=fr, amplitude_v=a, position_mag_m_v=abs(r),
                                  position_phase_deg=math.degrees(np.angle(r)), position_mag_std_db=0.0,
                                  position_phase_std_deg=0.0, current_mag_a_v=1e-9, current_phase_deg=0.0,
                                  current_mag_std_db=0.0, current_phase_std_deg=0.0, sensing_mag_a_m=1e-5,
                                  sensing_phase_deg=0.0, sensing_mag_std_db=0.0, sensing_phase_std_deg=0.0, n_blocks=4))
    return SweepFile(kind="ieap-rt-sweep", material="ipmc3", amplitude_v=max(AMPS), amplitudes_v=AMPS, points=tuple(pts))


@pytest.mark.parametrize("f, tol", [(_tanh, 6e-3), (_algebraic, 1e-2), (_cubic, 6e-3)])
def test_curve_recovered_from_the_describing_gains(f, tol):
    """The fitted curve is the plant's (scaled to its small-signal gain at the first amplitude: the
    linear model holds that) within the piecewise-linear interpolation's error, whatever its shape."""
    fit = fit_curve(_sweep(f))
    c = fit.curve
    v = np.linspace(0.01, 3.5, 300)
    scale = _df_quad(lambda x: float(f(x)), AMPS[0])  # N(V) = V below the first knot: the gain there
    truth = f(v) / scale
    assert np.max(np.abs(c.n(v) - truth) / truth) < tol
    assert np.max(np.abs(c.n(-v) + truth) / truth) < tol  # odd
    assert fit.spread < 1e-9 and np.max(np.abs(fit.phase_deg)) < 1e-9  # a static curve: the same at each frequency
    # inverse and composition: N(N^-1(y)) = y
    y = np.linspace(-3, 3, 101)
    assert np.max(np.abs(c.n(c.inverse(y)) - y)) < 1e-12


def test_a_linear_plant_gives_the_identity():
    fit = fit_curve(_sweep(lambda v: 1.7 * np.asarray(v)))
    v = np.linspace(-4, 4, 81)
    assert np.max(np.abs(fit.curve.n(v) - v)) < 1e-6


def test_linearized_sweep_is_the_linear_part():
    sw = _sweep(_tanh)
    fit = fit_curve(sw)
    lin = linearize_sweep(sw, fit.curve)
    g = lin.response("position").reshape(2, len(AMPS))
    assert np.max(np.abs(g / g[:, :1] - 1)) < 2e-3  # every amplitude: the small-signal response


def test_curve_keys_validated():
    with pytest.raises(ValueError, match="increase"):
        InputCurve((1.0, 0.5), (1.0, 2.0))
    with pytest.raises(ValueError, match="monotone"):
        InputCurve((1.0, 2.0), (1.0, 0.9))


def test_amplitude_sweep_on_the_sim_and_fit(tmp_path, capsys):
    """identify sweep with amplitudes_v on a sim plant with the knee N = 3 tanh(V/3) (no noise), then
    identify fit --curve: the material file carries the curve, within 1 % of the knee's."""
    ideal = dict(profile="ideal", gain_knee_v=3.0)
    amps = list(AMPS)
    base = {"material": "ipmc3", "controller": {"type": "open_loop"}, "sim": ideal}
    sweeps = {"amp": {"frequencies_hz": [0.5, 2.0], "amplitudes_v": amps, "min_duration_s": 2.0, "settle_s": 4.0,
                      "max_blocks": 2},
              "freq": {"frequencies_hz": [0.5, 2.0, 5.0, 9.0, 14.0], "amplitude_v": 2.0, "min_duration_s": 1.0,
                       "settle_s": 4.0, "max_blocks": 2}}
    for name, sweep in sweeps.items():
        p = tmp_path / f"{name}.yaml"
        p.write_text(yaml.safe_dump({**base, "sweep": sweep}))
        assert main(["identify", "sweep", str(p), "--sim", "--out", str(tmp_path / name), "--seed", "1"]) == 0
    amp_sw = load_sweep(tmp_path / "amp" / "amp_sweep.yaml")
    assert len(amp_sw.points) == 16 and amp_sw.amplitudes_v == tuple(amps)
    out = tmp_path / "fitted.yaml"
    assert main(["identify", "fit", str(tmp_path / "freq" / "freq_sweep.yaml"), "--material", "ipmc3",
                 "--curve", str(tmp_path / "amp" / "amp_sweep.yaml"), "--out", str(out), "--starts", "1"]) == 0
    text = capsys.readouterr().out
    assert "input curve from" in text
    m = load_material(out)
    c = curve_of(m)
    assert c is not None and c.knots_v == pytest.approx(amps, rel=1e-3)
    v = np.linspace(0.05, 3.5, 100)
    truth = _tanh(v) / _df_quad(lambda x: float(_tanh(x)), 0.25)
    assert np.max(np.abs(c.n(v) - truth) / truth) < 1e-2
    assert "input_curve_v:" in out.read_text() and "FITTED: the amplitude sweep" in out.read_text()
    # the linear model is the small-signal one: within 1 % of Table 1's G(0) (the 2 V sweep's DF corrected)
    from ieap_rt.models import actuation_tf

    g0 = float(np.real(actuation_tf(m, reduced=True)(0)))
    g0_t1 = float(np.real(actuation_tf(load_material("ipmc3"), reduced=True)(0)))
    assert g0 == pytest.approx(g0_t1 * _df_quad(lambda x: float(_tanh(x)), 0.25), rel=1e-2)
    # an amplitude sweep given as the sweep to fit: one line
    assert main(["identify", "fit", str(tmp_path / "amp" / "amp_sweep.yaml"), "--out", str(tmp_path / "x.yaml")]) == 2
    assert "give it as --curve" in capsys.readouterr().err


def test_bad_curve_inputs_are_one_line(tmp_path):
    """A frequency sweep given as --curve, and a material file with half a curve or a falling one."""
    from ieap_rt.errors import ConfigError, IdentifyError
    from ieap_rt.materials import load, path_of

    sw = _sweep(_tanh)
    one = SweepFile(kind="ieap-rt-sweep", material="ipmc3", amplitude_v=2.0,
                    points=tuple(p for p in sw.points if p.amplitude_v == 2.0))
    with pytest.raises(IdentifyError, match="needs an amplitude sweep"):
        fit_curve(one)
    base = path_of("ipmc3").read_text()
    for extra, msg in (("input_curve_v: [1.0, 2.0]\n", "go together"),
                       ("input_curve_v: [1.0, 2.0]\ninput_curve_n_v: [1.0, 0.9]\n", "monotone"),
                       ("input_curve_v: [1.0, 2.0]\ninput_curve_n_v: [1.0]\n", "same length")):
        p = tmp_path / "m.yaml"
        p.write_text(base + extra)
        with pytest.raises(ConfigError, match=msg) as exc:
            load(p)
        assert "\n" not in str(exc.value) and "input_curve" in str(exc.value)
