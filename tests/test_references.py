"""Reference kinds: the Bessel band-pass against scipy's analog design, the random signal's
repeatability and scale, the sine's one-period table, the registry's errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal

from ieap_rt.config import FieldError, dump_yaml, parse
from ieap_rt.errors import ConfigError
from ieap_rt.references import (
    ReferenceConfig,
    build_reference,
    flat_keys,
    rebuild_reference,
    reference_kind,
    reference_kind_names,
)
from ieap_rt.references.random import bessel_bandpass_sos

RATE = 10_000.0


def ref(**kw) -> ReferenceConfig:
    return parse(ReferenceConfig, kw, source="test")


@pytest.mark.parametrize("hi", [2.0, 3.0, 4.0])
def test_bessel_bandpass_matches_the_analog_design_in_frequency(hi: float) -> None:
    """Against scipy's *analog* 4th-order Bessel band-pass (norm mag): the digital SOS filter has the
    same response far below Nyquist (the bilinear transform's warping is < 1e-6 there), -3 dB at
    both corners, 0 dB in the pass band and the 4th-order roll-off (80 dB/decade) on both sides."""
    lo = 0.1
    sos = bessel_bandpass_sos((lo, hi), RATE, 4)
    assert sos.shape == (4, 6)  # 8 poles: the 4th-order prototype moved to a band
    assert np.all(np.abs(np.concatenate([np.roots(s[3:]) for s in sos])) < 1.0)
    f = np.logspace(-3, 2, 400)
    _, h = signal.sosfreqz(sos, worN=f, fs=RATE)
    # the analog design with the corners prewarped as the bilinear transform does
    w_lo, w_hi = (2 * RATE * np.tan(np.pi * x / RATE) for x in (lo, hi))
    b, a = signal.bessel(4, [w_lo, w_hi], btype="bandpass", analog=True, norm="mag")
    _, ha = signal.freqs(b, a, worN=2 * RATE * np.tan(np.pi * f / RATE))
    db, dba = 20 * np.log10(np.abs(h)), 20 * np.log10(np.abs(ha))
    band = dba > -100
    np.testing.assert_allclose(db[band], dba[band], atol=0.01)
    _, hc = signal.sosfreqz(sos, worN=[lo, hi, math.sqrt(lo * hi)], fs=RATE)
    np.testing.assert_allclose(20 * np.log10(np.abs(hc[:2])), -3.0103, atol=1e-3)
    assert abs(20 * np.log10(abs(hc[2]))) < 0.1
    # roll-off: one decade further out loses 80 dB (n = 4 poles per side, asymptotically)
    _, hr = signal.sosfreqz(sos, worN=[hi * 20, hi * 200, lo / 20, lo / 200], fs=RATE)
    slope_hi = 20 * np.log10(abs(hr[0]) / abs(hr[1]))
    slope_lo = 20 * np.log10(abs(hr[2]) / abs(hr[3]))
    assert slope_hi == pytest.approx(80.0, abs=1.0)
    assert slope_lo == pytest.approx(80.0, abs=1.0)


def test_random_reference_is_the_same_for_every_build_and_scaled_exactly() -> None:
    cfg = ref(kind="random", band_hz=[0.1, 2.0], peak_mm=1.0, seed=7)
    a = build_reference(cfg, RATE, 100_000)
    b = build_reference(cfg, RATE, 100_000)
    assert a.head == b.head  # bit for bit: every sample set gets the same signal
    x = np.asarray(a.head)
    assert x.size == 100_000 and a.cycle == [a.head[-1]]
    assert np.max(np.abs(x)) == pytest.approx(1e-3, rel=1e-12)
    assert abs(x[0]) < 1e-9  # filtered from rest: no jump at t = 0
    other = build_reference(ref(kind="random", band_hz=[0.1, 2.0], peak_mm=1.0, seed=8), RATE, 100_000)
    assert not np.allclose(np.asarray(other.head), x)
    r = build_reference(ref(kind="random", band_hz=[0.1, 4.0], rms_mm=0.3, seed=7), RATE, 100_000)
    assert np.sqrt(np.mean(np.square(r.head))) == pytest.approx(0.3e-3, rel=1e-12)
    # the definition rebuilds the same table
    again = rebuild_reference(json.dumps(a.definition))
    assert again.head == a.head
    assert a.definition["seed"] == 7 and a.definition["kind"] == "random"


def test_random_reference_power_lies_in_its_band() -> None:
    x = np.asarray(build_reference(ref(kind="random", band_hz=[0.1, 2.0], rms_mm=1.0), RATE, 600_000).head)
    f, p = signal.welch(x, fs=RATE, nperseg=1 << 17)
    inside = p[(f >= 0.05) & (f <= 4.0)].sum() / p.sum()
    assert inside > 0.98


def test_periodic_random_reference_repeats_one_table() -> None:
    r = build_reference(ref(kind="random", band_hz=[0.1, 3.0], peak_mm=1.0, period_s=10.0), RATE, 72_000_000)
    assert r.head == [] and len(r.cycle) == 100_000 and r.period_s == 10.0


def test_a_periodic_random_table_is_the_filters_periodic_steady_state() -> None:
    """With period_s the table is what scipy's sosfilt gives for the seeded noise repeated until the
    band-pass's start has died (the last repetition), turned to start at a zero crossing: it wraps
    without a jump. (It was the signal filtered once from rest: its end did not meet its start, and
    the feedforward of a 0.2 mm rms table needed 427 V at the seam: every such reference was refused.)"""
    n = 20_000
    cfg = ref(kind="random", band_hz=[0.1, 2.0], rms_mm=0.2, period_s=n / RATE, seed=5, offset_mm=0.1)
    table = np.asarray(build_reference(cfg, RATE, 10 * n).cycle)
    x = np.random.default_rng(5).standard_normal(n)
    last = signal.sosfilt(bessel_bandpass_sos((0.1, 2.0), RATE, 4), np.tile(x, 40))[-n:]
    scale = 0.2e-3 / np.sqrt(np.mean(last * last))
    want = 0.1e-3 + scale * last
    k = int(np.argmin([np.max(np.abs(np.roll(want, -j)[:50] - table[:50])) for j in range(n)]))
    np.testing.assert_allclose(table, np.roll(want, -k), rtol=0, atol=1e-7 * 0.2e-3)
    assert abs(table[0] - 0.1e-3) <= np.max(np.abs(np.diff(table)))  # it starts at the offset's zero crossing
    assert abs(table[0] - table[-1]) <= np.max(np.abs(np.diff(table)))  # and wraps as smoothly as it moves


def test_a_periodic_random_reference_is_reachable_by_the_model(tmp_path) -> None:
    """The feedforward of a 0.2 mm rms periodic random reference needs about what the same signal
    played once needs (the model's inverse over the band), not the seam's hundreds of volts."""
    from ieap_rt.design.feedforward import FeedforwardConfig, reachability
    from ieap_rt.models import actuation_tf
    from ieap_rt import materials

    G = actuation_tf(materials.load("ipmc2"), reduced=True)
    periodic = build_reference(ref(kind="random", band_hz=[0.1, 2.0], rms_mm=0.2, period_s=5.0), RATE, 100_000)
    once = build_reference(ref(kind="random", band_hz=[0.1, 2.0], rms_mm=0.2), RATE, 50_000)
    need_p = reachability(G, periodic, 1 / RATE, FeedforwardConfig())
    need_once = reachability(G, once, 1 / RATE, FeedforwardConfig())
    assert need_p < 3.5 and need_p < 2 * need_once


def test_long_sine_is_one_period_table() -> None:
    r = build_reference(ref(kind="sine", amplitude_mm=1.0, frequency_hz=1.0, start_s=0.25), RATE, 72_000_000)
    assert len(r.cycle) == 10_000 and len(r.head) == 2500
    x = r.samples(40_000)
    k = np.arange(40_000)
    want = np.where(k < 2500, 0.0, 1e-3 * np.sin(2 * np.pi * (k - 2500) / 10_000))
    np.testing.assert_allclose(x, want, atol=1e-15)
    assert r.definition["period_samples"] == 10_000


def test_sine_period_rounds_to_whole_samples_and_says_so() -> None:
    r = build_reference(ref(kind="sine", frequency_hz=3.0), RATE, 300_000)
    assert len(r.cycle) == 3333
    assert r.definition["frequency_hz_played"] == pytest.approx(RATE / 3333)


@pytest.mark.parametrize("section, message", [
    ({"kind": "ramp"}, "reference.kind: unknown reference kind 'ramp'; known: "),
    ({"kind": "random", "band_hz": [0.1, 2.0]}, "reference.rms_mm: a random reference needs exactly one of"),
    ({"kind": "random", "rms_mm": 1, "peak_mm": 1}, "reference.rms_mm: a random reference needs exactly one of"),
    ({"kind": "random", "band_hz": [3.0, 2.0], "rms_mm": 1}, "reference.band_hz: low corner must be below"),
    ({"kind": "step", "band_hz": [0.1, 3.0]}, "reference.band_hz: not used by a 'step' reference"),
    ({"kind": "sine"}, "reference.frequency_hz: missing"),
    ({"kind": "sine", "frequency_hz": 1, "seed": 3}, "reference.seed: not used by a 'sine' reference"),
])
def test_reference_config_errors_are_one_line(section: dict, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse(ReferenceConfig, section, source="x.yaml", path="reference")
    assert str(exc.value).startswith("x.yaml: " + message)
    assert "\n" not in str(exc.value)


def test_every_kind_is_registered_with_its_keys() -> None:
    assert set(reference_kind_names()) >= {"step", "sine", "random", "constant"}
    for kind in map(reference_kind, reference_kind_names()):
        assert set(kind.keys) <= set(flat_keys())


@pytest.fixture
def ramp():
    """A kind registered at run time: the ramp of docs/kinds.md."""
    from ieap_rt import references
    from dataclasses import dataclass

    from ieap_rt.config import param
    from ieap_rt.references import Reference, ReferenceKind, amplitude_param, definition, offset_param
    from ieap_rt.references.constant import level_summary, level_words

    @dataclass(frozen=True, kw_only=True)
    class RampConfig:  # a key of its own (ramp_s) beside two every level has
        amplitude_mm: float = amplitude_param("the level reached [mm]")
        ramp_s: float = param(1.0, gt=0, unit="s", doc="how long the ramp takes")
        offset_mm: float = offset_param()

    def build(cfg, rate_hz, n_samples):
        k = max(1, int(round(cfg.ramp_s * rate_hz)))
        off, amp = cfg.offset_mm * 1e-3, cfg.amplitude_mm * 1e-3
        return Reference([off + amp * i / k for i in range(k)], [off + amp], None, definition(cfg, ramp_samples=k))

    references.register(ReferenceKind("ramp", build, RampConfig, level_words, level_summary, holds_level=True,
                                      analysis="step"))
    yield
    references.KINDS.unregister("ramp")


def test_a_registered_kind_loads_builds_and_is_rebuilt_from_its_definition(tmp_path, ramp) -> None:
    from ieap_rt.experiment_config import load_experiment
    from ieap_rt.metrics import run_kind

    f = tmp_path / "x.yaml"
    f.write_text("material: ipmc2\ncontroller: {type: pi, pi: {kp_v_per_m: 600, ki_v_per_m_s: 9000}}\n"
                 "reference: {kind: ramp, amplitude_mm: 0.5, ramp_s: 0.002}\n")
    cfg = load_experiment(f).cfg
    r = build_reference(cfg.reference, RATE, 100)
    np.testing.assert_allclose(r.samples(25), [0.5e-3 * min(i, 20) / 20 for i in range(25)], rtol=0, atol=1e-18)
    assert cfg.reference.of_kind.summary(cfg.reference) == "ramp 0.5 mm"
    assert run_kind(r.definition, 15.0) == "step"
    back = rebuild_reference(json.dumps(r.definition))
    assert back.head == r.head and back.cycle == r.cycle
    assert "ramp_s: 0.002" in dump_yaml(cfg.reference)  # the run file's config records its key
    with pytest.raises(ConfigError, match=r"x.yaml: reference.frequency_hz: not used by a 'ramp' reference"):
        f.write_text(f.read_text().replace("ramp_s: 0.002", "frequency_hz: 1"))
        load_experiment(f)
    with pytest.raises(ConfigError, match=r"x.yaml: reference.ramp_s: not used by a 'step' reference"):
        f.write_text(f.read_text().replace("kind: ramp, amplitude_mm: 0.5, frequency_hz: 1", "kind: step, ramp_s: 2"))
        load_experiment(f)


def test_a_key_is_replaced_as_in_the_flat_section() -> None:
    import dataclasses

    sine = ReferenceConfig(kind="sine", frequency_hz=1.0, start_s=0.2)
    moved = dataclasses.replace(sine, start_s=0.01)
    assert (moved.kind, moved.start_s, moved.frequency_hz) == ("sine", 0.01, 1.0)
    moved.validate()
    with pytest.raises(FieldError, match="start_s: not used by a 'constant' reference"):
        dataclasses.replace(ReferenceConfig(kind="constant"), start_s=1.0).validate()
