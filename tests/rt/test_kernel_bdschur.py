"""ieap_rt.rt.kernel.bdschur is python-control's bdschur (the same calls, so the same numbers): the
loop process uses it to build its code without importing python-control."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from ieap_rt.design.discretize import discretize
from ieap_rt.models import inverse_sensing_abcd, load_material, sensor_actuation_abcd
from ieap_rt.rt.kernel import bdschur


def _matrices() -> list[np.ndarray]:
    out = []
    for name in ("cpc1", "ipmc2", "ipmc3"):
        m = load_material(name)
        out += [discretize(inverse_sensing_abcd(m), 1e-4, "zoh").A, discretize(sensor_actuation_abcd(m), 1e-4, "zoh").A]
    rng = np.random.default_rng(3)
    out += [rng.standard_normal((n, n)) for n in (2, 3, 5, 8)]
    out.append(np.array([[0.5, 1.0, 0.0], [0.0, 0.5, 1.0], [0.0, 0.0, 0.5]]))  # defective: a Jordan block
    return out


@pytest.mark.parametrize("condmax", [1e4, 1e8])
def test_bdschur_is_python_controls(condmax: float) -> None:
    for A in _matrices():
        try:
            want = ct.bdschur(A, condmax=condmax)
        except RuntimeError:
            with pytest.raises(RuntimeError):
                bdschur(A, condmax)
            continue
        got = bdschur(A, condmax)
        for g, w in zip(got, want):
            assert np.array_equal(np.asarray(g), np.asarray(w))
