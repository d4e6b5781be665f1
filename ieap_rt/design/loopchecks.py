"""The control-theory checks a run's setup makes before the loop starts.

The design checks its controller against the reduced actuation model with the laser's position.
A run closes more than that: the full sensor + actuation model, and with IEAP feedback the position
estimator on the modelled sensor current (and, for the observer, the applied voltage). Here:

- :func:`loop_stability_notes`: that loop (:mod:`.interconnect`) is stable, marginal (reported),
  or refused in one line naming why;
- :func:`observer_bound` and :func:`check_estimator`: an observer's estimation error must be
  faster than the control loop's slowest mode (:func:`laser_loop_time_constant_s`), or than what
  the config accepts;
- :func:`ieap_hold_s` and :func:`hold_note`: how long IEAP feedback with the inverse estimator can
  hold a level before |u| reaches the limit (the leaky integrator forgets a static deflection).

Setup (:mod:`ieap_rt.rt.setup`) calls these; nothing here runs per sample.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DesignError
from .estimators import DiscreteEstimator, estimator_kind, time_constant_s
from .interconnect import full_plant, interconnect

if TYPE_CHECKING:
    from ..experiment_config import ExperimentConfig
    from ..materials import Material

__all__ = ["closed_loop_radius", "loop_stability_notes", "motion_states", "laser_loop_time_constant_s",
           "ObserverBound", "observer_bound", "check_estimator", "ieap_hold_s", "hold_note"]


def closed_loop_radius(material: "Material", ctrl: tuple, est: tuple, dt_s: float, feedback: str,
                       est_inputs: tuple[str, ...] = ("sensor",),
                       relaxation: tuple[float, float] | None = None) -> float:
    """Spectral radius of the discrete loop: full model (ZOH), controller, and the estimator on the
    modelled sensor current (and the applied voltage, for the observer). < 1: stable.

    ``relaxation`` (b, tau_s): the plant relaxes back, 1 - b/(tau s + 1) before the model (the strip
    as an observer with that back-relaxation models it). With IEAP feedback the estimator's phase
    lag (the inverse's mirrored right-half-plane zero) can destabilize a fast controller -- cpc1's
    zero is at only ~20 rad/s; the observer does not invert H and has no such lag.
    """
    loop = interconnect(full_plant(material, dt_s, relaxation), ctrl, est=est, est_inputs=est_inputs,
                        feedback=feedback)
    return float(loop.radius()[0])


def loop_stability_notes(material: "Material", ctrl: tuple, estimator: DiscreteEstimator,
                         cfg: "ExperimentConfig", controller_kind: str) -> list[str]:
    """The run's loop is stable: [] ; marginally (a note for the user); else a one-line DesignError."""
    relaxation = estimator.back_relaxation
    rho = closed_loop_radius(material, ctrl, estimator.abcd, cfg.dt_s, cfg.feedback, estimator.inputs, relaxation)
    if 1.0 - 1e-9 <= rho <= 1.0 + 1e-9:
        # PI with IEAP feedback: the sensor sees no DC (H(0) = 0), so the integrator is not closed at
        # DC and stays at z = 1: a constant estimate error integrates; the saturation watchdog guards
        return [(f"marginally stable loop (max |z| = {rho:.12f}): the integral action sees no DC "
                 "through the sensor, a constant estimate error integrates")]
    if rho > 1.0:
        via = (f"through the position estimator ({estimator.kind}; IEAP feedback: the inverse's mirrored "
               "right-half-plane zero costs phase; use estimator kind observer, laser feedback or a slower "
               "controller)") if cfg.feedback == "ieap" else \
            "with the full actuation model"
        raise DesignError(
            f"{cfg.source or 'config'}: the {controller_kind} controller does not stabilize the loop {via}: "
            f"max |z| = {rho:.6f}"
        )
    return []


def motion_states(A: np.ndarray, c_position: np.ndarray) -> int:
    """How many leading states of ``sensor_actuation_ss`` make the motion: the smallest n whose block
    neither depends on the rest nor leaves the position to it (the sensing model's states are
    driven by the motion and never act on it)."""
    N = A.shape[0]
    for n in range(1, N + 1):
        if not np.any(A[:n, n:]) and not np.any(c_position[n:]):
            return n
    return N


def laser_loop_time_constant_s(material: "Material", ctrl: tuple, dt_s: float) -> float:
    """Slowest time constant [s] of the loop closed with the laser: the actuation model's motion
    states (ZOH) and the controller. The sensing model's own states are left out: with the laser they
    are driven by the loop and never act on it, so their modes are not the control loop's."""
    from ..models import sensor_actuation_abcd
    from .discretize import discretize

    A, B, C, _ = sensor_actuation_abcd(material)  # the arrays of sensor_actuation_ss
    n = motion_states(A, C[0])
    plant = discretize((A[:n, :n], B[:n], C[0:1, :n], np.zeros((1, 1))), dt_s, "zoh")
    return time_constant_s(interconnect(plant, ctrl).poles()[0], dt_s)


@dataclasses.dataclass(frozen=True)
class ObserverBound:
    """What an observer's slowest estimation error mode is held to (IEAP feedback).

    ``loop_s``: the control loop's slowest mode; ``accept_s``: what setup accepts (the config's
    ``estimator.max_error_time_constant_s``, else ``loop_s``); ``target_s``: what a chosen model
    noise aims at, the smaller of the two (a looser acceptance does not make the tuning slower)."""

    loop_s: float
    accept_s: float
    own: bool

    @property
    def target_s(self) -> float:
        return min(self.loop_s, self.accept_s)


def observer_bound(material: "Material", ctrl: tuple | None, cfg: "ExperimentConfig") -> ObserverBound | None:
    """The bound of an observer with a feedback loop (None: not an observer, or open loop)."""
    if not estimator_kind(cfg.estimator.kind_name).bounded_by_loop or ctrl is None:
        return None
    loop = laser_loop_time_constant_s(material, ctrl, cfg.dt_s)
    key = cfg.estimator.max_error_time_constant_s
    return ObserverBound(loop, loop if key is None else float(key), key is not None)


def check_estimator(est: DiscreteEstimator, cfg: "ExperimentConfig", bound: ObserverBound | None) -> list[str]:
    """Setup checks of an observer's error dynamics (raises DesignError); returns notes for the user.

    With an exact model the estimation error evolves on its own, e+ = A (I - M Ci) e, whatever the
    controller does: the loop's eigenvalues are those of the laser loop and those of the error. So
    the error dynamics must be stable, and with IEAP feedback their slowest mode (the separation of
    the sensor's bias from slow motion) faster than the control loop's slowest mode, or than
    ``estimator.max_error_time_constant_s`` where the config accepts a slower observer: else a jump
    of the sensor's bias shows in the position the loop acts on for longer than that.
    """
    if not estimator_kind(est.kind).bounded_by_loop:
        return []
    tau_e = time_constant_s(est.error_poles, cfg.dt_s)
    where = cfg.source or "config"
    if not math.isfinite(tau_e):
        raise DesignError(f"{where}: estimator: the observer's estimation error dynamics are not stable")
    if cfg.feedback != "ieap" or bound is None:
        return []
    q = est.model_noise_v_per_sqrt_hz
    loop = f"the control loop's slowest mode ({bound.loop_s:.3g} s)"
    against = f"estimator.max_error_time_constant_s ({bound.accept_s:.3g} s)" if bound.own else loop
    if tau_e >= bound.accept_s:
        if est.model_noise_chosen:
            raise DesignError(
                f"{where}: estimator: no model_noise_v_per_sqrt_hz from 1e-5 to 1 makes the observer's estimation error "
                f"faster than {against}: the fastest is {tau_e:.3g} s (q = {q:g}); set estimator.max_error_time_constant_s "
                "above it to accept a slower observer (a sensor bias jump then shows in the estimate for about that long)")
        raise DesignError(
            f"{where}: estimator.model_noise_v_per_sqrt_hz: with {q:g} the observer's slowest estimation error mode "
            f"({tau_e:.3g} s) is not faster than {against} (null chooses one that is, where one exists)")
    if est.model_noise_chosen or bound.own:
        how = "chosen" if est.model_noise_chosen else "given"
        rel = "faster than" if tau_e < bound.loop_s else f"slower than {loop}, accepted by"
        return [(f"observer: model_noise_v_per_sqrt_hz {q:g} {how}: slowest estimation error mode {tau_e:.3g} s, "
                 f"{rel} {against if bound.own else loop}")]
    return []


def ieap_hold_s(material: "Material", cfg: "ExperimentConfig") -> float | None:
    """How long IEAP feedback can hold a constant reference level before |u| reaches the limit.

    The estimate is F H y with F H = all-pass x s / (s + eps) (the leaky integrator, eps = 2 pi
    leak_hz): a static deflection is forgotten. Holding the estimate at a level r needs the tip at
    y(t) = r (1 + eps t) (the inverse of s / (s + eps) applied to a step), so the command
    y / G(0) reaches u_max after (u_max |G(0)| / |r| - 1) / eps. None: not a held level (sine,
    laser feedback, zero level); 0: the level needs more than u_max even at rest.
    """
    ref = cfg.reference
    forgets = estimator_kind(cfg.estimator.kind_name).forgets_level
    if cfg.feedback != "ieap" or not ref.of_kind.holds_level or forgets is None:
        return None  # the observer takes DC from the model: it does not forget a held level
    level = abs(ref.amplitude_mm + ref.offset_mm) * 1e-3
    if level == 0.0:
        return None
    from ..models import actuation_polynomials

    num, den = actuation_polynomials(material, reduced=True)
    g0 = abs(float(num[-1] / den[-1]))  # G(0)
    eps = 2.0 * math.pi * forgets(cfg.estimator.section)
    from ..inputcurve import linear_limit

    return max(0.0, (linear_limit(material, cfg.u_max_v) * g0 / level - 1.0) / eps)  # in G's input: N(u_max)


def hold_note(material: "Material", cfg: "ExperimentConfig") -> str | None:
    """The note for the user when IEAP feedback cannot hold the run's level to its end (None: it can)."""
    hold = ieap_hold_s(material, cfg)
    if hold is None:
        return None
    start = cfg.reference.of_kind.start_s(cfg.reference)
    if start + hold >= cfg.duration_s:
        return None
    ref = cfg.reference
    level = f"{ref.amplitude_mm + ref.offset_mm:g} mm"
    if hold == 0.0:
        return (f"holding {level} needs more than {cfg.u_max_v:g} V even at rest (G(0) of the model); "
                "the saturation watchdog will stop the run")
    forgets = estimator_kind(cfg.estimator.kind_name).forgets_level
    leak_hz = forgets(cfg.estimator.section) if forgets is not None else 0.0
    return (f"IEAP feedback forgets a static deflection (estimator leak {leak_hz:g} Hz): holding "
            f"{level} needs |u| to ramp and reaches {cfg.u_max_v:g} V about "
            f"{hold:.1f} s after the reference is set, before the run's end; the saturation watchdog will stop it "
            "(use laser feedback to hold a level)")
