"""H-infinity weights: the (s/M + wb)/(s + wb A) family, the Bessel target form, the per-material defaults.

A weight of order n is Skogestad's W(s) = (s / M^(1/n) + wb)^n / (s + wb A^(1/n))^n: 1/|W| is A at
low frequency and M at high frequency. W_e (on S) is dimensionless; W_u (on KS) bounds the
controller's gain from error [m] to voltage [V], so its M and A are in V/m. The target form
(``bessel_order``; :func:`bessel_target_tf`) is W_e = shelf / (1 - T) with T a Bessel step response:
it asks the loop to follow T. ``{num, den}`` gives any other weight.

Default weights (``DEFAULTS``; the report prints the weights it used) were tuned for this project on
the reduced actuation model of each material, scoring the linear 1 mm step of the discretized loop at
10 kHz: t_s <= 0.10 s and PO <= 15 %, gain margin >= 6 dB and phase margin >= 45 deg, and peak |u|
within 3.5 V wherever the model allows it. ``gamma_backoff`` 1.1 throughout. What they achieve
(``ieap-rt design configs/hinf_<material>.yaml`` prints the figures):

- ipmc2: target form, T the 4th-order Bessel at 40 rad/s (M 2 above 120 rad/s, A 1e-4), W_u the
  constant 1.2e-4 (|KS| <= gamma x 8.3e3 V/m): t_s 0.082 s, PO 1.0 %, peak |u| 3.03 V (at 0.083 s,
  when y ~ 0.93 mm), GM 9.5 dB, PM 66 deg; within the limit, which never engages. Chosen from a grid
  over the target's order (4, 5), cutoff (36-52 rad/s), M (1.5-3), shelf corner (1.5-5 x cutoff), A
  and the W_u constant (5e-5 - 2e-4): a larger W_u lowers the peak (2.93 V at 1.8e-4) but lets
  the response sag back towards the 95 % edge after the rise (deviation after 0.1 s 4 % against
  1.7 % here), a faster target raises it (46 rad/s: 0.073 s at 3.45 V). The first family cannot do
  this: ~3200 random pairs and ~45 Nelder-Mead runs ended at ~3.6 V for t_s ~0.076 s (it leaves a
  lightly damped pair next to the plant's 54 rad/s resonance, whose residue makes the response
  sag). That family's best (t_s 0.073 s, peak 3.97 V) was the default before.
  Like every S/KS design of this plant, the controller cancels the plant's lightly damped resonance
  (zeta 0.10 at 54.6 rad/s) with a pair of zeros: the step is sensitive to where the resonance really
  is. Measured by the design's robustness check over the default uncertainty set (``ieap-rt design
  configs/hinf_ipmc2.yaml``, 216 plants): 1 unstable (freq 0.9, gain 1.2, damping 0.7, slow_pole 1.2;
  worst gain margin -1.7 dB), worst PO 24 %, the slowest settled plant 1.6 s.
- ipmc3: t_s ~0.048 s, PO ~5 %, peak |u| 3.3 V: within the 3.5 V limit. Its W_u is flat in effect
  (M ~ A ~ 4.1e3 V/m: zero and pole nearly cancel); they sit at ~3.0e3 rad/s, so the reduced
  controller's fastest pole (~3.0e3 rad/s) is a decade below the Nyquist frequency (3.1e4 rad/s).
  (Placed at 4.7e4 rad/s, above Nyquist, they gave the same step and margins.)
- cpc1: t_s ~0.087 s, PO ~2.5 %, peak |u| ~17 V. The model's slow electrical pole (0.91 rad/s)
  makes 1 mm in 0.1 s impossible within 3.5 V (at a constant 3.5 V it takes 0.16 s), so the
  default meets the linear target and relies on the limit and the anti-windup on the rig
  (limited: t_s ~0.16 s, the physical bound).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import math
from dataclasses import dataclass

import numpy as np

from ...errors import DesignError
from ...config import FieldError, param

if TYPE_CHECKING:  # imported where used (python-control, scipy: ~1 s to import)
    import control as ct

__all__ = ["WeightConfig", "DEFAULTS", "default_weights", "weight_tf", "bessel_target_tf", "describe_weight"]

@dataclass(frozen=True, kw_only=True)
class WeightConfig:
    """A weight W(s) = (s / M^(1/n) + wb)^n / (s + wb A^(1/n))^n, n = order (Skogestad's form).

    1/|W| bounds the weighted closed-loop map: by A at low frequency, by M at high frequency, with
    the transition near wb. W_e (on S): M ~ 1.2-2 (peak sensitivity), A small (near-integral action).
    W_u (on KS, in V/m): A > M makes it high-pass (little control effort at high frequency).
    With ``bessel_order`` n (2-6) the weight is instead the inverse of a target sensitivity
    1 - T_n(s), T_n the n-th order Bessel low-pass with its -3 dB frequency at wb_rad_s: 1/|W| is A
    at DC and M above the shelf corner wh_rad_s (see :func:`ieap_rt.design.weights.bessel_target_tf`).
    Instead of these the weight may be given as polynomials ``num``/``den``.
    """

    m: float | None = param(None, gt=0, doc="high-frequency bound M of the weighted map")
    wb_rad_s: float | None = param(None, gt=0, unit="rad/s", doc="crossover frequency")
    a: float | None = param(None, gt=0, doc="low-frequency bound A (small: near-integral action)")
    order: int = param(1, ge=1, le=2, doc="1 or 2")
    bessel_order: int | None = param(
        None, ge=2, le=6, doc="target form: order of the Bessel response T whose 1 - T the weight inverts"
    )
    wh_rad_s: float | None = param(
        None, gt=0, unit="rad/s", doc="target form: corner above which 1/|W| is M (a first-order shelf)"
    )
    num: tuple[float, ...] | None = param(None, doc="numerator coefficients, highest power first")
    den: tuple[float, ...] | None = param(None, doc="denominator coefficients, highest power first")

    def validate(self) -> None:
        form = (self.m, self.wb_rad_s, self.a)
        poly = (self.num, self.den)
        if all(v is None for v in form) and all(v is None for v in poly):
            raise FieldError("m", "missing: give m, wb_rad_s and a (or num and den)")
        if any(v is not None for v in poly):
            if any(v is not None for v in (*form, self.bessel_order, self.wh_rad_s)):
                raise FieldError("num", "give either m, wb_rad_s, a (and bessel_order, wh_rad_s) or num, den, not both")
            if self.num is None or self.den is None or not self.num or not self.den:
                raise FieldError("den" if self.num else "num", "give both num and den (non-empty lists)")
            return
        for key, v in zip(("m", "wb_rad_s", "a"), form):
            if v is None:
                raise FieldError(key, "missing: a weight needs m, wb_rad_s and a")
        if (self.bessel_order is None) != (self.wh_rad_s is None):
            raise FieldError(
                "wh_rad_s" if self.bessel_order is not None else "bessel_order",
                "the target form needs both bessel_order and wh_rad_s",
            )


# material -> (W_e, W_u)
DEFAULTS: dict[str, tuple[WeightConfig, WeightConfig]] = {
    "ipmc2": (
        WeightConfig(bessel_order=4, wb_rad_s=40.0, m=2.0, a=1e-4, wh_rad_s=120.0),
        WeightConfig(num=(1.2e-4,), den=(1.0,)),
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


def bessel_target_tf(order: int, wb_rad_s: float, m: float, a: float, wh_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of a weight that inverts a target sensitivity (the "target" form).

    The target is S_t = 1 - T with T the Bessel low-pass of ``order`` (-3 dB at ``wb_rad_s``;
    ``scipy.signal.bessel(norm="mag")``): a step response with ~1 % overshoot and no ringing. With
    T = b / p, S_t = s q(s) / p(s). The weight is::

        W(s) = p(s) (s / (M wh) + 1) / ( q(s) (s + delta) (s / wh + 1) ),   delta = A p(0) / q(0)

    -- 1 / S_t with its zero at s = 0 moved to -delta, so that 1/|W(0)| = A (the bound on the
    steady-state error, as in the first form), times a first-order shelf that makes 1/|W| = M above
    ``wh_rad_s`` (a plant of relative degree >= 2 cannot have |S| <= 1 at all frequencies). Minimizing
    ||W S|| then asks S to follow S_t's shape -- the closed loop to follow T -- up to the scale gamma.
    """
    from scipy import signal

    b, p = signal.bessel(order, wb_rad_s, btype="low", analog=True, norm="mag")
    p = np.asarray(p, float)
    sn = p - np.concatenate([np.zeros(p.size - np.size(b)), np.atleast_1d(b)])
    q = sn[:-1]  # the constant term of p - b is zero: T(0) = 1
    delta = a * p[-1] / q[-1]
    num = np.polymul(p, [1.0 / (m * wh_rad_s), 1.0])
    den = np.polymul(np.polymul(q, [1.0, delta]), [1.0 / wh_rad_s, 1.0])
    return num, den


def weight_tf(w: WeightConfig, name: str) -> ct.StateSpace:
    """The weight as a state-space system, checked: proper, stable, no pole on the imaginary axis.

    Raises
    ------
    DesignError
        One line naming the weight (``name``: ``W_e`` or ``W_u``) and the cause.
    """
    import control as ct

    if w.num is not None or w.den is not None:
        num = np.trim_zeros(np.asarray(w.num or (), float), "f")
        den = np.trim_zeros(np.asarray(w.den or (), float), "f")
        if num.size == 0 or den.size == 0 or not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
            raise DesignError(f"{name}: num and den must be non-zero, finite coefficient lists")
        if num.size > den.size:
            raise DesignError(f"{name} is improper (numerator degree {num.size - 1} > denominator degree {den.size - 1})")
    elif w.bessel_order is not None:
        if w.m is None or w.wb_rad_s is None or w.a is None or w.wh_rad_s is None:
            raise DesignError(f"{name}: the target form needs bessel_order, wb_rad_s, m, a and wh_rad_s")
        num, den = bessel_target_tf(w.bessel_order, w.wb_rad_s, w.m, w.a, w.wh_rad_s)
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
        num_p = np.poly1d([1.0 / w.m ** (1.0 / n), w.wb_rad_s]) ** n
        den_p = np.poly1d([1.0, w.wb_rad_s * w.a ** (1.0 / n)]) ** n
        num, den = np.asarray(num_p.coeffs, float), np.asarray(den_p.coeffs, float)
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
        wden = w.den or ()
        if len(w.num) == 1 and len(wden) == 1 and wden[0] != 0 and w.num[0] != 0:
            k = w.num[0] / wden[0]
            return f"constant {k:.4g}   (1/|W| = {1 / abs(k):.4g} at all frequencies)"
        return f"num {list(w.num)} / den {list(w.den or ())}"
    if w.bessel_order is not None:
        return (
            f"(1 - T)^-1 x shelf, T the order-{w.bessel_order} Bessel at {w.wb_rad_s:.4g} rad/s   "
            f"(M {w.m:.4g} above {w.wh_rad_s:.4g} rad/s, A {w.a:.3g} at DC)"
        )
    if w.m is None or w.wb_rad_s is None or w.a is None:
        return "incomplete (needs m, wb_rad_s and a)"
    n = w.order
    base = f"(s/{w.m ** (1 / n):.4g} + {w.wb_rad_s:.4g}) / (s + {w.wb_rad_s * w.a ** (1 / n):.4g})"
    text = base if n == 1 else f"[{base}]^2"
    return f"{text}   (M {w.m:.4g}, wb {w.wb_rad_s:.4g} rad/s, A {w.a:.3g}, order {n})"
