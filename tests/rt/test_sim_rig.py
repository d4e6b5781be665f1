"""The rig-like effects of the simulated plant, each against its closed form, and the profiles.

Each effect is switched on alone over the ``ideal`` profile and compared with what its definition
(drivers/sim.py) says the plant must do; the model's own G(s) is taken from ieap_rt.models, whose
closed forms tests/test_models.py checks by hand.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ieap_rt import models
from ieap_rt.config import parse
from ieap_rt.datalog import open_run
from ieap_rt.errors import ConfigError
from ieap_rt.experiment_config import LabConfig, load_experiment
from ieap_rt.materials import load as load_material
from ieap_rt.models import NOMINAL, Perturbation
from ieap_rt.rt.backend import BackendSetup, load_backend
from ieap_rt.runner import run_config
from ieap_rt.uncertainty import DEFAULT_SET

DT = 1e-4
LAB = LabConfig()


def sim(material="ipmc2", seed=1, **opts):
    cls = load_backend("sim")
    be = cls(BackendSetup(rate_hz=1 / DT, lab=LAB, material=load_material(material), seed=seed), opts)
    be.configure()
    be.arm()
    return be


def drive(be, ao, n):
    """Tip position [m] read after each of n writes (ao: a constant or an array of AO volts)."""
    ao = np.broadcast_to(np.asarray(ao, float), (n,))
    out = np.empty(n)
    for k in range(n):
        be.write(float(ao[k]))
        out[k] = be.read()[0]
    return (out - LAB.laser_offset_v) / LAB.laser_v_per_m


def g_of(material, s, reduced=False):
    return complex(np.asarray(models.actuation_tf(load_material(material), reduced)(s)).ravel()[0])


@pytest.mark.parametrize("material, beta, tau", [("ipmc2", 0.3, 2.0), ("ipmc3", 0.5, 1.5)])
def test_back_relaxation_decays_as_its_closed_form(material, beta, tau):
    """Held V: x(t) = G(0) V (1 - b) + b G(-1/tau) V exp(-t/tau) once the fast transients are gone."""
    n = 50_000
    x = drive(sim(material, profile="ideal", back_relaxation_fraction=beta, back_relaxation_tau_s=tau), 0.5, n)
    V = 0.5 * LAB.amplifier_gain_v_per_v
    t = (np.arange(n) + 1) * DT  # the reading after write k is the state at (k + 1) dt
    want = g_of(material, 0).real * V * (1 - beta) + beta * g_of(material, -1 / tau).real * V * np.exp(-t / tau)
    late = t > 3.0  # the resonance (xi wn = 5.5/s on ipmc2) and the slow pole have decayed by e^-16
    assert np.max(np.abs(x[late] - want[late])) < 1e-6 * abs(want[0])
    # and the "zero" moves: back at 0 V the tip undershoots and creeps back
    be = sim(material, profile="ideal", back_relaxation_fraction=beta, back_relaxation_tau_s=tau)
    drive(be, 0.5, 20_000)
    after = drive(be, 0.0, 20_000)
    assert after[-1] < 0 and after[-1] > after[5000]


def test_gain_nonlinearity_is_k_tanh_v_over_k():
    k = 1.5
    for ao in (0.2, 1.0, -1.5):
        x = drive(sim("ipmc3", profile="ideal", gain_knee_v=k), ao, 30_000)
        V = ao * LAB.amplifier_gain_v_per_v
        assert x[-1] == pytest.approx(g_of("ipmc3", 0).real * k * math.tanh(V / k), rel=1e-6)
    # small signals: unit gain (the design model's gain is kept near 0 V)
    x = drive(sim("ipmc3", profile="ideal", gain_knee_v=k), 0.005, 30_000)
    assert x[-1] == pytest.approx(g_of("ipmc3", 0).real * 0.01, rel=1e-4)


def test_gain_nonlinearity_of_the_algebraic_shape():
    """gain_knee_shape: algebraic: N(V) = V / sqrt(1 + (V/k)^2), another soft clip."""
    k = 1.5
    for ao in (0.2, 1.0, -1.5):
        x = drive(sim("ipmc3", profile="ideal", gain_knee_v=k, gain_knee_shape="algebraic"), ao, 30_000)
        V = ao * LAB.amplifier_gain_v_per_v
        assert x[-1] == pytest.approx(g_of("ipmc3", 0).real * V / math.sqrt(1 + (V / k) ** 2), rel=1e-6)


def test_bending_mode_is_its_closed_form_relative_to_the_rigid_rod():
    """Tip/joint = 1 - e (jw/w2)^2 / ((jw/w2)^2 + 2 z jw/w2 + 1): DC unchanged, 1 - j e/(2z) at w2."""
    e, f2, z = 0.03, 120.0, 0.02
    for f in (f2, 60.0):
        n = 40_000
        t = np.arange(n) * DT
        ao = 0.5 * np.sin(2 * np.pi * f * t)
        rigid = drive(sim(profile="ideal"), ao, n)
        flex = drive(sim(profile="ideal", bending_mode_residue=e, bending_mode_hz=f2, bending_mode_damping=z), ao, n)
        tail = slice(n // 2, n)  # transients (slowest 5.5/s and 15/s) gone to ~1e-5 after 2 s
        M = np.column_stack([np.cos(2 * np.pi * f * t[tail]), np.sin(2 * np.pi * f * t[tail])])

        def phasor(y, M=M, tail=tail):
            c, s = np.linalg.lstsq(M, y[tail], rcond=None)[0]
            return complex(c, -s)

        r = 1j * f / f2
        want = 1 - e * r * r / (r * r + 2 * z * r + 1)
        assert phasor(flex) / phasor(rigid) == pytest.approx(want, rel=2e-3)
    x_step = drive(sim(profile="ideal", bending_mode_residue=e), 0.5, 30_000)
    assert x_step[-1] == pytest.approx(g_of("ipmc2", 0).real * 1.0, rel=1e-6)


def test_fixed_mismatch_is_the_perturbed_model():
    pert = Perturbation(freq=0.9, gain=1.2, damping=0.7, slow_pole=1.2)
    be = sim(profile="ideal", mismatch=dict(freq=0.9, gain=1.2, damping=0.7, slow_pole=1.2))
    x = drive(be, 0.5, 60_000)  # xi wn is 3.4/s here: 6 s
    assert x[-1] == pytest.approx(1.2 * g_of("ipmc2", 0).real, rel=1e-6)
    Ad = be.discrete_plant()[0]
    ct_poles = models.sensor_actuation_ss(load_material("ipmc2"), pert).poles()
    want = np.sort_complex(np.exp(ct_poles * DT))
    got = np.sort_complex(np.linalg.eigvals(Ad))
    got = got[np.argsort(np.abs(got - 1 + 1 / (20.0 * 5e-3) * DT))][1:]  # drop the electrical model's pole
    assert np.allclose(np.sort_complex(got), want, rtol=0, atol=1e-9)
    assert be.run_attrs()["sim_mismatch_freq"] == 0.9 and be.run_attrs()["sim_mismatch_drawn"] == 0


def test_drawn_mismatch_is_seeded_inside_its_set_and_recorded():
    draws = [sim(profile="ideal", mismatch={"draw": True}, seed=s).effects.mismatch for s in (1, 1, 2)]
    assert draws[0] == draws[1] != draws[2]
    assert all(DEFAULT_SET.contains(p) for p in draws)
    assert draws[0] == DEFAULT_SET.draw(np.random.default_rng(1))
    be = sim(profile="ideal", mismatch={"draw": True, "seed": 5, "within": {"freq": [0.8, 0.85]}}, seed=1)
    assert 0.8 <= be.effects.mismatch.freq <= 0.85
    assert be.effects.mismatch == sim(profile="ideal", mismatch={"draw": True, "seed": 5,
                                                                  "within": {"freq": [0.8, 0.85]}}, seed=99).effects.mismatch
    assert "drawn freq" in be.summary()


def test_profiles_are_the_documented_sets():
    from ieap_rt.drivers.sim import RIG, SimOptions, resolve

    ideal = resolve(SimOptions(profile="ideal"), "ipmc3", 1)
    assert ideal.mismatch == NOMINAL and not (ideal.laser_quantize or ideal.adc_quantize or ideal.amplifier_saturation)
    assert ideal.laser_noise_m == ideal.sensor_drift_a_per_sqrt_s == ideal.back_relaxation_fraction == 0
    inst = resolve(SimOptions(), "ipmc3", 1)
    assert inst.mismatch == NOMINAL and inst.back_relaxation_fraction == 0 and inst.gain_knee_v == 0
    assert inst.laser_quantize and inst.sensor_drift_a_per_sqrt_s == 2e-13
    rig = resolve(SimOptions(profile="rig"), "ipmc3", 1)
    assert not rig.mismatch_drawn and rig.mismatch == RIG["*"]["mismatch"].perturbation(None)
    assert DEFAULT_SET.contains(rig.mismatch)  # a vertex of the set the designs are checked over
    for key, v in RIG["ipmc3"].items():
        assert getattr(rig, key) == v
    cpc = resolve(SimOptions(profile="rig"), "cpc1", 1)
    assert cpc.mismatch == RIG["cpc1"]["mismatch"].perturbation(None) and DEFAULT_SET.contains(cpc.mismatch)
    assert rig.laser_quantize and rig.bending_mode_residue == RIG["*"]["bending_mode_residue"]
    # a key beside the profile overrides it; {} switches the mismatch off
    off = resolve(parse(SimOptions, {"profile": "rig", "back_relaxation_fraction": 0.0, "mismatch": {}}), "ipmc3", 1)
    assert off.back_relaxation_fraction == 0 and off.mismatch == NOMINAL and off.gain_knee_v == RIG["ipmc3"]["gain_knee_v"]


@pytest.mark.parametrize("bad, match", [
    ({"profile": "rigg"}, r"sim.profile: expected one of .* \(did you mean 'rig'\?\)"),
    ({"mismatch": {"freq": 0.9, "draw": True}}, r"sim.mismatch.freq: give fixed factors or draw: true, not both"),
    ({"mismatch": {"gain": -1}}, r"sim.mismatch.gain: must be >= 0.1"),
    ({"back_relaxation_fraction": 1.0}, r"sim.back_relaxation_fraction: must be < 1"),
    ({"mismatch": {"draw": True, "within": {"freq": [1.1, 0.9]}}}, r"sim.mismatch.within.freq: expected \[low, high\]"),
])
def test_bad_options_are_one_line_errors(bad, match):
    cls = load_backend("sim")
    with pytest.raises(ConfigError, match="x.yaml: " + match):
        cls(BackendSetup(rate_hz=1e4, lab=LAB, material=load_material("ipmc2"), source="x.yaml"), bad)


def test_a_run_on_the_rig_profile_says_which_plant_it_had(tmp_path):
    from importlib import resources

    exp = load_experiment(str(resources.files("ieap_rt.configs") / "hinf_ipmc2.yaml"))
    exp = exp.with_changes(duration_s=0.05, sim={"profile": "rig", "mismatch": {"draw": True}},
                           reference=dataclasses.replace(exp.cfg.reference, start_s=0.01))
    res = run_config(exp, sim=True, out_dir=tmp_path, seed=7, realtime=False)
    assert res.completed
    want = DEFAULT_SET.draw(np.random.default_rng(7))
    assert res.plant == f"plant profile rig, mismatch drawn {want.describe()}"
    with open_run(res.path) as run:
        assert run.meta["sim_profile"] == "rig"
        assert run.meta["sim_mismatch_freq"] == want.freq and run.meta["sim_mismatch_drawn"] == 1
        assert "back-relaxation" in run.meta["sim_effects"] and "profile rig" in run.meta["backend"]
