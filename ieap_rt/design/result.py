"""What a design produces: the evaluation of a discrete controller and the design's result.

Kept apart from :mod:`.build` (which makes them) and :mod:`.report` (which renders them), so
that neither imports the other's module for its types.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .controller_artifact import ControllerArtifact
from .discretize import DiscreteSS, FreqDeviation
from .robust import RobustReport
from .simulate import LoopFigures, StepResult
from .tracking import TrackingReport

__all__ = ["Evaluation", "DesignResult"]


@dataclass(frozen=True)
class Evaluation:
    """A discrete controller in the loop with the ZOH model: margins and the two step responses, and
    the same over the uncertainty set (``robust``; None when not evaluated), and tracking with and
    without feedforward over it (``tracking``; None when not evaluated)."""

    plant: DiscreteSS
    loop: LoopFigures
    linear: StepResult
    limited: StepResult
    u_max_v: float
    robust: RobustReport | None = None
    tracking: TrackingReport | None = None  # sines and the feedforward's step over the set (ieap-rt design)


@dataclass(frozen=True)
class DesignResult:
    """Everything a design produced; ``details`` holds the lines specific to PI or H-infinity."""

    artifact: ControllerArtifact
    evaluation: Evaluation | None  # None: an open-loop kind (nothing to evaluate in closed loop)
    deviation: FreqDeviation | None
    gamma: float | None
    details: list[str] = field(default_factory=list)
    aw_text: str = ""
