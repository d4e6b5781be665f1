"""From an experiment config to a controller artifact: the kind's design, then the evaluation.

``build_controller(exp)`` is what the loop calls; ``design(exp)`` also returns the report and the
figures ``ieap-rt design`` prints. Which controller is designed is the kind's business
(:mod:`.controllers`: ``pi`` in :mod:`.controllers.pi`, ``hinf`` in :mod:`.controllers.hinf`, ...); this module evaluates any
kind's discrete controller the same way (the model's step, margins, the robustness check) and has
:mod:`.report` render the report once.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ArtifactError, ConfigError, DesignError
from ..experiment_config import Experiment, ExperimentConfig
from ..materials import Material
from ..models import actuation_tf
from ..uncertainty import UncertaintySet
from .artifact import load_artifact
from .controller_artifact import ControllerArtifact
from .cache import cache_key, cached, design_key, store
from .discretize import DiscreteSS, discretize
from .controllers import get_kind

if TYPE_CHECKING:
    import control as ct

    from .result import DesignResult, Evaluation

__all__ = ["DesignResult", "design", "with_tracking", "build_controller", "obtain_controller", "design_key", "evaluate", "Evaluation",
           "STEP_M"]

STEP_M = 1e-3  # the paper's 1 mm step


def __getattr__(name: str) -> object:
    """``DesignResult`` and ``Evaluation``, re-exported from :mod:`.result` on first use: the
    evaluation's modules (report, robust, simulate) are imported by a design, not by a command that
    finds its controller in the cache (``ieap-rt check``)."""
    if name in ("DesignResult", "Evaluation"):
        from . import result

        return getattr(result, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _plant(m: Material) -> "ct.StateSpace":
    import control as ct

    return ct.ss(actuation_tf(m, reduced=True))


def evaluate(art: ControllerArtifact, m: Material, u_max_v: float, uset: UncertaintySet | None = None) -> Evaluation:
    """Simulate the artifact with the model (ZOH at the artifact's rate): linear and limited steps,
    and with ``uset`` the limited step and the margins over its plants (:mod:`.robust`).

    Raises
    ------
    DesignError
        The discrete closed loop is unstable.
    """
    from ..inputcurve import linear_limit

    from .result import Evaluation
    from .robust import evaluate_robust
    from .simulate import loop_figures, step_limited, step_linear

    plant = discretize(_plant(m), art.dt_s, "zoh")
    ctrl = DiscreteSS(art.A, art.B, art.C, art.D, art.dt_s)
    F = art.prefilter_ss()
    lin = step_linear(plant, ctrl, STEP_M, pre=F)
    figs = loop_figures(plant, ctrl)
    base = min(4.0, max(0.5, 3 * lin.metrics.ts_s if lin.metrics.settled else 2.0))
    # with the material's input curve N the loop is linear in N's output, limited to N(u_max)
    v_max = linear_limit(m, u_max_v)
    lim = step_limited(plant, ctrl, art.L, v_max, STEP_M, horizon_s=base, pre=F)
    rob = None
    if uset is not None:
        # long enough for perturbed plants to settle a few times slower than the model
        horizon = min(6.0, max(2.0, 4 * lim.metrics.ts_s if lim.metrics.settled else 4.0))
        rob = evaluate_robust(ctrl, art.L, m, uset, v_max, height_m=STEP_M, horizon_s=horizon, prefilter=F)
    return Evaluation(plant, figs, lin, lim, u_max_v, rob)


def with_tracking(exp: Experiment, art: ControllerArtifact, ev: Evaluation) -> Evaluation:
    """``ev`` with tracking over the uncertainty set, with and without the config's feedforward
    (:mod:`.tracking`; seconds: ``ieap-rt design`` adds it, a run does not wait for it)."""
    from .tracking import evaluate_tracking

    if ev.robust is None:
        return ev
    from ..inputcurve import linear_limit

    ctrl = DiscreteSS(art.A, art.B, art.C, art.D, art.dt_s)
    m = exp.material
    rep = evaluate_tracking(ctrl, art.L, m, ev.robust.uset, linear_limit(m, ev.u_max_v),
                            ff=exp.cfg.feedforward, prefilter=art.prefilter_ss())
    return dataclasses.replace(ev, tracking=rep)


def design(exp: Experiment, artifact_path: str | Path | None = None) -> DesignResult:
    """Design the controller of the experiment with its kind (:mod:`.controllers`), discretize it and evaluate it.

    The report is rendered here, once, by :mod:`.report` (with the artifact's path when given).

    Raises
    ------
    ConfigError
        ``controller.type`` is not a registered kind.
    DesignError
        One line naming the cause (weights, synthesis, reduction, discretization, tuning).
    """
    from .report import report_text
    from .result import DesignResult

    cfg = exp.cfg
    ctl = cfg.controller
    if ctl.path:
        raise DesignError("a controller given by path is loaded, not designed: use build_controller or load_artifact")
    kind = get_kind(ctl.type)
    if not kind.closed_loop:
        raise DesignError(f"{cfg.source or 'config'}: controller type {kind.name!r} has no feedback: nothing to design")
    m = exp.material
    src = cfg.source or "config"
    try:
        kd = kind.design(cfg, m, _plant(m))
    except DesignError as exc:  # every design refusal names the file and the controller's section
        text = str(exc)
        if not text.startswith(src):
            raise DesignError(f"{src}: controller.{kind.name if ctl.section is not None else 'type'}: {text}") from None
        raise
    F = kd.prefilter
    art = ControllerArtifact(
        A=kd.Kd.A.copy(), B=kd.Kd.B.copy(), C=kd.Kd.C.copy(), D=kd.Kd.D.copy(), L=np.asarray(kd.L, float),
        dt_s=float(cfg.dt_s), kind=kind.name, material=m.name, report="", design_key=design_key(exp),
        prefilter=None if F is None else (F.A.copy(), F.B.copy(), F.C.copy(), F.D.copy()),
    )
    art.validate("designed controller")
    ev = evaluate(art, m, cfg.u_max_v, ctl.uncertainty) if kind.closed_loop else None
    res = DesignResult(art, ev, kd.deviation, kd.gamma, kd.details, kd.aw_text)
    text = report_text(exp, res, artifact_path=artifact_path)
    return dataclasses.replace(res, artifact=dataclasses.replace(art, report=text))


def build_controller(exp: Experiment) -> ControllerArtifact:
    """The discrete controller the loop runs for the experiment: designed by its kind, built by a kind that
    is not designed (open loop), or loaded (``controller.path``).

    Raises
    ------
    DesignError
        The design failed (one line).
    ArtifactError
        ``controller.path``: the file is missing, unreadable, of the wrong shape, unstable, for another
        sample rate, another material or another kind than ``controller.type``.
    """
    cfg = exp.cfg
    kind = get_kind(cfg.controller.type)
    if cfg.controller.path:
        path = cfg.controller.path
        src = cfg.source or "config"
        try:  # the config and its key first: the artifact's own message names only the artifact
            art = load_artifact(path, dt_s=cfg.dt_s)
        except ArtifactError as exc:
            raise ArtifactError(f"{src}: controller.path: {exc}") from None
        name = exp.material.name
        if art.material != name:
            raise ArtifactError(f"{src}: controller.path: {path}: controller was designed for {art.material}, the "
                                f"config's material is {name}")
        if art.kind != kind.name:
            raise ArtifactError(f"{src}: controller.path: {path}: a {art.kind} controller, the config's controller.type "
                                f"is {kind.name}")
        return art
    if kind.artifact is not None:
        return kind.artifact(cfg.dt_s, exp.material.name)
    return design(exp).artifact


def obtain_controller(exp: Experiment, *, save: bool = True) -> tuple[ControllerArtifact, str]:
    """The controller ``ieap-rt run`` uses, and where it came from (one line).

    ``controller.path``: that file. A kind that is not designed: what it builds. Otherwise the
    artifact ``ieap-rt design`` wrote at :func:`default_artifact_path` when its design key matches
    this config and this code; else the design cache's entry for it (:mod:`.cache`); else the
    controller is designed now and kept in the cache. Then it is saved at the default path (a failure
    to save is not an error: the run goes on; ``save`` False: not saved there, for ``ieap-rt check``,
    which writes nothing but the cache).
    """
    cfg = exp.cfg
    if cfg.controller.path:
        return build_controller(exp), f"loaded from {cfg.controller.path}"
    kind = get_kind(cfg.controller.type)
    if kind.artifact is not None:
        return build_controller(exp), kind.origin
    path = default_artifact_path(cfg)
    key = design_key(exp)
    if path.is_file():
        try:
            art = load_artifact(path, dt_s=cfg.dt_s)
        except ArtifactError:
            art = None
        if art is not None and art.design_key == key:
            return art, f"loaded from {path} (designed for this config and this code)"
    from .artifact import save_artifact

    ckey = cache_key(exp, key)
    hit = cached(cfg, key, ckey)
    if hit is not None:
        art, origin = hit, "loaded from the design cache"
    else:
        art, origin = design(exp, artifact_path=path).artifact, "designed now"
        store(art, ckey)
    if not save:
        return art, f"{origin} (not saved)"
    try:
        save_artifact(art, path)
        where = f"{origin}, saved to {path}"
    except ArtifactError:
        where = f"{origin} (not saved: the artifact directory is not writable)"
    return art, where


def default_artifact_path(cfg: ExperimentConfig) -> Path:
    """``runs/controllers/<config name>.npz`` (relative to the working directory), or
    ``$IEAP_RT_CONTROLLER_DIR/<config name>.npz`` when that is set (the test suite sets it, so a test
    never leaves a controller in the checkout); a name that is a path is refused, so the artifact
    never lands outside that directory."""
    from ..experiment_config import check_name

    name = cfg.name or "controller"
    bad = check_name(name)
    if bad:
        raise ConfigError(f"{cfg.source or '<config>'}: name: {bad}")
    return controller_dir() / f"{name}.npz"


def controller_dir() -> Path:
    """Where ``ieap-rt design`` and ``run`` keep a config's controller by default:
    ``$IEAP_RT_CONTROLLER_DIR`` when set and not empty, else ``runs/controllers``."""
    env = os.environ.get("IEAP_RT_CONTROLLER_DIR", "").strip()
    return Path(env) if env else Path("runs") / "controllers"
