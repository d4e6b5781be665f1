"""Controller design: PI and H-infinity synthesis, reduction, discretization, controller artifacts.

Public API (what the loop calls)::

    build_controller(exp: Experiment) -> ControllerArtifact  # ieap_rt.experiment_config.load_experiment
    obtain_controller(exp) -> (ControllerArtifact, where)   # reuses `ieap-rt design`'s artifact
    save_artifact(art: ControllerArtifact, path) -> Path
    load_artifact(path, *, dt_s: float | None = None) -> ControllerArtifact

Names are imported lazily: ``ieap_rt.experiment_config`` imports ``ieap_rt.design.config`` while
``ieap_rt.design.build`` imports ``ieap_rt.experiment_config``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["build_controller", "obtain_controller", "design_key", "design", "save_artifact", "load_artifact", "ControllerArtifact", "FORMAT_VERSION"]

_WHERE = {
    "build_controller": "build",
    "design": "build",
    "obtain_controller": "build",
    "design_key": "cache",
    "save_artifact": "artifact",
    "load_artifact": "artifact",
    "ControllerArtifact": "controller_artifact",
    "FORMAT_VERSION": "artifact",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        from importlib import import_module

        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
