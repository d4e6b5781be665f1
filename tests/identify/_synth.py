"""Synthetic measurements with known truth, for the identification tests."""

from __future__ import annotations

import math

import numpy as np

from ieap_rt.identify.sweepfile import SweepFile, SweepPoint
from ieap_rt.models import actuation_tf, sensing_tf


def model_sweep(m, freqs_hz, *, material="ipmc2", std_db=0.01, std_deg=0.05, noise=None, rng=None) -> SweepFile:
    """A sweep file holding the python-control models' responses of ``m`` (optionally with noise:
    relative complex noise of sd ``noise`` on each response)."""
    f = np.asarray(freqs_hz, float)
    s = 2j * math.pi * f
    G = np.asarray(actuation_tf(m)(s)).ravel()
    H = np.asarray(sensing_tf(m)(s)).ravel()
    if noise:
        rng = rng or np.random.default_rng(0)
        G = G * (1 + noise * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)))
        H = H * (1 + noise * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)))
    pts = []
    for fk, g, h in zip(f, G, H):
        i = g * h
        pts.append(SweepPoint(
            frequency_hz=float(fk), amplitude_v=2.0,
            position_mag_m_v=float(abs(g)), position_phase_deg=math.degrees(np.angle(g)),
            position_mag_std_db=std_db, position_phase_std_deg=std_deg,
            current_mag_a_v=float(abs(i)), current_phase_deg=math.degrees(np.angle(i)),
            current_mag_std_db=std_db, current_phase_std_deg=std_deg,
            sensing_mag_a_m=float(abs(h)), sensing_phase_deg=math.degrees(np.angle(h)),
            sensing_mag_std_db=std_db, sensing_phase_std_deg=std_deg, n_blocks=10,
        ))
    return SweepFile(kind="ieap-rt-sweep", material=material, amplitude_v=2.0, backend="synthetic", points=tuple(pts))


def log_freqs(lo=0.2, hi=15.0, n=16) -> np.ndarray:
    return np.logspace(math.log10(lo), math.log10(hi), n)
