"""The simulated plant's ZOH is scipy.signal.cont2discrete's to the last bit (drivers/sim.py builds it
from arrays without importing scipy.signal or python-control)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

from ieap_rt import materials
from ieap_rt.experiment_config import LabConfig

from ._plans import DT, make_sim


@pytest.mark.parametrize("name", ["cpc1", "ipmc3"])
@pytest.mark.parametrize("opts", [dict(profile="ideal"), dict(profile="rig")])
def test_sim_plant_is_cont2discrete(name: str, opts: dict) -> None:
    from ieap_rt.drivers.sim import _plant_abcd

    be = make_sim(materials.load(name), LabConfig(), **opts)
    want = cont2discrete(_plant_abcd(be.material, be.effects, be.options), DT, method="zoh")[:4]
    for got, w in zip(be.discrete_plant_2(), want):
        assert np.array_equal(got, w)
