"""The ``constant`` reference kind: a level held from the first sample."""

from __future__ import annotations

from dataclasses import dataclass

from . import Reference, ReferenceConfig, ReferenceKind, amplitude_param, definition, offset_param

__all__ = ["ConstantConfig", "KIND"]


@dataclass(frozen=True, kw_only=True)
class ConstantConfig:
    """The constant's keys of the ``reference`` section."""

    amplitude_mm: float = amplitude_param("the constant value [mm]")
    offset_mm: float = offset_param()


def constant(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """A constant level amplitude_mm + offset_mm from the first sample."""
    return Reference([], [(cfg.amplitude_mm + cfg.offset_mm) * 1e-3], None, definition(cfg))


def level_words(cfg: ReferenceConfig) -> str:
    """A held level in a few words (``0.5 mm constant``)."""
    return f"{cfg.amplitude_mm + cfg.offset_mm:g} mm {cfg.kind}"


def level_summary(cfg: ReferenceConfig) -> str:
    """What ``ieap-rt check`` says of a held level (``constant 0.5 mm``)."""
    return f"{cfg.kind} {cfg.amplitude_mm:g} mm"


KIND = ReferenceKind("constant", constant, ConstantConfig, level_words, level_summary,
                     holds_level=True, analysis="constant")
