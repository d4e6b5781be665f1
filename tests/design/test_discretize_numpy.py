"""The numpy discretization (ieap_rt.design.discretize.sample, .expm) against python-control and
scipy, which the setup no longer imports: the same systems to rounding."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg

from ieap_rt.design.discretize import discretize, expm
from ieap_rt.design.interconnect import full_plant
from ieap_rt.models import actuation_tf, inverse_sensing_abcd, load_material, sensor_actuation_abcd

DT = 1e-4


def _close(got: np.ndarray, want: np.ndarray, rtol: float) -> None:
    """Equal to ``rtol`` of the matrix's largest entry (entries far below it carry no weight)."""
    want = np.asarray(want, float)
    scale = max(float(np.max(np.abs(want))), 1e-300) if want.size else 1.0
    assert np.max(np.abs(np.asarray(got) - want), initial=0.0) <= rtol * scale


def test_expm_matches_scipy_on_random_matrices() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 9))
        A = rng.standard_normal((n, n)) * 10 ** rng.uniform(-4, 1.5)
        _close(expm(A), scipy.linalg.expm(A), 1e-11)
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))


@pytest.mark.parametrize("name", ["cpc1", "ipmc2", "ipmc3"])
@pytest.mark.parametrize("method", ["zoh", "foh", "tustin"])
def test_arrays_discretize_as_control_sample_system(name: str, method: str) -> None:
    m = load_material(name)
    g = ct.ss(actuation_tf(m, reduced=True))
    for abcd in (inverse_sensing_abcd(m), sensor_actuation_abcd(m), (g.A, g.B, g.C, g.D)):
        got = discretize(tuple(abcd), DT, method)
        want = ct.sample_system(ct.ss(*abcd), DT, method=method)
        for x, y in zip((got.A, got.B, got.C, got.D), (want.A, want.B, want.C, want.D)):
            _close(x, y, 1e-9)  # the stiff [G; H G] (fast pole ~1e8 rad/s for ipmc3) agrees to ~2e-11


def test_full_plant_with_relaxation_is_control_series() -> None:
    m = load_material("ipmc2")
    b, tau = 0.3, 2.0
    R = ct.ss([[-1.0 / tau]], [[1.0 / tau]], [[-b]], [[1.0]])
    want = discretize(ct.series(R, ct.ss(*sensor_actuation_abcd(m))), DT, "zoh")
    got = full_plant(m, DT, (b, tau))
    for x, y in zip((got.A, got.B, got.C, got.D), (want.A, want.B, want.C, want.D)):
        _close(x, y, 1e-12)


@pytest.mark.parametrize("name", ["cpc1", "ipmc2", "ipmc3"])
def test_feedforward_plant_modes_from_polynomials(name: str) -> None:
    from ieap_rt.design.feedforward import _plant_modes, _response
    from ieap_rt.models import actuation_polynomials

    m = load_material(name)
    u = np.random.default_rng(0).standard_normal(5000)
    want = _response(_plant_modes(actuation_tf(m, reduced=True), DT), u)
    got = _response(_plant_modes(actuation_polynomials(m, reduced=True), DT), u)
    _close(got, want, 1e-10)
