"""Feedforward from the model and the known reference: the tables a two-degree-of-freedom loop plays.

Every reference is a table built at setup, and the design model G (the material's reduced actuation
model, :func:`~ieap_rt.models.actuation_tf`) is known, so the loop can be told the voltage the
reference needs before it needs it. Setup builds two tables from the reference r::

    u_ff = advance_d( W r ),    W(s) = Q(s) / G(s)
    r_s  = G_d u_ff             (G_d: the model's zero-order-hold discretization, from rest)

Q is an ``order``-th Bessel low-pass normalized to a group delay ``tau`` (``scipy.signal.bessel``,
``norm="delay"``): it makes W proper (``order`` >= G's relative degree, 3) and adds no overshoot
and almost no phase distortion below 1/tau. Its delay is taken back by playing the table d = tau/dt
+ 1/2 samples early (preview: the table is known; the half sample is the hold's). W's poles are
Q's, so W is stable whatever G is; W is bounded only if G has no zero in the right half-plane
(checked: G's inverse must be stable). The loop's error is then e = r_s - y: with the model as the
plant y = r_s exactly, so the feedback (unchanged, the robust one) only answers the model's error,
e ~ S (1 - G/G_model) r.

A periodic reference's cycle is computed circularly (its periodic steady state, by the DFT of the
cycle and the discrete frequency responses of W and G_d), so the cycle repeats seamlessly. The
head is simulated from rest over the reference's head extended by whole cycles until Q's start
transient has died (:data:`SETTLE_DELAYS` delays), where it meets the cycle; the reference's head is
extended by the same samples (the signal is unchanged). A step's or a sine's start therefore is a
smooth transition within the voltage limit. Nothing before t = 0 can be previewed (the tip starts at
rest): a step's or a constant's change within the first d samples is previewed as far as it can be
(its shaped transition starts at t = 0, from 0 V), and a signal that moves at t = 0 (a sine from 0 s)
is faded in over :data:`FADE_DELAYS` delays.

The delay is the smallest of a geometric ladder from ``delay_s`` to ``max_delay_s`` whose table stays
within ``peak_fraction x u_max_v`` (the rest is the feedback's). A step's (or a constant's) ladder
starts at ``transition_delay_s`` (default 10 / w_n of the model's resonance): a faster transition
would excite the resonance of a plant that is not the model, and the worst plants of the default
uncertainty set would overshoot more than with the feedback alone. A reference whose periodic or held part (its steady state) needs more
than ``u_max_v`` is unreachable (:func:`reachability`); with ``accept_saturation`` it runs anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..config import FieldError, param, written
from ..errors import DesignError
from .discretize import discretize

if TYPE_CHECKING:
    import control as ct

    from ..references import Reference

__all__ = ["FeedforwardConfig", "FFDesign", "design_table", "reachability", "unreachable", "refuse_unreachable",
           "SETTLE_DELAYS", "LADDER_RATIO",
           "FADE_DELAYS"]

#: Q's start transient is taken as died after this many delays (a 4th-order Bessel's step response
#: is within 1e-9 of its end after ~25 delays)
SETTLE_DELAYS = 40
#: ratio of consecutive delays of the ladder
LADDER_RATIO = 1.25
#: a signal that moves at t = 0 (nothing before it can be previewed) is faded in over this many delays
#: (a raised cosine from 0 at t = 0)
FADE_DELAYS = 5


@dataclass(frozen=True, kw_only=True)
class FeedforwardConfig:
    """The experiment's ``feedforward`` section: u_ff from the model and the reference (this module).

    ::

        feedforward: {enabled: true, learning: false, order: 4, delay_s: 0.005, max_delay_s: 0.4,
                      peak_fraction: 0.85, accept_saturation: false,
                      learning_gain: 0.5, learning_corner_hz: null, learning_curve: true,
                      initial_table: null}

    The ``learning*`` keys and ``initial_table`` are the learner's (:mod:`ieap_rt.design.learning`,
    :mod:`ieap_rt.runner.learner`).
    """

    enabled: bool = param(True, doc="add the model's feedforward to the feedback controller's output")
    learning: bool = param(False, doc="learn the feedforward's cycle across periods (a periodic reference)")
    order: int = param(4, ge=3, le=8, doc="order of the Bessel low-pass Q in W = Q / G (>= G's relative degree, 3)")
    delay_s: float = param(
        0.005, gt=0, le=1.0, unit="s",
        doc="the fastest shaping: Q's group delay, played ahead (5 ms: flat to within 0.1 % to ~10 Hz, and "
            "the resonances' band is left to the feedback)",
    )
    max_delay_s: float = param(
        0.4, gt=0, le=10.0, unit="s",
        doc="the slowest shaping the delay ladder tries when a transition (a step) needs more voltage",
    )
    transition_delay_s: float | None = param(
        None, gt=0, le=10.0, unit="s",
        doc="the fastest shaping of a step's (or a constant's) transition; null: 10 / w_n of the model's "
            "resonance (ipmc2 0.18 s, ipmc3 0.16 s, cpc1 0.10 s), where the shaped step has little left at "
            "the resonance of a plant 10 % off: faster, the worst plants of the default set overshoot "
            "more than with the feedback alone",
    )
    peak_fraction: float = param(
        0.85, gt=0, le=1.0,
        doc="the table's peak may use this fraction of u_max_v; the rest is left to the feedback (the "
            "default set's +-20 % gain error needs ~20 % more or less than the model)",
    )
    accept_saturation: bool = param(
        False,
        doc="run a reference whose steady state needs more than u_max_v (it saturates); false: such a "
            "reference is refused at check and run",
    )

    learning_gain: float = param(
        0.5, gt=0, lt=2.0,
        doc="learning: the gain gamma of each learning step; the default removes about half of the learned "
            "frequencies' error per step on the model (the learning converges below 2, monotonically where the "
            "design's check holds)",
    )
    learning_corner_hz: float | None = param(
        None, gt=0, unit="Hz",
        doc="learning: the corner of the learning filter's zero-phase low-pass; null: the highest below the "
            "resonance with which learning converges over the controller's uncertainty set (checked either way)",
    )
    learning_curve: bool = param(
        True,
        doc="learning: also learn the actuator's static curve, a cubic predistortion u = v + c v^3 of the table, from "
            "the harmonics above the learning filter's corner (a knee's third harmonic near the resonance, where the "
            "table learns nothing); where the uncertainty set gives no sure sign of its step it is not learned",
    )
    learn_from: Literal["feedback", "laser"] = param(
        "feedback",
        doc="learning: the position the error is taken from: the one the loop feeds back (the laser, or with IEAP "
            "feedback the estimate: learning then cannot beat the estimator's own error), or the laser (with IEAP "
            "feedback: learn the table with the laser present, then play it)",
    )
    initial_table: str | None = param(
        None,
        doc="a run file whose learned table (its /learning/table_v) the feedforward's cycle starts from; it must "
            "have been learned with this material, controller, feedback, reference and rate (a path, relative "
            "to the config)",
    )

    def validate(self) -> None:
        if self.max_delay_s < self.delay_s:
            raise FieldError("max_delay_s", f"must be >= delay_s ({self.delay_s:g} s), got {self.max_delay_s:g}")


@dataclass(frozen=True)
class FFDesign:
    """The tables the loop plays (aligned: the same head length, the same cycle length)."""

    ref_head: list[float]  # the reference's head, extended by whole cycles (the same signal)
    ref_cycle: list[float]
    ff_head: list[float]  # u_ff [V]
    ff_cycle: np.ndarray
    shaped_head: list[float]  # r_s [m]
    shaped_cycle: list[float]
    delay_s: float  # Q's delay chosen by the ladder
    advance_samples: int
    need_v: float  # the steady state's peak |u_ff| (cycle) [V]
    peak_v: float  # the whole table's peak |u_ff| [V]
    attrs: dict[str, Any] = field(default_factory=dict)  # how the table was built (the run file's attributes)


def _modal(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """H(z) = D + sum_i r_i / (z - lam_i) of a SISO system with distinct poles (eigendecomposition)."""
    A = np.atleast_2d(np.asarray(A, float))
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e10:
        raise DesignError("feedforward: the model's modes are (nearly) repeated; cannot build the table")
    b = np.linalg.solve(V, np.asarray(B, float).reshape(-1, 1).astype(complex))[:, 0]
    c = (np.asarray(C, float).reshape(1, -1) @ V)[0]
    return lam, c * b, float(np.asarray(D, float).reshape(-1)[0])


def _response(modes: tuple[np.ndarray, np.ndarray, float], u: np.ndarray) -> np.ndarray:
    """The system's output from rest for the input sequence u (each mode a first-order recursion)."""
    lam, res, d = modes
    y = d * u
    uc = u.astype(complex)
    for li, ri in zip(lam, res):
        paired = li.imag != 0.0 and bool(np.any(lam == np.conj(li)))  # a real system's conjugate pair
        if paired and li.imag < 0:
            continue  # its response is the conjugate of its partner's: counted there, twice
        y = y + (2.0 if paired else 1.0) * (ri * _one_pole(complex(li), uc)).real
    return y


_BLOCK = 64  # samples per block of _one_pole: a 64 x 64 matrix per mode, N / 64 steps of Python


def _one_pole(lam: complex, u: np.ndarray) -> np.ndarray:
    """x[k] = lam x[k-1] + u[k-1], x[0] = 0 (``scipy.signal.lfilter([0, 1], [1, -lam], u)``), in
    blocks: within a block the response to its own inputs is one lower-triangular Toeplitz product,
    the state carried between blocks a short recursion (numpy only, for ``ieap-rt check``)."""
    n = u.size
    v = np.zeros(n, complex)
    v[1:] = u[:-1]
    nb = -(-n // _BLOCK)
    flat = np.zeros(nb * _BLOCK, complex)
    flat[:n] = v
    vb = flat.reshape(nb, _BLOCK)
    i = np.arange(_BLOCK)
    diff = i[:, None] - i[None, :]
    T = np.where(diff >= 0, lam ** np.maximum(diff, 0), 0.0)  # T[i, m] = lam^(i - m), m <= i
    local = vb @ T.T  # each block from rest
    grow = lam ** (i + 1)  # a carried state's share after i + 1 steps
    carry = np.empty(nb, complex)
    c = 0j
    lam_l = lam**_BLOCK
    last = local[:, -1]
    for b in range(nb):
        carry[b] = c
        c = lam_l * c + last[b]
    return (local + carry[:, None] * grow[None, :]).reshape(-1)[:n]


def _periodic(modes: tuple[np.ndarray, np.ndarray, float], cycle: np.ndarray, advance: int = 0) -> np.ndarray:
    """The periodic steady-state output for the input repeating ``cycle`` (its DFT times H(e^jw)),
    advanced by ``advance`` samples (circularly)."""
    n = cycle.size
    lam, res, d = modes
    z = np.exp(2j * np.pi * np.fft.fftfreq(n))
    H = d + np.sum(res[:, None] / (z[None, :] - lam[:, None]), axis=0)
    Y = np.fft.fft(cycle) * H * z**advance
    return np.fft.ifft(Y).real


def _land_on_cycle(modes: tuple[np.ndarray, np.ndarray, float], u_head: np.ndarray, u_cyc: np.ndarray) -> np.ndarray:
    """u_head corrected (least norm) so that the model, from rest, ends the head in the state from
    which the cycle's periodic steady state starts: the head and the cycle of r_s join exactly.

    Without it the start's transient leaves a free response of the model's slowest mode at the
    junction (cpc1's slow pole is 1.1 s: 0.04 % of a 2 Hz sine's amplitude, decaying for seconds).
    Per mode x_i+ = lam_i x_i + u: the periodic state is sum_j lam_i^(n-1-j) u_j / (1 - lam_i^n),
    the head's end state sum_j lam_i^(K-1-j) u_j; the correction solves the difference for the
    modes' real and imaginary parts, spread over the head.
    """
    K, n = u_head.size, u_cyc.size
    if K == 0:
        return u_head
    lam = modes[0]
    rows, rhs = [], []
    for li in lam:
        g = _falling_powers(li, K)
        end = g @ u_head.astype(complex)  # the state after the head (numpy: no scipy.signal at check)
        per = _falling_powers(li, n) @ u_cyc.astype(complex) / (1.0 - li**n)
        rows += [g.real, g.imag]
        rhs += [(per - end).real, (per - end).imag]
    du = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=1e-12)[0]
    return u_head + du


def _falling_powers(lam: complex, m: int) -> np.ndarray:
    """lam^(m-1), ..., lam^1, lam^0, as exp(k log lam) (~6x faster than ``lam ** k`` for a complex
    lam, equal to rounding)."""
    k = np.arange(m - 1, -1, -1, dtype=float)
    return lam**k if lam == 0 else np.exp(k * np.log(complex(lam)))


def _bessel_q(order: int, delay_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Q(s) = theta_n(0) / theta_n(s delay_s): the order-n Bessel low-pass of group delay
    ``delay_s`` at DC (scipy's ``bessel(n, 1/delay_s, analog=True, norm="delay")``), from the
    reverse Bessel polynomial's coefficients a_k = (2n - k)! / (2^(n-k) k! (n-k)!) (numpy only:
    ``ieap-rt check`` evaluates it without importing scipy.signal)."""
    n = int(order)
    a = [math.factorial(2 * n - k) / (2 ** (n - k) * math.factorial(k) * math.factorial(n - k)) for k in range(n + 1)]
    den = np.array([a[k] * delay_s**k for k in range(n, -1, -1)], float)  # highest power first
    return np.array([a[0]], float), den


def _model_checks(G: "ct.TransferFunction | tuple[np.ndarray, np.ndarray]") -> tuple[np.ndarray, np.ndarray]:
    """G's numerator and denominator (G a SISO transfer function or its (num, den) polynomials);
    refuses a model whose inverse is not stable (a zero with Re >= 0) or that is not strictly
    stable itself."""
    raw_num, raw_den = G if isinstance(G, tuple) else (G.num[0][0], G.den[0][0])
    num = np.trim_zeros(np.asarray(raw_num, float), "f")
    den = np.trim_zeros(np.asarray(raw_den, float), "f")
    zeros = np.roots(num) if num.size > 1 else np.zeros(0)
    if np.any(zeros.real >= 0):
        z = zeros[np.argmax(zeros.real)]
        raise DesignError(f"feedforward: the model has a zero at {z:.4g} rad/s (Re >= 0): its inverse is not stable")
    if np.any(np.real(np.roots(den)) >= 0):
        raise DesignError("feedforward: the model is not stable")
    return num, den


def _w_modes(num: np.ndarray, den: np.ndarray, order: int, delay_s: float, dt_s: float):
    """W = Q / G discretized (Tustin: W's poles are Q's, far below Nyquist) in modal form.

    From W's partial fractions, each pole mapped alone: the bilinear substitution of
    r / (s - p) is (r / a) + (r / a)(1 + lam) / (z - lam) with a = 2/dt - p, lam = (2/dt + p) / a, so
    the discrete modes are exact whatever the order. (The eigenvectors of a Tustin companion form
    of the same W are conditioned ~1e9 at order 4 and 5 ms, beyond 1e12 from order 5 on: the modes
    could not be taken from them.) W's poles are Q's (the reverse Bessel polynomial's roots, at unit
    delay, over ``delay_s``) and G's zeros.
    """
    qb, qa = _bessel_q(order, delay_s)
    wn, wd = np.polymul(qb, den), np.polymul(qa, num)
    if wn.size > wd.size:
        raise DesignError(f"feedforward: order {order} does not make Q/G proper (G's relative degree is "
                          f"{den.size - num.size}); raise feedforward.order")
    _, unit = _bessel_q(order, 1.0)
    poles = np.concatenate([np.roots(unit) / delay_s, np.roots(num) if num.size > 1 else np.zeros(0)])
    diff = np.where(np.eye(poles.size, dtype=bool), 1.0, poles[:, None] - poles[None, :])
    if poles.size > 1 and np.min(np.abs(diff) + np.eye(poles.size) * np.max(np.abs(poles))) <= 1e-6 * np.max(np.abs(poles)):
        raise DesignError("feedforward: the model's zeros (nearly) meet Q's poles; cannot build the table")
    direct = wn[0] / wd[0] if wn.size == wd.size else 0.0
    rest = np.polysub(wn, direct * wd) if wn.size == wd.size else wn
    # r_i = rest(p_i) / W's denominator's derivative at p_i (its roots are the poles: a product of differences)
    res = np.polyval(rest, poles) / (wd[0] * np.prod(diff, axis=1))
    a = 2.0 / dt_s - poles
    lam = (2.0 / dt_s + poles) / a
    return lam, res * (1.0 + lam) / a, float(np.real(direct + np.sum(res / a)))


def _tf2ss(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A proper SISO num/den (den monic, highest power first) in controller canonical form, the
    form of ``scipy.signal.tf2ss``."""
    n = den.size - 1
    b = np.concatenate([np.zeros(den.size - num.size), num])
    D = np.array([[b[0]]])
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = (b[1:] - b[0] * den[1:]).reshape(1, n)
    return A, B, C, D


def _plant_modes(G: "ct.TransferFunction | tuple[np.ndarray, np.ndarray]", dt_s: float):
    """G's ZOH modes; G as (num, den) is realized by :func:`_tf2ss` (numpy: no python-control), the
    modes are the realization's invariants (its poles and residues)."""
    if isinstance(G, tuple):
        num, den = (np.asarray(x, float) for x in G)
        P = discretize(_tf2ss(num / den[0], den / den[0]), dt_s, "zoh")
    else:
        import control as ct

        P = discretize(ct.ss(G), dt_s, "zoh")
    return _modal(P.A, P.B, P.C, P.D)


#: the transition's shaping delay by default, in units of 1 / w_n of the model's resonance
TRANSITION_PER_WN = 10.0


def transition_delay_s(cfg: FeedforwardConfig, den: np.ndarray) -> float:
    """The fastest shaping of a level change: the config's, else TRANSITION_PER_WN / w_n (the model's
    least damped complex pole pair; a model without one: delay_s)."""
    if cfg.transition_delay_s is not None:
        return float(cfg.transition_delay_s)
    poles = np.roots(den)
    cplx = poles[np.abs(poles.imag) > 1e-9 * np.abs(poles)]
    if cplx.size == 0:
        return cfg.delay_s
    p = cplx[np.argmin(-cplx.real / np.abs(cplx))]
    return max(cfg.delay_s, TRANSITION_PER_WN / float(abs(p)))


def fastest_delay_s(cfg: FeedforwardConfig, dt_s: float) -> float:
    """The ladder's first delay: ``delay_s``, at least one loop period. Shorter, Q's corner lies beyond
    the Nyquist frequency, where W = Q/G turns the tables' rounding into any voltage (a 1 mm sine at 1 Hz
    "needed" 1.96e8 V at 1 ns): a written ``delay_s`` below it is refused; the default (5 ms) is one
    period of a loop slower than 200 Hz."""
    if cfg.delay_s >= dt_s * (1 - 1e-9):
        return float(cfg.delay_s)
    if written(cfg, "delay_s"):
        raise DesignError(f"feedforward.delay_s: {cfg.delay_s:g} s is shorter than one loop period ({dt_s:g} s): Q's "
                          "corner would lie beyond the Nyquist frequency, where W = Q/G amplifies the tables' rounding "
                          f"to any voltage; use at least {dt_s:g} s")
    return float(dt_s)


def _ladder(cfg: FeedforwardConfig, dt_s: float, start_s: float | None = None) -> list[float]:
    fastest = fastest_delay_s(cfg, dt_s)
    out = [fastest if start_s is None else max(fastest, start_s)]
    while out[-1] * LADDER_RATIO < cfg.max_delay_s * (1 + 1e-12):
        out.append(out[-1] * LADDER_RATIO)
    if out[-1] < cfg.max_delay_s:
        out.append(cfg.max_delay_s)
    return out


def _tables(ref: "Reference", wmodes, dt_s: float, delay_s: float):
    """(extended head r, u_ff head, u_ff cycle, advance) for one shaping delay."""
    head = np.asarray(ref.head, float)
    cyc = np.asarray(ref.cycle, float)
    n = cyc.size
    d = int(round(delay_s / dt_s + 0.5))
    settle = int(math.ceil(SETTLE_DELAYS * delay_s / dt_s)) + d
    m = -(-settle // n)  # whole cycles added to the head
    ext = np.concatenate([head, np.tile(cyc, m)])
    # the head's u_ff: W from rest over the head, the cycles that follow it and the advance
    reps = -(-(m * n + d + 1) // n) + 1
    r_long = np.concatenate([head, np.tile(cyc, m + reps)])
    # nothing before t = 0 can be previewed: where r leaves rest within the first d samples, u_ff[0] would
    # be W's response already under way (a voltage jump at t = 0)
    a = d
    if n == 1 and _one_level(ref.head):  # a step or a constant: the head ends in the cycle's one level
        # a change at k1 < d is previewed as far as it can be (k1 samples: its shaped transition starts at t = 0
        # from 0 V, d - k1 samples late); the head meets the cycle at a constant, so its own advance does not show
        moving = np.flatnonzero(r_long[:d + 1] != 0.0)
        a = int(moving[0]) if moving.size else d
    elif r_long[0] != 0.0 or (r_long.size > 1 and r_long[1] != r_long[0]):  # a signal moving at t = 0: faded in
        nf = min(max(2, int(round(FADE_DELAYS * delay_s / dt_s))), ext.size)
        fade = np.ones(r_long.size)
        fade[:nf] = 0.5 - 0.5 * np.cos(np.pi * np.arange(nf) / nf)
        r_long = r_long * fade
    u_head = _response(wmodes, r_long)[a:a + ext.size]
    u_cyc = _periodic(wmodes, cyc, advance=d)
    return ext, u_head, u_cyc, d


def design_table(G: "ct.TransferFunction | tuple[np.ndarray, np.ndarray]", ref: "Reference", dt_s: float, cfg: FeedforwardConfig,
                 u_max_v: float) -> FFDesign:
    """The feedforward tables of ``ref`` for the design model ``G`` (see the module doc; setup).
    ``u_max_v``: the limit of the command, in G's input (with an input curve N: N(u_max)).

    Raises
    ------
    DesignError
        The model's inverse is not stable, or Q does not make it proper (one line).
    """
    num, den = _model_checks(G)
    gmodes = _plant_modes(G, dt_s)
    levels = len(ref.cycle) == 1 and _one_level(ref.head)  # a step or a constant: only its transition is shaped
    ladder = _ladder(cfg, dt_s, transition_delay_s(cfg, den) if levels else None)
    limit = cfg.peak_fraction * u_max_v
    base = None
    chosen = None
    for tau in ladder:
        wm = _w_modes(num, den, cfg.order, tau, dt_s)
        ext, u_head, u_cyc, d = _tables(ref, wm, dt_s, tau)
        peak = float(max(np.max(np.abs(_played(ref, u_head, d)), initial=0.0), np.max(np.abs(u_cyc))))
        if base is None:
            base = (tau, ext, u_head, u_cyc, d, peak)
            need = _need(ref, u_head, u_cyc, d)
            limit = max(limit, need)  # a steady state beyond the fraction: only the transitions are shaped slower
        if peak <= limit * (1 + 1e-12):
            chosen = (tau, ext, u_head, u_cyc, d, peak)
            break
    fits = chosen is not None
    if chosen is None:  # not even the slowest shaping keeps the transition within the limit
        chosen = (tau, ext, u_head, u_cyc, d, peak)
    tau, ext, u_head, u_cyc, d, peak = chosen
    u_head = _land_on_cycle(gmodes, u_head, u_cyc)
    # r_s = G_d u_ff: the model's own response, from rest in the head, periodic in the cycle
    # one response over the head and the cycle's first sample: its last value is the junction's (an
    # output depends only on the inputs up to it)
    rs_ext = _response(gmodes, np.concatenate([u_head, u_cyc[:1]])) if u_head.size else np.zeros(0)
    rs_head = rs_ext[:-1]
    rs_cyc = _periodic(gmodes, u_cyc)
    junction = float(abs(rs_ext[-1] - rs_cyc[0])) if u_head.size else 0.0
    attrs = {
        "method": "u_ff = W r advanced, W = Q/G, Q a Bessel low-pass (norm delay); r_s = G_zoh u_ff",
        "order": int(cfg.order),
        "delay_s": float(tau),
        "advance_samples": int(d),
        "ladder_s": [float(x) for x in ladder],
        "transition": bool(levels),
        "fits_peak_fraction": bool(fits),
        "peak_fraction": float(cfg.peak_fraction),
        "need_v": need,
        "peak_v": peak,
        "head_samples": int(ext.size),
        "head_extended_samples": int(ext.size - len(ref.head)),
        "cycle_samples": int(u_cyc.size),
        "junction_m": junction,
        "model_num": [float(x) for x in num],
        "model_den": [float(x) for x in den],
    }
    return FFDesign(ext.tolist(), list(ref.cycle), u_head.tolist(), np.ascontiguousarray(u_cyc),
                    rs_head.tolist(), rs_cyc.tolist(), float(tau), int(d), need, peak, attrs)


def reachability(G: "ct.TransferFunction | tuple[np.ndarray, np.ndarray]", ref: "Reference", dt_s: float, cfg: FeedforwardConfig) -> float:
    """The voltage the reference's steady state needs by the model [V]: the peak of u_ff over its
    cycle at the fastest shaping (a step's or a constant's level / G(0); a sine's amplitude /
    |G(j w)| with its offset), or over the whole table of a signal played once (a random reference
    without a period). A transition (a step's edge, a sine's start) is not counted: the ladder
    shapes it within the limit."""
    num, den = _model_checks(G)
    tau = fastest_delay_s(cfg, dt_s)
    wm = _w_modes(num, den, cfg.order, tau, dt_s)
    _ext, u_head, u_cyc, d = _tables(ref, wm, dt_s, tau)
    return _need(ref, u_head, u_cyc, d)


def _one_level(head: list[float]) -> bool:
    h = np.asarray(head, float)
    return bool(h.size == 0 or np.all(h == h[0]))


def _played(ref: "Reference", u_head: np.ndarray, d: int) -> np.ndarray:
    """The part of the head's u_ff a run plays before its end: a table played once (a random
    reference without a period) stops moving where it ends, and the kink there, previewed, lies in
    the run's last samples (ramped to 0 V anyway): it does not count."""
    if ref.period_s is None and len(ref.cycle) == 1:
        n = int(ref.definition.get("n_samples") or 0)
        if n:
            return u_head[:max(0, n - 4 * d)]
    return u_head


def _need(ref: "Reference", u_head: np.ndarray, u_cyc: np.ndarray, d: int) -> float:
    if ref.period_s is None and not _one_level(ref.head):
        # a table played once: all of it is the signal (its held last value counts only as reached)
        return float(max(np.max(np.abs(_played(ref, u_head, d)), initial=0.0), abs(float(u_cyc[0]))))
    return float(np.max(np.abs(u_cyc)))


def unreachable(cfg: Any, material: Any, ref: "Reference | None" = None) -> str:
    """'' when the reference's steady state is within ``u_max_v`` by the design model (or the config
    accepts saturation, or the run is open loop), else the one-line reason (setup, check).

    With feedforward the table asks for that voltage; without it the feedback must find it. Either
    way a steady state beyond the limit saturates the run for as long as it lasts. With the
    material's input curve N (:mod:`ieap_rt.inputcurve`) the model asks for N(V): the voltage is
    N^-1 of what the linear model needs.
    """
    from ..inputcurve import curve_of
    from ..models import actuation_polynomials
    from ..references import build_reference

    if not cfg.controller.kind.closed_loop or cfg.feedforward.accept_saturation:
        return ""
    if ref is None:
        ref = build_reference(cfg.reference, cfg.rate_hz, int(round(cfg.duration_s * cfg.rate_hz)))
    try:
        need = reachability(actuation_polynomials(material, reduced=True), ref, cfg.dt_s, cfg.feedforward)
    except DesignError as exc:  # the model's inverse, or the order: one line naming the file
        raise DesignError(f"{cfg.source or 'config'}: {exc}") from None
    curve = curve_of(material)
    if curve is not None:  # the model's input is N(V): the voltage it needs is N^-1 of it
        need = float(curve.inverse(need))
    if need <= cfg.u_max_v:
        return ""
    from ..references import describe_reference

    return (f"reference: the {describe_reference(cfg.reference)} needs {need:.3g} V by the model of {material.name}, "
            f"beyond u_max_v ({cfg.u_max_v:g} V); set feedforward: {{accept_saturation: true}} to run it saturated")


def refuse_unreachable(exps: list[Any], where: str, labels: list[str] | None = None) -> None:
    """Raise the first unreachable reference of ``exps`` (resolved experiments,
    :class:`ieap_rt.experiment_config.Experiment`: a campaign's runs, or one) as a one-line
    :class:`~ieap_rt.errors.ConfigError`, as ``run`` refuses it: ``check`` and ``campaign`` say it before
    any run starts. ``labels``: the runs' names in the message (default: the configs' names)."""
    from ..errors import ConfigError

    for i, exp in enumerate(exps):
        bad = unreachable(exp.cfg, exp.material)
        if bad:
            name = labels[i] if labels is not None else exp.cfg.name
            raise ConfigError(f"{where}: run {name}: {bad}" if len(exps) > 1 else f"{where}: {bad}")
