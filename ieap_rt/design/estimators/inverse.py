"""The ``inverse`` estimator kind: the inverse sensing model F(s), discretized at the loop rate.

Input: the sensor current. F (:func:`ieap_rt.models.inverse_sensing_ss`) is a leaky integrator with
the right-half-plane zero of H mirrored: the paper's estimator. It forgets a static deflection (the
leak) and its bias error is bounded only by the leak. The default with laser feedback, where the
estimate is only recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ...config import param
from ...errors import DesignError
from ...materials import Material
from ...models import inverse_sensing_abcd
from ..discretize import discretize
from . import DiscreteEstimator, EstimatorKind

__all__ = ["InverseConfig", "inverse_estimator", "KIND"]


@dataclass(frozen=True, kw_only=True)
class InverseConfig:
    """The inverse's keys of the ``estimator`` section."""

    leak_hz: float = param(0.02, gt=0, le=1.0, unit="Hz", doc="leaky-integrator corner, below the band")
    discretization: Literal["tustin", "zoh", "foh", "matched"] = param(
        "zoh", doc="zoh: F's far poles map to z ~ 0 (Tustin would put them near z = -1)"
    )


def inverse_estimator(material: Material, dt_s: float, cfg: InverseConfig, *,
                      limit_s: float | None = None) -> DiscreteEstimator:
    """The inverse sensing model F(s), discretized (``cfg.discretization``, ZOH by default);
    ``limit_s`` is not used (nothing to tune).

    ZOH: F's far poles (up to ~1e6 rad/s, e.g. ipmc3) would land near z = -1 with Tustin and ring at
    the Nyquist frequency; ZOH maps them to z ~ 0.
    """

    F = inverse_sensing_abcd(material, leak_hz=cfg.leak_hz)  # the arrays of inverse_sensing_ss
    try:
        Fd = discretize(F, dt_s, cfg.discretization)
    except DesignError as exc:  # a method without a state-space form, or an unstable mapping
        raise DesignError(f"estimator.discretization: {exc}") from None
    A, B, C, D = Fd.A, Fd.B, Fd.C, Fd.D
    poles = np.linalg.eigvals(A)
    if np.max(np.abs(poles)) >= 1.0:
        raise DesignError("estimator: the discretized inverse sensing model is not stable")
    return DiscreteEstimator("inverse", A, B, C, D, ("sensor",), poles)


def _leak_hz(cfg: InverseConfig) -> float:
    return cfg.leak_hz


KIND = EstimatorKind("inverse", InverseConfig, inverse_estimator, default_for="laser", forgets_level=_leak_hz)
