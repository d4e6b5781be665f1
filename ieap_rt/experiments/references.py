"""Reference signals: the schema of an experiment's ``reference`` section and the signal tables.

A reference is built at setup into a float table the loop indexes (``table[k]`` for k < len, and for
a periodic reference ``table[k % period]``): no per-sample math, no allocation in the loop.

::

    reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
    reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..config import FieldError, param

__all__ = ["ReferenceConfig", "Reference", "build_reference"]


@dataclass(frozen=True, kw_only=True)
class ReferenceConfig:
    """The reference the tip should follow."""

    kind: Literal["step", "sine", "constant"] = param("step")
    amplitude_mm: float = param(1.0, doc="step height, sine amplitude or constant value [mm]")
    start_s: float = param(0.5, ge=0, unit="s", doc="step time, or the sine's start")
    frequency_hz: float | None = param(None, gt=0, unit="Hz", doc="sine frequency")
    offset_mm: float = param(0.0, doc="added to the signal [mm]")

    def validate(self) -> None:
        if self.kind == "sine" and self.frequency_hz is None:
            raise FieldError("frequency_hz", "missing: a sine reference needs its frequency (a number > 0, Hz)")

    def period_s(self) -> float | None:
        """Period of a periodic reference, None otherwise."""
        return 1.0 / self.frequency_hz if self.kind == "sine" and self.frequency_hz else None


@dataclass(frozen=True)
class Reference:
    """A reference sampled at the loop rate [m]: ``head`` is played once, then ``cycle`` repeats.

    A step is a head of zeros and a one-sample cycle; a sine a head of zeros (before ``start_s``) and
    one period. The loop indexes these lists: no per-sample math and no allocation.
    """

    head: list[float]
    cycle: list[float]
    period_s: float | None

    def value(self, k: int) -> float:
        """Sample k [m] (setup/analysis helper; the loop inlines the same indexing)."""
        nh = len(self.head)
        if k < nh:
            return self.head[k]
        return self.cycle[(k - nh) % len(self.cycle)]

    def samples(self, n: int) -> np.ndarray:
        """The first n samples [m] as an array."""
        return np.array([self.value(k) for k in range(n)]) if n < 10_000 else self._samples_fast(n)

    def _samples_fast(self, n: int) -> np.ndarray:
        head = np.asarray(self.head, float)
        cyc = np.asarray(self.cycle, float)
        if n <= head.size:
            return head[:n].copy()
        reps = -(-(n - head.size) // cyc.size)
        return np.concatenate([head, np.tile(cyc, reps)])[:n]


def build_reference(cfg: ReferenceConfig, rate_hz: float) -> Reference:
    """Sample the configured reference at ``rate_hz`` into a :class:`Reference` (setup)."""
    amp = cfg.amplitude_mm * 1e-3
    off = cfg.offset_mm * 1e-3
    k0 = int(round(cfg.start_s * rate_hz))
    if cfg.kind == "constant":
        return Reference([], [amp + off], None)
    if cfg.kind == "step":
        return Reference([off] * k0, [amp + off], None)
    assert cfg.frequency_hz is not None
    # one period, rounded to whole samples; the frequency error is reported by the period length
    n = max(2, int(round(rate_hz / cfg.frequency_hz)))
    w = 2.0 * math.pi / n
    cycle = [off + amp * math.sin(w * i) for i in range(n)]
    return Reference([off] * k0, cycle, n / rate_hz)
