"""Tracking over the uncertainty set against closed forms of the same discrete loop.

Feedback only, a sine in the periodic steady state leaves RMS error |S(e^{jwT})| A / sqrt(2) on each
plant (S from python-control's frequency responses of the ZOH plant and the controller); with the
feedforward built on the nominal model, the nominal plant's error is the table's own (~0).
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from ieap_rt import materials
from ieap_rt.design.discretize import DiscreteSS
from ieap_rt.design.tracking import evaluate_tracking, tracking_summary
from ieap_rt.models import actuation_tf
from ieap_rt.uncertainty import UncertaintySet

DT = 1e-4


def _pi(kp=300.0, ki=6000.0):
    Kd = ct.c2d(ct.ss(ct.tf([kp, ki], [1.0, 0.0])), DT, "tustin")
    return DiscreteSS(*(np.asarray(x, float) for x in (Kd.A, Kd.B, Kd.C, Kd.D)), DT), Kd


def test_feedback_only_error_is_the_sensitivity_and_feedforward_removes_it_on_the_model():
    m = materials.load("ipmc2")
    ctrl, Kd = _pi()
    uset = UncertaintySet(gain=(0.9, 1.1), freq=(1.0, 1.0), damping=(1.0, 1.0), slow_pole=(1.0, 1.0), n_random=0)
    rep = evaluate_tracking(ctrl, np.zeros((1, 1)), m, uset, 20.0, freqs_hz=(1.0,))
    s = rep.sines[0]
    Gd = ct.sample_system(ct.ss(actuation_tf(m, reduced=True)), DT, method="zoh")
    w = 2 * np.pi * s.frequency_hz
    z = np.exp(1j * w * DT)
    L = complex(Gd(z)) * complex(Kd(z))
    want = 100.0 * abs(1.0 / (1.0 + L)) / np.sqrt(2.0)
    assert s.nominal_fb_pct == pytest.approx(want, rel=2e-3)
    # the set's worst: a gain 0.9 plant (the loop gain lower, |S| larger), by the same closed form
    L09 = 0.9 * L
    assert s.worst_fb_pct == pytest.approx(100.0 * abs(1.0 / (1.0 + L09)) / np.sqrt(2.0), rel=2e-3)
    assert s.nominal_ff_pct < 0.05 and s.worst_ff_pct < s.worst_fb_pct / 3
    assert np.isfinite(rep.step_worst_ts_s) and rep.step_worst_po_pct >= 0
    js = tracking_summary(rep)
    assert js["sines"][0]["worst_feedforward_pct"] == pytest.approx(s.worst_ff_pct)


def test_the_figures_are_the_periodic_steady_state_even_of_a_slow_loop():
    """A PI whose integral zero is slow (2 rad/s) leaves a closed-loop mode of ~0.5 s: over the
    feedforward's head and two periods of a 3 Hz sine (1.7 s) its start has not died. The figures must
    be the periodic steady state all the same: with and without feedforward, on every plant, the closed
    form of the discrete loop u = u_ff + C (r_s - y), u_ff = z^d W r, r_s = G_zoh u_ff, at the sine's
    frequency (python-control's responses of the ZOH plants and the controller, scipy's Bessel for Q):
    feedback only |S| / sqrt(2), with feedforward |1 - P z^d W (1 + C G) S| / sqrt(2)."""
    from scipy.signal import bessel, freqs

    from ieap_rt.design.feedforward import FeedforwardConfig
    from ieap_rt.models import NOMINAL, perturbed_actuation_tf

    m = materials.load("ipmc2")
    ctrl, Kd = _pi(kp=300.0, ki=600.0)
    uset = UncertaintySet(gain=(0.8, 1.2), freq=(0.9, 0.9), damping=(0.7, 0.7), slow_pole=(1.0, 1.0), n_random=0)
    tau = 0.01
    rep = evaluate_tracking(ctrl, np.zeros((1, 1)), m, uset, 20.0, freqs_hz=(3.0,),
                            ff=FeedforwardConfig(delay_s=tau, max_delay_s=tau))
    s = rep.sines[0]
    w = 2 * np.pi * s.frequency_hz
    z = np.exp(1j * w * DT)
    wa = 2 / DT * np.tan(w * DT / 2)
    G = actuation_tf(m, reduced=True)
    b, a = bessel(4, 1 / tau, analog=True, norm="delay")
    W = freqs(b, a, [wa])[1][0] / complex(G(1j * wa)) * z ** round(tau / DT + 0.5)
    g = complex(ct.sample_system(ct.ss(G), DT, method="zoh")(z))
    C = complex(Kd(z))
    fb, ff = [], []
    for p in [NOMINAL] + uset.plants():
        P = complex(ct.sample_system(ct.ss(perturbed_actuation_tf(m, p, True)), DT, method="zoh")(z))
        S = 1 / (1 + P * C)
        fb.append(100 * abs(S) / np.sqrt(2))
        ff.append(100 * abs(1 - P * W * (1 + C * g) * S) / np.sqrt(2))
    assert s.worst_fb_pct == pytest.approx(max(fb), rel=1e-3)
    assert s.worst_ff_pct == pytest.approx(max(ff), rel=1e-3)
    assert s.nominal_ff_pct == pytest.approx(ff[0], rel=1e-2, abs=1e-3)
