"""Discretization of controllers and plants in state-space form, and its frequency-domain check.

Always state space (``control.sample_system``'s operations on the arrays, :func:`sample`): going
through transfer functions loses many digits at 10 kHz, where every pole maps close to z = 1 (docs/domain.md §4).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import math
from dataclasses import dataclass

import numpy as np

from ..errors import DesignError

if TYPE_CHECKING:  # imported where used (python-control, scipy: ~1 s to import)
    import control as ct

__all__ = ["DiscreteSS", "discretize", "sample", "expm", "bilinear", "zoh_batch", "freqresp", "dfreqresp", "FreqDeviation", "compare_discretization"]

_METHODS = {"tustin": "tustin", "zoh": "zoh", "foh": "foh"}


@dataclass(frozen=True)
class DiscreteSS:
    """A discrete state-space system x+ = A x + B u, y = C x + D u with period ``dt_s``.

    One input; the frequency responses here are of its first output (SISO), the loop's
    interconnection (:mod:`.interconnect`) also reads further output rows (the sensor signal).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt_s: float

    @property
    def nstates(self) -> int:
        return int(self.A.shape[0])

    def to_control(self) -> ct.StateSpace:
        """The same system as a python-control StateSpace (the robustness tests use it)."""
        import control as ct

        return ct.ss(self.A, self.B, self.C, self.D, self.dt_s)


def discretize(sys: "ct.StateSpace | ct.TransferFunction | tuple", dt_s: float, method: str = "tustin") -> DiscreteSS:
    """Sample a continuous SISO state-space system.

    Parameters
    ----------
    sys
        Continuous-time system: a python-control system (sampled with scipy.linalg's expm: the
        numbers of ``control.sample_system``), or its arrays ``(A, B, C, D)`` (then neither
        python-control nor scipy is imported: :func:`expm`).
    dt_s
        Sample period [s].
    method
        ``"tustin"`` (bilinear; controllers), ``"zoh"`` (plants behind a DAC) or ``"foh"``.

    Raises
    ------
    DesignError
        Unknown method, or a stable continuous pole mapped outside the unit circle.
    """
    if method not in _METHODS:
        raise DesignError(f"discretization {method!r} is not available in state-space form; use tustin, zoh or foh")
    exp: Callable[[np.ndarray], np.ndarray] | None = None  # arrays (the setup): numpy's expm, no scipy
    if isinstance(sys, tuple):
        Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(x, dtype=float)) for x in sys)
    else:  # a python-control system (a design, which has imported scipy): control.sample_system's numbers
        import control as ct
        import scipy.linalg

        exp = scipy.linalg.expm
        s = ct.ss(sys)
        Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (s.A, s.B, s.C, s.D))
    A, B, C, D = (np.atleast_2d(x) for x in sample(Ac, Bc, Cc, Dc, dt_s, _METHODS[method], exp=exp))
    if A.size == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0))
    else:
        pc = np.linalg.eigvals(Ac)
        pd = np.abs(np.linalg.eigvals(A))
        n_marginal_c = int(np.sum(pc.real >= -1e-12 * max(1.0, np.max(np.abs(pc)))))
        if int(np.sum(pd >= 1.0)) > n_marginal_c or not np.all(np.isfinite(A)):
            raise DesignError(
                f"{method} discretization at {1 / dt_s:g} Hz is unstable (max |z| = {pd.max():.6g})"
            )
    return DiscreteSS(A, B, C, D, float(dt_s))


def sample(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, dt_s: float, method: str, *,
           exp: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) sampled at ``dt_s`` by ``method`` ("zoh", "foh" or "tustin"): the formulas of
    ``scipy.signal.cont2discrete``, which ``control.sample_system`` calls, in numpy alone (python-control
    and scipy cost ~1 s of imports per command); tested against ``control.sample_system``.

    ``exp``: the matrix exponential, :func:`expm` by default; the simulated plant passes
    ``scipy.linalg.expm`` (``cont2discrete``'s own: the same numbers to the last bit; for its stiff
    [G; H G] it is ~1e-13 closer to the exact one than :func:`expm`)."""
    expm_ = expm if exp is None else exp
    n, m = A.shape[0], B.shape[1]
    if n == 0:
        return A, B, C, D
    if method == "zoh":
        em = np.vstack((np.hstack((A, B)), np.zeros((m, n + m))))
        ms = expm_(dt_s * em)[:n, :]
        return ms[:, :n], ms[:, n:], C, D
    if method == "foh":
        em = np.zeros((n + 2 * m, n + 2 * m))
        em[:n, :n], em[:n, n:n + m], em[n:n + m, n + m:] = A * dt_s, B * dt_s, np.eye(m)
        ms = expm_(em)
        ms11, ms12, ms13 = ms[:n, 0:n], ms[:n, n:n + m], ms[:n, n + m:]
        return ms11, ms12 - ms13 + ms11 @ ms13, C, D + C @ ms13
    if method == "tustin":
        ima = np.eye(n) - 0.5 * dt_s * A
        bd = np.linalg.solve(ima, dt_s * B)
        return (np.linalg.solve(ima, np.eye(n) + 0.5 * dt_s * A), bd,
                np.linalg.solve(ima.T, C.T).T, D + 0.5 * (C @ bd))
    raise DesignError(f"discretization {method!r} is not available in state-space form; use tustin, zoh or foh")


# Pade coefficients b_k of r_m = V^-1 U (Higham 2005, "The scaling and squaring method for the matrix
# exponential revisited", SIAM J. Matrix Anal. Appl. 26(4)) and the bounds theta_m on eta of
# Al-Mohy & Higham 2009 ("A new scaling and squaring algorithm for the matrix exponential", SIAM J.
# Matrix Anal. Appl. 31(3), Algorithm 3.1), the algorithm scipy.linalg.expm implements
_PADE = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0,
        3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
         129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
         40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}
_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1, 9: 2.097847961257068e0}
_THETA13 = 4.25


def _norm1(A: np.ndarray) -> float:
    return float(np.max(np.sum(np.abs(A), axis=0))) if A.size else 0.0


def _ell(A: np.ndarray, m: int) -> int:
    """The extra squarings the backward-error bound of r_m asks for (Al-Mohy & Higham 2009, eq. 3.13)."""
    na = _norm1(A)
    if na == 0.0:
        return 0
    c_recip = math.factorial(2 * m) * math.factorial(2 * m + 1) / math.factorial(m) ** 2
    alpha = _norm1(np.linalg.matrix_power(np.abs(A), 2 * m + 1)) / (na * c_recip)
    return 0 if alpha == 0.0 else max(0, int(math.ceil(math.log2(alpha / 2.0**-53) / (2 * m))))


def _pade(A: np.ndarray, m: int, powers: dict[int, np.ndarray]) -> np.ndarray:
    b = _PADE[m]
    eye = np.eye(A.shape[0])
    U = b[1] * eye
    V = b[0] * eye
    for k in range(1, m // 2 + 1):
        U = U + b[2 * k + 1] * powers[2 * k]
        V = V + b[2 * k] * powers[2 * k]
    U = A @ U
    return np.linalg.solve(V - U, V + U)


def expm(A: np.ndarray) -> np.ndarray:
    """The matrix exponential by scaling and squaring with a diagonal Pade approximant, the order and
    the scaling chosen from ||A^k||^(1/k) (Al-Mohy & Higham 2009, Algorithm 3.1: fewer squarings
    than ||A|| would ask for a non-normal A such as a stiff plant's), in numpy alone; agrees with
    ``scipy.linalg.expm`` to rounding (``tests/design/test_discretize_numpy.py``)."""
    A = np.asarray(A, float)
    if A.size == 0:
        return A.copy()
    pw = {2: A @ A}
    for k in (4, 6, 8, 10):
        pw[k] = pw[k - 2] @ pw[2]
    d = {k: _norm1(pw[k]) ** (1.0 / k) for k in (4, 6, 8, 10)}
    eta3 = max(d[4], d[6])
    for m, eta in ((3, eta3), (5, eta3), (7, max(d[6], d[8])), (9, max(d[6], d[8]))):
        if eta < _THETA[m] and _ell(A, m) == 0:
            return _pade(A, m, pw)
    eta5 = min(max(d[6], d[8]), max(d[8], d[10]))
    s = 0 if eta5 == 0.0 else max(0, int(math.ceil(math.log2(eta5 / _THETA13))))
    s += _ell(A / 2.0**s, 13)
    As = A / 2.0**s
    B2 = As @ As
    B4 = B2 @ B2
    B6 = B2 @ B4
    b = _PADE[13]
    eye = np.eye(A.shape[0])
    U = As @ (B6 @ (b[13] * B6 + b[11] * B4 + b[9] * B2) + b[7] * B6 + b[5] * B4 + b[3] * B2 + b[1] * eye)
    V = B6 @ (b[12] * B6 + b[10] * B4 + b[8] * B2) + b[6] * B6 + b[4] * B4 + b[2] * B2 + b[0] * eye
    R = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        R = R @ R
    return R


def bilinear(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, dt_s: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tustin of (A, B, C, D) at ``dt_s`` in numpy alone: the formulas of
    ``scipy.signal.cont2discrete(..., method="bilinear")`` (the generalized bilinear transform with
    alpha = 1/2), for the code that must not import python-control (the feedforward's check)."""
    n = A.shape[0]
    M = np.linalg.inv(np.eye(n) - 0.5 * dt_s * A)
    return M @ (np.eye(n) + 0.5 * dt_s * A), dt_s * M @ B, C @ M, D + 0.5 * dt_s * C @ M @ B


def zoh_batch(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of many continuous systems at once: A (N, n, n), B (N, n, m) -> (Ad, Bd).

    Through the eigendecomposition, Ad = V e^(L dt) V^-1, Bd = V diag((e^(l dt) - 1) / l) V^-1 B:
    for systems with distinct nonzero poles (the perturbed actuation models: the slow real pole and
    the resonance; a batched matrix exponential of the augmented blocks cost ~10 ms per plant here).

    Raises
    ------
    DesignError
        A pole at 0 or a defective (repeated) eigenvalue, where this form does not hold.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    lam, V = np.linalg.eig(A)
    if np.any(lam == 0) or np.any(np.linalg.cond(V) > 1e10):
        raise DesignError("batched ZOH: a pole at 0 or a repeated pole (use discretize)")
    Vi = np.linalg.inv(V)
    e = np.exp(lam * dt_s)
    Ad = np.einsum("nij,nj,njk->nik", V, e, Vi).real
    Bd = np.einsum("nij,nj,njk,nkm->nim", V, (e - 1.0) / lam, Vi, B.astype(complex)).real
    return Ad, Bd


def _resp(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """C (p I - A)^-1 B + D at each complex point p (through an eigendecomposition when it is safe)."""
    n = A.shape[0]
    d = complex(D.ravel()[0]) if D.size else 0j
    if n == 0:
        return np.full(pts.shape, d)
    w, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:
        b = np.linalg.solve(V, B[:, 0])
        c = C[0] @ V
        return (c * b) @ (1.0 / (pts[None, :] - w[:, None])) + d
    eye = np.eye(n)
    return np.array([C[0] @ np.linalg.solve(p * eye - A, B[:, 0]) for p in pts]) + d


def freqresp(sys: ct.StateSpace, w_rad_s: np.ndarray) -> np.ndarray:
    """Complex frequency response of a continuous SISO system at ``w_rad_s``."""
    A, B, C, D = (np.atleast_2d(np.asarray(x, float)) for x in (sys.A, sys.B, sys.C, sys.D))
    return _resp(A, B, C, D, 1j * np.asarray(w_rad_s, float))


def dfreqresp(sys: DiscreteSS, w_rad_s: np.ndarray) -> np.ndarray:
    """Complex frequency response of a discrete SISO system at ``w_rad_s`` (z = exp(j w dt))."""
    return _resp(sys.A, sys.B, sys.C, sys.D, np.exp(1j * np.asarray(w_rad_s, float) * sys.dt_s))


@dataclass(frozen=True)
class FreqDeviation:
    """Worst deviation of a discretized controller from the continuous one over a band."""

    rel: float
    gain_db: float
    phase_deg: float
    at_hz: float
    f_max_hz: float

    def text(self) -> str:
        return (
            f"worst |Kd - K|/|K| = {100 * self.rel:.3g} % at {self.at_hz:.4g} Hz up to {self.f_max_hz:g} Hz "
            f"(gain {self.gain_db:+.2f} dB, phase {self.phase_deg:+.2f} deg)"
        )


def compare_discretization(
    sys_c: ct.StateSpace, sys_d: DiscreteSS, f_max_hz: float = 1000.0, n: int = 600
) -> FreqDeviation:
    """Compare a continuous controller with its discretization on a log grid up to ``f_max_hz``.

    The band stops below the Nyquist frequency if that is lower. Returns the worst relative
    complex deviation |Kd - K| / |K| and the gain and phase errors at that frequency.
    """
    f_top = min(f_max_hz, 0.45 / sys_d.dt_s)
    f = np.logspace(-2, math.log10(f_top), n)
    w = 2 * np.pi * f
    kc = freqresp(sys_c, w)
    kd = dfreqresp(sys_d, w)
    rel = np.abs(kd - kc) / np.maximum(np.abs(kc), 1e-300)
    k = int(np.argmax(rel))
    return FreqDeviation(
        rel=float(rel[k]),
        gain_db=float(20 * np.log10(abs(kd[k]) / abs(kc[k]))),
        phase_deg=float(np.degrees(np.angle(kd[k] / kc[k]))),
        at_hz=float(f[k]),
        f_max_hz=float(f_top),
    )
