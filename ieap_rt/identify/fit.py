"""Fitting the model parameters that cannot be measured directly to a sweep (paper section 2.5).

The paper fits d, alpha0 (actuation and sensing), kappa_e (actuation and sensing), C- and r2' with
MATLAB's fminsearch (Nelder-Mead) to the measured frequency responses of actuation and sensing. Here:

- **misfit**: for each response (actuation G = X/U, sensing H = I/X) and each frequency, the complex
  logarithm of measured over model, ln(Gm / G) = ln|Gm / G| + j angle(Gm / G): its real part is the
  magnitude error in nepers (1 Np = 8.69 dB), its imaginary part the phase error in radians (wrapped),
  so magnitude and phase are weighed alike (0.1 dB ~ 0.66 deg). The cost is the sum of their squares
  over both responses, plus a ridge ``prior * sum (theta - theta0)^2`` with prior = 1e-4: the data
  must lower the misfit by more than 1e-4 to move a parameter a factor e from its start. It keeps
  the directions the data do not determine near their start values (the fit is then unique and the
  values plausible: with 1e-6, on the rig-like plant, whose back-relaxation the model cannot express,
  d and C- wandered to 8e-8 m^2/s and 0.4 mol/m^3 along their flat valley, responses unchanged) and
  biases a noise-free fit from a start 50 % off by < 0.01 dB (tests/identify/test_fit.py).
- **positivity** by reparametrization: theta = ln|p|, p = sign * exp(theta), the sign that of the
  start value (alpha0_a < 0 < alpha0_s in the paper's convention).
- **Nelder-Mead** (scipy.optimize, adaptive), restarted from its own result until it stops improving
  (a collapsed simplex is the method's known failure), from several starts: the start material and
  ``n_starts - 1`` draws around it (each theta moved by a normal of sd ln 3, seeded): the best wins.
- **what the data determine**: the Jacobian J of the residuals in theta at the optimum gives the
  covariance s^2 (J'J)^-1 (s^2: the residual variance, at least the sweep's own scatter), hence each
  parameter's standard deviation with all others free (in theta: a relative one) and with the others
  fixed, the correlation matrix, and the singular values of J: each one is a combination of
  parameters (a product of powers) the data pin down; the rest are not determined. For the paper's
  models in 0.2-15 Hz about four combinations are: G's DC gain and slow pole, H's pole K_s and gain.

Measured quantities (geometry, Y, r0, Ixx, f0, xi, t) are not fitted: they come with the start
material (or a free-oscillation measurement) and are carried over.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from ..errors import IdentifyError
from ..materials import Material
from .response import actuation_response, sensing_response
from .sweepfile import SweepFile

__all__ = ["FITTED", "SYMBOLS", "LITERATURE", "FitResult", "fit_sweep", "misfit_figures", "Determination"]

#: the fitted parameters (Material field names), in the paper's order
FITTED: tuple[str, ...] = (
    "diffusivity_m2_s",
    "coupling_actuator_j_c",
    "coupling_sensor_j_c",
    "permittivity_actuator_f_m",
    "permittivity_sensor_f_m",
    "anion_concentration_mol_m3",
    "through_resistance_ohm_m",
)
SYMBOLS = {
    "diffusivity_m2_s": "d",
    "coupling_actuator_j_c": "a0_a",
    "coupling_sensor_j_c": "a0_s",
    "permittivity_actuator_f_m": "ke_a",
    "permittivity_sensor_f_m": "ke_s",
    "anion_concentration_mol_m3": "C-",
    "through_resistance_ohm_m": "r2'",
    "natural_frequency_hz": "f0",
    "damping_ratio": "xi",
}
#: start values when no start material gives them: the orders of magnitude of the paper's Table 1
#: for Nafion-based samples (its #2; the paper starts from the literature it cites, [23, 44, 45])
LITERATURE: dict[str, float] = {
    "diffusivity_m2_s": 3.5e-11,
    "coupling_actuator_j_c": -0.03,
    "coupling_sensor_j_c": 3.0e5,
    "permittivity_actuator_f_m": 5.0e-7,
    "permittivity_sensor_f_m": 1.5e-3,
    "anion_concentration_mol_m3": 1070.0,
    "through_resistance_ohm_m": 1.0e-5,
}
PRIOR = 1e-4
#: standard deviation (in theta = ln|p|) below which a parameter counts as determined (~5 %)
DETERMINED_SD = 0.05
#: ... and above which it counts as not determined (a factor e)
UNDETERMINED_SD = 1.0


@dataclass(frozen=True)
class Determination:
    """What the data say about one parameter at the optimum."""

    name: str
    sd_free: float  #: sd of ln|p| with every other parameter free (from the covariance)
    sd_fixed: float  #: sd of ln|p| with the others held (1 / column norm, scaled)
    sensitivity: float  #: norm of J's column: residual change per e-fold of the parameter

    @property
    def verdict(self) -> str:
        if self.sd_free <= DETERMINED_SD:
            return "determined"
        if self.sd_free <= UNDETERMINED_SD:
            return "weakly determined"
        return "not determined"


@dataclass(frozen=True)
class FitResult:
    """The fit's outcome; ``material`` is the start material with the fitted values put in."""

    material: Material
    start: Material
    names: tuple[str, ...]
    cost: float
    start_cost: float
    n_evaluations: int
    n_starts: int
    seconds: float
    converged: bool
    determination: tuple[Determination, ...]
    correlation: np.ndarray
    singular_values: np.ndarray
    combinations: tuple[str, ...]  #: the determined combinations, strongest first
    residual_sd: float  #: s, in nepers/radians
    scatter_sd: float  #: the sweep's own scatter of a point, same units


def _theta(m: Material, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    vals = np.array([getattr(m, n) for n in names], float)
    return np.log(np.abs(vals)), np.sign(vals)


def _material(base: Material, names: tuple[str, ...], theta: np.ndarray, signs: np.ndarray) -> Material:
    return base.replace(**{n: float(s * math.exp(t)) for n, t, s in zip(names, theta, signs)})


def _residuals(m: Material, w: np.ndarray, Gm: np.ndarray, Hm: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        rg = np.log(Gm / actuation_response(m, w))
        rh = np.log(Hm / sensing_response(m, w))
    r = np.concatenate([rg.real, rg.imag, rh.real, rh.imag])
    return np.where(np.isfinite(r), r, 1e3)


def misfit_figures(m: Material, sw: SweepFile) -> dict[str, tuple[float, float]]:
    """Worst |magnitude error| [dB] and |phase error| [deg] of ``m`` against the sweep, per response."""
    w = 2.0 * math.pi * sw.freqs_hz
    out = {}
    for key, model, channel in (("actuation", actuation_response, "position"), ("sensing", sensing_response, "sensing")):
        r = sw.response(channel) / model(m, w)
        out[key] = (float(np.max(np.abs(20 * np.log10(np.abs(r))))), float(np.max(np.abs(np.degrees(np.angle(r))))))
    return out


def _nelder_mead(fun, x0: np.ndarray, max_fev: int) -> tuple[np.ndarray, float, int, bool]:
    """Nelder-Mead restarted from its own result until it no longer improves (at most 6 rounds)."""
    x, f, fev, ok = np.asarray(x0, float), float(fun(x0)), 1, False
    for _ in range(6):
        simplex = np.vstack([x] + [x + 0.5 * e for e in np.eye(x.size)])  # steps of 0.5 in ln: x1.65
        r = optimize.minimize(fun, x, method="Nelder-Mead",
                              options={"initial_simplex": simplex, "xatol": 1e-7, "fatol": 1e-14,
                                       "maxfev": max_fev, "adaptive": True})
        fev += r.nfev
        improved = f - r.fun > 1e-10 * max(1.0, abs(f))
        if r.fun <= f:
            x, f = r.x, float(r.fun)
        ok = bool(r.success)
        if not improved:
            break
    return x, f, fev, ok


def fit_sweep(sw: SweepFile, start: Material, *, names: tuple[str, ...] = FITTED, n_starts: int = 6,
              seed: int = 0, max_fev: int = 6000, prior: float = PRIOR) -> FitResult:
    """Fit ``names`` of ``start`` to the sweep's actuation and sensing responses (see the module doc).

    Raises
    ------
    IdentifyError
        The cost is not finite at the start, or no start converged.
    """
    t0 = time.perf_counter()
    w = 2.0 * math.pi * sw.freqs_hz
    Gm, Hm = sw.response("position"), sw.response("sensing")
    theta0, signs = _theta(start, names)

    def cost(theta: np.ndarray) -> float:
        r = _residuals(_material(start, names, theta, signs), w, Gm, Hm)
        return float(r @ r) + prior * float((theta - theta0) @ (theta - theta0))

    c0 = cost(theta0)
    if not math.isfinite(c0):
        raise IdentifyError("fit: the misfit is not finite at the start values: check the start material")
    rng = np.random.default_rng(seed)
    starts = [theta0] + [theta0 + rng.normal(0.0, math.log(3.0), theta0.size) for _ in range(max(0, n_starts - 1))]
    best = None
    fev = 0
    for th in starts:
        x, f, n, ok = _nelder_mead(cost, th, max_fev)
        fev += n
        if best is None or f < best[1]:
            best = (x, f, ok)
    assert best is not None
    x, f, ok = best
    if not math.isfinite(f):
        raise IdentifyError("fit: Nelder-Mead did not converge from any start (the misfit is not finite)")
    fitted = _material(start, names, x, signs)
    det, corr, sv, combos, s, scatter = _analyse(fitted, names, x, signs, start, w, Gm, Hm, sw)
    return FitResult(fitted, start, names, f, c0, fev, len(starts), time.perf_counter() - t0, ok, det, corr, sv,
                     combos, s, scatter)


def _scatter_sd(sw: SweepFile) -> float:
    """Typical standard error of one residual component from the sweep's own block scatter."""
    var = []
    for channel in ("position", "sensing"):
        db, deg = sw.scatter(channel)
        nb = np.array([p.n_blocks for p in sw.points], float)
        var.append((db * math.log(10) / 20) ** 2 / nb)
        var.append(np.radians(deg) ** 2 / nb)
    return float(math.sqrt(np.mean(np.concatenate(var))))


def _analyse(fitted, names, x, signs, start, w, Gm, Hm, sw):
    """Sensitivity, covariance, correlation and the determined combinations at the optimum."""
    r0 = _residuals(fitted, w, Gm, Hm)
    h = 1e-5
    J = np.empty((r0.size, x.size))
    for i in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        J[:, i] = (_residuals(_material(start, names, xp, signs), w, Gm, Hm)
                   - _residuals(_material(start, names, xm, signs), w, Gm, Hm)) / (2 * h)
    scatter = _scatter_sd(sw)
    dof = max(1, r0.size - x.size)
    s = max(math.sqrt(float(r0 @ r0) / dof), scatter, 1e-9)
    JtJ = J.T @ J
    ridge = 1e-12 * max(1.0, float(np.trace(JtJ)))
    cov = s**2 * np.linalg.inv(JtJ + ridge * np.eye(x.size))
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(sd, sd)
    colnorm = np.linalg.norm(J, axis=0)
    det = tuple(
        Determination(n, float(sd[i]), float(s / colnorm[i]) if colnorm[i] > 0 else math.inf, float(colnorm[i]))
        for i, n in enumerate(names)
    )
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    combos = []
    for k, v in enumerate(Vt):
        sd_k = s / sv[k] if sv[k] > 0 else math.inf
        if sd_k > DETERMINED_SD:
            continue
        v = v / v[np.argmax(np.abs(v))]
        terms = [f"{SYMBOLS.get(n, n)}^{c:+.2f}" for n, c in zip(names, v) if abs(c) >= 0.05]
        combos.append(f"{' '.join(terms)} (to {100 * sd_k:.2g} %)")
    return det, corr, sv, tuple(combos), s, scatter
