"""The ``step`` reference kind: offset_mm until start_s, then offset_mm + amplitude_mm (the paper's
1 mm step at 0.5 s, 15 s runs)."""

from __future__ import annotations

from dataclasses import dataclass

from . import (Reference, ReferenceConfig, ReferenceKind, amplitude_param, check_starts, check_table, definition,
               offset_param, start_param)
from .constant import level_summary, level_words

__all__ = ["StepConfig", "KIND"]


@dataclass(frozen=True, kw_only=True)
class StepConfig:
    """The step's keys of the ``reference`` section."""

    amplitude_mm: float = amplitude_param("step height [mm]")
    start_s: float = start_param("step time")
    offset_mm: float = offset_param()


def _fits(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    check_starts(cfg.start_s, "start_s", duration_s)
    check_table(cfg.start_s * rate_hz, "start_s", f"a step at {cfg.start_s:g} s", rate_hz)


def step(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """offset_mm until start_s, then offset_mm + amplitude_mm (paper: 1 mm at 0.5 s, 15 s runs)."""
    k0 = int(round(cfg.start_s * rate_hz))
    off = cfg.offset_mm * 1e-3
    return Reference([off] * k0, [off + cfg.amplitude_mm * 1e-3], None, definition(cfg, start_sample=k0))


def _start_s(cfg: ReferenceConfig) -> float:
    return cfg.start_s


KIND = ReferenceKind("step", step, StepConfig, level_words, level_summary, fits=_fits,
                     holds_level=True, start_s=_start_s, analysis="step")
