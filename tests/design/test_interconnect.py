"""The loop's interconnection against python-control and scipy (independent truth).

python-control builds the same loop from named blocks (``tests/loop_truth.py``: plant, estimator,
prefilter, controller, the error and command sums, the feedforward added before the limit) and
``scipy.signal.dlsim`` simulates it; with the limit, python-control simulates the loop with the
saturation as a static nonlinear block feeding d = u_sat - u back to the controller's anti-windup
input (``control.input_output_response``). :mod:`ieap_rt.design.interconnect` must agree with both,
for one loop and batched over perturbed plants.
"""

from __future__ import annotations

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest
from scipy.signal import dlsim

import loop_truth

from ieap_rt.design import interconnect as ic
from ieap_rt.design.discretize import DiscreteSS
from ieap_rt.design.estimators.inverse import inverse_estimator
from ieap_rt.materials import load as load_material
from ieap_rt.metrics import settling_times, step_metrics
from ieap_rt.models import Perturbation, perturbed_actuation_tf
from ieap_rt.uncertainty import UncertaintySet

DT = 1e-3  # coarse enough for python-control's sample-by-sample nonlinear simulation
N_SAMPLES = 600


def _d(sys: ct.StateSpace) -> DiscreteSS:
    return DiscreteSS(*(np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D)), DT)


def controller() -> DiscreteSS:
    """A PI with a lead (2 states), Tustin."""
    s = ct.tf("s")
    K = 500.0 * (1 + 10.0 / s) * (s / 30.0 + 1) / (s / 120.0 + 1)
    return _d(ct.sample_system(ct.ss(K), DT, "tustin"))


def aw_gain(ctrl: DiscreteSS) -> np.ndarray:
    """An anti-windup gain with A - L C Schur-stable (the controller's modes while saturated)."""
    return 0.05 * np.linalg.solve(ctrl.C @ ctrl.C.T, ctrl.C).T


def prefilter() -> DiscreteSS:
    s = ct.tf("s")
    return _d(ct.sample_system(ct.ss(1 / (s / 25.0 + 1) ** 2), DT, "tustin"))


def observer_like(n_e: int = 3, seed: int = 4) -> DiscreteSS:
    """Some stable 2-input estimator [sensor, u_applied] -> estimate, no feedthrough of u_applied."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n_e, n_e)))
    A = Q @ np.diag(rng.uniform(0.3, 0.95, n_e)) @ Q.T
    B = rng.standard_normal((n_e, 2)) * np.array([1e4, 1e-4])
    C = rng.standard_normal((1, n_e)) * 1e-4
    D = np.array([[0.3, 0.0]])
    return DiscreteSS(A, B, C, D, DT)


def pc_loop(plant, ctrl, **kw):
    return loop_truth.pc_loop(plant, ctrl, DT, **kw)


def inputs(n: int = N_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * DT
    r = 1e-3 * np.sin(2 * np.pi * 1.0 * t) + 0.4e-3 * (t > 0.2)
    u_ff = 0.8 * np.sin(2 * np.pi * 3.0 * t)
    return r, u_ff


def assert_close(got, want, rel=1e-9):
    scale = np.max(np.abs(want))
    assert scale > 0
    assert np.max(np.abs(got - want)) <= rel * scale


@pytest.mark.parametrize("feedback, est_inputs, with_pre", [
    ("laser", None, False),
    ("laser", None, True),
    ("ieap", ("sensor",), False),
    ("ieap", ("sensor", "u_applied"), True),
    ("laser", ("u_applied", "sensor"), True),
])
def test_linear_loop_matches_python_control(feedback, est_inputs, with_pre):
    m = load_material("ipmc2")
    plant = ic.full_plant(m, DT)
    ctrl = controller()
    pre = prefilter() if with_pre else None
    est = None
    if est_inputs == ("sensor",):
        est = inverse_estimator(m, DT, SimpleNamespace(leak_hz=0.02, discretization="zoh"))
    elif est_inputs is not None:
        e = observer_like()
        cols = [("sensor", "u_applied").index(k) for k in est_inputs]
        est = DiscreteSS(e.A, e.B[:, cols], e.C, e.D[:, cols], DT)
    outs = ("y", "u", "est") if est is not None else ("y", "u")
    loop = ic.interconnect(plant, ctrl, est=est, est_inputs=est_inputs or ("sensor",), feedback=feedback, pre=pre)
    truth = pc_loop(plant, ctrl, est=est, est_inputs=est_inputs or ("sensor",), feedback=feedback, pre=pre,
                    outputs=outs)
    r, u_ff = inputs()
    _, want, _ = dlsim((truth.A, truth.B, truth.C, truth.D, DT), np.column_stack([r, u_ff]))
    got = ic.simulate(loop, r, u_ff, outputs=outs)
    for j, o in enumerate(outs):
        assert_close(got[o], want[:, j])
    # the matrices themselves: the same system (dlsim of Loop.ss) and the same poles
    _, mine, _ = dlsim((*loop.ss(outputs=outs), DT), np.column_stack([r, u_ff]))
    assert_close(mine, want)
    # (the prefilter's double pole splits by ~sqrt(eps) in either eigensolver)
    assert np.allclose(np.sort_complex(loop.poles()[0]), np.sort_complex(truth.poles()), rtol=0, atol=1e-6)
    assert loop.radius()[0] == pytest.approx(np.max(np.abs(truth.poles())), rel=1e-9)


@pytest.mark.parametrize("with_ff, feedback", [(False, "laser"), (True, "laser"), (True, "ieap")])
def test_limited_loop_matches_python_control(with_ff, feedback):
    """The saturated loop with the anti-windup term, feedforward before the limit, and an estimator
    (reading the applied, limited voltage; with IEAP feedback the inverse sensing model)."""
    m = load_material("ipmc2")
    plant = ic.full_plant(m, DT)
    ctrl = controller()
    L = aw_gain(ctrl)
    pre = prefilter()
    if feedback == "laser":
        e, est_inputs = observer_like(), ("sensor", "u_applied")
    else:
        e, est_inputs = inverse_estimator(m, DT, SimpleNamespace(leak_hz=0.02, discretization="zoh")), ("sensor",)
    r, u_ff = inputs()
    r = 4 * r  # far beyond what 1.2 V holds: the limit is reached, often
    u_ff = u_ff if with_ff else None
    loop = ic.interconnect(plant, ctrl, L=L, est=e, est_inputs=est_inputs, feedback=feedback, pre=pre)
    assert loop.radius()[0] < 1 + 1e-9  # IEAP: the integrator sees no DC through the sensor (z = 1)
    truth = pc_loop(plant, ctrl, est=e, est_inputs=est_inputs, feedback=feedback, pre=pre, L=L,
                    u_max=1.2, outputs=("y", "u", "est", "u_sat"))
    T = np.arange(N_SAMPLES) * DT
    U = np.vstack([r, np.zeros_like(r) if u_ff is None else u_ff])
    want = ct.input_output_response(truth, T, U).outputs
    got = ic.simulate(loop, r, u_ff, u_max_v=1.2, outputs=("y", "u", "est", "u_sat"), block=64)
    assert np.mean(np.abs(got["u"]) > 1.2) > 0.1, "the test must saturate"
    for j, o in enumerate(("y", "u", "est", "u_sat")):
        assert_close(got[o], want[j])
    assert got.u_peak_v == pytest.approx(1.2)
    # the other tests' fast truth (the loop cut open at the limit, closed by the plain recursion) is
    # python-control's nonlinear simulation too
    cut = loop_truth.open_limit(plant, ctrl, DT, est=e, est_inputs=est_inputs, feedback=feedback, pre=pre, L=L,
                                outputs=("y", "est", "u_sat"))
    fast = loop_truth.limited_response([cut], r, 1.2, u_ff)[:, 0]
    for j, row in ((0, 1), (1, 0), (2, 2), (3, 3)):
        assert_close(fast[:, row], want[j])


def perts() -> list[Perturbation]:
    return UncertaintySet(n_random=5, seed=3).plants()[::7]


def test_perturbed_plants_are_the_zoh_of_the_perturbed_models():
    m = load_material("ipmc2")
    ps = perts()
    plants = ic.perturbed_plants(m, ps, DT)
    u = np.sin(np.arange(300) * 0.05)
    for i, p in enumerate(ps):
        Gd = ct.sample_system(ct.ss(perturbed_actuation_tf(m, p)), DT, method="zoh")
        _, want, _ = dlsim((Gd.A, Gd.B, Gd.C, Gd.D, DT), u)
        _, got, _ = dlsim((plants.A[i], plants.B[i], plants.C[i], np.zeros((1, 1)), DT), u)
        assert_close(got[:, 0], want[:, 0], rel=1e-8)


@pytest.mark.parametrize("u_max", [np.inf, 1.0])
def test_batched_over_plants_matches_each_loop_alone(u_max):
    """Batched over plants (shared and per-plant input sequences): each column is python-control's
    loop of that plant."""
    m = load_material("ipmc2")
    ps = perts()
    plants = ic.perturbed_plants(m, ps, DT)
    ctrl, pre = controller(), prefilter()
    L = aw_gain(ctrl)
    loop = ic.interconnect(plants, ctrl, L=L, pre=pre)
    assert loop.batched and loop.n == len(ps)
    r, u_ff = inputs(400)
    shift = np.linspace(0.5, 1.5, len(ps))
    got = {pp: ic.simulate(loop, 3 * r, np.outer(u_ff, shift) if pp else u_ff, u_max_v=u_max, outputs=("y", "u"),
                           block=50) for pp in (False, True)}
    for i in range(len(ps)):
        one = DiscreteSS(plants.A[i], plants.B[i], plants.C[i], np.zeros((1, 1)), DT)
        truth = pc_loop(one, ctrl, pre=pre, L=L, u_max=None if np.isinf(u_max) else u_max, outputs=("y", "u"))
        for per_plant in (False, True):
            U = np.vstack([3 * r, u_ff * (shift[i] if per_plant else 1.0)])
            if np.isinf(u_max):
                want = dlsim((truth.A, truth.B, truth.C, truth.D, DT), U.T)[1].T
            else:
                want = ct.input_output_response(truth, np.arange(400) * DT, U).outputs
            assert_close(got[per_plant]["y"][:, i], want[0])
            assert_close(got[per_plant]["u"][:, i], want[1])
        if np.isinf(u_max):
            assert np.max(np.abs(loop.poles()[i])) == pytest.approx(np.max(np.abs(truth.poles())), rel=1e-9)
    if not np.isinf(u_max):
        assert np.mean(np.abs(got[True]["u"]) > u_max) > 0.05, "the test must saturate"


def test_batched_over_controllers():
    """A batch of controllers on one plant (as a tuner scores candidates) equals each loop alone."""
    plant = ic.reduced_plant(load_material("ipmc2"), DT)
    gains = np.array([500.0, 1000.0, 2000.0])
    Ks = [_d(ct.sample_system(ct.ss(ct.tf([k, 10 * k], [1, 0])), DT, "tustin")) for k in gains]
    batch = tuple(np.stack([getattr(K, a) for K in Ks]) for a in "ABCD")
    loop = ic.interconnect(plant, batch, L=np.stack([np.array([[0.05 / K.C[0, 0]]]) for K in Ks]))
    got = ic.step(loop, 1e-3, 500, u_max_v=1.5)
    for i, K in enumerate(Ks):
        one = ic.step(ic.interconnect(plant, K, L=np.array([[0.05 / K.C[0, 0]]])), 1e-3, 500, u_max_v=1.5)
        truth = pc_loop(plant, K, L=np.array([[0.05 / K.C[0, 0]]]), u_max=1.5, outputs=("y",))
        want = ct.input_output_response(truth, np.arange(500) * DT, np.vstack([np.full(500, 1e-3), np.zeros(500)]))
        assert_close(got["y"][:, i], want.outputs)
        assert_close(one["y"], want.outputs)


def test_feedback_poles_of_continuous_systems():
    """The same algebra for continuous G and K: the poles of control.feedback(G K)."""
    G = ct.ss(perturbed_actuation_tf(load_material("cpc1"), Perturbation()))
    s = ct.tf("s")
    K = ct.ss(800.0 * (1 + 5.0 / s) / (s / 300.0 + 1))
    want = ct.feedback(G * K, 1).poles()
    got = ic.closed_loop_poles(G, K)
    assert np.allclose(np.sort_complex(got), np.sort_complex(want), rtol=1e-7)


def test_refuses_what_it_cannot_build():
    m = load_material("ipmc2")
    with pytest.raises(Exception, match="estimator"):
        ic.interconnect(ic.reduced_plant(m, DT), controller(), feedback="ieap")
    e = observer_like()
    bad = DiscreteSS(e.A, e.B, e.C, np.array([[0.3, 1.0]]), DT)
    with pytest.raises(Exception, match="feedthrough"):
        ic.interconnect(ic.full_plant(m, DT), controller(), est=bad, est_inputs=("sensor", "u_applied"))
    with pytest.raises(Exception, match="no output"):
        ic.simulate(ic.interconnect(ic.reduced_plant(m, DT), controller()), 1e-3, n=10, outputs=("est",))


def test_settling_time_is_the_interpolated_entry_into_the_band():
    """The paper's 5 % band: a first-order step 1 - exp(-t/tau) enters it at -tau ln 0.05 exactly
    (the interpolation's error is second order in dt), batched and as step_metrics gives it."""
    t = np.arange(4001) * 1e-4
    taus = np.array([0.02, 0.05, 0.08])
    y = 1e-3 * (1 - np.exp(-t[:, None] / taus[None, :]))
    ts = settling_times(t, y, 1e-3)
    assert np.allclose(ts, -taus * np.log(0.05), atol=1e-6)
    assert ts[1] == step_metrics(t, y[:, 1], 1e-3).ts_s
    assert settling_times(t, -y[:, 0], -1e-3) == ts[0]
    assert np.isnan(settling_times(t, 0.5 * y, 1e-3)).all()  # never inside: not settled
    assert settling_times(t, np.full(t.size, 1e-3), 1e-3) == 0.0
