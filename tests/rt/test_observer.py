"""The observer estimator: in the loop against an offline simulation of the same discrete
interconnection, bias rejection, a held step with drift, the estimate-error watchdog, setup checks."""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np
import pytest

from ieap_rt import materials
from ieap_rt.design.estimators.observer import ObserverConfig, kalman_gain, observer_estimator, observer_model
from ieap_rt.errors import ConfigError, DesignError
from ieap_rt.experiment_config import load_experiment
from ieap_rt.references import ReferenceConfig
from ieap_rt.rt.loop import END_ESTIMATE, END_FINISH, END_SATURATION, build_loop, run_plan
from ieap_rt.shm.ring import CH, FLAG_WATCHDOG, Ring

from ._plans import DT, IDEAL, make_plan, make_sim, observer_loop_dlsim

OBS = ObserverConfig()


def observer_plan(material, **kw):
    m = materials.load(material)
    est = observer_estimator(m, DT, OBS)
    return make_plan(material, feedback="ieap", est=est.abcd, est_inputs=est.inputs, **kw)


class Biased:
    """The real sim backend with a sensor bias current added from sample ``k0`` on (a test harness
    that plays the electrometer's offset: raw[1] is the amplifier's volts)."""

    def __init__(self, be, bias_a, v_per_a, k0=0):
        self.be, self.k, self.k0 = be, 0, k0
        self.dv = bias_a * v_per_a
        self.raw = [0.0, 0.0, 0.0]

    def read(self):
        r = self.be.read()
        self.raw[0], self.raw[1], self.raw[2] = r[0], r[1] + (self.dv if self.k >= self.k0 else 0.0), r[2]
        self.k += 1
        return self.raw

    def write(self, v):
        self.be.write(v)

    def wait(self):
        return False


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
def test_observer_loop_matches_dlsim_of_the_interconnection(material):
    """Noise, drift and quantization off: the generated loop equals scipy's dlsim of the discrete
    interconnection plant -> observer(i, u) -> controller, assembled by python-control."""
    n = 4000
    ref = ReferenceConfig(kind="sine", amplitude_mm=0.3, frequency_hz=2.0, start_s=0.0)
    m, lab, plan = observer_plan(material, n=n, ref=ref, laser_range_m=None)
    be = make_sim(m, lab, **IDEAL)
    ring = Ring(n + 256)
    fn, src = build_loop(plan)
    end, k, *_ = run_plan(fn, plan, be, ring)
    assert end == END_FINISH and k == n
    rec = ring.data[:n]
    assert np.max(np.abs(rec[:, CH["u_v"]])) < 3.5, "test must stay out of saturation"
    # the applied voltage drives the observer's state update, after the write
    assert "(us)" in src[src.index("write("):]

    n -= plan.ramp_n  # a completed run's last ramp_n samples ramp to 0 V; compare the closed loop before
    rec = rec[:n]
    y = observer_loop_dlsim(plan, be, n)
    for j, ch in enumerate(("laser_m", "est_m", "u_v")):
        got, want = rec[:, CH[ch]], y[:, j]
        scale = np.max(np.abs(want))
        assert scale > 0
        assert np.max(np.abs(got - want)) <= 1e-9 * scale, ch


def test_constant_sensor_bias_is_rejected_in_steady_state():
    """A constant bias current (here 100 pA: the current of ~0.5 mm/s of motion on ipmc2) leaves no
    steady estimate error with the observer; the inverse's leaky integrator turns it into an offset."""
    n = 100_000  # 10 s
    bias = 1e-10
    ref = ReferenceConfig(kind="step", amplitude_mm=0.5, start_s=0.01)
    tail = slice(n - 10_000, n - 200)  # before the completed run's closing ramp to 0 V
    m, lab, plan = observer_plan("ipmc2", n=n, ref=ref, laser_range_m=None)
    be = Biased(make_sim(m, lab, **IDEAL), bias, lab.sensor_amp_gain_v_per_a)
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    assert run_plan(fn, plan, be, ring)[0] == END_FINISH
    d = ring.data[tail, CH["est_m"]] - ring.data[tail, CH["laser_m"]]
    assert np.max(np.abs(d)) < 1e-9, "observer: bias rejected to < 1 nm"
    assert np.max(np.abs(ring.data[tail, CH["laser_m"]] - 0.5e-3)) < 1e-9, "the tip holds the reference"
    # the same bias through the inverse (laser feedback so that it runs to the end): a steady offset
    _, _, inv = make_plan("ipmc2", n=n, ref=ref, laser_range_m=None)
    be = Biased(make_sim(m, lab, **IDEAL), bias, lab.sensor_amp_gain_v_per_a)
    ring2 = Ring(n + 256)
    fn2, _ = build_loop(inv)
    run_plan(fn2, inv, be, ring2)
    d_inv = ring2.data[tail, CH["est_m"]] - ring2.data[tail, CH["laser_m"]]
    assert np.min(np.abs(d_inv)) > 1e-5, "the inverse's estimate is off by > 10 um"


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
def test_held_step_with_drift_holds(material):
    """1 mm held for 15 s with IEAP feedback, the sim's drift, noise and quantization on: the observer
    holds (a plain PI here, slower than the shipped controllers: tip within 10 % from 5 s to the end,
    no trip); the inverse on the same plan runs to the limit."""
    from ._plans import pi_controller

    n = 150_000
    ref = ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=0.5)
    ctrl = pi_controller(kp=100.0, ki=2000.0) if material == "cpc1" else pi_controller()
    m, lab, plan = observer_plan(material, n=n, ref=ref, ctrl=ctrl, sat_window=10_000, u_max_v=3.5)
    be = make_sim(m, lab, seed=3)  # drift: the sim's per-material default
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    end, k, *_ = run_plan(fn, plan, be, ring)
    assert end == END_FINISH and k == n
    t = ring.data[:n, CH["t_s"]]
    x = ring.data[:n, CH["laser_m"]]
    assert np.max(np.abs(x[(t >= 5.0) & (t < (n - plan.ramp_n) * DT)] - 1e-3)) <= 0.1e-3
    if material == "ipmc2":  # the inverse forgets the deflection and saturates (the 3.7-3.9 s)
        _, _, inv = make_plan(material, feedback="ieap", n=n, ref=ref, ctrl=ctrl, sat_window=10_000)
        ring2 = Ring(n + 256)
        fn2, _ = build_loop(inv)
        assert run_plan(fn2, inv, make_sim(m, lab, seed=3), ring2)[0] == END_SATURATION


def test_estimate_error_watchdog_trips_and_ends_at_zero_volts():
    n = 50_000
    ref = ReferenceConfig(kind="step", amplitude_mm=0.5, start_s=0.01)
    m, lab, plan = observer_plan("ipmc2", n=n, ref=ref, est_error_max_m=0.05e-3)
    k0 = 20_000
    be = Biased(make_sim(m, lab, **IDEAL), 2e-9, lab.sensor_amp_gain_v_per_a, k0=k0)  # a sudden 2 nA
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    end, k, trip_k, *_ = run_plan(fn, plan, be, ring)
    assert end == END_ESTIMATE
    assert k0 <= trip_k < k0 + 2000
    d = ring.data[:trip_k, CH["est_m"]] - ring.data[:trip_k, CH["laser_m"]]
    assert np.max(np.abs(d)) <= 0.05e-3
    assert abs(ring.data[trip_k, CH["est_m"]] - ring.data[trip_k, CH["laser_m"]]) > 0.05e-3
    assert ring.data[k - 1, CH["u_v"]] == 0.0
    assert int(ring.data[k - 1, CH["flags"]]) & FLAG_WATCHDOG
    assert k == trip_k + plan.ramp_n


def test_actuator_zero_drift_state_is_unobservable():
    """Why the observer has no actuator zero-drift state: H(0) = 0, the current cannot see it."""
    m = materials.load("ipmc2")
    mod = observer_model(m, DT, 0.01, 1e-13, 5e-14, zero_drift_v_per_sqrt_s=1e-3)
    n = mod.A.shape[0]
    obs = np.vstack([mod.Ci @ np.linalg.matrix_power(mod.A, k) for k in range(n)])
    # PBH at z = 1: the zero-drift direction (plant at its new rest, drift d) makes no current
    d = np.zeros(n)
    d[-1] = 1.0
    d[:-2] = np.linalg.solve(np.eye(n - 2) - mod.A[:-2, :-2], mod.A[:-2, -1])
    assert np.allclose(mod.A @ d, d) and abs((mod.Ci @ d).item()) < 1e-9 * np.abs(mod.Ci).max()
    try:
        _P, M = kalman_gain(mod)
    except DesignError:
        return
    radius = np.max(np.abs(np.linalg.eigvals(mod.A @ (np.eye(n) - M @ mod.Ci))))
    assert radius > 1.0 - 1e-9, "the undetectable mode stays on the unit circle"
    assert obs.shape[0] == n


def _cfg(tmp_path, material, controller, estimator, extra=""):
    p = tmp_path / f"{controller}_{material}_{estimator}.yaml"
    p.write_text(f"material: {material}\nfeedback: ieap\ncontroller: {{type: {controller}}}\n"
                 f"estimator: {{kind: {estimator}}}\nreference: {{kind: step, amplitude_mm: 1.0, start_s: 0.5}}\n"
                 f"duration_s: 15\n{extra}")
    return p


def test_hinf_ieap_on_cpc1_is_accepted_with_the_observer(tmp_path, monkeypatch):
    from ieap_rt.rt.setup import prepare

    monkeypatch.chdir(tmp_path)
    prep = prepare(load_experiment(_cfg(tmp_path, "cpc1", "hinf", "observer")), sim=True, pacing="free", seed=1)
    assert prep.plan.est_inputs == ("sensor", "u_applied")
    assert not any("forgets a static deflection" in n for n in prep.notes), "the hold note is the inverse's"
    with pytest.raises(DesignError, match="does not stabilize the loop through the position estimator"):
        prepare(load_experiment(_cfg(tmp_path, "cpc1", "hinf", "inverse")), sim=True, pacing="free", seed=1)


def test_unknown_estimator_kind_is_one_line(tmp_path):
    p = _cfg(tmp_path, "ipmc2", "pi", "kalmann")
    with pytest.raises(ConfigError) as info:
        load_experiment(p)
    msg = str(info.value)
    assert msg == f"{p}: estimator.kind: must be one of inverse, observer, got 'kalmann'"


def test_estimate_error_watchdog_key_is_checked(tmp_path):
    p = _cfg(tmp_path, "ipmc2", "pi", "observer", "watchdog: {estimate_error_mm: -1}\n")
    with pytest.raises(ConfigError, match=r"watchdog\.estimate_error_mm: must be > 0"):
        load_experiment(p)


def _slowest_s(z):
    return -DT / np.log(np.max(np.abs(z)))


def _laser_loop_slowest_s(material, art):
    """The laser loop's slowest mode, closed by python-control on the actuation model's transfer
    function G (its own realization, not the setup's state space)."""
    from ieap_rt.models import actuation_tf

    Pd = ct.sample_system(ct.ss(actuation_tf(materials.load(material))), DT, method="zoh")
    K = ct.ss(np.asarray(art.A), np.asarray(art.B), np.asarray(art.C), np.asarray(art.D), DT)
    return _slowest_s(ct.poles(ct.feedback(Pd * K, 1)))


@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
def test_observer_error_is_tuned_faster_than_the_control_loop(material, tmp_path, monkeypatch):
    """model_noise null: the largest grid value whose error dynamics beat the loop's slowest mode."""
    from ieap_rt.design.estimators.observer import MODEL_NOISE_GRID
    from ieap_rt.rt.setup import prepare

    monkeypatch.chdir(tmp_path)
    exp = load_experiment(Path(__file__).resolve().parents[2] / "configs" / f"hinf_{material}_observer.yaml")
    prep = prepare(exp, sim=True, pacing="free", seed=1)
    tau_c = _laser_loop_slowest_s(material, prep.controller)
    tau_e = _slowest_s(np.linalg.eigvals(prep.estimator.A))
    assert tau_e < tau_c
    chosen = [n for n in prep.notes if "chosen" in n]
    assert len(chosen) == 1
    q = float(chosen[0].split("model_noise_v_per_sqrt_hz ")[1].split()[0])
    for g in (g for g in MODEL_NOISE_GRID if g > q * 1.01):  # every value up (more weight on the sensor) is too slow
        est = observer_estimator(materials.load(material), DT, ObserverConfig(model_noise_v_per_sqrt_hz=g))
        assert _slowest_s(est.error_poles) >= tau_c, g
    # the run file's config is the resolved one: the chosen value, and the same filter from it
    assert prep.cfg.estimator.model_noise_v_per_sqrt_hz == pytest.approx(q, rel=1e-2)
    again = prepare(prep.experiment, sim=True, pacing="free", seed=1)
    assert np.array_equal(again.estimator.A, prep.estimator.A)
    assert not any("chosen" in n for n in again.notes)


def test_observer_slower_than_the_loop_is_refused_naming_the_key(tmp_path, monkeypatch):
    from ieap_rt.rt.setup import prepare

    monkeypatch.chdir(tmp_path)
    p = _cfg(tmp_path, "ipmc3", "pi", "observer").read_text().replace(
        "kind: observer", "kind: observer, model_noise_v_per_sqrt_hz: 0.03")
    (tmp_path / "c.yaml").write_text(p)
    with pytest.raises(DesignError) as info:
        prepare(load_experiment(tmp_path / "c.yaml"), sim=True, pacing="free", seed=1)
    msg = str(info.value)
    assert "estimator.model_noise_v_per_sqrt_hz: with 0.03" in msg and "\n" not in msg
    assert "not faster than the control loop's slowest mode" in msg


def test_observer_that_cannot_beat_the_loop_is_refused_unless_accepted(tmp_path, monkeypatch):
    """cpc1 with PI: the model's slow pole keeps the error >= 0.86 s, the PI loop's slowest mode is
    ~0.54 s; refused, unless the config accepts a slower observer explicitly."""
    from ieap_rt.rt.setup import prepare

    monkeypatch.chdir(tmp_path)
    with pytest.raises(DesignError, match=r"set estimator\.max_error_time_constant_s above it"):
        prepare(load_experiment(_cfg(tmp_path, "cpc1", "pi", "observer")), sim=True, pacing="free", seed=1)
    p = _cfg(tmp_path, "cpc1", "pi", "observer").read_text().replace(
        "kind: observer", "kind: observer, max_error_time_constant_s: 1.0")
    (tmp_path / "c.yaml").write_text(p)
    prep = prepare(load_experiment(tmp_path / "c.yaml"), sim=True, pacing="free", seed=1)
    tau_e = _slowest_s(np.linalg.eigvals(prep.estimator.A))
    assert _laser_loop_slowest_s("cpc1", prep.controller) < tau_e < 1.0
    assert prep.cfg.estimator.model_noise_v_per_sqrt_hz == 0.01  # the fastest the grid has for cpc1
    note, = [n for n in prep.notes if n.startswith("observer:")]
    assert "accepted by estimator.max_error_time_constant_s (1 s)" in note


def test_a_looser_acceptance_does_not_make_the_chosen_observer_slower(tmp_path, monkeypatch):
    """max_error_time_constant_s above the loop only accepts; the model noise still aims at the loop."""
    from ieap_rt.rt.setup import prepare

    monkeypatch.chdir(tmp_path)
    plain = prepare(load_experiment(_cfg(tmp_path, "ipmc3", "pi", "observer")), sim=True, pacing="free", seed=1)
    p = tmp_path / "c.yaml"
    p.write_text(_cfg(tmp_path, "ipmc3", "pi", "observer").read_text().replace(
        "kind: observer", "kind: observer, max_error_time_constant_s: 1.0"))
    loose = prepare(load_experiment(p), sim=True, pacing="free", seed=1)
    assert np.array_equal(loose.estimator.A, plain.estimator.A)
    assert loose.cfg.estimator.model_noise_v_per_sqrt_hz == plain.cfg.estimator.model_noise_v_per_sqrt_hz


@pytest.mark.parametrize("key", ["sensor_noise_a", "model_noise_v_per_sqrt_hz", "bias_drift_a_per_sqrt_s"])
@pytest.mark.parametrize("value", ["1.0e-300", "1.0e-170"])
def test_noise_intensities_whose_covariance_underflows_are_one_line_naming_the_key(key, value, tmp_path, monkeypatch):
    """The program decides, before any solver runs: a covariance below the floor (1e-300 squared is 0
    in doubles; 1e-170 squared is a subnormal) is refused naming the key, on every CPU alike."""
    import scipy.linalg

    from ieap_rt.rt.setup import prepare

    def no_solver(*args, **kwargs):
        raise AssertionError("the Riccati solver must not be reached")

    monkeypatch.setattr(scipy.linalg, "solve_discrete_are", no_solver)  # imported from there where it runs
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "c.yaml"
    p.write_text(_cfg(tmp_path, "ipmc3", "pi", "observer").read_text().replace(
        "kind: observer", f"kind: observer, {key}: {value}"))
    with pytest.raises(DesignError) as info:
        prepare(load_experiment(p), sim=True, pacing="free", seed=1)
    msg = str(info.value)
    assert msg.startswith(f"{p}: estimator.{key}: {float(value):g} gives a covariance that underflows")
    assert "\n" not in msg


@pytest.mark.parametrize("key", ["model_noise_v_per_sqrt_hz", "bias_drift_a_per_sqrt_s", "sensor_noise_a"])
def test_noise_intensities_beyond_any_physical_value_are_refused_at_load(key, tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(_cfg(tmp_path, "ipmc2", "pi", "observer").read_text().replace(
        "kind: observer", f"kind: observer, {key}: 1.0e+300"))
    with pytest.raises(ConfigError, match=rf"estimator\.{key}: must be <="):
        load_experiment(p)


def test_with_laser_feedback_the_observer_is_only_recorded_and_not_held_to_the_loop(tmp_path, monkeypatch):
    """The bound is about IEAP feedback: with the laser in the loop a slow observer only logs an estimate."""
    from ieap_rt.rt.setup import prepare

    monkeypatch.chdir(tmp_path)
    p = tmp_path / "c.yaml"
    p.write_text(_cfg(tmp_path, "ipmc3", "pi", "observer").read_text().replace(
        "kind: observer", "kind: observer, model_noise_v_per_sqrt_hz: 0.03").replace("feedback: ieap", "feedback: laser"))
    prep = prepare(load_experiment(p), sim=True, pacing="free", seed=1)
    assert _slowest_s(np.linalg.eigvals(prep.estimator.A)) > 1.0  # slower than any loop here, and accepted
    assert not any(n.startswith("observer:") for n in prep.notes)
