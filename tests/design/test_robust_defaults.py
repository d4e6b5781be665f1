"""The shipped default controllers over the model uncertainty, measured on python-control's ZOH of
every perturbed plant (its own realization of ``perturbed_actuation_tf``) and its feedback poles,
with the designed artifact in the loop's limited simulation (``design/interconnect.py``, itself
tested against python-control in ``test_interconnect.py``).

Plants: the default set's 16 vertices and 24 of its seeded random plants, and the wider set's
(resonance +-15 %, gain +-25 %) 16 vertices; the README's design-figures table gives the figures
over all 216 plants of each set (``tools/robust_search.py MATERIAL --check CONFIG``).
"""

from __future__ import annotations

import functools
from dataclasses import replace
from pathlib import Path

import control as ct
import numpy as np
import pytest

from ieap_rt.design.build import design
from ieap_rt.design.discretize import DiscreteSS
from ieap_rt.design.interconnect import Plants, interconnect, step
from ieap_rt.experiment_config import load_experiment
from ieap_rt.materials import load as load_material
from ieap_rt.metrics import settling_times
from ieap_rt.models import NOMINAL, Perturbation, perturbed_actuation_tf
from ieap_rt.uncertainty import DEFAULT_SET

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
WIDE = replace(DEFAULT_SET, freq=(0.85, 1.15), gain=(0.75, 1.25), n_random=0)
DEFAULT = replace(DEFAULT_SET, n_random=24)
H = 1e-3


@functools.lru_cache(maxsize=None)
def _designed(name: str):
    exp = load_experiment(CONFIGS / f"{name}.yaml")
    return exp.cfg, design(exp)


def _over(name: str, uset, T: float = 1.5) -> dict[str, np.ndarray]:
    """Stability, t_s (5 %), PO and peak |u| of the limited 1 mm step on the nominal model and every plant."""
    cfg, res = _designed(name)
    art, m = res.artifact, load_material(cfg.material)
    dt = art.dt_s
    plants = [ct.c2d(ct.ss(perturbed_actuation_tf(m, p)), dt, "zoh") for p in [NOMINAL, *uset.plants()]]
    K = ct.ss(art.A, art.B, art.C, art.D, dt)
    stable = np.array([np.max(np.abs(ct.feedback(g * K, 1).poles())) < 1 for g in plants])
    G = Plants(*(np.array([np.asarray(getattr(g, x)) for g in plants]) for x in "ABC"), dt)
    n = int(round(T / dt))
    ctrl = DiscreteSS(art.A, art.B, art.C, art.D, dt)
    r = step(interconnect(G, ctrl, L=art.L, pre=art.prefilter_ss()), H, n, u_max_v=cfg.u_max_v,
             outputs=("y", "u"))
    ts = np.where(stable, settling_times(r.t_s, r["y"], H), np.nan)
    po = 100 * np.maximum(0.0, r["y"].max(axis=0) - H) / H
    return {"stable": stable, "ts": np.where(np.isnan(ts), np.inf, ts), "po": po,
            "upk": np.max(np.abs(r["u"]), axis=0)}


@pytest.mark.parametrize("name", [f"{k}_{m}" for k in ("pi", "hinf") for m in ("cpc1", "ipmc2", "ipmc3")])
def test_every_default_is_stable_over_both_sets(name: str) -> None:
    for uset in (DEFAULT, WIDE):
        cfg, res = _designed(name)
        art = res.artifact
        m = load_material(cfg.material)
        K = ct.ss(art.A, art.B, art.C, art.D, art.dt_s)
        for p in uset.plants():
            g = ct.c2d(ct.ss(perturbed_actuation_tf(m, p)), art.dt_s, "zoh")
            assert np.max(np.abs(ct.feedback(g * K, 1).poles())) < 1, (name, p)


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
def test_hinf_slot_worst_case_targets_and_faster_than_pi(material: str) -> None:
    h = _over(f"hinf_{material}", DEFAULT)
    p = _over(f"pi_{material}", DEFAULT, T=3.0)
    assert h["stable"].all()
    assert h["ts"].max() <= 0.30, h["ts"].max()
    assert h["po"].max() <= 20.0, h["po"].max()
    assert h["ts"].max() < p["ts"].max()
    assert h["ts"][0] < p["ts"][0]
    if material != "cpc1":  # the model allows 1 mm within 3.5 V: the nominal step keeps it
        assert h["upk"][0] <= 3.5


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
def test_pi_keeps_the_margin_floor(material: str) -> None:
    _, res = _designed(f"pi_{material}")
    assert res.evaluation.loop.gm_db >= 6.0 and res.evaluation.loop.pm_deg >= 45.0


def test_the_fast_option_shows_its_fragility() -> None:
    nominal_fast = _designed("hinf_ipmc2_fast")[1].evaluation.linear.metrics.ts_s
    assert nominal_fast <= 0.10  # the nominal-optimal weights: fast on the model ...
    r = _over("hinf_ipmc2_fast", DEFAULT)
    # ... and not robust: some plant of the default set is unstable or misses the worst-case t_s
    assert not (r["stable"].all() and r["ts"].max() <= 0.30)
    assert nominal_fast < _designed("hinf_ipmc2")[1].evaluation.linear.metrics.ts_s


def test_ipmc2_feedback_bounds_what_the_feedforward_leaves_of_a_slow_sine() -> None:
    """configs/hinf_ipmc2.yaml's search bounded, over the set, the steady-state error the 2-DOF loop
    leaves of a 0.5 Hz sine with the model's feedforward: e = S_p (1 - G_p/G) r (issue 19), RMS in %
    of the amplitude |e/r| / sqrt(2) <= 3.9 % (4.26 % before that bound). Measured here on python-
    control's ZOH of each plant and the designed discrete controller at z = exp(j w T)."""
    cfg, res = _designed("hinf_ipmc2")
    art, m = res.artifact, load_material(cfg.material)
    dt = art.dt_s
    z = np.exp(1j * 2 * np.pi * 0.5 * dt)
    K = complex(ct.ss(art.A, art.B, art.C, art.D, dt)(z))
    G = np.array([complex(ct.c2d(ct.ss(perturbed_actuation_tf(m, p)), dt, "zoh")(z))
                  for p in [NOMINAL, *DEFAULT.plants()]])
    e_pct = 100 * np.abs((1 - G / G[0]) / (1 + G * K)) / np.sqrt(2)
    assert e_pct[0] < 1e-9  # the model itself: the feedforward leaves nothing
    assert e_pct.max() <= 3.95, e_pct.max()
    # the rig profile's plant (drivers/sim.py RIG: freq 0.9 gain 1.2 damping 0.7 slow_pole 0.8): what the
    # quick and paper campaigns' 0.5 Hz cell has besides the laser's 1.53 % floor (below 2.94 % together)
    g = complex(ct.c2d(ct.ss(perturbed_actuation_tf(m, Perturbation(freq=0.9, gain=1.2, damping=0.7, slow_pole=0.8))),
                       dt, "zoh")(z))
    e_rig = 100 * abs((1 - g / G[0]) / (1 + g * K)) / np.sqrt(2)
    assert np.hypot(e_rig, 1.53) < 2.94, e_rig
