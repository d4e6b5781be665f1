"""The loop with the actuator's input curve N on a plant whose actuator is N: the linear loop.

The plant here is the sim's ``ideal`` plant behind a static curve applied to the written voltage
by this test's own code (``np.interp`` of the same points: independent of the loop's generated
inverse). Where nothing saturates the generated loop must then be the linear loop python-control
assembles (``tests/loop_truth.py``) simulated by ``scipy.signal.dlsim``, to 1e-9: the controller,
the feedforward and the observer all see N's output v. With the limit, the limited recursion of the
same loop with |v| <= N(u_max); the recorded voltage is then at +-u_max exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.signal import dlsim

from loop_truth import limited_response, open_limit, pc_loop

from ieap_rt.references import ReferenceConfig
from ieap_rt.rt.loop import END_FINISH, build_loop, generate, run_plan
from ieap_rt.shm.ring import CH, FLAG_SATURATED, Ring

from ._plans import DT, IDEAL, make_plan, make_sim

KNOTS = (0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
VALUES = tuple(float(3.0 * np.tanh(v / 3.0) / (3.0 * np.tanh(0.25 / 3.0) / 0.25)) for v in KNOTS)
VALUES = (0.25,) + VALUES[1:]  # slope 1 below the first knot


def n_curve(v):
    """N, by the test's own interpolation (odd, last slope beyond the last knot)."""
    xs, ys = np.r_[0.0, KNOTS], np.r_[0.0, VALUES]
    a = np.abs(v)
    out = np.interp(a, xs, ys) + np.where(a > xs[-1], (a - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2]), 0.0)
    return np.sign(v) * out


class CurvedActuator:
    """The sim's plant with N applied to the voltage it is written."""

    def __init__(self, be, amp_v_per_v):
        self.be, self.k = be, amp_v_per_v
        self.read, self.wait = be.read, be.wait

    def write(self, ao):
        self.be.write(float(n_curve(ao * self.k)) / self.k)

    def discrete_plant(self):
        return self.be.discrete_plant()


def _ff_plan(material, feedback, n, refc, u_max_v=3.5):
    from ieap_rt.design.feedforward import FeedforwardConfig, design_table
    from ieap_rt.inputcurve import InputCurve
    from ieap_rt.models import actuation_tf
    from ieap_rt.references import build_reference
    from ieap_rt.shm.fftable import FFTable

    m, lab, plan = make_plan(material, feedback=feedback, n=n, ref=refc, laser_range_m=None, u_max_v=u_max_v)
    vmax = InputCurve(KNOTS, VALUES).linear_limit(u_max_v)
    d = design_table(actuation_tf(m, reduced=True), build_reference(refc, 1.0 / DT), DT,
                     FeedforwardConfig(accept_saturation=True), vmax)
    plan = dataclasses.replace(plan, ref_head=d.ref_head, ref_cycle=d.ref_cycle, ff=FFTable(d.ff_head, d.ff_cycle),
                               shaped_head=d.shaped_head, shaped_cycle=d.shaped_cycle, input_curve=(KNOTS, VALUES))
    return m, lab, plan, d


def _table(d, n, head, cycle):
    h, c = list(getattr(d, head)), list(getattr(d, cycle))
    return np.array([h[i] if i < len(h) else c[(i - len(h)) % len(c)] for i in range(n)])


@pytest.mark.parametrize("feedback", ["laser", "ieap"])
def test_compensated_loop_is_the_linear_loop(feedback):
    """A 1 mm, 2 Hz sine on ipmc3 (the voltage goes to ~2 V, where N is 10 % below linear)."""
    n = 9000
    refc = ReferenceConfig(kind="sine", amplitude_mm=1.0, frequency_hz=2.0, start_s=0.1)
    m, lab, plan, d = _ff_plan("ipmc3", feedback, n, refc)
    be = make_sim(m, lab, **IDEAL)
    act = CurvedActuator(be, lab.amplifier_gain_v_per_v)
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    end, k, *_ = run_plan(fn, plan, act, ring)
    assert end == END_FINISH and k == n
    n -= plan.ramp_n
    rec = ring.data[:n]
    u = rec[:, CH["u_v"]]
    assert 1.5 < np.max(np.abs(u)) < 3.5 and not np.any(rec[:, CH["flags"]].astype(int) & FLAG_SATURATED)
    sys = pc_loop(be.discrete_plant(), plan.ctrl, DT, est=plan.est, est_inputs=plan.est_inputs, feedback=feedback,
                  outputs=("y", "est", "u"))
    rs, uff = _table(d, n, "shaped_head", "shaped_cycle"), _table(d, n, "ff_head", "ff_cycle")
    _, y, _ = dlsim((sys.A, sys.B, sys.C, sys.D, DT), np.column_stack([rs, uff]))
    for j, got in enumerate((rec[:, CH["laser_m"]], rec[:, CH["est_m"]], n_curve(u))):
        assert np.max(np.abs(got - y[:, j])) <= 1e-9 * np.max(np.abs(y[:, j])), ("laser_m", "est_m", "N(u_v)")[j]
    # and u_v is the voltage: N^-1 of the linear command, beyond it where N bends
    assert np.max(np.abs(u)) > 1.05 * np.max(np.abs(y[:, 2]))


def test_limit_is_N_of_u_max_and_flags_right():
    """A sine the limit clips: the loop equals the limited recursion of the linear loop with
    |v| <= N(u_max) (anti-windup on v), saturated samples are flagged and written at +-u_max."""
    n = 6000
    refc = ReferenceConfig(kind="sine", amplitude_mm=1.6, frequency_hz=3.0, start_s=0.05)
    m, lab, plan, d = _ff_plan("ipmc3", "laser", n, refc, u_max_v=2.0)
    L = np.array([[0.05 / plan.ctrl[2].item()]])  # back-calculation (the PI's A - L C = 0.95), the same in the truth
    plan = dataclasses.replace(plan, ctrl_L=L)
    be = make_sim(m, lab, **IDEAL)
    ring = Ring(n + 256)
    fn, _ = build_loop(plan)
    run_plan(fn, plan, CurvedActuator(be, lab.amplifier_gain_v_per_v), ring)
    n -= plan.ramp_n
    rec = ring.data[:n]
    vmax = float(n_curve(2.0))
    sys = open_limit(be.discrete_plant(), plan.ctrl, DT, L=L, outputs=("y",))
    rs, uff = _table(d, n, "shaped_head", "shaped_cycle"), _table(d, n, "ff_head", "ff_cycle")
    out = limited_response([sys], rs, vmax, u_ff=uff)[:, 0, :]
    v = out[:, 0]
    sat = np.abs(v) > vmax
    assert sat.sum() > 100, "the test must saturate"
    flags = rec[:, CH["flags"]].astype(int) & FLAG_SATURATED
    assert np.array_equal(flags.astype(bool), sat)
    u = rec[:, CH["u_v"]]
    assert np.allclose(np.abs(u[sat]), 2.0, rtol=0, atol=1e-12) and np.max(np.abs(u)) <= 2.0 + 1e-12
    y = out[:, 1]
    assert np.max(np.abs(rec[:, CH["laser_m"]] - y)) <= 1e-9 * np.max(np.abs(y))


def test_no_curve_no_change_and_open_loop_refused():
    """Without a curve the generated source has no inverse; an open-loop plan refuses one."""
    _, _, plan = make_plan("ipmc3")
    src = generate(plan)
    assert "uv" not in src and "write(us *" in src
    curved = generate(dataclasses.replace(plan, input_curve=(KNOTS, VALUES)))
    assert "write(uv *" in curved
    from ieap_rt.errors import DesignError

    with pytest.raises(DesignError, match="open-loop"):
        dataclasses.replace(plan, controller_stage="open_loop", input_curve=(KNOTS, VALUES))
