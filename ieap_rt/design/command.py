"""``ieap-rt design CONFIG [--out FILE] [--json]``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from ..experiment_config import load_experiment

__all__ = ["design_command"]


def design_command(config: str, *, out: str | None = None, as_json: bool = False) -> int:
    """Design the config's controller, write the artifact, print the report (or one JSON object).

    A config that gives ``controller.path`` is not redesigned: the file is loaded, checked and
    simulated again, and its stored report is printed below the new figures.

    Raises
    ------
    ConfigError, DesignError, ArtifactError
        One line (the CLI prints it and exits 2).
    """
    from .artifact import save_artifact
    from .build import build_controller, default_artifact_path, design, evaluate, with_tracking
    from .report import report_text, robust_lines, step_table, summary

    from .artifact import check_target

    if out is not None:
        check_target(out)  # before the design's seconds, and never onto a device or a FIFO
    exp = load_experiment(config)
    cfg = exp.cfg
    if cfg.controller.path:
        art = build_controller(exp)
        ev = with_tracking(exp, art, evaluate(art, exp.material, cfg.u_max_v, cfg.controller.uncertainty))
        path = Path(cfg.controller.path or "")
        if as_json:
            print(json.dumps(summary(art.kind, art.material, art.order, None, ev, str(path))))
            return 0
        print(f"controller file {path}: {art.kind}, order {art.order}, {1 / art.dt_s:g} Hz, material {art.material}")
        print("\n".join(step_table(art.kind, art.material, ev)))
        print("\n".join(robust_lines(ev)))
        print("stored report:")
        print(art.report)
        return 0
    path = Path(out) if out else default_artifact_path(cfg)
    res = design(exp, artifact_path=path)
    if res.evaluation is not None:  # the robustness section with tracking, with and without feedforward
        res = dataclasses.replace(res, evaluation=with_tracking(exp, res.artifact, res.evaluation))
        res = dataclasses.replace(res, artifact=dataclasses.replace(res.artifact, report=report_text(exp, res, path)))
    art = res.artifact
    save_artifact(art, path)
    if as_json:
        print(json.dumps(summary(art.kind, art.material, art.order, res.gamma, res.evaluation, str(path))))
    else:
        print(art.report)
    return 0
