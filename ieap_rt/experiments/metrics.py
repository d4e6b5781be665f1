"""Step-response figures from sampled data (the paper's Tables 2 and 3), pure numpy.

The figures are measured from the step time ``t0`` and relative to the reference height ``h``
(not to the final value, which a drifting or not yet settled response may miss)::

    td  delay time       first time y reaches 50 % of h
    tr  rise time        from 10 % to 90 % of h (first crossings)
    tp  peak time        time of the largest value (for h > 0), NaN when the response never
                         exceeds h (overdamped: the paper's mark "a")
    PO  overshoot [%]    100 (y_peak - h) / |h|, 0 when it never exceeds h
    ts  settling time    the time after which |y - h| stays within band |h| (5 %) to the end of
                         the record; NaN when the last sample is outside the band

Crossing times are interpolated linearly between samples, so the figures are not quantized to the
sample period. A negative step is measured on the mirrored response. Works on any sampled record:
the design's simulations and the campaign's run files alike.

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0, 1, 10001)
>>> m = step_metrics(t, 1 - np.exp(-t / 0.05), 1.0)
>>> round(m.ts_s, 4)  # -tau ln 0.05
0.1498
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["StepMetrics", "step_metrics"]


@dataclass(frozen=True)
class StepMetrics:
    """Figures of one step response; times in seconds from the step, NaN where not reached."""

    td_s: float
    tr_s: float
    tp_s: float
    po_pct: float
    ts_s: float
    peak: float

    def as_dict(self) -> dict[str, float | None]:
        """The five figures of the paper (td, tr, tp, PO, ts), NaN as None (JSON null)."""
        d = asdict(self)
        d.pop("peak")
        return {k: (None if not math.isfinite(v) else float(v)) for k, v in d.items()}

    @property
    def settled(self) -> bool:
        """True when the response ends inside the band."""
        return math.isfinite(self.ts_s)


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time y (rising) reaches ``level``, interpolated; NaN if never."""
    idx = np.flatnonzero(y >= level)
    if idx.size == 0:
        return math.nan
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def step_metrics(
    t: np.ndarray,
    y: np.ndarray,
    height: float,
    *,
    t0: float = 0.0,
    y0: float = 0.0,
    band: float = 0.05,
) -> StepMetrics:
    """Delay, rise, peak and settling times and overshoot of a sampled step response.

    Parameters
    ----------
    t, y
        Sample times [s] and the response (any unit; the same as ``height``), 1-D, same length.
    height
        The reference step height (nonzero), in the unit of ``y``.
    t0
        Time of the step [s]; samples before it are ignored and times are measured from it.
    y0
        The response's value before the step (subtracted).
    band
        Settling band as a fraction of |height| (paper: 0.05).

    Returns
    -------
    StepMetrics
        ``peak`` is the extreme of ``y - y0`` in the step's direction (same unit as ``y``).
    """
    t = np.asarray(t, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if t.shape != y.shape or t.size < 2:
        raise ValueError("t and y must be 1-D of the same length >= 2")
    if height == 0 or not math.isfinite(height):
        raise ValueError("height must be finite and nonzero")
    keep = t >= t0
    t = t[keep] - t0
    sign = 1.0 if height > 0 else -1.0
    h = abs(height)
    y = sign * (y[keep] - y0)
    if t.size < 2:
        raise ValueError("no samples after the step time")
    td = _first_crossing(t, y, 0.5 * h)
    t10 = _first_crossing(t, y, 0.1 * h)
    t90 = _first_crossing(t, y, 0.9 * h)
    tr = t90 - t10 if math.isfinite(t10) and math.isfinite(t90) else math.nan
    k_peak = int(np.argmax(y))
    peak = float(y[k_peak])
    if peak > h:
        tp = float(t[k_peak])
        po = 100.0 * (peak - h) / h
    else:
        tp, po = math.nan, 0.0
    outside = np.flatnonzero(np.abs(y - h) > band * h)
    if outside.size == 0:
        ts = 0.0
    else:
        k = int(outside[-1])
        if k == t.size - 1:
            ts = math.nan
        else:
            # interpolate where the response enters the band between samples k and k+1
            e0, e1 = abs(y[k] - h), abs(y[k + 1] - h)
            frac = (e0 - band * h) / (e0 - e1) if e0 != e1 else 1.0
            ts = float(t[k] + min(max(frac, 0.0), 1.0) * (t[k + 1] - t[k]))
    return StepMetrics(td_s=td, tr_s=tr, tp_s=tp, po_pct=po, ts_s=ts, peak=sign * peak)
