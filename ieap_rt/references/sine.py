"""The ``sine`` reference kind: offset_mm until start_s, then offset + amplitude sin(2 pi f (t - start_s)),
one period's table whatever the run's length."""

from __future__ import annotations

import math

import numpy as np

from ..config import FieldError
from ..errors import ConfigError
from dataclasses import dataclass

from ..config import param
from . import (Reference, ReferenceConfig, ReferenceKind, amplitude_param, check_playable_sine, check_starts,
               check_table, definition, offset_param, start_param)

__all__ = ["SineConfig", "KIND"]


@dataclass(frozen=True, kw_only=True)
class SineConfig:
    """The sine's keys of the ``reference`` section."""

    amplitude_mm: float = amplitude_param("sine amplitude [mm]")
    frequency_hz: float | None = param(None, gt=0, unit="Hz", doc="sine frequency")
    start_s: float = start_param("when the sine starts (offset_mm before)")
    offset_mm: float = offset_param()


def _check(cfg: ReferenceConfig) -> None:
    if cfg.frequency_hz is None:
        raise FieldError("frequency_hz", "missing: a sine reference needs its frequency (a number > 0, Hz)")


def _fits(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    assert cfg.frequency_hz is not None  # _check
    check_starts(cfg.start_s, "start_s", duration_s)
    check_table(cfg.start_s * rate_hz, "start_s", f"a sine from {cfg.start_s:g} s", rate_hz)
    check_playable_sine(cfg.frequency_hz, "frequency_hz", rate_hz, duration_s, cfg.start_s)


def sine(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """offset_mm until start_s, then offset + amplitude sin(2 pi f (t - start_s)); one period's table."""
    assert cfg.frequency_hz is not None
    k0 = int(round(cfg.start_s * rate_hz))
    n = int(round(rate_hz / cfg.frequency_hz))
    if n < 2:
        raise ConfigError(f"reference.frequency_hz: {cfg.frequency_hz:g} Hz is at or above the loop's Nyquist rate")
    off, amp = cfg.offset_mm * 1e-3, cfg.amplitude_mm * 1e-3
    cycle = (off + amp * np.sin(2.0 * math.pi * np.arange(n) / n)).tolist()
    return Reference([off] * k0, cycle, n / rate_hz,
                     definition(cfg, start_sample=k0, period_samples=n, frequency_hz_played=rate_hz / n))


def _words(cfg: ReferenceConfig) -> str:
    return f"{cfg.amplitude_mm:g} mm sine at {cfg.frequency_hz:g} Hz" + (
        f" (offset {cfg.offset_mm:g} mm)" if cfg.offset_mm else "")


def _summary(cfg: ReferenceConfig) -> str:
    return f"sine {cfg.amplitude_mm:g} mm" + (f" at {cfg.frequency_hz:g} Hz" if cfg.frequency_hz else "")


def _period(cfg: ReferenceConfig) -> float | None:
    return 1.0 / cfg.frequency_hz if cfg.frequency_hz else None


def _start_s(cfg: ReferenceConfig) -> float:
    return cfg.start_s


KIND = ReferenceKind("sine", sine, SineConfig, _words, _summary,
                     check=_check, fits=_fits, periodic_sine=True, period=_period, start_s=_start_s, analysis="sine")
