"""The actuator's static input nonlinearity N (a Hammerstein model: N, then the linear model G).

A material may carry a measured curve (``input_curve_v``, ``input_curve_n_v``: knots V_i and N(V_i),
fitted by ``ieap-rt identify fit`` from a sweep at several amplitudes, :mod:`ieap_rt.identify.curve`).
N is odd, piecewise linear through (0, 0) and the knots, and continues beyond the last knot with
the last segment's slope; every slope is > 0, so N is a bijection of the real line. Its slope below
the first knot is the linear model's gain: N(V) = V for |V| <= V_1 (the identification's smallest
amplitude is taken as linear). Without the keys the actuator is linear (N(V) = V) and nothing
changes.

Where the design material has a curve, the closed loop works in N's output domain ("v", the input
the linear model G expects): the controller and the feedforward compute v, the limiter clips it to
+-N(u_max) (:func:`linear_limit`), and the voltage written is u = N^-1(v) (the loop's write stage,
:mod:`ieap_rt.rt.loop`). The anti-windup and the observer see v; the run file's ``u_v`` is u.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["InputCurve", "curve_of", "linear_limit", "describing_gain"]


@dataclass(frozen=True)
class InputCurve:
    """N through (0, 0) and ``(knots_v[i], values_v[i])``, odd, linear beyond the last knot."""

    knots_v: tuple[float, ...]
    values_v: tuple[float, ...]

    def __post_init__(self) -> None:
        k = np.asarray(self.knots_v, float)
        n = np.asarray(self.values_v, float)
        if k.ndim != 1 or k.size < 1 or k.size != n.size:
            raise ValueError("input curve: knots and values must be two lists of the same length >= 1")
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(n))):
            raise ValueError("input curve: knots and values must be finite")
        if not (k[0] > 0 and np.all(np.diff(k) > 0)):
            raise ValueError("input curve: the knots must be > 0 and increase")
        if not (n[0] > 0 and np.all(np.diff(n) > 0)):
            raise ValueError("input curve: the values must be > 0 and increase (N monotone)")

    @property
    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """(V, N(V)) from 0 through the knots."""
        return np.concatenate([[0.0], self.knots_v]), np.concatenate([[0.0], self.values_v])

    @property
    def slopes(self) -> np.ndarray:
        """The segments' slopes (the last also beyond the last knot)."""
        v, n = self.points
        return np.diff(n) / np.diff(v)

    def n(self, v: Any) -> Any:
        """N(v) (array or float)."""
        return _pwl(self.points, self.slopes[-1], v)

    def inverse(self, y: Any) -> Any:
        """N^-1(y) (array or float)."""
        v, n = self.points
        return _pwl((n, v), 1.0 / self.slopes[-1], y)

    def linear_limit(self, u_max_v: float) -> float:
        """The limit of the linear domain that a voltage limit ``u_max_v`` gives: N(u_max)."""
        return float(self.n(float(u_max_v)))

    def describing_gain(self, amplitude_v: float) -> float:
        """The fundamental's gain of N for a sine of ``amplitude_v`` (1 in the linear part)."""
        return describing_gain(self.n, amplitude_v)


def _pwl(points: tuple[np.ndarray, np.ndarray], end_slope: float, x: Any) -> Any:
    xs, ys = points
    a = np.abs(np.asarray(x, float))
    out = np.interp(a, xs, ys)
    beyond = a > xs[-1]
    out = np.where(beyond, ys[-1] + end_slope * (a - xs[-1]), out)
    out = np.sign(np.asarray(x, float)) * out
    return float(out) if np.ndim(out) == 0 else out


#: samples of one period in the describing-function integrals (midpoints: exact for the
#: piecewise-linear curve's breakpoints to ~1e-7 of the amplitude)
_DF_SAMPLES = 8192


def describing_gain(f: Any, amplitude_v: float) -> float:
    """The fundamental's gain of a static odd map ``f`` (vectorized) for A sin(theta): 1/(pi A)
    times the integral of f(A sin theta) sin theta over a period."""
    th = (np.arange(_DF_SAMPLES) + 0.5) * (2.0 * math.pi / _DF_SAMPLES)
    s = np.sin(th)
    return float(2.0 * np.mean(np.asarray(f(amplitude_v * s), float) * s) / amplitude_v)


def curve_of(material: Any) -> InputCurve | None:
    """The material's curve, or None: linear (a material without the keys)."""
    knots = getattr(material, "input_curve_v", None)
    if knots is None:
        return None
    return InputCurve(tuple(float(x) for x in knots), tuple(float(x) for x in material.input_curve_n_v))


def linear_limit(material: Any, u_max_v: float) -> float:
    """The limit of the loop's command in the linear model's input domain: N(u_max) with the
    material's curve, u_max without one."""
    c = curve_of(material)
    return float(u_max_v) if c is None else c.linear_limit(u_max_v)
