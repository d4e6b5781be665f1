"""Setup refuses a loop that the model says is unstable (e.g. IEAP feedback on cpc1)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ieap_rt.errors import DesignError
from ieap_rt.experiment_config import load_experiment
from ieap_rt.rt.setup import prepare


def _cfg(tmp_path, material, controller, feedback, estimator="inverse"):
    """The paper's inverse sensing model unless said (IEAP feedback's default is the observer)."""
    p = tmp_path / f"{controller}_{feedback}_{material}.yaml"
    p.write_text(f"material: {material}\nfeedback: {feedback}\ncontroller: {{type: {controller}}}\n"
                 "reference: {kind: sine, amplitude_mm: 0.5, frequency_hz: 1.0}\n"
                 + ("" if estimator is None else f"estimator: {{kind: {estimator}}}\n"))
    return load_experiment(p)


def test_ieap_feedback_defaults_to_the_observer_which_runs_hinf_on_cpc1(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(tmp_path, "cpc1", "hinf", "ieap", estimator=None)
    assert cfg.cfg.estimator.kind == "observer"
    assert _cfg(tmp_path, "cpc1", "hinf", "laser", estimator=None).cfg.estimator.kind == "inverse"
    prep = prepare(cfg, sim=True, pacing="free", seed=1)  # the inverse's refusal below does not happen
    assert prep.plan.est_inputs == ("sensor", "u_applied")


def test_fast_controller_with_ieap_feedback_on_cpc1_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = _cfg(tmp_path, "cpc1", "hinf", "ieap")
    with pytest.raises(DesignError, match=r"does not stabilize the loop through the position estimator.*max \|z\| = 1\.000"):
        prepare(cfg, sim=True, pacing="free", seed=1)


def test_refusal_agrees_with_the_loop_itself(tmp_path, monkeypatch):
    """The same controller run anyway (laser feedback setup, then IEAP plan) diverges on the ideal plant."""
    from ieap_rt.rt.loop import build_loop, run_plan
    from ieap_rt.shm.ring import CH, Ring

    from ._plans import IDEAL, make_sim

    monkeypatch.chdir(tmp_path)
    laser = prepare(_cfg(tmp_path, "cpc1", "hinf", "laser"), sim=True, pacing="free", seed=1)
    n = 30_000
    plan = dataclasses.replace(laser.plan, feedback="ieap", n_samples=n, u_max_v=1e30, sat_window=10**9,
                               laser_range_m=None)
    be = make_sim(laser.material, laser.cfg.lab, **IDEAL)
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    run_plan(fn, plan, be, ring)
    u = np.abs(ring.data[:n, CH["u_v"]])
    # |z| = 1.00078 per sample: e-fold every ~1300 samples
    assert u[20000:22000].max() > 1e3 * u[2000:4000].max(), "the loop grows, as the radius > 1 says"


@pytest.mark.parametrize("material", ["ipmc2", "ipmc3"])
def test_hinf_with_ieap_feedback_is_accepted_where_stable(tmp_path, monkeypatch, material):
    monkeypatch.chdir(tmp_path)
    prepare(_cfg(tmp_path, material, "hinf", "ieap"), sim=True, pacing="free", seed=1)  # does not raise


def test_pi_with_ieap_feedback_is_marginal_and_says_so(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    prep = prepare(_cfg(tmp_path, "ipmc2", "pi", "ieap"), sim=True, pacing="free", seed=1)
    assert len(prep.notes) == 1 and "marginally stable" in prep.notes[0]


def _step_cfg(tmp_path, feedback, duration_s, kind="step"):
    p = tmp_path / f"hold_{feedback}_{kind}.yaml"
    ref = ("{kind: step, amplitude_mm: 1.0, start_s: 0.5}" if kind == "step"
           else "{kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0}")
    p.write_text(f"material: ipmc2\nfeedback: {feedback}\ncontroller: {{type: hinf}}\nreference: {ref}\n"
                 f"duration_s: {duration_s}\nestimator: {{kind: inverse}}\n")
    return load_experiment(p)


def test_ieap_feedback_holding_a_step_says_when_it_saturates(tmp_path, monkeypatch):
    """The note's time agrees with the loop run on the simulated plant (ideal sensor, no drift)."""
    from ieap_rt.rt.loop import build_loop, run_plan
    from ieap_rt.shm.ring import CH, Ring
    from ieap_rt.design.loopchecks import ieap_hold_s

    from ._plans import IDEAL, make_sim

    monkeypatch.chdir(tmp_path)
    prep = prepare(_step_cfg(tmp_path, "ieap", 8.0), sim=True, pacing="free", seed=1)
    hold = ieap_hold_s(prep.material, prep.cfg)
    assert hold is not None and 3.0 < hold < 5.0
    assert len(prep.notes) == 1 and "forgets a static deflection" in prep.notes[0] and f"{hold:.1f} s" in prep.notes[0]
    n = prep.plan.n_samples
    plan = dataclasses.replace(prep.plan, sat_window=10**9)  # run on through the limit
    be = make_sim(prep.material, prep.cfg.lab, **IDEAL)
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    run_plan(fn, plan, be, ring)
    u = np.abs(ring.data[:n, CH["u_v"]])
    first = np.flatnonzero(u >= 3.5 * (1 - 1e-9))[0] * prep.cfg.dt_s
    assert first - 0.5 == pytest.approx(hold, rel=0.05)
    # laser feedback holds it; a sine is not a held level; a short run ends first: no note
    for cfg in (_step_cfg(tmp_path, "laser", 8.0), _step_cfg(tmp_path, "ieap", 8.0, "sine"), _step_cfg(tmp_path, "ieap", 3.0)):
        assert not any("static deflection" in x for x in prepare(cfg, sim=True, pacing="free", seed=1).notes)
