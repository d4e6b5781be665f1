"""Schema of an experiment's ``controller`` section (owned by the design package).

::

    controller:
      type: hinf            # pi | hinf | file
      path: null            # type file: a saved controller artifact (.npz from `ieap-rt design`)
      discretization: tustin
      pi:   {kp_v_per_m: null, ki_v_per_m_s: null}     # null: tuned automatically
      hinf: {order: 5, we: null, wu: null}             # null: the material's documented defaults
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..config import FieldError, param

__all__ = ["WeightConfig", "PIConfig", "HinfConfig", "ControllerConfig"]


@dataclass(frozen=True, kw_only=True)
class WeightConfig:
    """A first- or second-order weight (s/M + wb)^n / (s + wb A)^n, n = order."""

    m: float = param(gt=0, doc="high-frequency gain bound M (W_e) or 1/high-frequency gain (W_u)")
    wb_rad_s: float = param(gt=0, unit="rad/s", doc="crossover frequency")
    a: float = param(gt=0, doc="low-frequency gain bound A (small: near-integral action)")
    order: int = param(1, ge=1, le=2, doc="1 or 2")


@dataclass(frozen=True, kw_only=True)
class PIConfig:
    """PI gains on the tracking error in metres; both null: tuned automatically."""

    kp_v_per_m: float | None = param(None, doc="proportional gain")
    ki_v_per_m_s: float | None = param(None, doc="integral gain")

    def validate(self) -> None:
        if (self.kp_v_per_m is None) != (self.ki_v_per_m_s is None):
            raise FieldError("ki_v_per_m_s", "give both kp_v_per_m and ki_v_per_m_s, or neither (auto-tune)")


@dataclass(frozen=True, kw_only=True)
class HinfConfig:
    """Mixed-sensitivity H-infinity design options."""

    order: int = param(5, ge=1, doc="order of the reduced controller")
    we: WeightConfig | None = param(None, doc="performance weight on S; null: material default")
    wu: WeightConfig | None = param(None, doc="control weight on KS; null: material default")


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Which controller the loop runs and how it is obtained."""

    type: Literal["pi", "hinf", "file"] = param(doc="pi, hinf, or file (a saved artifact)")
    path: str | None = param(None, doc="type file: path of the controller artifact (.npz)")
    discretization: Literal["tustin", "zoh", "foh", "matched"] = param("tustin")
    pi: PIConfig = param(default_factory=PIConfig)
    hinf: HinfConfig = param(default_factory=HinfConfig)

    def validate(self) -> None:
        if self.type == "file" and not self.path:
            raise FieldError("path", "type 'file' needs the path of a controller artifact")
