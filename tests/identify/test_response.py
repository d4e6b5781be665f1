"""The fit's closed-form responses against python-control's systems of ieap_rt.models."""

import math

import numpy as np
import pytest

from ieap_rt.identify.response import responses
from ieap_rt.materials import load
from ieap_rt.models import actuation_tf, sensing_tf


@pytest.mark.parametrize("name", ["cpc1", "ipmc2", "ipmc3"])
def test_responses_match_the_models(name):
    m = load(name)
    w = 2 * math.pi * np.logspace(-2, 3, 60)
    G, H = responses(m, w)
    G0 = np.asarray(actuation_tf(m)(1j * w)).ravel()
    H0 = np.asarray(sensing_tf(m)(1j * w)).ravel()
    assert np.max(np.abs(G / G0 - 1)) < 1e-9
    assert np.max(np.abs(H / H0 - 1)) < 1e-9


def test_a_changed_parameter_changes_the_response():
    m = load("ipmc2")
    w = np.array([2 * math.pi])
    G, H = responses(m, w)
    G2, H2 = responses(m.replace(coupling_actuator_j_c=2 * m.coupling_actuator_j_c), w)
    assert abs(G2[0] / G[0] - 2) < 1e-12  # G is linear in a0_a
    assert H2[0] == H[0]
