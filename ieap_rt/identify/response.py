"""The models' frequency responses evaluated directly in numpy, for fitting.

The fit evaluates G(jw) and H(jw) thousands of times; building python-control systems each time
(:func:`ieap_rt.models.actuation_tf`, :func:`~ieap_rt.models.sensing_tf`) costs ~1 ms per call, the
closed forms below ~20 us. They are the same formulas as :mod:`ieap_rt.models` (paper eqs. 1-10), and
the tests check them against those systems.

- G(s) = p(s) q(s): actuator voltage [V] -> tip position [m];
- H(s) = C f(s) g(s): tip position [m] -> sensor short-circuit current [A].
"""

from __future__ import annotations

import math

import numpy as np

from ..materials import Material
from ..models import FARADAY_C_MOL, GAS_J_MOL_K, sensing_constants

__all__ = ["actuation_response", "sensing_response", "responses"]


def _K(m: Material, permittivity: float) -> float:
    return FARADAY_C_MOL**2 * m.diffusivity_m2_s * m.anion_concentration_mol_m3 / (
        permittivity * GAS_J_MOL_K * m.temperature_k
    )


def actuation_response(m: Material, w_rad_s: np.ndarray) -> np.ndarray:
    """G(jw) [m/V] of the full actuation model (the fast electrical pole included)."""
    s = 1j * np.asarray(w_rad_s, float)
    ke = m.permittivity_actuator_f_m
    h = m.half_thickness_m
    K = _K(m, ke)
    gamma = h * math.sqrt(K / m.diffusivity_m2_s)
    r2 = m.through_resistance_ohm_m
    num = m.coupling_actuator_j_c * ke * K * m.actuator_width_m * h * (1.0 - gamma)
    p = num / ((gamma * ke * r2) * s * s + (gamma * (h + ke * K * r2)) * s + K * h)
    wn = 2.0 * math.pi * m.natural_frequency_hz
    q = (m.elongation_length_m / m.inertia_kg_m2) / (s * s + (2.0 * m.damping_ratio * wn) * s + wn * wn)
    return p * q


def sensing_response(m: Material, w_rad_s: np.ndarray) -> np.ndarray:
    """H(jw) [A/m] of the sensing model."""
    s = 1j * np.asarray(w_rad_s, float)
    c = sensing_constants(m)  # the model's own constants: one definition of K, C, lambda and mu
    l1, l2, l3 = c.lambdas
    m1, m2, m3, m4, m5 = c.mus
    f = s * ((l1 * s + l2) * s + l3) / (s + c.K_1_s)
    g = ((m1 * s + m2) * s + m3) / ((s + m4) * s + m5)
    return c.C * f * g


def responses(m: Material, w_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G(jw), H(jw)) at the angular frequencies ``w_rad_s``."""
    return actuation_response(m, w_rad_s), sensing_response(m, w_rad_s)
