"""The actuator's static input curve N from a sweep at several amplitudes (a Hammerstein model).

The plant is taken to be N (static, odd, monotone) followed by the linear model G. A sine of
amplitude A through N has a fundamental of DF(A) A sin(w t), DF the describing-function gain of N;
through G it gives X1 = G(jw) DF(A) A. So at one frequency the measured responses at two amplitudes
are in the ratio DF(A_i) / DF(A_1) whatever G is (its resonance, slow pole, back-relaxation and the
rod's mode cancel): the amplitude dependence is N's alone. An amplitude sweep
(``sweep: {frequencies_hz: [...], amplitudes_v: [...]}``, every frequency at every amplitude) gives
these ratios at each of its frequencies; their magnitudes are averaged over the frequencies (their
spread is the check that N is static: a dynamic nonlinearity would give ratios that depend on the
frequency, and phases away from 0).

N is fitted as the odd piecewise-linear curve through (0, 0) and knots at the swept amplitudes,
linear (slope 1: the linear model's gain) below the smallest amplitude, continued beyond the largest
with its last slope (:class:`~ieap_rt.inputcurve.InputCurve`). Its describing gain is linear in the
segments' slopes, and the gain at amplitude A_i depends only on the segments below A_i, so the
slopes follow from the ratios by a bounded linear least squares (every slope >= ``MIN_SLOPE``: N
monotone) that is square and triangular: no family of curves is assumed. What it assumes, and says:
N is linear below the smallest amplitude (a curve bending there is seen as a gain of the linear
model: choose it small), and it is continued linearly beyond the largest (sweep up to u_max).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import IdentifyError
from ..inputcurve import InputCurve, describing_gain
from .sweepfile import SweepFile

__all__ = ["CurveFit", "fit_curve", "linearize_sweep", "format_curve", "MIN_SLOPE"]

#: the smallest slope of a fitted segment (N stays a bijection: its inverse is the loop's)
MIN_SLOPE = 0.02


@dataclass(frozen=True)
class CurveFit:
    """The fitted curve and what the data say about it."""

    curve: InputCurve
    freqs_hz: tuple[float, ...]  #: the frequencies whose ratios were used
    amplitudes_v: tuple[float, ...]  #: the swept amplitudes (the first is the linear reference)
    measured: np.ndarray  #: |ratio| per frequency (rows) and amplitude (columns)
    phase_deg: np.ndarray  #: the ratios' phases, same shape (0 for a static N)
    fitted: np.ndarray  #: the fitted curve's DF(A_i) / DF(A_1) per amplitude

    @property
    def spread(self) -> float:
        """The largest spread of a ratio over the frequencies (relative; the check that N is static)."""
        m = self.measured
        return float(np.max((m.max(axis=0) - m.min(axis=0)) / m.mean(axis=0))) if m.shape[0] > 1 else 0.0

    @property
    def residual(self) -> float:
        """The largest |fitted - measured mean| of a ratio (relative)."""
        return float(np.max(np.abs(self.fitted - self.measured.mean(axis=0)) / self.measured.mean(axis=0)))


def _groups(sw: SweepFile) -> dict[float, list]:
    out: dict[float, list] = {}
    for p in sw.points:
        out.setdefault(round(p.frequency_hz, 9), []).append(p)
    return out


def fit_curve(sw: SweepFile, *, where: str = "sweep") -> CurveFit:
    """The input curve of an amplitude sweep (every frequency at the same amplitudes, >= 3 of them).

    Raises
    ------
    IdentifyError
        The sweep has fewer than 3 amplitudes at a frequency, or its frequencies were not swept at
        the same amplitudes (one line).
    """
    groups = {f: sorted(ps, key=lambda p: p.amplitude_v) for f, ps in _groups(sw).items()}
    sizes = {len(ps) for ps in groups.values()}
    if max(sizes) < 3:
        raise IdentifyError(f"{where}: one amplitude per frequency: the input curve needs an amplitude sweep "
                            "(sweep: {frequencies_hz: [...], amplitudes_v: [at least 3, the smallest in the linear "
                            "range]})")
    if len(sizes) != 1:
        raise IdentifyError(f"{where}: the frequencies were swept at different numbers of amplitudes "
                            f"({sorted(sizes)}): every frequency needs every amplitude")
    amps = np.array([[p.amplitude_v for p in ps] for ps in groups.values()])
    a = amps.mean(axis=0)
    if np.any(np.abs(amps - a) > 0.02 * a):
        raise IdentifyError(f"{where}: the frequencies were not swept at the same amplitudes")
    if np.any(np.diff(a) <= 0.02 * a[1:]):
        raise IdentifyError(f"{where}: two swept amplitudes are within 2 % of each other")
    resp = np.array([[p.value("position") for p in ps] for ps in groups.values()])
    ratio = resp / resp[:, :1]
    mag = np.abs(ratio)
    phase = np.degrees(np.angle(ratio))
    target = mag.mean(axis=0)
    n = a.size
    # basis j: the slope of segment j ([a_{j-1}, a_j], a_{-1} = 0; the last one unbounded)
    edges = np.concatenate([[0.0], a[:-1]])

    def basis(j: int):
        lo = edges[j]
        hi = a[j] if j < n - 1 else math.inf
        return lambda v: np.sign(v) * np.clip(np.abs(v) - lo, 0.0, hi - lo)

    D = np.array([[describing_gain(basis(j), a[i]) for j in range(n)] for i in range(n)])
    # segment 0 has slope 1 (DF(a_0) = 1: the linear reference); the others from the ratios
    from scipy.optimize import lsq_linear

    rhs = target[1:] - D[1:, 0]
    sol = lsq_linear(D[1:, 1:], rhs, bounds=(MIN_SLOPE, np.inf), method="bvls")
    slopes = np.concatenate([[1.0], sol.x])
    values = np.cumsum(slopes * np.diff(np.concatenate([[0.0], a])))
    curve = InputCurve(tuple(float(x) for x in a), tuple(float(x) for x in values))
    fitted = np.array([curve.describing_gain(ai) for ai in a])
    return CurveFit(curve, tuple(float(f) for f in groups), tuple(float(x) for x in a), mag, phase, fitted)


def linearize_sweep(sw: SweepFile, curve: InputCurve) -> SweepFile:
    """``sw`` with each point's voltage responses (position X/U, current I/U) divided by the curve's
    describing gain at the point's amplitude: the responses of the linear model G alone (the
    sensing response I/X does not see N and is kept)."""
    import dataclasses

    pts = []
    for p in sw.points:
        g = curve.describing_gain(p.amplitude_v)
        pts.append(dataclasses.replace(p, position_mag_m_v=p.position_mag_m_v / g, current_mag_a_v=p.current_mag_a_v / g))
    return dataclasses.replace(sw, points=tuple(pts))


def format_curve(fit: CurveFit, path: str) -> str:
    """The curve's report: per amplitude the measured ratio (mean, spread), the fitted one, N."""
    lines = [(f"input curve from {path}: {len(fit.amplitudes_v)} amplitudes at {len(fit.freqs_hz)} frequencies "
              f"({', '.join(f'{f:.3g}' for f in fit.freqs_hz)} Hz); piecewise linear, linear below "
              f"{fit.amplitudes_v[0]:.3g} V"),
             f"  {'A [V]':>7s} {'|G(A)/G(A1)|':>20s} {'spread':>7s} {'phase':>7s} {'fitted':>8s} {'N(A) [V]':>9s}"]
    m = fit.measured
    for i, ai in enumerate(fit.amplitudes_v):
        sp = (m[:, i].max() - m[:, i].min()) / m[:, i].mean() if m.shape[0] > 1 else 0.0
        lines.append(f"  {ai:7.3g} {m[:, i].mean():20.5f} {100 * sp:6.2f}% {np.max(np.abs(fit.phase_deg[:, i])):6.2f}d "
                     f"{fit.fitted[i]:8.5f} {fit.curve.n(ai):9.4f}")
    lines.append(f"  worst misfit of a ratio {100 * fit.residual:.3g} %, spread over the frequencies "
                 f"{100 * fit.spread:.3g} % (a static N: ~0)")
    return "\n".join(lines)
