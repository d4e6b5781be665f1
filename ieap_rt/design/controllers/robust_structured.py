"""The fixed-structure two-degree-of-freedom controller: a PI with a notch pair and roll-off, and a
Bessel reference prefilter, tuned offline over the plant set (``tools/robust_search.py``).

::

    feedback (e = r_f - y [m] -> u [V]):
        K(s) = k (1 + w_i / s) (s^2/w_z^2 + 2 z_z s/w_z + 1) / ((s/p + 1)(s^2/w_p^2 + 2 z_p s/w_p + 1))
    prefilter (r -> r_f):
        F(s) = the order-n Bessel low-pass with its -3 dB frequency at w_f (unit DC gain);
        n = 0: none (r_f = r, one degree of freedom: the shipped configs, whose search found
        feedback alone that meets the worst-case targets)

Why this structure (the evidence is in docs/design.md and the tool's output): every mixed-sensitivity (S/KS, S/KS/T) design of these plants that reaches a
nominal t_s <= 0.1 s puts controller zeros exactly on the plant's lightly damped resonance, and a
10-15 % shift of the resonance then costs 5-18x in settling time or stability. Here each part has
one job, and every number was chosen against the whole uncertainty set at once, not against the
model:

- ``k (1 + w_i/s)``: integral action (zero steady-state error under any gain error); w_i near the
  slow electrical pole of p(s) so that the loop is fast where the actuator is slow.
- the zero pair ``(w_z, z_z)`` near the resonance: a *broad* notch (its damping is chosen with the
  resonance's whole range in view), so the loop gain stays low over the range the mode may be in,
  rather than cancelling the model's mode exactly;
- the real pole ``p`` and the pole pair ``(w_p, z_p)``: roll-off (|K| falls above them: laser noise
  and the rod's unmodelled bending mode above the band see little gain);
- ``F`` (optional): the reference is shaped so that the step does not excite the mode and stays
  within the voltage limit; the feedback then only has to correct the model's error. Without it
  the same search finds feedback alone that meets the worst-case targets (README, design figures).

The optimization (``tools/robust_search.py``): minimize the worst 5 % settling time of the 1 mm
step over the default uncertainty set (the loop as it runs: Tustin at the loop rate, the voltage
limit, the anti-windup), plus a fifth of the nominal one, with the PO and the nominal peak voltage
penalized, subject to H-infinity bounds: nominal ||S||inf <= 2 (gain margin >= 6 dB, phase margin
>= 29 deg), ||S||inf <= 4 on every plant of the set, and the voltage noise from the laser's noise
and resolution (15 um rms white at 10 kHz) through KS below ``noise_v`` rms. Its result is shipped
as the ``robust_structured:`` section of the configs; ``ieap-rt design`` only builds, discretizes and
checks it (milliseconds).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dataclasses import dataclass

import numpy as np

from ...config import FieldError, param
from ...errors import DesignError
from . import ControllerKind, KindDesign, check_loop

if TYPE_CHECKING:  # imported where used (python-control, scipy: ~1 s to import)
    import control as ct

__all__ = ["RobustStructuredConfig", "feedback_tf", "prefilter_tf", "describe"]


@dataclass(frozen=True, kw_only=True)
class RobustStructuredConfig:
    """The fixed-structure 2-DOF controller (:mod:`ieap_rt.design.robust_structured`): every parameter given.

    K(s) = k (1 + w_i/s) (s^2/w_z^2 + 2 z_z s/w_z + 1) / ((s/p + 1)(s^2/w_p^2 + 2 z_p s/w_p + 1)) on
    e = r_f - y, and r_f = F r with F the Bessel low-pass of ``prefilter_order`` at ``prefilter_rad_s``.
    The shipped values come from ``tools/robust_search.py``.
    """

    k_v_per_m: float = param(gt=0, unit="V/m", doc="mid-band gain k")
    integral_zero_rad_s: float = param(gt=0, unit="rad/s", doc="w_i: the PI zero")
    zero_w_rad_s: float = param(gt=0, unit="rad/s", doc="w_z: the zero pair's natural frequency (near the resonance)")
    zero_damping: float = param(gt=0, le=2, doc="z_z: the zero pair's damping ratio")
    pole_rad_s: float = param(gt=0, unit="rad/s", doc="p: the real roll-off pole")
    pole_w_rad_s: float = param(gt=0, unit="rad/s", doc="w_p: the roll-off pole pair's natural frequency")
    pole_damping: float = param(gt=0, le=5, doc="z_p: the roll-off pole pair's damping ratio")
    prefilter_order: int = param(3, ge=0, le=6, doc="order of the Bessel reference prefilter (0: none, r_f = r)")
    prefilter_rad_s: float | None = param(None, gt=0, unit="rad/s", doc="the prefilter's -3 dB frequency")

    def validate(self) -> None:
        if self.prefilter_order > 0 and self.prefilter_rad_s is None:
            raise FieldError("prefilter_rad_s", f"missing: a prefilter of order {self.prefilter_order} needs its frequency")


def _pair(w: float, z: float) -> np.ndarray:
    """s^2/w^2 + 2 z s/w + 1."""
    return np.array([1.0 / (w * w), 2.0 * z / w, 1.0])


def feedback_tf(c: RobustStructuredConfig) -> ct.TransferFunction:
    """K(s) [V/m] of the module docstring.

    Raises
    ------
    DesignError
        A parameter is not a positive finite number (the config's validation already refuses it;
        this guards programmatic use).
    """
    import control as ct

    vals = (c.k_v_per_m, c.integral_zero_rad_s, c.zero_w_rad_s, c.zero_damping, c.pole_rad_s, c.pole_w_rad_s,
            c.pole_damping)
    if not all(np.isfinite(v) and v > 0 for v in vals):
        raise DesignError(f"structured controller: every parameter must be a positive finite number, got {vals}")
    num = c.k_v_per_m * np.polymul([1.0, c.integral_zero_rad_s], _pair(c.zero_w_rad_s, c.zero_damping))
    den = np.polymul([1.0, 0.0], np.polymul([1.0 / c.pole_rad_s, 1.0], _pair(c.pole_w_rad_s, c.pole_damping)))
    return ct.tf(num, den)


def prefilter_tf(c: RobustStructuredConfig) -> ct.TransferFunction | None:
    """F(s): the Bessel low-pass of order ``prefilter_order`` at ``prefilter_rad_s`` (-3 dB), F(0) = 1;
    None for order 0 (no prefilter: a one-degree-of-freedom loop)."""
    from scipy import signal
    import control as ct

    if c.prefilter_order == 0 or c.prefilter_rad_s is None:
        return None
    b, a = signal.bessel(c.prefilter_order, c.prefilter_rad_s, btype="low", analog=True, norm="mag")
    return ct.tf(np.atleast_1d(b) / a[-1], a / a[-1])


def describe(c: RobustStructuredConfig) -> list[str]:
    """Report lines: the parameters with their meaning."""
    feedback = (
        f"  feedback      K(s) = {c.k_v_per_m:.5g} V/m (1 + {c.integral_zero_rad_s:.4g}/s) "
        f"(s^2/{c.zero_w_rad_s:.4g}^2 + 2 {c.zero_damping:.3g} s/{c.zero_w_rad_s:.4g} + 1) / "
        f"((s/{c.pole_rad_s:.4g} + 1)(s^2/{c.pole_w_rad_s:.4g}^2 + 2 {c.pole_damping:.3g} s/{c.pole_w_rad_s:.4g} + 1))"
    )
    prefilter = (
        "  prefilter     none (prefilter_order 0): one degree of freedom, e = r - y" if c.prefilter_rad_s is None
        or c.prefilter_order == 0 else
        f"  prefilter     F(s) = order-{c.prefilter_order} Bessel low-pass, -3 dB at {c.prefilter_rad_s:.4g} rad/s "
        f"({c.prefilter_rad_s / (2 * np.pi):.3g} Hz), on the reference"
    )
    tuning = (
        "  tuning        fixed structure, parameters from tools/robust_search.py (worst-case t_s over the "
        "default uncertainty set, H-infinity bounds on S and the noise through KS)"
    )
    return [feedback, prefilter, tuning]


def design_structured(cfg, m, G: ct.StateSpace):
    """The structured kind: build K and F from the config, Tustin, Riccati anti-windup; F is the artifact's prefilter."""
    import control as ct

    from ..antiwindup import antiwindup_gain
    from ..discretize import compare_discretization, discretize

    c: RobustStructuredConfig = cfg.controller.section
    K = ct.ss(feedback_tf(c))
    Kd = discretize(K, cfg.dt_s, cfg.controller.discretization)
    check_loop(G, Kd, cfg.dt_s, "the structured controller")
    F = prefilter_tf(c)
    Fd = None if F is None else discretize(ct.ss(F), cfg.dt_s, cfg.controller.discretization)
    L = antiwindup_gain(Kd.A, Kd.B, Kd.C, Kd.D)
    aw = np.linalg.eigvals(Kd.A - L @ Kd.C).astype(complex)
    shown = ", ".join(f"{abs(s):.3g}" for s in sorted(np.log(aw) / cfg.dt_s, key=abs))
    aw_text = (f"conditioned observer form, L from the dual Riccati equation (Q = BB', R = D^2): "
               f"eig(A - L C) at |s| = {shown} rad/s")
    return KindDesign(Kd=Kd, L=L, aw_text=aw_text, details=describe(c), deviation=compare_discretization(K, Kd),
                      prefilter=Fd)


KIND = ControllerKind(name="robust_structured",
                      title="robust fixed-structure (PI, zero pair, roll-off; Bessel prefilter on r; tuned over the "
                            "uncertainty set)",
                      design=design_structured, schema=RobustStructuredConfig, section_required=True,
                      paper_slot="hinf")
