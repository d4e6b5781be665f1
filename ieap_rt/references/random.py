"""The ``random`` reference kind: Gaussian random numbers through a Bessel band-pass, scaled to
rms_mm or peak_mm (the paper's Table 5: 0.1-2, 0.1-3, 0.1-4 Hz)."""

from __future__ import annotations

import numpy as np

from ..config import FieldError
from ..errors import ConfigError
from dataclasses import dataclass

from ..config import param
from . import MAX_TABLE_SAMPLES, Reference, ReferenceConfig, ReferenceKind, check_table, definition, offset_param

__all__ = ["RandomConfig", "bessel_bandpass_sos", "KIND"]


@dataclass(frozen=True, kw_only=True)
class RandomConfig:
    """The random signal's keys of the ``reference`` section."""

    band_hz: tuple[float, float] = param((0.1, 2.0), gt=0, unit="Hz", doc="random: the band-pass's -3 dB corners")
    order: int = param(4, ge=1, le=8, doc="random: order of the Bessel low-pass prototype (the band-pass has 2x)")
    rms_mm: float | None = param(None, gt=0, doc="random: scale the signal to this RMS [mm]")
    peak_mm: float | None = param(None, gt=0, doc="random: scale the signal to this peak |r| [mm]")
    seed: int = param(2018, ge=0, doc="random: seed of the random numbers (the same signal for every sample set)")
    period_s: float | None = param(
        None, gt=0, unit="s", doc="random: repeat a table this long (default: one table for the whole run)"
    )
    offset_mm: float = offset_param()


def bessel_bandpass_sos(band_hz: tuple[float, float], rate_hz: float, order: int = 4) -> np.ndarray:
    """The random reference's filter: a digital Bessel band-pass in second-order sections.

    ``scipy.signal.bessel(order, band_hz, "bandpass", fs=rate_hz, norm="mag", output="sos")``: the
    low-pass prototype of ``order`` (the paper's "fourth-order", as MATLAB's and scipy's ``n`` count
    it) moved to the band, so the band-pass has ``2 order`` poles; ``norm="mag"`` puts the -3 dB
    points exactly at the band's corners (bilinear transform, prewarped). Second-order sections
    because the polynomial form of a 0.1-2 Hz band at 10 kHz is numerically unusable (docs/domain.md §4):
    its poles sit within 1e-4 of z = 1.
    """
    from scipy.signal import bessel

    lo, hi = band_hz
    if not 0 < lo < hi < rate_hz / 2:
        raise ConfigError(f"reference.band_hz: need 0 < low < high < {rate_hz / 2:g} Hz (Nyquist), got {lo:g}, {hi:g}")
    return bessel(order, [lo, hi], btype="bandpass", fs=rate_hz, norm="mag", output="sos")


def _check(cfg: ReferenceConfig) -> None:
    if (cfg.rms_mm is None) == (cfg.peak_mm is None):
        raise FieldError("rms_mm", "a random reference needs exactly one of rms_mm and peak_mm")
    if not cfg.band_hz[0] < cfg.band_hz[1]:
        raise FieldError("band_hz", f"low corner must be below the high one, got {list(cfg.band_hz)}")


def _fits(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    if cfg.band_hz[1] >= rate_hz / 2:
        raise FieldError("band_hz", f"the high corner {cfg.band_hz[1]:g} Hz is at or above the Nyquist frequency of the "
                                    f"{rate_hz:g} Hz loop ({rate_hz / 2:g} Hz)")
    if cfg.period_s is not None:
        if cfg.period_s > duration_s:  # the scale is computed over the table: the played part would not have it
            raise FieldError("period_s", f"{cfg.period_s:g} s is longer than the run (duration_s {duration_s:g} s): the "
                                         "table would not be played to its end (leave period_s out for one table "
                                         "of the run's length)")
        check_table(cfg.period_s * rate_hz, "period_s", f"a random period of {cfg.period_s:g} s", rate_hz)
    else:
        check_table(duration_s * rate_hz, "period_s", f"a random signal of the run's {duration_s:g} s (no period_s)",
                    rate_hz)


def random_signal(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """Gaussian random numbers through a Bessel band-pass (from rest), scaled to rms_mm or peak_mm.

    ``numpy.random.default_rng(seed).standard_normal(n)`` filtered by :func:`bessel_bandpass_sos`
    with zero initial state, so the signal starts at 0 and builds up smoothly (no jump at t = 0).
    With ``period_s`` the table is the filter's periodic steady state instead (:func:`_periodic`):
    it repeats without a jump, and starts at a zero crossing.
    The scale is computed over the table (the run's duration, or ``period_s``), so one config gives
    the same signal, sample for sample, to every material, controller and feedback.
    """
    from scipy.signal import sosfilt

    n = int(round(cfg.period_s * rate_hz)) if cfg.period_s is not None else max(1, n_samples)
    if n > MAX_TABLE_SAMPLES:
        raise ConfigError(
            f"reference: a random table of {n / rate_hz:g} s is longer than {MAX_TABLE_SAMPLES / rate_hz:g} s; "
            "set reference.period_s to repeat a shorter one"
        )
    sos = bessel_bandpass_sos(cfg.band_hz, rate_hz, cfg.order)
    x = np.random.default_rng(cfg.seed).standard_normal(n)
    y = sosfilt(sos, x) if cfg.period_s is None else _periodic(sos, x)
    if cfg.rms_mm is not None:
        norm, target_m = float(np.sqrt(np.mean(y * y))), cfg.rms_mm * 1e-3
    else:
        assert cfg.peak_mm is not None  # validated: exactly one of the two
        norm, target_m = float(np.max(np.abs(y))), cfg.peak_mm * 1e-3
    scale = target_m / norm if norm > 0 else 0.0
    table = (cfg.offset_mm * 1e-3 + scale * y).tolist()
    if cfg.period_s is not None:  # (circular: the periodic steady state; a table learned on the earlier,
        # once-filtered signal of the same keys lacks it and is refused as another reference)
        return Reference([], table, n / rate_hz, definition(cfg, table_samples=n, scale=scale, circular=True))
    return Reference(table, [table[-1]], None, definition(cfg, table_samples=n, scale=scale))


def _periodic(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The band-pass's periodic steady state for the input repeating ``x`` (circular: the DFT of x
    times the sections' frequency response at its bins), turned to start at the upward zero crossing
    nearest to zero. A table filtered from rest and repeated would jump where it wraps (its end is
    not its start): the feedforward through the model's inverse, ~s^3 there, needed hundreds of
    volts at that jump, and every periodic random reference was unreachable."""
    n = x.size
    z = np.exp(-2j * np.pi * np.fft.rfftfreq(n))  # z^-1 at each bin
    h = np.prod([(b0 + b1 * z + b2 * z * z) / (a0 + a1 * z + a2 * z * z) for b0, b1, b2, a0, a1, a2 in sos], axis=0)
    y = np.fft.irfft(np.fft.rfft(x) * h, n)
    up = np.flatnonzero((y < 0) & (np.roll(y, -1) >= 0))  # y[k] < 0 <= y[k + 1] (circularly)
    k = int((up[np.argmin(np.abs(y[(up + 1) % n]))] + 1) % n) if up.size else int(np.argmin(np.abs(y)))
    return np.roll(y, -k)


def _level(cfg: ReferenceConfig) -> str:
    return f"rms {cfg.rms_mm:g} mm" if cfg.rms_mm is not None else f"peak {cfg.peak_mm:g} mm"


def _words(cfg: ReferenceConfig) -> str:
    return f"random {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz reference ({_level(cfg)})"


def _summary(cfg: ReferenceConfig) -> str:
    return f"random {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz, {_level(cfg)}, seed {cfg.seed}"


def _period(cfg: ReferenceConfig) -> float | None:
    return cfg.period_s


KIND = ReferenceKind("random", random_signal, RandomConfig, _words, _summary, check=_check, fits=_fits, period=_period,
                     period_key="period_s", run_length=True, analysis="random")
