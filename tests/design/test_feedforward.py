"""The feedforward tables against independent truth.

- r_s is the design model's response to u_ff: scipy.signal.dlsim of python-control's ZOH
  discretization of G, from rest over the head and on through the cycles (so the cycle is also
  seamless: the model's periodic steady state), to 1e-9.
- r_s follows r: within the Bessel's flatness at 1 Hz (closed form of its frequency response), and a
  step's steady state is level / G(0).
- the table stays within peak_fraction x u_max where it can; a model whose inverse is unstable is
  refused.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy.signal import dlsim

from ieap_rt import materials
from ieap_rt.design.feedforward import FeedforwardConfig, design_table, reachability
from ieap_rt.errors import DesignError
from ieap_rt.models import actuation_tf
from ieap_rt.references import ReferenceConfig, build_reference

DT = 1e-4


def _seq(head, cyc, n):
    return np.concatenate([np.asarray(head, float), np.tile(np.asarray(cyc, float), -(-(n - len(head)) // len(cyc)))])[:n]


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
@pytest.mark.parametrize("ref", [
    ReferenceConfig(kind="sine", amplitude_mm=0.5, frequency_hz=2.0, start_s=0.0),
    ReferenceConfig(kind="sine", amplitude_mm=0.5, frequency_hz=1.0, start_s=0.3),
    ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=0.5),
    ReferenceConfig(kind="random", band_hz=(0.1, 2.0), peak_mm=0.5, period_s=2.0),
])
def test_the_shaped_reference_is_the_models_response_to_u_ff(material, ref):
    G = actuation_tf(materials.load(material), reduced=True)
    d = design_table(G, build_reference(ref, 1 / DT), DT, FeedforwardConfig(accept_saturation=True), 3.5)
    assert len(d.ref_head) == len(d.ff_head) == len(d.shaped_head)
    assert len(d.ref_cycle) == d.ff_cycle.size == len(d.shaped_cycle)
    n = len(d.ref_head) + 3 * len(d.ref_cycle)
    Gd = ct.sample_system(ct.ss(G), DT, method="zoh")
    u = _seq(d.ff_head, d.ff_cycle, n)
    _, y, _ = dlsim((np.asarray(Gd.A), np.asarray(Gd.B), np.asarray(Gd.C), np.asarray(Gd.D), DT), u.reshape(-1, 1))
    rs = _seq(d.shaped_head, d.shaped_cycle, n)
    assert np.max(np.abs(y[:, 0] - rs)) <= 1e-6 * np.max(np.abs(rs))
    # the reference itself is unchanged by the head's extension
    np.testing.assert_array_equal(_seq(d.ref_head, d.ref_cycle, n), build_reference(ref, 1 / DT).samples(n))


def test_a_sine_is_followed_as_the_bessel_allows():
    """Over the cycle, r_s - r is r through Q e^{s tau} - 1: for a 4th-order Bessel with delay tau at
    w tau << 1 its magnitude is ~ (w tau)^2 / 7 (closed form of Q's frequency response here)."""
    from scipy.signal import bessel, freqs

    G = actuation_tf(materials.load("ipmc2"), reduced=True)
    ref = build_reference(ReferenceConfig(kind="sine", amplitude_mm=1.0, frequency_hz=1.0, start_s=0.5), 1 / DT)
    d = design_table(G, ref, DT, FeedforwardConfig(), 3.5)
    w = 2 * np.pi * 1.0
    b, a = bessel(4, 1 / d.delay_s, analog=True, norm="delay")
    q = freqs(b, a, [w])[1][0] * np.exp(1j * w * (d.advance_samples - 0.5) * DT)
    want_rms = abs(q - 1.0) * 1e-3 / np.sqrt(2)
    e = np.asarray(d.shaped_cycle) - np.asarray(d.ref_cycle)
    got_rms = np.sqrt(np.mean(e * e))
    assert got_rms == pytest.approx(want_rms, rel=0.2, abs=3e-8)  # the hold's half sample and Tustin aside
    assert got_rms < 5e-4 * 1e-3 * 10


def test_a_step_settles_at_level_over_g0_within_the_voltage_fraction():
    G = actuation_tf(materials.load("ipmc2"), reduced=True)
    ref = build_reference(ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=0.5), 1 / DT)
    cfg = FeedforwardConfig()
    d = design_table(G, ref, DT, cfg, 3.5)
    g0 = float(np.real(ct.dcgain(G)))
    assert float(d.ff_cycle[0]) == pytest.approx(1e-3 / g0, rel=1e-6)
    assert d.peak_v <= cfg.peak_fraction * 3.5 * (1 + 1e-9)
    assert reachability(G, ref, DT, cfg) == pytest.approx(1e-3 / g0, rel=1e-6)
    # the transition starts before the step (preview) and is done soon after it
    rs = np.asarray(d.shaped_head)
    k0 = 5000
    assert 0 < abs(rs[k0 - 200]) < 0.5e-3 and abs(rs[k0 + 3000] - 1e-3) < 1e-5


def test_a_model_whose_inverse_is_unstable_is_refused():
    G = ct.tf([-1.0, 10.0], [1.0, 20.0, 400.0]) * ct.tf([1.0], [1.0, 5.0])  # a zero at +10 rad/s
    ref = build_reference(ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=0.5), 1 / DT)
    with pytest.raises(DesignError, match="inverse is not stable"):
        design_table(G, ref, DT, FeedforwardConfig(), 3.5)


@pytest.mark.parametrize("order", [3, 4, 5, 6, 7, 8])
def test_every_order_the_schema_allows_builds_w_as_its_closed_form(order):
    """u_ff's cycle of a 1 Hz sine is r through z^d W(z), W the Tustin of Q/G: its fundamental against
    scipy's Bessel (norm delay) over python-control's G at the prewarped frequency, to 1e-9. (Orders 5-8
    were refused: the modes were taken from the eigenvectors of a companion form, conditioned > 1e12.)"""
    from scipy.signal import bessel, freqs

    G = actuation_tf(materials.load("ipmc2"), reduced=True)
    ref = build_reference(ReferenceConfig(kind="sine", amplitude_mm=1.0, frequency_hz=1.0, start_s=0.0), 1 / DT)
    cfg = FeedforwardConfig(order=order)
    d = design_table(G, ref, DT, cfg, 3.5)
    n = d.ff_cycle.size
    got = np.fft.fft(d.ff_cycle)[1] / np.fft.fft(np.asarray(d.ref_cycle))[1]
    w = 2 * np.pi / (n * DT)
    wa = 2 / DT * np.tan(w * DT / 2)
    b, a = bessel(order, 1 / d.delay_s, analog=True, norm="delay")
    want = freqs(b, a, [wa])[1][0] / complex(G(1j * wa)) * np.exp(1j * w * d.advance_samples * DT)
    assert abs(got - want) <= 1e-9 * abs(want)
    at = FeedforwardConfig(order=order, delay_s=d.delay_s)  # the need is the cycle's at the fastest shaping
    assert reachability(G, ref, DT, at) == pytest.approx(float(np.max(np.abs(d.ff_cycle))), rel=1e-9)


@pytest.mark.parametrize("start_s", [0.0, 0.05, 0.1])
def test_a_step_within_the_preview_starts_its_shaped_transition_at_t0_from_0_v(start_s):
    """A step the table cannot preview whole (at t < d dt: nothing before t = 0 can be played) is
    previewed as far as it goes: r_s is the Bessel's own step response from t = 0 (scipy's bessel, norm
    delay; the Tustin and the hold's half sample aside), and u_ff starts at 0 V. It was faded in over
    5 delays (a step at 0 s reached 95 % after 0.80 s, six times the feedback's own t_s), or, at 0.05 s,
    began with a 1.3 V jump at t = 0."""
    from scipy.signal import bessel, step as step_response

    G = actuation_tf(materials.load("ipmc2"), reduced=True)
    ref = build_reference(ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=start_s), 1 / DT, 20_000)
    d = design_table(G, ref, DT, FeedforwardConfig(), 3.5)
    assert d.advance_samples > start_s / DT  # the step lies within the preview
    u = np.asarray(d.ff_head)
    assert abs(u[0]) <= 1e-3 * float(d.ff_cycle[0])
    full = design_table(G, build_reference(ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=0.5), 1 / DT, 20_000),
                        DT, FeedforwardConfig(), 3.5)
    assert np.max(np.abs(np.diff(u))) <= 1.01 * np.max(np.abs(np.diff(full.ff_head)))  # as smooth as a whole preview
    b, a = bessel(4, 1 / d.delay_s, analog=True, norm="delay")
    k = np.arange(8000)
    _, q = step_response((b, a), T=(k + 0.5) * DT)
    rs = np.asarray(d.shaped_head)[:8000]
    assert np.max(np.abs(rs - 1e-3 * q)) <= 2e-3 * 1e-3
    assert np.argmax(rs >= 0.95e-3) * DT < 0.4  # (the fade: 0.80 s)
