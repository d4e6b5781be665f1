"""Schema of an experiment's ``controller`` section (owned by the design package).

::

    controller:
      type: hinf            # a registered kind (ieap_rt.design.kinds: pi, hinf, open_loop, ...) | file
      path: null            # type file: a saved controller artifact (.npz from `ieap-rt design`)
      options: {}           # options of a kind without its own section (parsed by its schema)
      discretization: tustin
      pi:   {kp_v_per_m: null, ki_v_per_m_s: null, tt_s: null,   # null gains: tuned automatically,
             gm_min_db: 6, pm_min_deg: 45}                    # keeping these margins (0: off)
      hinf: {order: 5, we: null, wu: null, gamma_backoff: 1.1}   # null weights: material defaults
      open_loop: {signal: sine, amplitude_v: 2.0, frequency_hz: 1.0} # type open_loop: the voltage applied
      structured: {k_v_per_m, integral_zero_rad_s, zero_w_rad_s, zero_damping, pole_rad_s,
                   pole_w_rad_s, pole_damping, prefilter_order, prefilter_rad_s}   # type structured
      uncertainty: {freq: [0.9, 1.1], gain: [0.8, 1.2], damping: [0.7, 1.5], slow_pole: [0.8, 1.2],
                    n_random: 200, seed: 0}   # the robustness check's plants (ieap_rt.uncertainty)

A weight is ``{m, wb_rad_s, a, order}`` (the form below), ``{bessel_order, wb_rad_s, m, a, wh_rad_s}``
(the inverse of a target sensitivity, see :func:`ieap_rt.design.weights.bessel_target_tf`) or
``{num, den}`` (polynomial coefficients, highest power first). The per-material default weights are
in :mod:`ieap_rt.design.weights`.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Literal

from ..config import FieldError, param
from ..errors import ConfigError
from .openloop import OpenLoopConfig
from ..uncertainty import UncertaintySet

__all__ = ["WeightConfig", "PIConfig", "HinfConfig", "StructuredConfig", "ControllerConfig"]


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


@dataclass(frozen=True, kw_only=True)
class PIConfig:
    """PI gains on the tracking error in metres; both null: tuned automatically."""

    kp_v_per_m: float | None = param(None, doc="proportional gain")
    ki_v_per_m_s: float | None = param(None, doc="integral gain")
    tt_s: float | None = param(
        None, gt=0, unit="s", doc="anti-windup tracking time constant (back-calculation); null: Ti = kp/ki"
    )
    gm_min_db: float = param(
        6.0, ge=0, le=40, unit="dB", doc="auto-tuning keeps at least this gain margin on the model (0: no floor)"
    )
    pm_min_deg: float = param(
        45.0, ge=0, lt=90, unit="deg", doc="auto-tuning keeps at least this phase margin on the model (0: no floor)"
    )

    def validate(self) -> None:
        if (self.kp_v_per_m is None) != (self.ki_v_per_m_s is None):
            raise FieldError("ki_v_per_m_s", "give both kp_v_per_m and ki_v_per_m_s, or neither (auto-tune)")


@dataclass(frozen=True, kw_only=True)
class HinfConfig:
    """Mixed-sensitivity H-infinity design options."""

    order: int = param(5, ge=1, doc="order of the reduced controller")
    we: WeightConfig | None = param(None, doc="performance weight on S; null: material default")
    wu: WeightConfig | None = param(None, doc="control weight on KS [per V/m]; null: material default")
    gamma_backoff: float = param(
        1.1, ge=1.0, le=10.0, doc="implement the central controller at this multiple of the optimal gamma"
    )


@dataclass(frozen=True, kw_only=True)
class StructuredConfig:
    """The fixed-structure 2-DOF controller (:mod:`ieap_rt.design.structured`): every parameter given.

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


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Which controller the loop runs and how it is obtained."""

    type: str = param(doc="a registered controller kind (ieap_rt.design.kinds: pi, hinf, open_loop, ...) or file")
    path: str | None = param(None, doc="type file: path of the controller artifact (.npz)")
    discretization: Literal["tustin", "zoh", "foh"] = param("tustin", doc="state-space methods only")
    pi: PIConfig = param(default_factory=PIConfig)
    hinf: HinfConfig = param(default_factory=HinfConfig)
    open_loop: OpenLoopConfig = param(default_factory=OpenLoopConfig, doc="type open_loop: the voltage applied")
    structured: StructuredConfig | None = param(None, doc="type structured: its parameters")
    options: dict = param(
        default_factory=dict, doc="options of a registered kind that has no section of its own (its schema)"
    )
    uncertainty: UncertaintySet = param(
        default_factory=UncertaintySet,
        doc="the plants the design's robustness is evaluated over (see ieap_rt.uncertainty)",
    )

    def validate(self) -> None:
        from .kinds import get_kind, kind_names, parse_options

        if self.type == "file":
            if not self.path:
                raise FieldError("path", "type 'file' needs the path of a controller artifact")
            return
        if self.type == "structured" and self.structured is None:
            raise FieldError("structured", "type 'structured' needs its parameters (see tools/robust_search.py)")
        known = [*kind_names(), "file"]
        if self.type not in known:
            near = difflib.get_close_matches(self.type, known, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise FieldError("type", f"unknown controller kind {self.type!r}; known: {', '.join(known)}{hint}")
        try:
            parse_options(get_kind(self.type), self.options, source="\0", path="options")
        except ConfigError as exc:  # re-blame the key inside this section: "\0: options.x: problem"
            key, _, problem = str(exc).removeprefix("\0: ").partition(": ")
            raise FieldError(key, problem) from None
