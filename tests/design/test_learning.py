"""The learning filter's design against independent truth.

- the convergence condition computed from frequency responses, Q (1 - gamma L P_p), is what a
  time-domain simulation of the same perturbed plant shows, period after period (python-control's
  interconnection simulated by scipy's dlsim), where it converges and where it diverges;
- the design's process sensitivities (the loop algebra of :mod:`ieap_rt.design.interconnect`) equal
  python-control's frequency responses of the same loops, with the laser and through the observer;
- the corner: below the resonance, learning converging over every plant of the set.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy.signal import dlsim

from ieap_rt import materials
from ieap_rt.design.learning import (
    Q_AT_RESONANCE,
    RHO_MAX,
    LearningFilter,
    design_learning,
    process_sensitivities,
    q_shape,
)
from ieap_rt.errors import DesignError
from ieap_rt.models import Perturbation
from ieap_rt.uncertainty import UncertaintySet

from runner._periodic import DT, closed_loop, pi_controller, plant, process_sensitivity  # tests/ is on sys.path

N = 1000  # one period of 1 Hz at 1 kHz
PERT = Perturbation(freq=0.9, gain=1.2, damping=0.7, slow_pole=0.8)


def _filter(corner_hz: float, gamma_model=None) -> LearningFilter:
    f = np.arange(N // 2 + 1) / (N * DT)
    q = q_shape(f, corner_hz)
    lv = np.zeros(f.size, complex)
    lv[q > 0] = 1.0 / process_sensitivity(plant("ipmc2"), pi_controller())(f[q > 0])
    return LearningFilter(N, 1.0 / DT, q, lv)


def _iterate(filt: LearningFilter, r: np.ndarray, gamma: float, steps: int, settle: int = 4) -> np.ndarray:
    """The error's DFT after each learning step (no latency): each table is played ``settle`` periods
    from the state the last one left, the last period's error is learned from."""
    sys = closed_loop(plant("ipmc2", PERT), pi_controller())
    ss = (np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C), np.asarray(sys.D), DT)
    x = np.zeros(ss[0].shape[0])
    d = np.zeros(N)
    out = []
    for _ in range(steps):
        w = np.tile(np.stack([r, d], axis=1), (settle, 1))
        _, y, xs = dlsim(ss, w, x0=x)
        x = ss[0] @ xs[-1] + ss[1] @ w[-1]
        e = r - y[-N:, 0]
        out.append(np.fft.rfft(e))
        d = filt.update(d, e, gamma)
    return np.array(out)


def test_the_contraction_is_what_the_simulation_shows():
    """Per harmonic the distance to the fixed point shrinks by Q (1 - gamma L P_p) each step: the ratio of
    successive differences of the simulated error's harmonic (the fixed point cancels)."""
    t = np.arange(N) / N
    r = 1e-3 * np.sin(2 * np.pi * t) + 0.2e-3 * np.sin(2 * np.pi * 5 * t + 0.3)
    filt = _filter(5.0)
    gamma = 0.5
    E = _iterate(filt, r, gamma, steps=6)
    P = process_sensitivity(plant("ipmc2", PERT), pi_controller())
    for q in (1, 5):  # 1 Hz: Q ~ 1; 5 Hz: at the corner, Q = 0.5
        pred = filt.q[q] * (1.0 - gamma * filt.inv[q] * P(np.array([q * 1.0]))[0])
        dE = np.diff(E[:, q])
        meas = dE[1:] / dE[:-1]
        np.testing.assert_allclose(meas, pred, rtol=2e-3)
        assert abs(pred) < 1


def test_where_the_condition_fails_the_simulation_diverges():
    """A filter that learns at 8 Hz, at this plant's resonance (7.8 Hz): |Q (1 - gamma L P_p)| > 1 there,
    and the simulated error's 8 Hz harmonic grows by that factor each step."""
    t = np.arange(N) / N
    r = 1e-3 * np.sin(2 * np.pi * t) + 1e-6 * np.sin(2 * np.pi * 8 * t)
    filt = _filter(40.0)  # Q ~ 1 up to 40 Hz: what the design never gives
    gamma = 0.5
    P = process_sensitivity(plant("ipmc2", PERT), pi_controller())
    pred = filt.q[8] * (1.0 - gamma * filt.inv[8] * P(np.array([8.0]))[0])
    assert abs(pred) > 1.1
    E = _iterate(filt, r, gamma, steps=7, settle=6)
    dE = np.diff(E[:, 8])
    np.testing.assert_allclose((dE[1:] / dE[:-1])[2:], pred, rtol=2e-3)  # once the resonance's transient has died
    assert abs(dE[-1]) > 1.1**4 * abs(dE[1])


def _design(feedback, uset, output="fb"):
    from ieap_rt.experiment_config import load_experiment
    from ieap_rt.rt.setup import prepare

    exp = load_experiment("configs/hinf_ipmc2.yaml" if feedback == "laser" else "configs/hinf_ipmc2_observer.yaml")
    cfg = exp.cfg
    prep = prepare(exp, sim=True, pacing="free", seed=1)
    art = prep.controller
    ctrl = (art.A, art.B, art.C, art.D)
    pm, ps = process_sensitivities(prep.material, ctrl, np.asarray(art.L).reshape(-1, 1), prep.estimator.abcd,
                                   prep.plan.est_inputs, feedback, uset, cfg.dt_s, output=output)
    return cfg, prep, ctrl, pm, ps


@pytest.mark.filterwarnings("ignore:Unused output")  # the plant's position row, not used with IEAP feedback
@pytest.mark.parametrize("feedback,output", [("laser", "fb"), ("ieap", "fb"), ("ieap", "y")])
def test_process_sensitivity_is_python_controls(feedback, output):
    """The loop u_ff -> fed-back position (or, learning from the laser with IEAP feedback, the tip position)
    of the design equals python-control's feedback of the same blocks."""
    from ieap_rt.models import NOMINAL, actuation_tf, perturbed_actuation_tf, sensor_actuation_ss

    uset = UncertaintySet(n_random=2)
    cfg, prep, ctrl, pm, ps = _design(feedback, uset, output)
    dt = cfg.dt_s
    m = prep.material
    K = ct.ss(*ctrl, dt, inputs=["e"], outputs=["ufb"])
    f = np.array([0.3, 1.0, 3.0, 7.0, 20.0])
    z = np.exp(2j * np.pi * f * dt)
    perts = [NOMINAL, *uset.plants()]
    want = []
    for p in perts:
        if feedback == "laser":
            G = ct.sample_system(ct.ss(actuation_tf(m, reduced=True) if p is NOMINAL else
                                       perturbed_actuation_tf(m, p, reduced=True)), dt, "zoh")
            sys = ct.feedback(G, ct.ss(*ctrl, dt))
        else:
            G = ct.sample_system(sensor_actuation_ss(m, p), dt, "zoh")
            G = ct.ss(G.A, G.B, G.C[:2], G.D[:2], dt, inputs=["u"], outputs=["y", "i"])
            obs = ct.ss(*prep.estimator.abcd, dt, inputs=["i", "u"], outputs=["est"])
            err = ct.summing_junction(["-est"], "e", dt=dt)
            tot = ct.summing_junction(["ufb", "uff"], "u", dt=dt)
            sys = ct.interconnect([G, obs, K, err, tot], inputs=["uff"], outputs=["est" if output == "fb" else "y"])
        want.append(np.asarray(sys(z)).ravel())
    # through the observer the loop has ~20 states, some within 1e-5 of z = 1: python-control's own
    # evaluation of it is good to ~1e-6
    tol = 1e-8 if feedback == "laser" else 1e-5
    np.testing.assert_allclose(pm(f), want[0], rtol=tol)
    np.testing.assert_allclose(ps(f), np.array(want[1:]), rtol=tol)


def test_the_corner_is_below_the_resonance_and_converges_over_the_set():
    uset = UncertaintySet(n_random=20)
    cfg, prep, ctrl, pm, ps = _design("laser", uset)
    res = uset.freq[0] * prep.material.natural_frequency_hz
    d = design_learning(pm, ps, nyquist_hz=cfg.rate_hz / 2, resonance_hz=res, gamma=0.5)
    assert d.chosen and 3.0 < d.corner_hz < res
    assert q_shape(np.array([res]), d.corner_hz)[0] <= Q_AT_RESONANCE
    assert d.worst_rho <= RHO_MAX and d.rho.shape == (len(uset.plants()),)
    # independently: |Q (1 - gamma P_p / P)| on a fine grid, every plant
    f = np.linspace(0.01, 10 * d.corner_hz, 4000)
    rho = np.max(q_shape(f, d.corner_hz) * np.abs(1 - 0.5 * ps(f) / pm(f)), axis=1)
    assert rho.max() < 1.0
    # a corner near the resonance is refused in one line, naming what fails
    with pytest.raises(DesignError, match=r"^learning: corner_hz 8 Hz does not make learning converge") as exc:
        design_learning(pm, ps, nyquist_hz=cfg.rate_hz / 2, resonance_hz=res, gamma=0.5, corner_hz=8.0)
    assert "\n" not in str(exc.value)
    with pytest.raises(DesignError, match="gain must be in"):
        design_learning(pm, ps, nyquist_hz=cfg.rate_hz / 2, resonance_hz=res, gamma=2.5)


def test_the_filter_of_a_period_is_zero_phase_and_learns_below_the_corner():
    cfg, prep, ctrl, pm, ps = _design("laser", UncertaintySet(n_random=0))
    d = design_learning(pm, ps, nyquist_hz=cfg.rate_hz / 2, resonance_hz=7.83, gamma=0.5)
    filt = d.filter(10_000, cfg.rate_hz)
    assert filt.q[0] == 0.0 and np.all(filt.q >= 0) and np.all(filt.q <= 1)
    assert filt.learned_hz.max() <= 10 * d.corner_hz
    # Q alone (no error) on a 1 Hz + 20 Hz table: each harmonic scaled by Q, its phase unchanged
    t = np.arange(10_000) / 10_000
    d1 = np.sin(2 * np.pi * t) + np.sin(2 * np.pi * 20 * t)
    out = filt.update(d1, np.zeros(10_000), 0.5)
    np.testing.assert_allclose(out, filt.q[1] * np.sin(2 * np.pi * t) + filt.q[20] * np.sin(2 * np.pi * 20 * t),
                               atol=1e-12)
    assert filt.q[1] > 0.999 and filt.q[20] < 1e-4
    with pytest.raises(ValueError, match="takes 10000 samples"):
        filt.update(d1[:10], np.zeros(10), 0.5)
    assert materials.load("ipmc2").natural_frequency_hz == 8.7


def test_the_curve_adds_the_cube_above_the_corner_only():
    """u = v + c (1 - Q)[v^3]: with the learning filter's Q per harmonic, the cube's part below the corner
    (the fundamental's) is left to the table, the mean is unchanged, and above Q's span all of the cube is
    added (checked against the cube's own spectrum, one harmonic at a time)."""
    from ieap_rt.design.learning import design_curve

    n, rate = 1000, 1000.0
    design, p_set = _curve_design([1.0])
    filt = design.filter(n, rate)
    t = np.arange(n) / n
    v = 2.0 * np.sin(2 * np.pi * 3 * t) + 0.2 * np.sin(2 * np.pi * 9 * t + 0.3)
    curve, why = design_curve(design, p_set, filt, v)
    assert curve is not None, why
    c = 0.05
    du = np.fft.rfft(curve.apply(v, c) - v)
    cube = np.fft.rfft(v ** 3)
    f = np.arange(n // 2 + 1) * rate / n
    for h in (3, 9, 15, 21, 27):
        k = int(round(h * n / rate))
        np.testing.assert_allclose(du[k], c * (1 - filt.q[k]) * cube[k], rtol=1e-9, atol=1e-9)
    assert abs(du[0]) < 1e-9  # the mean: the integral action's
    assert np.max(np.abs(du[(f > 50)])) <= 1e-9 * np.max(np.abs(cube))  # nothing the cube does not have
    assert curve.apply(v, 0.0) is not v and np.array_equal(curve.apply(v, 0.0), v)


def _single_pole(f):
    return 1.0 / (1.0 + 1j * np.asarray(f, float) / 5.0)


def _curve_design(ratio):
    """The table's learning filter (4 Hz corner) of a model, and a set whose plants are the model times
    ``ratio`` (one complex number per plant): what the curve's step is checked over."""
    from ieap_rt.design.learning import design_learning

    ratio = np.asarray(ratio, complex)
    design = design_learning(_single_pole, lambda f: _single_pole(f)[None, :], nyquist_hz=500.0, resonance_hz=40.0,
                             gamma=0.5, corner_hz=4.0)
    return design, (lambda f: ratio[:, None] * _single_pole(f)[None, :])


def test_the_curve_step_is_gauss_newton_on_the_set():
    """On a set whose plants are the model times r, a_p is r's real part (one plant: exactly); the step
    is 0.5 / max a_p, and the factor per period the largest root of the delayed step z^2 - z + mu a_p
    (each step on the newest c from the error of the c before it), below 1 on every plant."""
    from ieap_rt.design.learning import design_curve

    n, rate = 1000, 1000.0
    cycle = np.sin(2 * np.pi * 3 * np.arange(n) / n)  # 3 Hz: its cube's 9 Hz above the 4 Hz corner
    for ratio in ([1.0], [1.0, 1.5 * np.exp(0.5j), 0.6 * np.exp(-0.7j)], [2.5]):
        design, p_set = _curve_design(ratio)
        curve, why = design_curve(design, p_set, design.filter(n, rate), cycle)
        assert curve is not None, why
        a = np.real(np.asarray(ratio, complex))
        np.testing.assert_allclose(curve.a, a, rtol=1e-9)
        assert curve.mu == pytest.approx(0.5 / a.max())
        # the distance to the fixed point under x_{k+1} = x_k - mu a x_{k-1}, iterated: its decay per period
        worst = 0.0
        for ap in a:
            x = [1.0, 1.0]
            for _ in range(400):
                x.append(x[-1] - curve.mu * ap * x[-2])
            worst = max(worst, (abs(x[-1]) + abs(x[-2])) ** (1 / 400))
        assert curve.contraction == pytest.approx(worst, abs=0.01)
        assert curve.contraction < 1
    # a plant turned by more than 90 deg at the harmonics: no sure sign, no curve, the filter as it was
    design, p_set = _curve_design([1.0, np.exp(1.8j)])
    curve, why = design_curve(design, p_set, design.filter(n, rate), cycle)
    assert curve is None and "no sure sign" in why


def test_the_curve_is_learned_for_an_odd_cycle_only():
    from ieap_rt.design.learning import design_curve

    n, rate = 1000, 1000.0
    design, p_set = _curve_design([1.0])
    t = np.arange(n) / n
    table_filter = design.filter(n, rate)
    curve, why = design_curve(design, p_set, table_filter, np.sin(2 * np.pi * 3 * t) + 0.1 * np.cos(2 * np.pi * 6 * t))
    assert curve is None and "not odd" in why
    curve, why = design_curve(design, p_set, table_filter, np.sin(2 * np.pi * 3 * t))
    assert curve is not None, why


def test_a_curve_step_moves_c_to_cancel_a_cubic_harmonic():
    """One step on a plant equal to the model, from the exact error a missing predistortion makes: c moves
    by mu times it (Gauss-Newton on a linear problem)."""
    from ieap_rt.design.learning import design_curve

    n, rate = 1000, 1000.0
    design, p_set = _curve_design([1.0])
    t = np.arange(n) / n
    v = 2.0 * np.sin(2 * np.pi * 3 * t)
    curve, why = design_curve(design, p_set, design.filter(n, rate), v)
    assert curve is not None, why
    c_true = 0.03
    # the played table lacks c_true (1 - Q)[v^3], which the plant (the model) turns into -P times that
    f = np.arange(n // 2 + 1) * rate / n
    q = design.filter(n, rate).q
    e = np.fft.irfft(_single_pole(f) * c_true * np.where(f > 0, 1 - q, 0) * np.fft.rfft(v ** 3), n)
    assert curve.update(0.0, v, e) == pytest.approx(curve.mu * c_true, rel=1e-6)


def test_the_curve_is_not_learned_where_its_cube_is_the_tables():
    """A sine's cube holds its fundamental and its third harmonic only (sin^3 x = (3 sin x - sin 3x) / 4). On a
    4 Hz corner a 0.5 Hz sine's third harmonic, 1.5 Hz, is the table's (1 - Q = 3.9e-4): the curve is not
    learned there (its c would be seen through 1 / (1 - Q), noise and all, on a harmonic the table learns
    too); a 2 Hz sine's, 6 Hz (1 - Q = 0.96), is learned, from that harmonic alone."""
    from ieap_rt.design.learning import design_curve

    design, p_set = _curve_design([1.0])
    rate = 1000.0
    for f0, learned in ((0.5, False), (2.0, True)):
        n = int(rate / f0)
        filt = design.filter(n, rate)
        cycle = 1.5 * np.sin(2 * np.pi * np.arange(n) / n)
        curve, why = design_curve(design, p_set, filt, cycle)
        if not learned:
            assert curve is None and why.startswith("curve: not learned: the table's cube has nothing where"), why
            continue
        assert curve is not None, why
        q3 = 1.0 / (1.0 + (3 * f0 / 4.0) ** 8)
        assert 1 - q3 > 0.9
        assert np.flatnonzero(curve.p_bins).tolist() == [3]  # the third harmonic's bin, not the fundamental's


@pytest.mark.parametrize("gamma,advice", [(0.05, "raise"), (1.95, "lower")])
def test_a_gain_no_corner_can_help_says_which_way_to_move_it(gamma, advice):
    """On a set equal to the model (r = 1) a step leaves |1 - gamma| of the error wherever Q ~ 1: 0.95 for 0.05
    and for 1.95, above RHO_MAX whatever the corner. A too small gain was told to be lowered."""
    from ieap_rt.design.learning import design_learning
    from ieap_rt.errors import DesignError

    for corner in ((None, 4.0) if advice == "raise" else (None,)):  # a given corner's own line otherwise
        with pytest.raises(DesignError) as exc:
            design_learning(_single_pole, lambda f: _single_pole(f)[None, :], nyquist_hz=500.0, resonance_hz=40.0,
                            gamma=gamma, corner_hz=corner)
        msg = str(exc.value)
        assert f"{advice} feedforward.learning_gain" in msg and "\n" not in msg, msg
        assert ("raise" if advice == "lower" else "lower") + " feedforward.learning_gain" not in msg, msg
