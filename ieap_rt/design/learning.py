"""Learning across periods: the iterative-learning filter of a periodic feedforward, designed from
the model and its uncertainty set.

A periodic reference repeats every ``n`` samples, and the loop plays a feedforward table of the same
period (:mod:`ieap_rt.shm.fftable`): u_ff = u0 + d, u0 the model's feedforward built at setup, d the
learned correction. After each period p the learner (:mod:`ieap_rt.runner.learner`) takes the
period's tracking error e_p (the reference minus the position the loop feeds back) and the
correction d_p that was played, and hands the loop

    d_next = Q (d_p + gamma L e_p)

``L ~ 1 / P``, the inverse of the model's *process sensitivity* P: the closed loop's transfer from
u_ff to the fed-back position (G S = G / (1 + G K) with the laser; through the observer with IEAP
feedback), so that nominally each period removes a fraction gamma of the error at every learned
frequency (the inverse of G alone would learn nothing where the feedback is strong: there G S ~ 1/K).
``Q`` is a zero-phase low-pass, |Butterworth|^2 of order :data:`Q_ORDER` (what forward-backward
filtering gives), Q(0) = 0 (the constant part is the integral action's) and Q = 0 above
:data:`Q_SPAN` x the corner. On one period both are applied per harmonic, by a discrete Fourier
transform of the period: exact for a periodic signal, and non-causal within the period (the
preview that makes the learned table lead the error it corrects).

Why it converges, and where: on a plant p whose process sensitivity is P_p, the periodic steady
state is e = e_0 - P_p d, so per harmonic f

    d* - d_next = Q(f) (1 - gamma L(f) P_p(f)) (d* - d_p)

The correction approaches its fixed point d* monotonically (every period's distance to it smaller in
the 2-norm, by Parseval) when rho_p = max_f |Q(f) (1 - gamma L(f) P_p(f))| < 1. :func:`design_learning`
evaluates rho over every plant of the uncertainty set on a frequency grid and picks the largest corner
with rho <= :data:`RHO_MAX` over the whole set: near the resonance P_p / P swings (a resonance
moved by 10 % turns the phase by up to 180 deg), and learning there diverged on a feasibility
prototype (near 7, 9 and 15 Hz: each material's mode), so the corner lands below it.

Latency: the error of period p is complete only when p + 1 has begun, so the learner's table is
played from period p + 2 on. The update takes the correction that was played in p (read back from the
ring), not the newest one, so the recursion is the one above on the even and the odd periods
separately: the same condition, each chain contracting by rho.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any
from dataclasses import dataclass

import numpy as np

from ..errors import DesignError

__all__ = [
    "LearningDesign",
    "LearningFilter",
    "design_learning",
    "q_shape",
    "Q_ORDER",
    "Q_SPAN",
    "RHO_MAX",
    "GAMMA_DEFAULT",
    "CurveStep",
    "design_curve",
    "CURVE_BAND_MIN",
]

#: Order of the Butterworth whose squared magnitude is Q: 4 falls to 1/257 an octave above the corner,
#: steep enough that the resonance (an octave above a 4-5 Hz corner) is not learned.
Q_ORDER = 4
#: Q is exactly zero above this many corners (there the Butterworth shape is below 1e-8, and the model's
#: inverse, growing with f^2 and more, is not worth evaluating).
Q_SPAN = 10.0
#: The largest contraction accepted over the set: 0.9 leaves room for what the set does not hold (the
#: rig's back-relaxation, its rod mode, noise) and still halves the distance every 7 periods.
RHO_MAX = 0.9
#: The learning gain: each learning step removes about half of the learned frequencies' error on the
#: nominal plant; the table's noise grows with gamma / (2 - gamma) (one third of the error's noise power).
GAMMA_DEFAULT = 0.5
#: Q at the lowest resonance of the set, at most: "nothing learned near the resonance" as a number (with
#: Q_ORDER 4 the corner is then at most 0.76 x that resonance).
Q_AT_RESONANCE = 0.1
#: The corners tried, from the lowest that still learns a 0.5 Hz reference up, 2 % apart.
CORNER_MIN_HZ = 0.5
CORNER_STEP = 1.02


def q_shape(f_hz: np.ndarray, corner_hz: float) -> np.ndarray:
    """Q at ``f_hz``: 1 / (1 + (f / fc)^(2 Q_ORDER)), 0 at DC and above Q_SPAN x fc (real, in [0, 1])."""
    f = np.abs(np.asarray(f_hz, float))
    q = 1.0 / (1.0 + (f / corner_hz) ** (2 * Q_ORDER))
    return np.where((f == 0.0) | (f > Q_SPAN * corner_hz), 0.0, q)


@dataclass(frozen=True)
class LearningFilter:
    """The learning filter on one period of ``n`` samples: Q and L per DFT bin (``numpy.fft.rfft``).

    Bin q is the harmonic at q rate_hz / n. :meth:`update` is the whole learning step.
    """

    n: int
    rate_hz: float
    q: np.ndarray  # (n // 2 + 1,) real in [0, 1]
    inv: np.ndarray  # (n // 2 + 1,) complex [V/m]: L, the inverse of the process sensitivity; 0 where q is 0

    def update(self, d: np.ndarray, e: np.ndarray, gamma: float) -> np.ndarray:
        """The next correction [V]: Q (d + gamma L e), from the correction ``d`` [V] played in a period
        and that period's error ``e`` [m] (both ``n`` samples, aligned with the reference's cycle)."""
        d = np.asarray(d, float)
        e = np.asarray(e, float)
        if d.shape != (self.n,) or e.shape != (self.n,):
            raise ValueError(f"a learning step takes {self.n} samples of d and e, got {d.shape} and {e.shape}")
        D = np.fft.rfft(d)
        E = np.fft.rfft(e)
        return np.fft.irfft(self.q * (D + gamma * self.inv * E), self.n)

    @property
    def learned_hz(self) -> np.ndarray:
        """The harmonics the filter learns at all (Q > 0) [Hz]."""
        return np.flatnonzero(self.q > 0) * self.rate_hz / self.n


@dataclass(frozen=True)
class LearningDesign:
    """The learning filter's design: its gain and corner, and the convergence over the set.

    ``rho`` is max over the grid of |Q (1 - gamma L P_p)| for each plant of the set; ``rho_nominal``
    the same on the design model (1 - gamma below the corner). ``p_model`` gives the model's process
    sensitivity [m/V] at any frequencies [Hz] (what :meth:`filter` inverts).
    """

    gamma: float
    corner_hz: float
    rho: np.ndarray  # (n_plants,)
    rho_nominal: float
    chosen: bool  # the corner was chosen here (False: given)
    p_model: Callable[[np.ndarray], np.ndarray]
    limit_hz: float  # the lowest frequency where some plant's |1 - gamma L P_p| reaches 1 (inf: none)

    @property
    def worst_rho(self) -> float:
        return float(np.max(self.rho))

    def filter(self, n: int, rate_hz: float) -> LearningFilter:
        """The filter on a period of ``n`` samples at ``rate_hz`` (setup)."""
        if n < 2:
            raise DesignError(f"learning: a period of {n} samples has nothing to learn")
        f = np.arange(n // 2 + 1) * (rate_hz / n)
        q = q_shape(f, self.corner_hz)
        live = q > 0
        lv = np.zeros(f.size, complex)
        if np.any(live):
            p = np.asarray(self.p_model(f[live]), complex)
            if not np.all(np.isfinite(p)) or np.any(p == 0):
                raise DesignError("learning: the model's process sensitivity is zero or not finite at a learned harmonic")
            lv[live] = 1.0 / p
        return LearningFilter(int(n), float(rate_hz), q, lv)

    def describe(self) -> str:
        how = "chosen" if self.chosen else "given"
        return (f"learning: gain {self.gamma:g}, corner {self.corner_hz:.3g} Hz ({how}); contraction per learning "
                f"step <= {self.worst_rho:.3f} over {self.rho.size} plants of the set, {self.rho_nominal:.3f} nominal"
                + (f"; |1 - gamma L P| reaches 1 from {self.limit_hz:.3g} Hz" if math.isfinite(self.limit_hz) else ""))


def _rho(f_hz: np.ndarray, growth: np.ndarray, corner_hz: float) -> np.ndarray:
    """max over ``f_hz`` of Q |1 - gamma P_p / P| per plant (``growth``: |1 - gamma P_p / P|, (n_plants, n_f))."""
    return np.max(q_shape(f_hz, corner_hz)[None, :] * growth, axis=1)


def _too_low(gamma: float, f_hz: np.ndarray, ratio: np.ndarray, growth: np.ndarray, corner_hz: float) -> str:
    """'' or, where the contraction fails at ``corner_hz`` because the gain is too low, why: at the worst point
    (plant, frequency) of Q |1 - gamma r_p| a larger gamma gives less (d|1 - gamma r|^2 / d gamma < 0: gamma <
    Re r / |r|^2; below the loop's bandwidth every plant's r is ~1, so a gain of 0.05 leaves 0.95 per step there
    whatever the corner)."""
    k = np.unravel_index(int(np.argmax(q_shape(f_hz, corner_hz)[None, :] * growth)), growth.shape)
    r = complex(ratio[k])
    if not (np.isfinite(r) and abs(r) > 0 and gamma < r.real / abs(r) ** 2):
        return ""
    return (f"a step leaves |1 - gain r| = {abs(1 - gamma * r):.4g} of the error at {float(f_hz[k[1]]):.3g} Hz on plant "
            f"{int(k[0])}, less with a larger gain: raise feedforward.learning_gain")


def design_learning(
    p_model: Callable[[np.ndarray], np.ndarray],
    p_set: Callable[[np.ndarray], np.ndarray],
    *,
    nyquist_hz: float,
    resonance_hz: float,
    gamma: float = GAMMA_DEFAULT,
    corner_hz: float | None = None,
    rho_max: float = RHO_MAX,
    n_freq: int = 1200,
) -> LearningDesign:
    """Design the learning filter (pure: the process sensitivities are given as functions).

    Parameters
    ----------
    p_model, p_set
        The design model's process sensitivity at frequencies [Hz] (shape (n_f,)), and every plant's
        of the uncertainty set (shape (n_plants, n_f)), complex [m/V]: the closed loop's transfer from
        u_ff to the fed-back position (:func:`process_sensitivities`).
    nyquist_hz
        Half the loop rate: the grid ends there (or at Q_SPAN x the corner, below it).
    resonance_hz
        The lowest resonance of the set's plants: Q there is at most :data:`Q_AT_RESONANCE`.
    gamma
        The learning gain, in (0, 2).
    corner_hz
        Q's corner [Hz]; None: the largest from :data:`CORNER_MIN_HZ` up (2 % steps) below the
        resonance (Q there at most :data:`Q_AT_RESONANCE`), below the lowest frequency where some
        plant's |1 - gamma L P_p| reaches 1 (so that below the corner every plant converges without
        Q's help), and with rho <= ``rho_max`` over the set. A given corner is held to the last two
        only: it may learn at the resonance where the set says learning converges there (what the
        set does not hold, the rig's rod mode or its noise, is then the user's to judge).

    Raises
    ------
    DesignError
        A given corner, or the lowest one, does not make learning converge over the set.
    """
    if not 0.0 < gamma < 2.0:
        raise DesignError(f"learning: the gain must be in (0, 2), got {gamma:g}")
    top = nyquist_hz * 0.999
    f = np.geomspace(min(0.01, CORNER_MIN_HZ / 10), top, n_freq)
    pm = np.asarray(p_model(f), complex)
    ps = np.asarray(p_set(f), complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = ps / pm[None, :]
    growth = np.where(np.isfinite(ratio), np.abs(1.0 - gamma * ratio), np.inf)
    worst = np.max(growth, axis=0)  # Q >= 0 is the same for every plant: the worst plant per frequency
    hit = np.flatnonzero(worst >= 1.0)
    limit_hz = float(f[hit[0]]) if hit.size else math.inf
    rho_nom_fn = lambda fc: float(np.max(q_shape(f, fc) * abs(1.0 - gamma)))  # noqa: E731 - the nominal ratio is 1
    # the chosen corner: nothing learned near the resonance (Q there <= Q_AT_RESONANCE), and below the
    # corner every plant converging without Q's help
    top_corner = min(resonance_hz * (1.0 / Q_AT_RESONANCE - 1.0) ** (-1.0 / (2 * Q_ORDER)), limit_hz)
    if corner_hz is not None:
        # a given corner may learn near the resonance where the set says it converges there (the controller
        # may damp it enough): it is held to the convergence over the set only
        rho = _rho(f, growth, corner_hz)
        if corner_hz > limit_hz or not np.max(rho) <= rho_max:
            i = int(np.argmax(rho))
            why = (f"|Q (1 - gamma L P)| reaches {float(rho[i]):.3g} (> {rho_max:g}) on plant {i}"
                   if not np.max(rho) <= rho_max else
                   f"it is above {limit_hz:.3g} Hz, where some plant's |1 - gamma L P| reaches 1")
            raise DesignError(f"learning: corner_hz {corner_hz:g} Hz does not make learning converge over the "
                              f"uncertainty set: {why} ({_too_low(gamma, f, ratio, growth, corner_hz) or 'null chooses the corner'})")
        return LearningDesign(gamma, float(corner_hz), rho, rho_nom_fn(corner_hz), False, p_model, limit_hz)
    best = None
    fc = CORNER_MIN_HZ
    while fc <= top_corner and fc * Q_SPAN / 4 < top:  # the shape must fit below Nyquist
        if float(np.max(q_shape(f, fc) * worst)) <= rho_max:
            best = fc
        fc *= CORNER_STEP
    if best is None:
        raise DesignError(
            f"learning: no corner from {CORNER_MIN_HZ:g} Hz up makes learning converge over the uncertainty set "
            f"with gain {gamma:g}" + (f" (some plant's |1 - gamma L P| reaches 1 from {limit_hz:.3g} Hz)"
                                      if math.isfinite(limit_hz) else "") + "; "
            + (_too_low(gamma, f, ratio, growth, CORNER_MIN_HZ) or "lower feedforward.learning_gain"))
    return LearningDesign(gamma, float(best), _rho(f, growth, best), rho_nom_fn(best), True, p_model, limit_hz)


# ---------------------------------------------------------------------------------------------------
# The actuator's static curve, learned across periods (a cubic predistortion of the table)
# ---------------------------------------------------------------------------------------------------
#
# The table learning above removes the repeatable error below Q's corner. A periodic command through an
# actuator whose static curve N is not linear (the stiff #3's "strong nonlinear relation between input
# voltage and output position") also makes odd harmonics of the reference: a 3 Hz sine's third harmonic
# is at 9 Hz, on the lowest resonance of ipmc3's set, where the table learns nothing. There the learner
# learns instead one number c of a predistortion of the table: N's inverse to third order,
# N^-1(v) ~ v + c v^3, restricted to the band the table does not learn,
#
#     u = v + c B[v^3],    B = 1 - Q per harmonic (zero-phase, on the period; 0 at DC),
#
# v the table in the linear model's input domain. Below the corner the cube's part (for a sine mostly a
# gain on the fundamental) is the table's to learn anyway, so the two never learn the same harmonic and
# c does not move the table's fundamental. The step is Gauss-Newton on the model: the change of the
# error per unit of c is predicted as -S_f = -P(f) B(f) FFT(v^3)(f) (P the model's process sensitivity):
#
#     c_next = c + mu Re(sum_f conj(S_f) E_f) / sum_f |S_f|^2
#
# the sums over the cube's odd harmonics where B >= CURVE_BAND_MIN (from 0.76 x the corner: where Q ~ 1
# the harmonic is the table's alone). On a plant p with process sensitivity P_p = r_p P the step sees the change of c scaled by
# a_p = Re(sum_f |S_f|^2 r_p(f)) / sum_f |S_f|^2 (one real number per plant: a weighted mean of r_p over
# those harmonics) and by the curve's slope N' in (0, 1]. c is one number for both
# learning chains: each step goes on the newest c, from the error of a period that played the c before
# it (the one-period latency), so the distance to the fixed point follows x_{k+1} = x_k - mu N' a_p x_{k-1},
# whose roots z^2 - z + mu N' a_p = 0 lie inside the unit circle for 0 < mu N' a_p < 1. That is a sign
# condition on the phase of r_p at the harmonics (within +-90 deg), not the |1 - gamma r_p| < 1 of
# learning a whole spectrum, which is why a curve can be learned where a table cannot.
# :func:`design_curve` checks a_p over the set with the model's table (and turns the curve off where
# it does not hold), and takes mu = CURVE_MU / max_p a_p.

#: A curve step's gain is this over max_p a_p: mu a_p <= 1/2 over the set, half the bound 1 of the delayed
#: step's stability (on the plant with the largest a_p the roots 1/2 +- j/2, |z| = 0.71 per period).
CURVE_MU = 0.5
#: Curve learning needs every plant's a_p at least this (a sure sign of the predicted change).
CURVE_A_MIN = 0.1
#: c stays where the cube's term at the table's peak is within this fraction of the peak (either sign).
CURVE_TERM_MAX = 0.5
#: A cycle is odd (only odd harmonics: a sine, or any x(t + T/2) = -x(t)) when its even harmonics hold at
#: most this fraction of its energy.
ODD_TOLERANCE = 1e-12
#: The step learns from the cube's harmonics where the band 1 - Q is at least this (Q <= 0.9: the table
#: leaves a tenth there, the rule of Q_AT_RESONANCE). Where Q ~ 1 the table learns the same harmonic as an
#: integrator does: c's effect there is the table's too (a direction neither error sees), and the Gauss-Newton
#: step, normalized by |S|^2 ~ (1 - Q)^2, amplifies the noise by 1 / (1 - Q): ipmc3's 1 Hz sine (its cube's
#: 3 Hz at 1 - Q = 0.0014) had c jump between its bounds +-0.157 /V^2 from period to period.
CURVE_BAND_MIN = 0.1


@dataclass(frozen=True)
class CurveStep:
    """The curve on one period of ``n`` samples: ``band`` B = 1 - Q per DFT bin (``numpy.fft.rfft``),
    ``p_bins`` the model's process sensitivity at the bins of the cube's harmonics the step learns from
    (B >= :data:`CURVE_BAND_MIN`; 0 elsewhere), ``mu`` the step's gain and ``a`` (n_plants,) each plant's a_p with the model's table."""

    n: int
    band: np.ndarray
    p_bins: np.ndarray
    mu: float
    a: np.ndarray

    @property
    def contraction(self) -> float:
        """The curve's factor per period over the set (N' = 1): the largest root of z^2 - z + mu a_p."""
        return float(max(np.max(np.abs(np.roots([1.0, -1.0, self.mu * a]))) for a in self.a))

    def term(self, v: np.ndarray) -> np.ndarray:
        """B[v^3] of a table ``v`` [V^3]: the predistortion's shape (c times it is added)."""
        return np.fft.irfft(self.band * np.fft.rfft(np.asarray(v, float) ** 3), self.n)

    def apply(self, v: np.ndarray, c: float) -> np.ndarray:
        """The table played for a table ``v`` (one period, in the linear model's input domain) [V]."""
        v = np.asarray(v, float)
        return v + c * self.term(v) if c != 0.0 else v.copy()

    @staticmethod
    def bounds(v: np.ndarray) -> tuple[float, float]:
        """The c a table ``v`` allows: the cube's term at the peak within CURVE_TERM_MAX of the peak."""
        peak = float(np.max(np.abs(v))) if np.size(v) else 0.0
        if peak <= 0.0:
            return 0.0, 0.0
        c = CURVE_TERM_MAX / (peak * peak)
        return -c, c

    def update(self, c: float, v: np.ndarray, e: np.ndarray, scale: float = 1.0) -> float:
        """The next c from ``c`` (the newest), the table ``v`` [V] and the error ``e`` [m] of a period
        (``scale``: the learning gain's fraction left after cuts)."""
        v = np.asarray(v, float)
        S = self.p_bins * self.band * np.fft.rfft(v ** 3)
        den = float(np.sum(np.abs(S) ** 2))
        if not den > 0.0:
            return float(c)
        num = float(np.real(np.sum(np.conj(S) * np.fft.rfft(np.asarray(e, float)))))
        lo, hi = self.bounds(v)
        return float(min(max(c + scale * self.mu * num / den, lo), hi))

    def describe(self) -> str:
        return (f"curve: u = v + c (1 - Q)[v^3] learned from the odd harmonics above the corner, step {self.mu:.3g}; "
                f"factor per period <= {self.contraction:.3f} over {self.a.size} plants of the set")


def design_curve(design: LearningDesign, p_set: Callable[[np.ndarray], np.ndarray], filt: LearningFilter,
                 cycle_v: np.ndarray) -> tuple[CurveStep | None, str]:
    """The curve's learning step beside the table's filter ``filt``, for the model's table ``cycle_v``; or
    None and why not.

    The curve is learned for an odd cycle only (a sine; any x(t + T/2) = -x(t)): an odd curve, N's inverse
    to third order, of an odd cycle makes odd harmonics, and the predistortion adds those only. Not learned
    either when the cube has nothing where B = 1 - Q >= :data:`CURVE_BAND_MIN` (from 0.76 x the corner: a
    sine whose third harmonic is below that is the table's alone), or when some plant of the set gives no sure sign
    (a_p < :data:`CURVE_A_MIN`).
    """
    n, rate = filt.n, filt.rate_hz
    f = np.arange(n // 2 + 1) * (rate / n)
    X = np.abs(np.fft.rfft(np.asarray(cycle_v, float))) ** 2
    X[0] = 0.0
    if not np.sum(X) > 0 or not float(np.sum(X[2::2])) <= ODD_TOLERANCE * float(np.sum(X)):
        return None, "curve: not learned: the reference's cycle is not odd (it has even harmonics)"
    band = np.where(f > 0, 1.0 - filt.q, 0.0)
    band[2::2] = 0.0  # an odd cycle's cube has none: nothing to add there
    V3 = band * np.fft.rfft(np.asarray(cycle_v, float) ** 3)
    mag = np.abs(V3)
    live = ((mag > 1e-6 * float(np.max(mag))) if np.max(mag) > 0 else np.zeros(f.size, bool)) & (band >= CURVE_BAND_MIN)
    if not np.any(live):
        return None, (f"curve: not learned: the table's cube has nothing where the table does not learn "
                      f"(1 - Q >= {CURVE_BAND_MIN:g}: from {_band_from_hz(design.corner_hz):.3g} Hz)")
    pm = np.zeros(f.size, complex)
    pm[live] = np.asarray(design.p_model(f[live]), complex)
    ps = np.asarray(p_set(f[live]), complex)
    S2 = np.abs(pm[live] * V3[live]) ** 2
    if not (np.all(np.isfinite(ps)) and np.all(np.isfinite(S2)) and np.sum(S2) > 0 and np.all(pm[live] != 0)):
        return None, "curve: not learned: the model's process sensitivity is zero or not finite at the cube's harmonics"
    a = np.real(np.sum(S2[None, :] * ps / pm[live][None, :], axis=1)) / float(np.sum(S2))
    if float(np.min(a)) < CURVE_A_MIN:
        return None, (f"curve: not learned: the set's phase at the cube's harmonics gives no sure sign "
                      f"(a plant's weighted mean ratio {float(np.min(a)):.2f} < {CURVE_A_MIN:g})")
    return CurveStep(n, band, pm, float(CURVE_MU / float(np.max(a))), a), ""


def _band_from_hz(corner_hz: float) -> float:
    """The lowest frequency where 1 - Q reaches CURVE_BAND_MIN [Hz]."""
    return corner_hz * (1.0 / (1.0 - CURVE_BAND_MIN) - 1.0) ** (1.0 / (2 * Q_ORDER))


def _freqresp_batch(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, z: np.ndarray) -> np.ndarray:
    """C (z I - A)^-1 B + D of N SISO systems at the points z: A (N, n, n), B (N, n), C (N, n), D (N,)
    -> (N, len(z)); through each system's eigendecomposition, or a solve per point where its
    eigenvectors are ill-conditioned."""
    lam, V = np.linalg.eig(A)
    out = np.empty((A.shape[0], z.size), complex)
    good = np.linalg.cond(V) < 1e8
    if np.any(good):
        b = np.linalg.solve(V[good], B[good][:, :, None].astype(complex))[:, :, 0]
        c = np.einsum("ni,nij->nj", C[good], V[good])
        out[good] = np.einsum("nj,njk->nk", c * b, 1.0 / (z[None, None, :] - lam[good][:, :, None])) + D[good, None]
    eye = np.eye(A.shape[1])
    for i in np.flatnonzero(~good):
        x = np.linalg.solve(z[:, None, None] * eye[None] - A[i][None], np.broadcast_to(B[i], (z.size, B.shape[1]))
                            [:, :, None].astype(complex))[:, :, 0]
        out[i] = x @ C[i] + D[i]
    return out


def process_sensitivities(material: Any, ctrl: tuple, L: np.ndarray | None, est: tuple | None,
                          est_inputs: tuple[str, ...], feedback: str, uset: Any, dt_s: float,
                          relaxation: tuple[float, float] | None = None, output: str = "fb"
                          ) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
    """The process sensitivity (u_ff -> the fed-back position ``fb``, or the tip position ``y``, the
    linear loop) of the design model and of every plant of ``uset``, as functions of the frequency [Hz]
    (:func:`design_learning`'s inputs).

    The loops are :func:`.interconnect.interconnect`'s, with the controller ``ctrl`` (and with IEAP
    feedback the estimator ``est`` on the sensor current and the applied voltage). Laser feedback: the
    reduced actuation model and its perturbed plants (:func:`.interconnect.perturbed_plants`, the
    robustness check's); IEAP feedback: the sensor + actuation model (``relaxation``: behind the
    back-relaxation an observer models) and the perturbed full models, whose sensor sees the
    perturbed motion.
    """
    import control as ct

    from ..models import NOMINAL, sensor_actuation_ss
    from .discretize import discretize, zoh_batch
    from .interconnect import Plants, full_plant, interconnect, perturbed_plants, relaxation_filter

    perts = uset.plants()
    model: Any
    plants: Any
    if feedback == "laser":
        model = perturbed_plants(material, [NOMINAL], dt_s)
        plants = perturbed_plants(material, perts, dt_s)
        kw: dict[str, Any] = {}
    else:
        model = full_plant(material, dt_s, relaxation)

        def full_model(p: Any) -> Any:
            P = sensor_actuation_ss(material, p)
            return P if relaxation is None else ct.series(relaxation_filter(*relaxation), P)

        full = [full_model(p) for p in perts]
        A, B = (np.stack([np.asarray(getattr(s, x), float) for s in full]) for x in "AB")
        C = np.stack([np.asarray(s.C, float)[:2] for s in full])
        try:  # one batched exact ZOH (the full models' poles are distinct and nonzero)
            Ad, Bd = zoh_batch(A, B, dt_s)
        except DesignError:
            d = [discretize(s, dt_s, "zoh") for s in full]
            Ad, Bd = np.stack([x.A for x in d]), np.stack([x.B for x in d])
        plants = Plants(Ad, Bd, C, float(dt_s))
        kw = dict(est=est, est_inputs=est_inputs)

    def responder(plant: Any) -> Callable[[np.ndarray], np.ndarray]:
        loop = interconnect(plant, ctrl, L=L, feedback=feedback, dt_s=dt_s, **kw)
        j, i = 1, loop.index(output)  # input u_ff
        A, B, C, D = loop.A, loop.B[:, :, j], loop.C[:, i, :], loop.D[:, i, j]

        def at(f_hz: np.ndarray) -> np.ndarray:
            return _freqresp_batch(A, B, C, D, np.exp(2j * np.pi * np.asarray(f_hz, float) * dt_s))

        return at

    p_model, p_set = responder(model), responder(plants)
    return (lambda f: p_model(f)[0]), p_set
