"""Frequency responses from recorded signals against the ZOH-discretized plant (python-control)."""

import math

import control as ct
import numpy as np
import pytest

from ieap_rt.errors import ConfigError
from ieap_rt.identify.frf import block_responses, harmonic_amplitudes, summarize
from ieap_rt.materials import load
from ieap_rt.models import sensor_actuation_ss

RATE = 10_000.0


def test_harmonic_amplitudes_ignore_offset_and_drift():
    t = np.arange(20_000) / RATE
    y = 0.3 * np.cos(2 * math.pi * 2 * t - 0.7) + 0.05 * np.cos(2 * math.pi * 6 * t + 1.0) + 1.5 + 0.2 * t
    Y = harmonic_amplitudes(y, t, np.array([2.0, 6.0]))
    assert Y[0] == pytest.approx(0.3 * np.exp(-0.7j), abs=1e-12)
    assert Y[1] == pytest.approx(0.05 * np.exp(1.0j), abs=1e-12)


@pytest.mark.parametrize("f_hz", [0.5, 8.0, 15.0])
def test_sine_response_of_the_discrete_plant(f_hz):
    """X/U and I/U of a simulated sine equal the discrete plant's frequency response at that frequency."""
    m = load("ipmc2")
    Pd = ct.sample_system(sensor_actuation_ss(m), 1 / RATE, "zoh")
    n = int(round(RATE / f_hz))
    k = np.arange(max(6 * n, int(6 * RATE)))
    u = 2.0 * np.sin(2 * math.pi * k / n)
    x, i = ct.forced_response(Pd, T=k / RATE, U=u).outputs
    br = block_responses(u, {"x": x, "i": i}, rate_hz=RATE, period_samples=n, freqs_hz=np.array([RATE / n]),
                         settle_s=2.0)
    z = np.exp(2j * math.pi * (RATE / n) / RATE)
    truth = np.asarray(Pd(z)).ravel()
    sx, si = summarize(br.ratios["x"])[0], summarize(br.ratios["i"])[0]
    assert abs(sx.value / truth[0] - 1) < 1e-5
    assert abs(si.value / truth[1] - 1) < 1e-5
    assert sx.mag_std_db < 1e-3 and sx.n_blocks >= 2


def test_scatter_reflects_the_noise():
    rng = np.random.default_rng(0)
    n = 1000
    k = np.arange(40 * n)
    u = np.sin(2 * math.pi * k / n)
    y = 0.5 * np.sin(2 * math.pi * k / n - 0.3) + rng.normal(0, 0.05, k.size)
    br = block_responses(u, {"y": y}, rate_hz=RATE, period_samples=n, freqs_hz=np.array([RATE / n]), settle_s=0.0)
    s = summarize(br.ratios["y"])[0]
    assert abs(s.value) == pytest.approx(0.5, rel=5e-3)
    assert math.degrees(-np.angle(s.value)) == pytest.approx(math.degrees(0.3), abs=0.5)
    # amplitude noise per block: sd of a tone's estimate = sigma * sqrt(2 / N), N = 4000 samples a block
    expect_db = 20 * math.log10(1 + 0.05 * math.sqrt(2 / 4000) / 0.5)
    assert 0.5 * expect_db < s.mag_std_db < 2 * expect_db


def test_multisine_gives_every_tone():
    m = load("ipmc2")
    Pd = ct.sample_system(sensor_actuation_ss(m), 1 / RATE, "zoh")
    n = 20_000  # base 0.5 Hz
    harmonics = np.array([1, 2, 5, 11, 23])
    k = np.arange(5 * n)
    phases = -math.pi * harmonics * (harmonics - 1) / len(harmonics)
    u = sum(0.4 * np.sin(2 * math.pi * h * k / n + ph) for h, ph in zip(harmonics, phases))
    x, i = ct.forced_response(Pd, T=k / RATE, U=u).outputs
    f = harmonics * RATE / n
    br = block_responses(u, {"x": x}, rate_hz=RATE, period_samples=n, freqs_hz=f, settle_s=2.0)
    truth = np.array([np.asarray(Pd(np.exp(2j * math.pi * fk / RATE))).ravel()[0] for fk in f])
    est = np.array([s.value for s in summarize(br.ratios["x"])])
    assert np.max(np.abs(est / truth - 1)) < 1e-4


def test_too_short_a_record_is_refused():
    with pytest.raises(ConfigError, match="need at least 2"):
        block_responses(np.zeros(1500), {"x": np.zeros(1500)}, rate_hz=RATE, period_samples=1000,
                        freqs_hz=np.array([10.0]), settle_s=0.0)
