"""Physics models against closed forms computed here, by hand, from Table 1 (tests/conftest.py).

Nothing expected below comes from ieap_rt.models' own helpers: every constant is recomputed from the
paper's formulas (docs/domain.md §3) and the hand-typed Table 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ieap_rt import materials, models
from ieap_rt.errors import ModelError

MATERIALS = ("cpc1", "ipmc2", "ipmc3")
F_C_MOL = 96485.33212
R_J_MOL_K = 8.314462618


def hand(t: dict) -> dict:
    """The model constants from the paper's formulas."""
    T = t["room_temperature_c"] + 273.15
    h = t["thickness_m"] / 2
    d = t["diffusivity_m2_s"]
    C = t["anion_concentration_mol_m3"]
    kea, kes = t["permittivity_actuator_f_m"], t["permittivity_sensor_f_m"]
    Ka = F_C_MOL**2 * d * C / (kea * R_J_MOL_K * T)
    Ks = F_C_MOL**2 * d * C / (kes * R_J_MOL_K * T)
    ga = h * math.sqrt(Ka / d)
    gs = h * math.sqrt(Ks / d)
    r2 = t["through_resistance_ohm_m"]
    p0 = t["coupling_actuator_j_c"] * kea * t["actuator_width_m"] * (1 - ga)
    # p's denominator a2 s^2 + a1 s + a0; slow root from the product of roots (no cancellation)
    a2, a1, a0 = ga * kea * r2, ga * (h + kea * Ka * r2), Ka * h
    fast = (-a1 - math.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
    slow = a0 / (a2 * fast)
    wn = 2 * math.pi * t["natural_frequency_hz"]
    xi = t["damping_ratio"]
    Le, Ixx = t["elongation_length_m"], t["inertia_kg_m2"]
    L = t["operational_length_m"]
    r0 = t["surface_resistance_ohm"]
    Cs = L / (1.3765 * Le + L)
    l1 = -3 * t["youngs_modulus_pa"] * t["sensor_width_m"] * h * math.sqrt(Ks * d) / (
        8 * t["coupling_sensor_j_c"] * L**3 * Ks**2
    )
    l2 = -4 * Ks * l1
    l3 = 8 * Ks**2 * (math.sqrt(d / (h * h * Ks)) - 1) * l1
    mu = (L * L / 6, 3 * h / (kes * r0), 12 * h * h / (kes**2 * r0**2 * L**2), 12 * h / (kes * r0 * L**2),
          24 * h * h / (kes**2 * r0**2 * L**4))
    # zeros of l1 s^2 + l2 s + l3 = l1 (s^2 - 4 Ks s + 8 Ks^2 (sqrt(d/(h^2 Ks)) - 1))
    root = math.sqrt(16 * Ks**2 - 32 * Ks**2 * (math.sqrt(d / (h * h * Ks)) - 1)) / 2
    z_r, z_l = 2 * Ks + root, 2 * Ks - root

    def p(s):
        return t["coupling_actuator_j_c"] * kea * Ka * t["actuator_width_m"] * h * (1 - ga) / (
            a2 * s * s + a1 * s + a0
        )

    def q(s):
        return (Le / Ixx) / (s * s + 2 * xi * wn * s + wn * wn)

    def f(s):
        return (l1 * s**3 + l2 * s**2 + l3 * s) / (s + Ks)

    def g(s):
        return (mu[0] * s * s + mu[1] * s + mu[2]) / (s * s + mu[3] * s + mu[4])

    return dict(Ka=Ka, Ks=Ks, ga=ga, gs=gs, p0=p0, slow=slow, fast=fast, wn=wn, xi=xi, Le=Le, Ixx=Ixx,
                L=L, Cs=Cs, l1=l1, l3=l3, z_r=z_r, z_l=z_l, p=p, q=q, f=f, g=g,
                G=lambda s: p(s) * q(s), H=lambda s: Cs * f(s) * g(s))


def resp(sys, s):
    return np.asarray(sys(s)).ravel()


def solve_resp(ss, s_values):
    """C (sI - A)^-1 B by a direct solve (python-control's own evaluator adds error of its own)."""
    A, B, C = (np.asarray(x, float) for x in (ss.A, ss.B, ss.C))
    n = A.shape[0]
    return np.array([(C @ np.linalg.solve(s * np.eye(n) - A, B)).ravel() for s in s_values]).T


@pytest.fixture(params=MATERIALS)
def case(request, table1_si):
    return materials.load(request.param), hand(table1_si[request.param])


# ---------------------------------------------------------------------------------------------- actuation


def test_actuation_constants_match_closed_forms(case):
    m, k = case
    c = models.actuation_constants(m)
    assert c.K_1_s == pytest.approx(k["Ka"], rel=1e-12)
    assert c.gamma == pytest.approx(k["ga"], rel=1e-12)
    assert c.p0_nm_v == pytest.approx(k["p0"], rel=1e-12)
    assert c.slow_pole_rad_s == pytest.approx(k["slow"], rel=1e-9)
    assert c.fast_pole_rad_s == pytest.approx(k["fast"], rel=1e-9)
    assert 1e6 < -c.fast_pole_rad_s < 1e9  # "very fast" (DOMAIN: ~1e7-1e8 rad/s)


def test_p_dc_gain_is_closed_form(case):
    m, k = case
    assert resp(models.actuation_p(m), 0.0)[0].real == pytest.approx(k["p0"], rel=1e-9)
    assert resp(models.actuation_p(m, reduced=True), 0.0)[0].real == pytest.approx(k["p0"], rel=1e-12)


def test_q_resonance_at_f0(case):
    m, k = case
    q = models.actuation_q(m)
    wn, xi = k["wn"], k["xi"]
    w = np.linspace(0.5 * wn, 1.5 * wn, 20001)
    mag = np.abs(resp(q, 1j * w))
    w_peak = w[np.argmax(mag)]
    assert w_peak == pytest.approx(wn * math.sqrt(1 - 2 * xi * xi), rel=1e-4)
    assert math.degrees(np.angle(resp(q, 1j * wn)[0])) == pytest.approx(-90.0, abs=1e-9)
    assert resp(q, 0.0)[0].real == pytest.approx(k["Le"] / (k["Ixx"] * wn * wn), rel=1e-12)


@pytest.mark.parametrize("which, build", [("G", models.actuation_tf), ("H", models.sensing_tf)])
def test_tf_equals_hand_formula_pointwise(case, which, build):
    m, k = case
    s = 2j * np.pi * np.logspace(-2, 3, 101)
    expected = np.array([k[which](x) for x in s])
    assert np.allclose(resp(build(m), s), expected, rtol=1e-9, atol=0)


def test_G_slow_pole_in_G(case):
    m, k = case
    poles = models.actuation_tf(m).poles()
    real = sorted(p.real for p in poles if abs(p.imag) < 1e-9 * abs(p))
    assert any(p == pytest.approx(k["slow"], rel=1e-9) for p in real)
    assert len(poles) == 4


def test_reduced_model_keeps_dc_gain_order_3_and_matches_to_1khz(case):
    m, _ = case
    G, Gr = models.actuation_tf(m), models.actuation_tf(m, reduced=True)
    assert len(Gr.poles()) == 3
    assert resp(Gr, 0.0)[0].real == pytest.approx(resp(G, 0.0)[0].real, rel=1e-12)
    s = 2j * np.pi * np.logspace(-2, 3, 201)
    g, gr = resp(G, s), resp(Gr, s)
    # the dropped pole is >= 4.6e6 rad/s: at 1 kHz it costs < 1.4e-3 rad of phase and ~1e-6 of gain
    assert np.max(np.abs(gr - g) / np.abs(g)) < 2e-3
    assert np.max(np.abs(np.abs(gr) / np.abs(g) - 1)) < 1e-5


SANITY = {  # docs/domain.md §3; tolerance: half a unit in the last quoted digit
    "ipmc2": dict(K=(2.77e5, 0.005e5), gamma=(1.58e4, 0.005e4), p0=(3.65e-6, 0.005e-6), slow=(-17.5, 0.05),
                  G0_mm=(0.43, 0.005), G1hz_mm=(0.41, 0.005)),
    "cpc1": dict(G0_mm=(2.09, 0.005), slow=(-0.91, 0.005)),
    "ipmc3": dict(G0_mm=(0.52, 0.005)),
}


@pytest.mark.parametrize("name", sorted(SANITY))
def test_sanity_values_of_domain_notes(name):
    m = materials.load(name)
    c = models.actuation_constants(m)
    G = models.actuation_tf(m)
    got = dict(K=c.K_1_s, gamma=c.gamma, p0=c.p0_nm_v, slow=c.slow_pole_rad_s,
               G0_mm=resp(G, 0.0)[0].real * 1e3, G1hz_mm=abs(resp(G, 2j * math.pi)[0]) * 1e3)
    for key, (value, tol) in SANITY[name].items():
        assert got[key] == pytest.approx(value, abs=tol * 1.001), key


# ---------------------------------------------------------------------------------------------- sensing


def test_H_is_improper_5_over_3(case):
    m, _ = case
    H = models.sensing_tf(m)
    assert len(H.zeros()) == 5 and len(H.poles()) == 3


def test_g_limits_through_H(case):
    """H / (C f) is g: g(0) = L^2/2, g(inf) = L^2/6 (f computed by hand)."""
    m, k = case
    H = models.sensing_tf(m)
    L = k["L"]
    for s, expected in ((1e-3j, L * L / 2), (1e14j, L * L / 6)):  # g's poles: 1e2-1e6 rad/s
        g = resp(H, s)[0] / (k["Cs"] * k["f"](s))
        assert g.real == pytest.approx(expected, rel=1e-5)
        assert abs(g.imag) < 1e-5 * expected


def test_H_zeros_at_0_and_about_minus_1_46_and_plus_5_46_K(case):
    m, k = case
    z = models.sensing_tf(m).zeros()
    Ks = k["Ks"]
    assert np.min(np.abs(z)) < 1e-9 * Ks
    near = lambda target: z[np.argmin(np.abs(z - target))]  # noqa: E731
    # "about": 2 +- sqrt(12) = 5.464 / -1.464 when the sqrt(d/(h^2 K)) term is negligible
    assert near(5.46 * Ks).real == pytest.approx(5.46 * Ks, rel=0.01)
    assert near(-1.46 * Ks).real == pytest.approx(-1.46 * Ks, rel=0.01)
    # exactly: K (2 +- sqrt(12 - 8 sqrt(d/(h^2 K))))
    assert near(k["z_r"]).real == pytest.approx(k["z_r"], rel=1e-9)
    assert near(k["z_l"]).real == pytest.approx(k["z_l"], rel=1e-9)


def test_H_low_frequency_is_a_positive_derivative(case):
    """H(s) ~ C (l3/K) (L^2/2) s at low frequency; l3 > 0 for the paper's signs."""
    m, k = case
    w = 1e-3
    expected = 1j * w * k["Cs"] * k["l3"] / k["Ks"] * k["L"] ** 2 / 2
    assert k["l3"] > 0
    assert resp(models.sensing_tf(m), 1j * w)[0] == pytest.approx(expected, rel=1e-4)


def test_sensor_actuation_ss_is_G_and_HG_pointwise(case):
    m, k = case
    P = models.sensor_actuation_ss(m)
    assert P.nstates == 7 and P.ninputs == 1 and P.noutputs == 2
    assert np.all(np.asarray(P.D) == 0)
    assert np.all(np.real(P.poles()) < 0)
    s = 2j * np.pi * np.logspace(-2, 3, 121)
    G = np.array([k["G"](x) for x in s])
    HG = np.array([k["H"](x) * k["G"](x) for x in s])
    direct = solve_resp(P, s)
    assert np.max(np.abs(direct[0] - G) / np.abs(G)) < 1e-9
    assert np.max(np.abs(direct[1] - HG) / np.abs(HG)) < 1e-9
    via_control = np.asarray(P(s))[:, 0, :]  # python-control's evaluator: looser, see the docstring
    assert np.max(np.abs(via_control[1] - HG) / np.abs(HG)) < 1e-7


# ---------------------------------------------------------------------------------------------- estimator


@pytest.mark.parametrize("leak_hz", [0.02, 0.05])
def test_estimator_stable_strictly_proper_within_1db(case, leak_hz):
    m, k = case
    F = models.inverse_sensing_ss(m, leak_hz=leak_hz)
    assert np.all(np.real(F.poles()) < 0)
    assert np.all(np.asarray(F.D) == 0)
    s = 2j * np.pi * np.logspace(-1, 1, 301)
    FH = resp(F, s) * np.array([k["H"](x) for x in s])
    assert np.max(np.abs(20 * np.log10(np.abs(FH)))) < 1.0


@pytest.mark.parametrize("leak_hz", [0.02, 0.05])
def test_estimator_error_is_the_documented_all_pass_and_leak(case, leak_hz):
    """F H = -(s - z_r)/(s + z_r) * s/(s + eps): phase -2 atan(w/z_r) + atan(eps/w), |.| of the leak."""
    m, k = case
    F = models.inverse_sensing_ss(m, leak_hz=leak_hz)
    eps = 2 * math.pi * leak_hz
    w = 2 * np.pi * np.logspace(-1, 1, 301)
    FH = resp(F, 1j * w) * np.array([k["H"](1j * x) for x in w])
    phase = -2 * np.arctan(w / k["z_r"]) + np.arctan(eps / w)
    assert np.allclose(np.angle(FH), phase, rtol=0, atol=1e-9)
    assert np.allclose(np.abs(FH), w / np.sqrt(w * w + eps * eps), rtol=1e-9)
    # and inverse_error reports those numbers (the phase is monotonic: worst at a band edge)
    max_db, worst_deg = models.inverse_error(m, F)
    assert max_db == pytest.approx(10 * math.log10(1 + (eps / (2 * math.pi * 0.1)) ** 2), rel=1e-6)
    edges = np.degrees(phase[[0, -1]])
    assert worst_deg == pytest.approx(edges[np.argmax(np.abs(edges))], abs=1e-6)


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan"), float("inf")])
def test_estimator_rejects_bad_leak(bad):
    with pytest.raises(ModelError, match="leak_hz"):
        models.inverse_sensing_ss(materials.load("ipmc2"), leak_hz=bad)
