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
    control's ZOH of each plant and the designed discrete controller at z = exp(j w T); and the
    formula checked against the loop itself: the model's feedforward table of a 1 mm 0.5 Hz sine and
    the controller, on the rig profile's plant (drivers/sim.py ``RIG``, one vertex of the set),
    interconnected by python-control (tests/loop_truth.py) and run by scipy's dlsim."""
    from scipy.signal import dlsim

    from ieap_rt.drivers.sim import RIG
    from ieap_rt.design.feedforward import FeedforwardConfig, design_table
    from ieap_rt.references import ReferenceConfig, build_reference
    from loop_truth import pc_loop

    cfg, res = _designed("hinf_ipmc2")
    art, m = res.artifact, load_material(cfg.material)
    dt = art.dt_s
    f_hz = 0.5
    z = np.exp(1j * 2 * np.pi * f_hz * dt)
    ctrl = ct.ss(art.A, art.B, art.C, art.D, dt)
    K = complex(ctrl(z))

    def zoh(p):
        return ct.c2d(ct.ss(perturbed_actuation_tf(m, p)), dt, "zoh")

    def rms_pct(g: complex, g0: complex) -> float:
        return float(100 * abs((1 - g / g0) / (1 + g * K)) / np.sqrt(2))

    G0 = complex(zoh(NOMINAL)(z))
    worst = max(rms_pct(complex(zoh(p)(z)), G0) for p in DEFAULT.plants())
    assert 3.5 < worst <= 3.95, worst

    mm = RIG["*"]["mismatch"]
    rig = zoh(Perturbation(freq=mm.freq, gain=mm.gain, damping=mm.damping, slow_pole=mm.slow_pole))
    closed_form = rms_pct(complex(rig(z)), G0)
    n = int(round(12.0 / dt))
    ref = build_reference(ReferenceConfig(kind="sine", amplitude_mm=1.0, frequency_hz=f_hz, start_s=0.0), 1.0 / dt, n)
    d = design_table(perturbed_actuation_tf(m, NOMINAL, reduced=True), ref, dt, FeedforwardConfig(), cfg.u_max_v)

    def table(head, cyc):
        head, cyc = np.asarray(head, float), np.asarray(cyc, float)
        return np.concatenate([head, np.tile(cyc, -(-(n - head.size) // cyc.size))])[:n]

    r, rs, uff = table(d.ref_head, d.ref_cycle), table(d.shaped_head, d.shaped_cycle), table(d.ff_head, d.ff_cycle)
    loop = pc_loop(rig, ctrl, dt, outputs=("y",))
    _, y, _ = dlsim((np.asarray(loop.A), np.asarray(loop.B), np.asarray(loop.C), np.asarray(loop.D), dt),
                    np.column_stack([rs, uff]))
    period = int(round(1.0 / (f_hz * dt)))
    e = (r - y[:, 0])[n - 2 * period:]  # the last two periods: the loop's slowest mode is ~0.16 s
    simulated = float(100 * np.sqrt(np.mean(e * e)) / 1e-3)
    assert simulated == pytest.approx(closed_form, rel=0.02), (simulated, closed_form)
    # what the campaigns' 0.5 Hz cell holds besides the laser's floor (10 um noise, 40 um steps: 1.53 %
    # of 1 mm), against the paper's 2.94 % (Table 4, H-inf, laser, #2); 3.01 % before the bound
    assert np.hypot(simulated, 1.53) < 2.94, simulated
