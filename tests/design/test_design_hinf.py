"""H-infinity synthesis and reduction against independent checks."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from ieap_rt.design.antiwindup import antiwindup_gain, pi_backcalculation_gain
from ieap_rt.design.controllers.hinf import reduce_controller, synthesize
from ieap_rt.design.controllers.weights import default_weights, weight_tf
from ieap_rt.materials import load as load_material
from ieap_rt.models import actuation_tf


def _design(material: str, order: int = 5):
    G = ct.ss(actuation_tf(load_material(material), reduced=True))
    we, wu = default_weights(material)
    res = synthesize(G, weight_tf(we, "W_e"), weight_tf(wu, "W_u"))
    return G, res, reduce_controller(G, res.K, order)


@pytest.mark.parametrize("material, order", [("ipmc2", 5), ("ipmc2", 3), ("cpc1", 4), ("ipmc3", 5)])
def test_reduced_controller_within_reported_error(material: str, order: int) -> None:
    G, res, red = _design(material, order)
    we, wu = (weight_tf(w, n) for w, n in zip(default_weights(material), ("W_e", "W_u")))
    assert red.order == order and red.order_full == G.nstates + we.nstates + wu.nstates
    w = np.logspace(-5, 7, 20_000)
    K = ct.frequency_response(res.K, w).complex.ravel()
    Kr = ct.frequency_response(red.Kr, w).complex.ravel()
    # K's peak and the error's peak are both at low frequency: allow the grid's resolution there
    assert np.max(np.abs(K - Kr)) <= red.rel_error * np.max(np.abs(K)) * (1 + 1e-4)
    # the reduced loop is stable (independent interconnection)
    cl = ct.feedback(G * red.Kr, 1)
    assert np.max(ct.poles(cl).real) < 0


def test_gamma_and_weighted_norm() -> None:
    """The full-order controller meets || [We S; Wu KS] ||inf <= gamma (the suboptimal one)."""
    G, res, _ = _design("ipmc2")
    we, wu = default_weights("ipmc2")
    We, Wu = weight_tf(we, "W_e"), weight_tf(wu, "W_u")
    w = np.logspace(-4, 6, 5000)
    L = ct.frequency_response(G * res.K, w).complex.ravel()
    S = 1 / (1 + L)
    KS = ct.frequency_response(res.K, w).complex.ravel() * S
    ws = np.abs(ct.frequency_response(We, w).complex.ravel() * S)
    wks = np.abs(ct.frequency_response(Wu, w).complex.ravel() * KS)
    peak = np.max(np.sqrt(ws**2 + wks**2))
    assert res.gamma_opt <= res.gamma
    assert peak <= res.gamma * (1 + 1e-3)
    assert peak >= res.gamma_opt * (1 - 1e-2)  # no controller does better than the optimum


def test_antiwindup_gains_are_schur_stable() -> None:
    A = np.array([[0.99, 0.05], [0.0, 0.5]])
    B = np.array([[1.0], [2.0]])
    C = np.array([[1.0, -1.0]])
    D = np.array([[3.0]])
    L = antiwindup_gain(A, B, C, D)
    assert max(abs(np.linalg.eigvals(A - L @ C))) < 1
    # invariant to the controller's gain: B and D scaled together
    np.testing.assert_allclose(antiwindup_gain(A, 10 * B, C, 10 * D), L, rtol=1e-6)
    assert pi_backcalculation_gain(1e-4, 0.02)[0, 0] == pytest.approx(1e-4 / 0.02)


@pytest.mark.parametrize("material", ["ipmc2", "cpc1"])
def test_gamma_equals_mixsyn(material: str) -> None:
    """The finite-start gamma iteration finds mixsyn's optimum (mixsyn run on the same mm scaling)."""
    G, res, _ = _design(material)
    we, wu = default_weights(material)
    _, _, info = ct.mixsyn(G * 1e3, weight_tf(we, "W_e"), weight_tf(wu, "W_u") * 1e3, None)
    assert res.gamma_opt == pytest.approx(info[0], rel=1e-5)


def test_bessel_target_weight_inverts_the_target_sensitivity() -> None:
    """|W(jw)| = |shelf| / |1 - T(jw)| (T from scipy's Bessel filter), 1/|W(0)| = A, 1/|W(inf)| = M."""
    from scipy import signal

    from ieap_rt.design.controllers.weights import WeightConfig

    n, wb, m, a, wh = 4, 40.0, 2.0, 1e-4, 120.0
    W = weight_tf(WeightConfig(bessel_order=n, wb_rad_s=wb, m=m, a=a, wh_rad_s=wh), "W_e")
    b, p = signal.bessel(n, wb, analog=True, norm="mag")
    w = np.logspace(0, 4, 400)  # >= 1e3 x the moved zero (~1e-3 rad/s): s + delta ~ s there
    _, T = signal.freqs(b, p, w)
    shelf = np.abs((1j * w / (m * wh) + 1) / (1j * w / wh + 1))
    got = np.abs(ct.frequency_response(W, w).complex.ravel())
    np.testing.assert_allclose(got, shelf / np.abs(1 - T), rtol=1e-3)
    assert 1 / abs(ct.dcgain(W)) == pytest.approx(a, rel=1e-9)
    assert 1 / abs(ct.frequency_response(W, [1e8]).complex.ravel()[0]) == pytest.approx(m, rel=1e-4)
    assert np.all(ct.poles(W).real < 0)

