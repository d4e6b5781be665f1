"""The PI tuner: its optimum is not beaten by an independent coarse grid search at the loop rate among
the gains that keep the margin floor, and the floor holds by python-control's own margins."""

from __future__ import annotations

import warnings

import control as ct
import numpy as np
import pytest
from loop_truth import limited_response, open_limit

from ieap_rt.design.controllers.pi import pi_margins_batch, search_ranges, tune_pi
from ieap_rt.materials import load as load_material
from ieap_rt.metrics import settling_times
from ieap_rt.models import actuation_tf

DT = 1e-4  # the loop rate
U_MAX = 3.5


def _settling_times(G: ct.StateSpace, kp: np.ndarray, ki: np.ndarray, T: float) -> np.ndarray:
    """5 % settling time at 10 kHz of the limited 1 mm step, independently of the tuner: python-control's
    ZOH plant and Tustin PI in its loop, back-calculation with Tt = Ti, the limit closed sample by sample."""
    Gd = ct.c2d(G, DT, "zoh")
    systems = []
    for p, i in zip(kp, ki):
        K = ct.c2d(ct.ss(ct.tf([p, i], [1.0, 0.0])), DT, "tustin")
        systems.append(open_limit(Gd, K, DT, L=DT * i / p / np.asarray(K.C).item(), outputs=("y",)))
    n = int(T / DT)
    y = limited_response(systems, np.full(n, 1e-3), U_MAX)[:, :, 1]
    ts = settling_times(np.arange(n) * DT, y, 1e-3)
    return np.where(np.isnan(ts), np.inf, ts)


def _margins(G: ct.StateSpace, kp: float, ki: float) -> tuple[float, float]:
    """(GM [dB], PM [deg]) of the discrete loop from python-control: ZOH plant, Tustin PI."""
    L = ct.c2d(G, DT, "zoh") * ct.c2d(ct.ss(ct.tf([kp, ki], [1.0, 0.0])), DT, "tustin")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its note that it falls back to the frequency response
        gm, pm, *_ = ct.stability_margins(L)
    return 20 * np.log10(gm) if np.isfinite(gm) else np.inf, pm


@pytest.mark.parametrize("material", ["ipmc2", "cpc1"])
def test_tuned_pi_beats_a_coarse_grid(material: str) -> None:
    G = ct.ss(actuation_tf(load_material(material), reduced=True))
    tun = tune_pi(G, U_MAX)
    (kp_lo, kp_hi), (ki_lo, ki_hi) = search_ranges(G)
    KP, KI = np.meshgrid(np.geomspace(kp_lo, kp_hi, 9), np.geomspace(ki_lo, ki_hi, 9), indexing="ij")
    gm, pm = pi_margins_batch(G, KP, KI, DT, n=4000)  # the grid's margins (python-control's: the tests below)
    ok = (gm >= 6.0) & (pm >= 45.0)
    kp = np.concatenate([KP.ravel()[ok], [tun.kp_v_per_m]])
    ki = np.concatenate([KI.ravel()[ok], [tun.ki_v_per_m_s]])
    assert ok.sum() >= 10  # the comparison is not empty
    ts = _settling_times(G, kp, ki, 2.0)
    grid_best, tuned = float(np.min(ts[:-1])), float(ts[-1])
    assert np.isfinite(tuned)
    # the search ran at 2 ms; verified here at 0.1 ms: allow a few samples of the coarse step
    assert tuned <= grid_best + 0.005, (tuned, grid_best)
    assert tun.ts_search_s == pytest.approx(tuned, abs=0.01)


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
def test_margin_floor_holds_by_python_control(material: str) -> None:
    G = ct.ss(actuation_tf(load_material(material), reduced=True))
    tun = tune_pi(G, U_MAX, gm_min_db=8.0, pm_min_deg=45.0)
    gm, pm = _margins(G, tun.kp_v_per_m, tun.ki_v_per_m_s)
    assert gm >= 8.0 - 0.05 and pm >= 45.0 - 0.2, (gm, pm)
    assert tun.gm_min_db == 8.0 and tun.pm_min_deg == 45.0


def test_margin_floor_changes_the_answer_where_it_binds() -> None:
    # without the floor the fastest PI of cpc1 sits 1.7 dB from instability
    G = ct.ss(actuation_tf(load_material("cpc1"), reduced=True))
    free = tune_pi(G, U_MAX, gm_min_db=0.0, pm_min_deg=0.0)
    floored = tune_pi(G, U_MAX)
    gm_free, _ = _margins(G, free.kp_v_per_m, free.ki_v_per_m_s)
    gm_floor, pm_floor = _margins(G, floored.kp_v_per_m, floored.ki_v_per_m_s)
    assert gm_free < 3.0 <= 6.0 - 0.05 <= gm_floor and pm_floor >= 45.0 - 0.2
    assert free.rejected == 0 < floored.rejected
    assert floored.ts_search_s > free.ts_search_s  # the margins cost speed: the floor is what binds
