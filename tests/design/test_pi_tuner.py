"""The PI tuner's optimum is not beaten by an independent coarse grid search at the loop rate."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from ieap_rt.design.pi import search_ranges, tune_pi
from ieap_rt.materials import load as load_material
from ieap_rt.models import actuation_tf

DT = 1e-4  # the loop rate
U_MAX = 3.5


def _settling_times(G: ct.StateSpace, kp: np.ndarray, ki: np.ndarray, T: float) -> np.ndarray:
    """5 % settling time at 10 kHz of the limited 1 mm step, written independently of the package:
    python-control's ZOH plant, Tustin PI, back-calculation with Tt = Ti, sample-based band test."""
    Gd = ct.c2d(G, DT, "zoh")
    Ag, Bg, Cg = np.asarray(Gd.A), np.asarray(Gd.B), np.asarray(Gd.C)
    n = int(T / DT)
    xg = np.zeros((Ag.shape[0], kp.size))
    xi = np.zeros(kp.size)
    last_out = np.full(kp.size, -1)
    for k in range(n):
        e = 1e-3 - (Cg @ xg)[0]
        u = xi + (kp + ki * DT / 2) * e
        us = np.clip(u, -U_MAX, U_MAX)
        xi = xi + ki * DT * e + (DT * ki / kp) * (us - u)
        xg = Ag @ xg + Bg * us
        last_out[np.abs(e) > 0.05e-3] = k
    ts = (last_out + 1) * DT
    ts[last_out == n - 1] = np.inf
    return ts


@pytest.mark.parametrize("material", ["ipmc2", "cpc1"])
def test_tuned_pi_beats_a_coarse_grid(material: str) -> None:
    G = ct.ss(actuation_tf(load_material(material), reduced=True))
    tun = tune_pi(G, U_MAX)
    (kp_lo, kp_hi), (ki_lo, ki_hi) = search_ranges(G)
    KP, KI = np.meshgrid(np.geomspace(kp_lo, kp_hi, 9), np.geomspace(ki_lo, ki_hi, 9), indexing="ij")
    kp = np.concatenate([KP.ravel(), [tun.kp_v_per_m]])
    ki = np.concatenate([KI.ravel(), [tun.ki_v_per_m_s]])
    ts = _settling_times(G, kp, ki, 2.0)
    grid_best, tuned = float(np.min(ts[:-1])), float(ts[-1])
    assert np.isfinite(tuned)
    # the search ran at 2 ms; verified here at 0.1 ms: allow a few samples of the coarse step
    assert tuned <= grid_best + 0.005, (tuned, grid_best)
    assert tun.ts_search_s == pytest.approx(tuned, abs=0.01)
