"""H-infinity weights: the (s/M + wb)/(s + wb A) family and the per-material defaults.

A weight of order n is Skogestad's W(s) = (s / M^(1/n) + wb)^n / (s + wb A^(1/n))^n: 1/|W| is A at
low frequency and M at high frequency. W_e (on S) is dimensionless; W_u (on KS) bounds the
controller's gain from error [m] to voltage [V], so its M and A are in V/m.

Default weights (``DEFAULTS``; the report prints the weights it used) were tuned for this project
on the reduced actuation model of each material: a random search plus Nelder-Mead over (M, wb, A)
of both weights, scoring the linear 1 mm step of the discretized loop at 10 kHz -- t_s <= 0.10 s
and PO <= 15 % first, gain margin >= 6 dB and phase margin >= 45 deg, then the smallest peak |u|
(ipmc2, cpc1) or the shortest t_s within 3.5 V (ipmc3). ``gamma_backoff`` 1.1 throughout.
What they achieve (linear, discretized, 10 kHz; ``ieap-rt design`` prints the figures):

- ipmc3: t_s ~0.048 s, PO ~5 %, peak |u| 3.3 V: within the 3.5 V limit. Its W_u is flat in effect
  (M ~ A ~ 4.1e3 V/m: zero and pole nearly cancel); they sit at ~3.0e3 rad/s, so the reduced
  controller's fastest pole (~3.0e3 rad/s) is a decade below the Nyquist frequency (3.1e4 rad/s).
  (Placed at 4.7e4 rad/s, above Nyquist, they gave the same step and margins.)
- ipmc2: t_s ~0.073 s, PO ~0.5 %, peak |u| ~4.0 V: above the 3.5 V limit, although the model
  allows it (a constant 3.5 V reaches 1 mm after 0.058 s). No weight of this family found keeps a
  1 mm step within 3.45 V with t_s <= 0.10 s at gamma_backoff 1.1. Searched: ~3200 random weight
  pairs (both orders of each weight, M_e 1.1-8, wb 3-150 rad/s, M_u 50-6000 V/m, A_u/M_u 1-200)
  and ~45 Nelder-Mead runs from the best of them and from other starts (M_e < 1, small M_u,
  second-order W_e), scoring peak |u| with t_s, PO, margins and the controller's fastest pole as
  constraints. With near-integral action (steady-state error <= 0.3 %) every run ends on the same
  frontier, ~3.6 V at t_s ~0.076 s (~3.8 V keeping 0.3 % inside the band at 0.088 s): H-inf
  leaves a lightly damped closed-loop pair (~65 rad/s, zeta ~0.35) next to the plant's resonance,
  and any lower peak |u| makes the response sag back below 95 % at ~0.12 s. Second-order W_e
  reaches ~3.0 V only with a 4.6 % steady-state error (rejected). A larger gamma_backoff lowers
  the peak (1.3: ~3.1 V, but settling only just inside the band; ~3.6 V with a 1 % margin). Not
  a limit of the model: a 5th-order closed loop T (K = T / (G (1 - T))) settles in 0.088 s at
  2.85 V. With the limit the default settles in ~0.075 s (saturated ~5 ms).
- cpc1: t_s ~0.087 s, PO ~2.5 %, peak |u| ~17 V. The model's slow electrical pole (0.91 rad/s)
  makes 1 mm in 0.1 s impossible within 3.5 V (at a constant 3.5 V it takes 0.16 s), so the
  default meets the linear target and relies on the limit and the anti-windup on the rig
  (limited: t_s ~0.16 s, the physical bound).
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from ..errors import DesignError
from .config import WeightConfig

__all__ = ["DEFAULTS", "default_weights", "weight_tf", "describe_weight"]

# material -> (W_e, W_u)
DEFAULTS: dict[str, tuple[WeightConfig, WeightConfig]] = {
    "ipmc2": (
        WeightConfig(m=1.965, wb_rad_s=21.69, a=2.113e-4, order=1),
        WeightConfig(m=1125.0, wb_rad_s=17.35, a=8459.0, order=2),
    ),
    "ipmc3": (
        WeightConfig(m=1.52, wb_rad_s=53.0, a=3e-5, order=1),
        WeightConfig(m=4190.0, wb_rad_s=47.0, a=4100.0, order=2),
    ),
    "cpc1": (
        WeightConfig(m=1.5, wb_rad_s=60.0, a=1e-4, order=1),
        WeightConfig(m=300.0, wb_rad_s=300.0, a=20000.0, order=2),
    ),
}


def default_weights(material: str) -> tuple[WeightConfig, WeightConfig]:
    """The documented default (W_e, W_u) of a shipped material; others get ipmc2's."""
    return DEFAULTS.get(material, DEFAULTS["ipmc2"])


def weight_tf(w: WeightConfig, name: str) -> ct.StateSpace:
    """The weight as a state-space system, checked: proper, stable, no pole on the imaginary axis.

    Raises
    ------
    DesignError
        One line naming the weight (``name``: ``W_e`` or ``W_u``) and the cause.
    """
    if w.num is not None or w.den is not None:
        num = np.trim_zeros(np.asarray(w.num or (), float), "f")
        den = np.trim_zeros(np.asarray(w.den or (), float), "f")
        if num.size == 0 or den.size == 0 or not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
            raise DesignError(f"{name}: num and den must be non-zero, finite coefficient lists")
        if num.size > den.size:
            raise DesignError(f"{name} is improper (numerator degree {num.size - 1} > denominator degree {den.size - 1})")
    else:
        if w.m is None or w.wb_rad_s is None or w.a is None:
            raise DesignError(f"{name}: needs m, wb_rad_s and a")
        if not (w.m > 0 and math.isfinite(w.m)):
            raise DesignError(f"{name} is improper (M = {w.m:g}: s/M has no finite high-frequency gain)")
        if not (w.wb_rad_s > 0 and w.a > 0):
            raise DesignError(
                f"{name} has a pole at s = 0 (wb A = {w.wb_rad_s * w.a:g}); use a small A > 0 for near-integral action"
            )
        n = w.order
        num = np.poly1d([1.0 / w.m ** (1.0 / n), w.wb_rad_s]) ** n
        den = np.poly1d([1.0, w.wb_rad_s * w.a ** (1.0 / n)]) ** n
        num, den = np.asarray(num.coeffs, float), np.asarray(den.coeffs, float)
    poles = np.roots(den)
    scale = max(1.0, float(np.max(np.abs(poles)))) if poles.size else 1.0
    if poles.size and np.any(np.abs(poles.real) <= 1e-12 * scale):
        raise DesignError(f"{name} has a pole on the imaginary axis (at s = {poles[np.argmin(np.abs(poles.real))]:.3g}); not allowed")
    if poles.size and np.any(poles.real > 0):
        raise DesignError(f"{name} is unstable (pole at s = {poles[np.argmax(poles.real)]:.3g})")
    return ct.ss(ct.tf(num, den))


def describe_weight(w: WeightConfig) -> str:
    """One line: the formula with its numbers."""
    if w.num is not None:
        return f"num {list(w.num)} / den {list(w.den or ())}"
    n = w.order
    base = f"(s/{w.m ** (1 / n):.4g} + {w.wb_rad_s:.4g}) / (s + {w.wb_rad_s * w.a ** (1 / n):.4g})"
    text = base if n == 1 else f"[{base}]^2"
    return f"{text}   (M {w.m:.4g}, wb {w.wb_rad_s:.4g} rad/s, A {w.a:.3g}, order {n})"
