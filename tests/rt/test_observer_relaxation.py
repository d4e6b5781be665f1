"""The observer's back-relaxation (a known input filter in its model) and the simulated strip of
another material (``sim.plant_material``), against the simulated plant's own back-relaxation."""

from __future__ import annotations

import numpy as np
import pytest

from ieap_rt import materials
from ieap_rt.design.estimators.observer import ObserverConfig, observer_estimator
from ieap_rt.errors import ConfigError
from ieap_rt.experiment_config import load_experiment
from ieap_rt.references import ReferenceConfig
from ieap_rt.rt.loop import END_FINISH, build_loop, run_plan
from ieap_rt.shm.ring import CH, Ring

from ._plans import DT, IDEAL, make_plan, make_sim, observer_loop_dlsim, pi_controller

B, TAU = 0.3, 0.7  # a strong, fast back-relaxation: 30 % of a held deflection over 0.7 s (tau != 1: a
# mix-up of tau and 1/tau shows)
RELAXING = dict(IDEAL, back_relaxation_fraction=B, back_relaxation_tau_s=TAU)


def _plan(est_cfg, *, feedback, n, ref, **kw):
    m = materials.load("ipmc2")
    est = observer_estimator(m, DT, est_cfg)
    m, lab, plan = make_plan("ipmc2", feedback=feedback, n=n, ref=ref, est=est.abcd, est_inputs=est.inputs, **kw)
    return m, lab, plan, est


def _run(plan, be, n):
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    end, k, *_ = run_plan(fn, plan, be, ring)
    assert end == END_FINISH and k == n
    return ring.data[: n - plan.ramp_n]


def test_relaxation_adds_a_known_state_not_an_error_mode():
    m = materials.load("ipmc2")
    plain = observer_estimator(m, DT, ObserverConfig())
    relax = observer_estimator(m, DT, ObserverConfig(back_relaxation_fraction=B,
                                                      back_relaxation_tau_s=TAU))
    assert relax.A.shape[0] == plain.A.shape[0] + 1
    np.testing.assert_array_equal(relax.error_poles, plain.error_poles)
    assert relax.back_relaxation == (B, TAU) and plain.back_relaxation is None
    assert relax.model_noise_v_per_sqrt_hz == plain.model_noise_v_per_sqrt_hz
    # the extra eigenvalue is the lag's own, e^(-dt/tau)
    extra = sorted(np.linalg.eigvals(relax.A), key=lambda z: abs(z - np.exp(-DT / TAU)))[0]
    assert abs(extra - np.exp(-DT / TAU)) < 1e-12
    # DC: 1 V held gives (1 - b) of the plain observer's estimate (its position from the model alone)
    def dc(est):
        A, Bm, C, _ = est.abcd
        x = np.linalg.solve(np.eye(A.shape[0]) - A, Bm[:, 1])
        return float((C @ x).item())
    assert abs(dc(relax) / dc(plain) - (1.0 - B)) < 1e-9


def test_observer_with_the_plants_relaxation_equals_dlsim_of_the_interconnection():
    """Noise and quantization off, the plant relaxing: the generated loop equals scipy's dlsim of
    plant -> observer(i, u) (with its relaxation filter) -> controller, to 1e-9."""
    n = 4000
    ref = ReferenceConfig(kind="sine", amplitude_mm=0.3, frequency_hz=2.0, start_s=0.0)
    cfg = ObserverConfig(back_relaxation_fraction=B, back_relaxation_tau_s=TAU)
    m, lab, plan, _ = _plan(cfg, feedback="ieap", n=n, ref=ref, laser_range_m=None)
    be = make_sim(m, lab, **RELAXING)
    rec = _run(plan, be, n)
    n = rec.shape[0]
    y = observer_loop_dlsim(plan, be, n)
    for j, ch in enumerate(("laser_m", "est_m", "u_v")):
        got, want = rec[:, CH[ch]], y[:, j]
        assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want)), ch


def test_the_estimate_follows_the_relaxing_tip_under_laser_feedback():
    """Laser feedback holds 0.5 mm on a strip relaxing 30 % over 0.7 s, so the voltage climbs by
    1/(1 - b); the observer (recorded beside) with the relaxation in its model estimates the tip
    within 0.2 % of the step the whole time — against the sim's own continuous series plant (ZOH),
    independent of the observer's discrete filter; without the relaxation (or with its sign or time
    constant wrong) the estimate is off by about the relaxed part."""
    n = 40_000
    ref = ReferenceConfig(kind="step", amplitude_mm=0.5, start_s=0.01)
    errs = {}
    for label, b, tau in (("modelled", B, TAU), ("not modelled", 0.0, TAU), ("tau as 1/tau", B, 1.0 / TAU)):
        cfg = ObserverConfig(back_relaxation_fraction=b, back_relaxation_tau_s=tau)
        m, lab, plan, _ = _plan(cfg, feedback="laser", n=n, ref=ref, ctrl=pi_controller(), laser_range_m=None)
        rec = _run(plan, make_sim(m, lab, **RELAXING), n)
        errs[label] = float(np.max(np.abs(rec[:, CH["est_m"]] - rec[:, CH["laser_m"]])))
    assert errs["modelled"] < 0.002 * 0.5e-3, errs
    assert errs["not modelled"] > 0.8 * B * 0.5e-3, errs
    assert errs["tau as 1/tau"] > 0.05 * 0.5e-3, errs


def test_a_relaxing_strip_is_held_only_by_an_observer_that_models_the_relaxation():
    """IEAP feedback, the plant relaxing 30 % over 0.7 s: with the relaxation in its model the
    observer holds the tip at 0.5 mm (within 1 %: the model is exact, the PI loop still settles on the
    slow closed-loop mode at the relaxation's zero, -(1 - b)/tau); without, the tip sags to
    ~(1 - b) of it, because the model says it is held and the current cannot say otherwise at DC."""
    n = 60_000  # 6 s: the relaxation is done
    ref = ReferenceConfig(kind="step", amplitude_mm=0.5, start_s=0.01)
    tail = slice(50_000, 59_000)
    tips = {}
    for label, cfg in (("modelled", ObserverConfig(back_relaxation_fraction=B, back_relaxation_tau_s=TAU)),
                       ("not modelled", ObserverConfig())):
        m, lab, plan, _ = _plan(cfg, feedback="ieap", n=n, ref=ref, ctrl=pi_controller(), laser_range_m=None)
        rec = _run(plan, make_sim(m, lab, **RELAXING), n)
        tips[label] = float(np.mean(rec[tail, CH["laser_m"]]))
        est = float(np.mean(rec[tail, CH["est_m"]]))
        assert abs(est / 0.5e-3 - 1.0) < 0.01, f"{label}: the loop holds its estimate"
    assert abs(tips["modelled"] / 0.5e-3 - 1.0) < 0.01
    assert tips["not modelled"] / 0.5e-3 < 1.0 - 0.8 * B


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_back_relaxation_is_refused_for_the_inverse_and_out_of_range(tmp_path):
    base = ("material: ipmc2\nfeedback: ieap\ncontroller: {type: pi}\nreference: {kind: step, amplitude_mm: 1.0}\n"
            "duration_s: 1\n")
    p = _write(tmp_path, "a.yaml", base + "estimator: {kind: inverse, back_relaxation_fraction: 0.2}\n")
    with pytest.raises(ConfigError, match="estimator.back_relaxation_fraction.*only the observer") as info:
        load_experiment(p)
    assert "\n" not in str(info.value)
    for bad in ("back_relaxation_fraction: 1.0", "back_relaxation_fraction: -0.1", "back_relaxation_tau_s: 0",
                "back_relaxation_tau_s: .nan"):
        p = _write(tmp_path, "b.yaml", base + f"estimator: {{kind: observer, {bad}}}\n")
        with pytest.raises(ConfigError, match=f"estimator.{bad.split(':')[0]}"):
            load_experiment(p)


def test_plant_material_keeps_the_strip_and_its_profile_effects(tmp_path):
    """A run whose material is a renamed copy of ipmc2 (as a fitted file is) on the rig profile with
    sim.plant_material ipmc2: the simulated strip is ipmc2 with ipmc2's rig effects, not the
    profile's defaults for an unknown name."""
    from ieap_rt.experiment_config import LabConfig
    from ieap_rt.rt.backend import BackendSetup, load_backend

    src = materials.path_of("ipmc2").read_text().replace("name: ipmc2", "name: mine")
    mine = _write(tmp_path, "mine.yaml", src)
    m = materials.load(mine)
    cfg = _write(tmp_path, "run.yaml", "material: mine.yaml\n")
    cls = load_backend("sim")
    setup = BackendSetup(rate_hz=1.0 / DT, lab=LabConfig(), material=m, seed=1, source=str(cfg))
    scaled = materials.load("ipmc3")
    be = cls(setup, {"profile": "rig", "plant_material": "ipmc3"})
    assert be.material.name == "ipmc3" and be.effects.back_relaxation_fraction == 0.4 and be.effects.gain_knee_v == 3.0
    assert "ipmc3" in be.describe()
    # a path relative to the config file
    _write(tmp_path, "strip.yaml", materials.path_of("ipmc3").read_text())
    be2 = cls(setup, {"profile": "ideal", "plant_material": "strip.yaml"})
    assert be2.material.youngs_modulus_pa == scaled.youngs_modulus_pa
    with pytest.raises(ConfigError, match="run.yaml: sim.plant_material: material .ipmc9.") as info:
        cls(setup, {"plant_material": "ipmc9"})
    assert "\n" not in str(info.value)


def test_check_refuses_a_plant_material_that_does_not_load(tmp_path, capsys):
    from ieap_rt.cli import main

    base = "material: ipmc2\ncontroller: {type: pi}\nreference: {kind: step, amplitude_mm: 1.0}\nduration_s: 1\n"
    ok = _write(tmp_path, "ok.yaml", base + "sim: {profile: rig, plant_material: ipmc3}\n")
    assert main(["check", str(ok)]) == 0
    for bad, what in (("ipmc9", "material 'ipmc9'"), ("missing.yaml", "missing.yaml")):
        p = _write(tmp_path, "bad.yaml", base + f"sim: {{plant_material: {bad}}}\n")
        capsys.readouterr()
        assert main(["check", str(p)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "bad.yaml: sim.plant_material: " in err and what in err


def test_the_loop_with_a_relaxing_model_has_the_laser_loops_modes_the_error_and_the_filter():
    """Separation, on the full model with the relaxation (python-control's ZOH of the continuous
    series): the IEAP loop's eigenvalues are the laser loop's, the observer's error poles and the
    filter's e^(-dt/tau); no false 'marginally stable' note even at the largest b and tau taken."""
    from ieap_rt.design.interconnect import full_plant, interconnect

    m = materials.load("ipmc2")
    b, tau = 0.2, 10.0
    est = observer_estimator(m, DT, ObserverConfig(back_relaxation_fraction=b,
                                                    back_relaxation_tau_s=tau))
    ctrl = pi_controller()
    plant = full_plant(m, DT, (b, tau))
    ieap = interconnect(plant, ctrl, est=est.abcd, est_inputs=est.inputs, feedback="ieap").poles()[0]
    laser_only = interconnect(plant, ctrl, est=est.abcd, est_inputs=est.inputs, feedback="laser").poles()[0]
    n_est = est.A.shape[0]
    # the laser loop's own modes: the laser-feedback matrix minus the estimator's (it only listens there)
    own = list(laser_only)
    for z in np.linalg.eigvals(est.A):
        own.pop(int(np.argmin(np.abs(np.array(own) - z))))
    want = np.concatenate([own, est.error_poles, [np.exp(-DT / tau)]])
    assert ieap.size == want.size == len(own) + n_est
    got = list(ieap)
    for z in sorted(want, key=lambda z: -abs(z)):
        k = int(np.argmin(np.abs(np.array(got) - z)))
        assert abs(got[k] - z) < 1e-6, (z, got[k])
        got.pop(k)


def test_no_false_marginal_note_at_the_largest_relaxation_taken(tmp_path, monkeypatch):
    from ieap_rt.rt.setup import prepare

    monkeypatch.chdir(tmp_path)
    p = _write(tmp_path, "r.yaml", "material: ipmc2\nfeedback: ieap\ncontroller: {type: pi}\n"
               "estimator: {kind: observer, back_relaxation_fraction: 0.9, back_relaxation_tau_s: 600}\n"
               "reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}\nduration_s: 2\n")
    prep = prepare(load_experiment(p), sim=True, pacing="free", seed=1)
    assert not any("marginally stable" in n for n in prep.notes), prep.notes
