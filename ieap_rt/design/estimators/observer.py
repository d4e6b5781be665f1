"""The ``observer`` estimator kind: a steady-state Kalman filter on the joint plant [G; H G].

Driven by the applied voltage (:func:`ieap_rt.models.sensor_actuation_ss`, ZOH at the loop rate),
with a random-walk bias state b of the sensor current, measuring i = (H G) u + b + v
(docs/domain.md §9). It never inverts H: the improper sensing model and its right-half-plane zero
need no special treatment. Below the crossover the position comes from the actuation model driven
by the known voltage, above it from the current; a constant bias is estimated by b and rejected
entirely. The price: the model's own low-frequency error (gain mismatch, back-relaxation) shows up
in the estimate as it is. The default with IEAP feedback.

Noise model (:class:`ObserverConfig`): ``model_noise_v_per_sqrt_hz`` — the model's error as a
white voltage disturbance at the actuator's input (one-sided ASD, per-sample variance S / (2 dt));
``bias_drift_a_per_sqrt_s`` — the bias's random walk (per-sample variance q^2 dt);
``sensor_noise_a`` — white measurement noise, rms per sample. The gain is the steady-state solution
of the discrete Riccati equation (``scipy.linalg.solve_discrete_are``) at the loop rate.

No actuator zero-drift state: a constant offset of the voltage moves the tip by G(0) u_0 but puts
no current in the sensor (H(0) = 0), so such a state is unobservable from the current, and the
Riccati equation has no stabilizing solution with it (checked in the tests).

The loop form (:class:`~ieap_rt.design.estimators.DiscreteEstimator`) is the "current estimate"
filter: with the predicted state x_k^- and the innovation gain M,

    est_k = Cx (x_k^- + M (i_k - Ci x_k^-))            (output: the measured i_k only)
    x_{k+1}^- = A (I - M Ci) x_k^- + A M i_k + B u_k   (update: after the write, u_k applied)

i.e. a linear system with inputs [i, u], no feedthrough of u; the loop generates it as any other.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ...config import FieldError, param, written
from ...errors import DesignError
from ...materials import Material
from ...models import sensor_actuation_abcd
from ..discretize import discretize
from . import DiscreteEstimator, EstimatorKind, time_constant_s

#: the largest back-relaxation fraction and time constant the observer's model takes
BACK_RELAXATION_MAX = 0.9
BACK_RELAXATION_TAU_MAX_S = 600.0

__all__ = [
    "ObserverConfig",
    "observer_estimator",
    "MODEL_NOISE_GRID",
    "ObserverModel",
    "observer_model",
    "kalman_gain",
    "with_back_relaxation",
    "KIND",
]


@dataclass(frozen=True, kw_only=True)
class ObserverConfig:
    """The observer's keys of the ``estimator`` section."""

    model_noise_v_per_sqrt_hz: float | None = param(
        None, gt=0, le=100.0, unit="V/sqrt(Hz)",
        doc="observer: the actuation model's error as white voltage noise at its input (one-sided ASD); larger "
            "trusts the sensor more (lower crossover from model to sensor). null: chosen at setup, the largest of "
            "1e-5, 3e-5, ..., 1 whose error dynamics are faster than the control loop (else the fastest)",
    )
    bias_drift_a_per_sqrt_s: float = param(
        1e-13, gt=0, le=1e-3, unit="A/sqrt(s)",
        doc="observer: random walk of the sensor current's bias; 1e-13 lies within the simulated plant's "
            "per-material guesses (2e-14 to 2e-13, unverified; the paper's abort times bound it to fA-pA)",
    )
    sensor_noise_a: float = param(
        5e-14, gt=0, le=1e-3, unit="A", doc="observer: white noise of the sensor current, rms per sample (the sim's default)"
    )
    back_relaxation_fraction: float = param(
        0.0, ge=0, le=BACK_RELAXATION_MAX,
        doc="observer: the actuator's back-relaxation in the observer's model, 1 - b/(tau s + 1) before G (a "
            "fraction b of a held deflection relaxes back over tau), as `ieap-rt identify relax` measures it on "
            "the rig; 0: none (the paper's model has none). A known input filter driven by the applied voltage: "
            "it assumes the strip relaxed at the start (after an earlier hold wait 5 tau, else the estimate is off "
            "for about tau)",
    )
    back_relaxation_tau_s: float = param(
        10.0, gt=0, le=BACK_RELAXATION_TAU_MAX_S, unit="s", doc="observer: time constant tau of that back-relaxation",
    )



@dataclass(frozen=True)
class ObserverModel:
    """The observer's discrete model: x+ = A x + B u, i = Ci x (+ bias state last), position = Cx x.

    States are those of :func:`sensor_actuation_ss` divided by their response to 1 V at 1 Hz (so
    the Riccati equation sees comparable magnitudes), then the bias [A] divided by the current's
    response to 1 V at 1 Hz."""

    A: np.ndarray
    B: np.ndarray
    Ci: np.ndarray
    Cx: np.ndarray
    Q: np.ndarray
    R: np.ndarray


def observer_model(material: Material, dt_s: float, model_noise_v_per_sqrt_hz: float, bias_drift_a_per_sqrt_s: float,
                   sensor_noise_a: float, *, zero_drift_v_per_sqrt_s: float | None = None) -> ObserverModel:
    """The augmented discrete model and its noise covariances (see the module doc).

    ``zero_drift_v_per_sqrt_s``: add an actuator zero-drift state (a random walk added to the
    voltage); it is unobservable from the current (H(0) = 0) — kept only to show that.
    """

    P = sensor_actuation_abcd(material)  # the arrays of sensor_actuation_ss
    Pd = discretize(P, dt_s, "zoh")
    A, B, C = (np.asarray(x, float) for x in (Pd.A, Pd.B, Pd.C))
    n = A.shape[0]
    w = 2.0 * math.pi
    scale = np.abs(np.linalg.solve(1j * w * np.eye(n) - P[0], P[1])).ravel()
    if not np.all(scale > 0):
        raise DesignError("observer: a state of the plant model does not respond to the voltage at 1 Hz")
    A = np.diag(1.0 / scale) @ np.asarray(Pd.A, float) @ np.diag(scale)
    B = np.diag(1.0 / scale) @ np.asarray(Pd.B, float)
    C = np.asarray(Pd.C, float) @ np.diag(scale)
    i_scale = abs(complex((C[1:2] @ np.linalg.solve(np.exp(1j * w * dt_s) * np.eye(n) - A, B)).item()))
    extra = 1 if zero_drift_v_per_sqrt_s is None else 2
    na = n + extra
    Aa = np.eye(na)
    Aa[:n, :n] = A
    Ba = np.zeros((na, 1))
    Ba[:n] = B
    Ci = np.zeros((1, na))
    Ci[0, :n] = C[1]
    Ci[0, n] = i_scale  # bias, in units of the current's 1 V / 1 Hz response
    Cx = np.zeros((1, na))
    Cx[0, :n] = C[0]
    Q = np.zeros((na, na))
    Q[:n, :n] = model_noise_v_per_sqrt_hz**2 / (2.0 * dt_s) * (B @ B.T)
    Q[n, n] = bias_drift_a_per_sqrt_s**2 * dt_s / i_scale**2
    if zero_drift_v_per_sqrt_s is not None:  # u + d drives the plant: x+ = A x + B (u + d)
        Aa[:n, n + 1] = B[:, 0]
        Q[n + 1, n + 1] = zero_drift_v_per_sqrt_s**2 * dt_s
    R = np.array([[sensor_noise_a**2]])
    _check_covariance("model_noise_v_per_sqrt_hz", model_noise_v_per_sqrt_hz,
                      float(np.max(np.abs(Q[:n, :n]))))
    _check_covariance("bias_drift_a_per_sqrt_s", bias_drift_a_per_sqrt_s, float(Q[n, n]))
    _check_covariance("sensor_noise_a", sensor_noise_a, float(R[0, 0]))
    return ObserverModel(Aa, Ba, Ci, Cx, Q, R)


#: The smallest covariance term the observer's Riccati equation is given. Below it, products of two
#: terms inside the solver leave the normal float range (1e-150 squared is 1e-300, above the
#: smallest normal double, 2.2e-308), and a covariance that underflows to 0 is a different problem
#: (a random walk with no noise has no stabilizing solution), which some LAPACK kernels solve and
#: others refuse: the program decides here, the same on every CPU.
COVARIANCE_FLOOR = 1e-150


def _check_covariance(key: str, intensity: float, term: float) -> None:
    """Refuse a noise intensity whose covariance is not finite or is below :data:`COVARIANCE_FLOOR`."""
    if not math.isfinite(term) or term < COVARIANCE_FLOOR:
        what = "underflows" if term < COVARIANCE_FLOOR else "is not finite"
        raise DesignError(f"estimator.{key}: {intensity:g} gives a covariance that {what} ({term:.3g}; the "
                          f"observer needs at least {COVARIANCE_FLOOR:g}): give a larger value")


def kalman_gain(model: ObserverModel) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state a-priori covariance P and innovation gain M = P Ci' (Ci P Ci' + R)^-1."""
    from scipy.linalg import solve_discrete_are

    if not (np.all(np.isfinite(model.Q)) and np.all(np.isfinite(model.R)) and float(model.R.min()) > 0.0):
        raise DesignError("observer: the noise intensities (estimator.model_noise_v_per_sqrt_hz, bias_drift_a_per_sqrt_s, "
                          "sensor_noise_a) give covariances that are not finite and positive")
    try:
        Pp = solve_discrete_are(model.A.T, model.Ci.T, model.Q, model.R)
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        raise DesignError(f"observer: the Riccati equation has no stabilizing solution ({exc})") from None
    if not np.all(np.isfinite(Pp)):
        raise DesignError("observer: the Riccati equation has no finite solution")
    S = model.Ci @ Pp @ model.Ci.T + model.R
    return Pp, Pp @ model.Ci.T @ np.linalg.inv(S)


#: model_noise_v_per_sqrt_hz tried when the config leaves it null (half-decade steps, 1e-5 to 1)
MODEL_NOISE_GRID: tuple[float, ...] = tuple(float(f"{10.0 ** (k / 2.0):.3g}") for k in range(-10, 1))
#: model_noise_v_per_sqrt_hz where the config leaves it null and there is no control loop to compare
#: with (offline tools): the crossover from model to sensor at 0.1-0.3 Hz for the shipped materials
MODEL_NOISE_OFFLINE = 0.01


def _observer(material: Material, dt_s: float, cfg: ObserverConfig, q: float) -> DiscreteEstimator:
    """The steady-state Kalman filter of the module doc with model noise q, in the loop's form."""
    model = observer_model(material, dt_s, q, cfg.bias_drift_a_per_sqrt_s, cfg.sensor_noise_a)
    _Pp, M = kalman_gain(model)
    na = model.A.shape[0]
    I_MC = np.eye(na) - M @ model.Ci
    A = model.A @ I_MC
    B = np.hstack([model.A @ M, model.B])
    C = model.Cx @ I_MC
    D = np.array([[float((model.Cx @ M).item()), 0.0]])
    poles = np.linalg.eigvals(A)
    if np.max(np.abs(poles)) >= 1.0:
        raise DesignError(f"observer: the estimation error dynamics are not stable (max |z| = {np.max(np.abs(poles)):.9f})")
    relaxation = None
    b = float(cfg.back_relaxation_fraction)
    if b > 0.0:
        A, B, C, D = with_back_relaxation(A, B, C, D, b, float(cfg.back_relaxation_tau_s), dt_s)
        relaxation = (b, float(cfg.back_relaxation_tau_s))
    return DiscreteEstimator("observer", A, B, C, D, ("sensor", "u_applied"), poles, model_noise_v_per_sqrt_hz=float(q),
                             back_relaxation=relaxation)


def with_back_relaxation(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, fraction: float, tau_s: float,
                         dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The observer (inputs [i, u]) driven by u - b w instead of u, w = u / (tau s + 1) (ZOH): the
    back-relaxation 1 - b/(tau s + 1) in series before the model, as a known input filter.

    w is a function of the applied voltage alone and the filter's gain on it is zero (a Riccati
    solution with w appended noise-free gives the same filter), so ``error_poles`` stay the Kalman
    filter's; w's own error, if the strip was not relaxed at the start (w = 0 assumes it), decays
    only as e^(-t/tau), uncorrected (H(0) = 0). w adds the eigenvalue e^(-dt/tau). Extra state last.
    """
    n = A.shape[0]
    a = math.exp(-dt_s / tau_s)
    A2 = np.zeros((n + 1, n + 1))
    A2[:n, :n] = A
    A2[:n, n] = -fraction * B[:, 1]
    A2[n, n] = a
    B2 = np.zeros((n + 1, 2))
    B2[:n] = B
    B2[n, 1] = 1.0 - a
    C2 = np.hstack([C, np.zeros((C.shape[0], 1))])
    return A2, B2, C2, D.copy()


def observer_estimator(material: Material, dt_s: float, cfg: ObserverConfig, *, limit_s: float | None = None) -> DiscreteEstimator:
    """The observer (module doc). ``cfg.model_noise_v_per_sqrt_hz`` null: with ``limit_s`` (the
    time constant the error dynamics must beat, from the control loop) the largest value of
    :data:`MODEL_NOISE_GRID` whose slowest error mode is faster than ``limit_s`` (the most weight on
    the sensor that keeps the estimate faster than the loop), or where none is, the one with the
    fastest error (setup then refuses it, unless the config accepts a slower one); without
    ``limit_s``, :data:`MODEL_NOISE_OFFLINE`. The error's time constant is not monotonic in the
    model noise: large values separate the bias from motion slowly, and as the value goes to 0 the
    error falls back to the plant's own poles (cpc1: its 1.1 s slow pole); the fastest lies between.
    ``model_noise_chosen`` says whether the value was chosen here."""
    if cfg.model_noise_v_per_sqrt_hz is not None:
        return _observer(material, dt_s, cfg, cfg.model_noise_v_per_sqrt_hz)
    if limit_s is None:
        est = _observer(material, dt_s, cfg, MODEL_NOISE_OFFLINE)
    else:
        # the bias and sensor intensities do not depend on q: refuse them here, not as a failed grid point
        observer_model(material, dt_s, max(MODEL_NOISE_GRID), cfg.bias_drift_a_per_sqrt_s, cfg.sensor_noise_a)
        best = None
        for q in sorted(MODEL_NOISE_GRID, reverse=True):
            try:
                cand = _observer(material, dt_s, cfg, q)
            except DesignError:
                continue
            tau = time_constant_s(cand.error_poles, dt_s)
            if best is None or tau < time_constant_s(best.error_poles, dt_s):
                best = cand
            if tau < limit_s:
                best = cand
                break
        if best is None:
            raise DesignError("observer: no model_noise_v_per_sqrt_hz from 1e-5 to 1 gives a stable filter")
        est = best
    return dataclasses.replace(est, model_noise_chosen=True)


def _check(cfg: ObserverConfig) -> None:
    """A back-relaxation time constant without its fraction has no effect: refused."""
    if cfg.back_relaxation_fraction == 0 and written(cfg, "back_relaxation_tau_s"):
        raise FieldError("back_relaxation_tau_s", "back_relaxation_fraction is 0 (no back-relaxation in the model): "
                                                  "its time constant has no effect (set the fraction, or remove it)")


KIND = EstimatorKind("observer", ObserverConfig, observer_estimator, default_for="ieap", bounded_by_loop=True,
                     check=_check)
