"""Anti-windup gains for a discrete controller (observer form).

The loop runs the controller as::

    u = C x + D e;   u_sat = clip(u, -u_max, u_max);   x+ = A x + B e + L (u_sat - u)

While the command is within the limit the last term is zero and the controller is exactly the
designed one. While it is limited, the controller runs as x+ = (A - L C) x + (B - L D) e + L u_sat:
an observer of its own state driven by the command actually applied, whose dynamics are those of
A - L C. L is chosen so that A - L C is Schur-stable with poles neither faster than the controller's
own fast poles nor slower than the closed loop:

- **PI** (one state, A = 1, C = 1): ordinary back-calculation, L = dt / Tt, with the tracking time
  constant Tt = Ti = kp / ki unless configured (pole at 1 - dt/Tt).
- **State-space controllers (H-infinity)**: pole placement on the dual system (A', C'). Every
  controller pole slower than ``w_aw`` (the closed-loop bandwidth; this includes the
  near-integrator of W_e) is moved to the real axis at about ``-w_aw``, poorly damped pairs
  (zeta < 0.5) get zeta = 0.7 at their own natural frequency; the others stay. The continuous
  targets are mapped by z = exp(s dt). If the placement is inaccurate (ill-conditioned), L comes
  from the dual discrete Riccati equation instead (scipy.linalg.solve_discrete_are with Q = B B' +
  eps I, R = D^2 + eps), which is always Schur-stable.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.signal

from ..errors import DesignError

__all__ = ["pi_backcalculation_gain", "antiwindup_targets", "antiwindup_gain", "spectral_radius"]


def spectral_radius(A: np.ndarray) -> float:
    """max |eig(A)| (0 for an empty matrix)."""
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def pi_backcalculation_gain(dt_s: float, tt_s: float) -> np.ndarray:
    """L = dt / Tt for the PI's integrator state (A - L C = 1 - dt/Tt)."""
    if not tt_s > dt_s / 2:
        raise DesignError(f"anti-windup tracking time {tt_s:g} s must exceed half the sample period")
    return np.array([[dt_s / tt_s]])


def antiwindup_targets(poles_c: np.ndarray, w_aw_rad_s: float) -> np.ndarray:
    """Continuous target poles of A - L C from the controller's continuous poles (see module doc)."""
    out: list[complex] = []
    slow = 0
    for p in sorted(poles_c, key=lambda z: (abs(z), z.imag)):
        if p.imag < 0:
            continue
        r = abs(p)
        if r < w_aw_rad_s or p.real >= 0:
            k = 2 if p.imag > 0 else 1
            for _ in range(k):
                out.append(complex(-w_aw_rad_s * (1.0 + 0.15 * slow)))
                slow += 1
        elif p.imag > 0:
            zeta = -p.real / r
            if zeta < 0.5:
                q = r * complex(-0.7, math.sqrt(1 - 0.49))
                out += [q, q.conjugate()]
            else:
                out += [p, p.conjugate()]
        else:
            out.append(complex(p.real))
    # distinct poles (single-output placement cannot repeat a pole)
    res: list[complex] = []
    for p in out:
        while any(abs(p - q) < 1e-6 * max(abs(p), 1.0) for q in res):
            p = p * 1.02
        res.append(p)
    return np.array(res)


def antiwindup_gain(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, dt_s: float, targets_c: np.ndarray
) -> tuple[np.ndarray, str]:
    """L (n x 1) placing eig(A - L C) at exp(targets_c dt); Riccati fallback. Returns (L, method)."""
    n = A.shape[0]
    if n == 0:
        return np.zeros((0, 1)), "none"
    zt = np.exp(np.asarray(targets_c) * dt_s)
    try:
        res = scipy.signal.place_poles(A.T, C.T, zt)
        L = np.asarray(res.gain_matrix, float).T.reshape(n, 1)
        got = np.sort_complex(np.linalg.eigvals(A - L @ C))
        want = np.sort_complex(zt)
        # accuracy measured in continuous terms: |log z_got - log z_want| relative to |s|
        err = np.max(np.abs(np.log(got) - np.log(want)) / np.maximum(np.abs(np.log(want)), 1e-12))
        if np.all(np.isfinite(L)) and err < 1e-3 and spectral_radius(A - L @ C) < 1:
            return L, "pole placement"
    except (ValueError, np.linalg.LinAlgError):
        pass
    eps = 1e-9 * max(1.0, float(np.linalg.norm(B)) ** 2)
    Q = B @ B.T + eps * np.eye(n)
    R = np.array([[float(D[0, 0]) ** 2 + eps]])
    try:
        P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"anti-windup gain: dual Riccati equation has no solution ({exc})") from exc
    L = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    if spectral_radius(A - L @ C) >= 1:
        raise DesignError("anti-windup gain: A - L C is not Schur-stable")
    return L, "dual Riccati"
