"""From an experiment config to a controller artifact: design, reduce, discretize, check, simulate.

``build_controller(cfg)`` is what the loop calls; ``design(cfg)`` also returns the report and the
figures ``ieap-rt design`` prints.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np

from ..errors import ArtifactError, DesignError
from ..experiment import ExperimentConfig
from ..materials import Material
from ..materials import load as load_material
from ..models import actuation_tf
from .antiwindup import antiwindup_gain, pi_backcalculation_gain, spectral_radius
from .artifact import ControllerArtifact, load_artifact
from .discretize import DiscreteSS, FreqDeviation, compare_discretization, discretize
from .hinf import Reduction, reduce_controller, synthesize
from .pi import PITuning, pi_ss, tune_pi
from .simulate import LoopFigures, StepResult, loop_figures, step_limited, step_linear
from .structured import describe as describe_structured
from .structured import feedback_tf, prefilter_tf
from .weights import default_weights, describe_weight, weight_tf

__all__ = ["DesignResult", "design", "build_controller", "obtain_controller", "design_key", "evaluate", "Evaluation",
           "STEP_M"]

STEP_M = 1e-3  # the paper's 1 mm step


@dataclass(frozen=True)
class Evaluation:
    """A discrete controller in the loop with the ZOH model: margins and the two step responses."""

    plant: DiscreteSS
    loop: LoopFigures
    linear: StepResult
    limited: StepResult
    u_max_v: float
    prefilter: DiscreteSS | None = None  # a 2-DOF controller's reference prefilter (None: r_f = r)


@dataclass(frozen=True)
class DesignResult:
    """Everything a design produced; ``details`` holds the lines specific to PI or H-infinity."""

    artifact: ControllerArtifact
    evaluation: Evaluation
    deviation: FreqDeviation | None
    gamma: float | None
    gamma_implemented: float | None
    details: list[str] = field(default_factory=list)
    aw_text: str = ""


def _plant(m: Material) -> ct.StateSpace:
    return ct.ss(actuation_tf(m, reduced=True))


def evaluate(art: ControllerArtifact, m: Material, u_max_v: float, pre: DiscreteSS | None = None) -> Evaluation:
    """Simulate the artifact with the model (ZOH at the artifact's rate): linear and limited steps.

    ``pre``: the reference prefilter of a two-degree-of-freedom controller (r -> r_f), or None.

    Raises
    ------
    DesignError
        The discrete closed loop is unstable.
    """
    plant = discretize(_plant(m), art.dt_s, "zoh")
    ctrl = DiscreteSS(art.A, art.B, art.C, art.D, art.dt_s)
    lin = step_linear(plant, ctrl, STEP_M, pre=pre)
    figs = loop_figures(plant, ctrl)
    base = min(4.0, max(0.5, 3 * lin.metrics.ts_s if lin.metrics.settled else 2.0))
    lim = step_limited(plant, ctrl, art.L, u_max_v, STEP_M, horizon_s=base, pre=pre)
    return Evaluation(plant, figs, lin, lim, u_max_v, pre)


def _check_loop(plant_c: ct.StateSpace, ctrl: DiscreteSS, dt_s: float, what: str) -> None:
    plant = discretize(plant_c, dt_s, "zoh")
    from .simulate import closed_loop

    rho = spectral_radius(closed_loop(plant, ctrl).A)
    if rho >= 1.0:
        raise DesignError(
            f"{what} discretized at {1 / dt_s:g} Hz gives an unstable loop (max |z| = {rho:.6g}); raise rate_hz"
        )


def _design_hinf(cfg: ExperimentConfig, m: Material, G: ct.StateSpace) -> tuple:
    h = cfg.controller.hinf
    we_d, wu_d = default_weights(m.name)
    we_cfg = h.we or we_d
    wu_cfg = h.wu or wu_d
    We = weight_tf(we_cfg, "W_e")
    Wu = weight_tf(wu_cfg, "W_u")
    res = synthesize(G, We, Wu, h.gamma_backoff)
    red: Reduction = reduce_controller(G, res.K, h.order)
    Kd = discretize(red.Kr, cfg.dt_s, cfg.controller.discretization)
    _check_loop(G, Kd, cfg.dt_s, f"the order-{red.order} H-infinity controller")
    dev = compare_discretization(red.Kr, Kd)
    src_e = "config" if h.we else f"default for {m.name}"
    src_u = "config" if h.wu else f"default for {m.name}"
    details = [
        f"  W_e (on S)    {describe_weight(we_cfg)}  [{src_e}]",
        f"  W_u (on KS)   {describe_weight(wu_cfg)}  [{src_u}; 1/|W_u| in V/m]",
        f"  gamma         {res.gamma_opt:.4g} optimal (SB10AD on augw(G, W_e, W_u), as mixsyn); controller at {res.gamma:.4g} "
        f"({h.gamma_backoff:g} x, central suboptimal controller)"
        + ("" if res.gamma_opt <= 1.0 else
           f"; gamma > 1: the weights' bounds |W_e S| <= 1, |W_u K S| <= 1 are exceeded by up to {res.gamma_opt:.3g} x"),
    ]
    if red.order < red.order_full:
        details.append(
            f"  reduction     {red.order_full} -> {red.order} states (balanced truncation, balred); "
            f"||K - Kr||inf / ||K||inf = {red.rel_error:.3g} ({red.method}); reduced loop stable"
        )
    else:
        details.append(f"  reduction     none needed: the full controller has {red.order_full} <= {h.order} states")
    return Kd, dev, res.gamma_opt, res.gamma, details


def _aw_text(Kd: DiscreteSS, L: np.ndarray, dt_s: float) -> str:
    aw = np.linalg.eigvals(Kd.A - L @ Kd.C).astype(complex)
    shown = ", ".join(f"{abs(s):.3g}" for s in sorted(np.log(aw) / dt_s, key=abs))
    return (
        f"conditioned observer form, L from the dual Riccati equation (Q = BB', R = D^2): "
        f"eig(A - L C) at |s| = {shown} rad/s"
    )


def _design_pi(cfg: ExperimentConfig, m: Material, G: ct.StateSpace) -> tuple:
    p = cfg.controller.pi
    if p.kp_v_per_m is None:
        tun: PITuning = tune_pi(G, cfg.u_max_v, height_m=STEP_M, dt_loop_s=cfg.dt_s, tt_s=p.tt_s,
                                gm_min_db=p.gm_min_db, pm_min_deg=p.pm_min_deg)
        kp, ki = tun.kp_v_per_m, tun.ki_v_per_m_s
        floor = (
            f"keeping GM >= {tun.gm_min_db:g} dB and PM >= {tun.pm_min_deg:g} deg ({tun.rejected} candidates refused)"
            if tun.gm_min_db > 0 or tun.pm_min_deg > 0 else "no margin floor (gm_min_db = pm_min_deg = 0)"
        )
        how = (
            f"auto-tuned: shortest 5 % settling of the {STEP_M * 1e3:g} mm step with |u| <= {cfg.u_max_v:g} V "
            f"and anti-windup, {floor}; {tun.evaluations} simulations, grids at {tun.dt_search_s * 1e3:g} ms, "
            f"best ones verified at the loop rate"
        )
    else:
        kp = p.kp_v_per_m
        ki = p.ki_v_per_m_s if p.ki_v_per_m_s is not None else 0.0  # the config gives both or neither
        how = "from the config"
    if not (kp > 0 and ki > 0):
        raise DesignError(f"PI gains must be positive (kp {kp:g} V/m, ki {ki:g} V/(m s))")
    K = pi_ss(kp, ki)
    Kd = discretize(K, cfg.dt_s, cfg.controller.discretization)
    _check_loop(G, Kd, cfg.dt_s, "the PI controller")
    dev = compare_discretization(K, Kd)
    details = [
        f"  gains         kp = {kp:.5g} V/m ({kp * 1e-3:.4g} V/mm), ki = {ki:.5g} V/(m s), Ti = {kp / ki:.4g} s",
        f"  tuning        {how}",
    ]
    return Kd, dev, kp, ki, details


def _design_structured(cfg: ExperimentConfig, m: Material, G: ct.StateSpace) -> tuple:
    c = cfg.controller.structured
    assert c is not None  # the config's validation requires it for this type
    K = ct.ss(feedback_tf(c))
    Kd = discretize(K, cfg.dt_s, cfg.controller.discretization)
    _check_loop(G, Kd, cfg.dt_s, "the structured controller")
    F = prefilter_tf(c)
    Fd = None if F is None else discretize(ct.ss(F), cfg.dt_s, cfg.controller.discretization)
    return Kd, Fd, compare_discretization(K, Kd), describe_structured(c)


def design(cfg: ExperimentConfig) -> DesignResult:
    """Design (PI or H-infinity) the controller of ``cfg``, discretize it and simulate it.

    Raises
    ------
    DesignError
        One line naming the cause (weights, synthesis, reduction, discretization, tuning).
    """
    ctl = cfg.controller
    if ctl.type == "file":
        raise DesignError("controller type 'file' is loaded, not designed: use build_controller or load_artifact")
    if ctl.type == "open_loop":
        raise DesignError(f"{cfg.source or 'config'}: controller type 'open_loop' applies a voltage signal: nothing to design")
    m = load_material(cfg.material)
    G = _plant(m)
    pre: DiscreteSS | None = None
    if ctl.type == "structured":
        Kd, pre, dev, details = _design_structured(cfg, m, G)
        gamma = gamma_impl = None
        L = antiwindup_gain(Kd.A, Kd.B, Kd.C, Kd.D)
        aw_text = _aw_text(Kd, L, cfg.dt_s)
        kind = "structured"
    elif ctl.type == "hinf":
        Kd, dev, gamma, gamma_impl, details = _design_hinf(cfg, m, G)
        L = antiwindup_gain(Kd.A, Kd.B, Kd.C, Kd.D)
        aw_text = _aw_text(Kd, L, cfg.dt_s)
        kind = "hinf"
    else:
        Kd, dev, kp, ki, details = _design_pi(cfg, m, G)
        tt = ctl.pi.tt_s if ctl.pi.tt_s is not None else kp / ki
        L = pi_backcalculation_gain(cfg.dt_s, tt)
        aw_text = f"back-calculation, L = dt/Tt with Tt = {tt:.4g} s ({'config' if ctl.pi.tt_s else 'Ti'})"
        gamma = gamma_impl = None
        kind = "pi"
    art = ControllerArtifact(
        A=Kd.A.copy(), B=Kd.B.copy(), C=Kd.C.copy(), D=Kd.D.copy(), L=np.asarray(L, float),
        dt_s=float(cfg.dt_s), kind=kind, material=m.name, report="", design_key=design_key(cfg),
    )
    art.validate("designed controller")
    ev = evaluate(art, m, cfg.u_max_v, pre)
    res = DesignResult(art, ev, dev, gamma, gamma_impl, details, aw_text)
    from .report import report_text

    text = report_text(cfg, res)
    art = ControllerArtifact(**{**art.__dict__, "report": text})
    return DesignResult(art, ev, dev, gamma, gamma_impl, details, aw_text)


def _material_name(cfg: ExperimentConfig) -> str:
    return load_material(cfg.material).name


def build_controller(cfg: ExperimentConfig) -> ControllerArtifact:
    """The discrete controller the loop runs for ``cfg``: designed (pi, hinf) or loaded (file).

    Raises
    ------
    DesignError
        The design failed (one line).
    ArtifactError
        Type ``file``: the file is missing, unreadable, of the wrong shape, unstable, for another
        sample rate or for another material.
    """
    if cfg.controller.type == "open_loop":
        from .openloop import open_loop_artifact

        return open_loop_artifact(cfg.dt_s, _material_name(cfg))
    if cfg.controller.type == "file":
        path = cfg.controller.path or ""
        art = load_artifact(path, dt_s=cfg.dt_s)
        name = _material_name(cfg)
        if art.material != name:
            raise ArtifactError(f"{path}: controller was designed for {art.material}, the config's material is {name}")
        return art
    _refuse_unrunnable(cfg)
    return design(cfg).artifact


def _refuse_unrunnable(cfg: ExperimentConfig) -> None:
    """A structured controller with a reference prefilter cannot run yet: the artifact and the loop
    carry the feedback part only (issue 11's 2-DOF artifact brings the prefilter; until then running
    the feedback alone would silently change the step)."""
    c = cfg.controller.structured
    if cfg.controller.type == "structured" and c is not None and c.prefilter_order > 0:
        raise DesignError(
            f"{cfg.source or 'config'}: controller.structured has a reference prefilter (order {c.prefilter_order}), "
            "which the loop cannot apply yet; `ieap-rt design` evaluates it, runs need prefilter_order 0"
        )


def design_key(cfg: ExperimentConfig) -> str:
    """A hash of everything a design depends on: the material's parameters, the controller section,
    the loop rate and voltage limit, and the source of the design code itself (so that a changed
    default weight or tuner never reuses a stale artifact)."""
    from .. import __version__
    from ..config import dump_yaml

    h = hashlib.sha256()
    for part in (__version__, dump_yaml(load_material(cfg.material)), dump_yaml(cfg.controller),
                 repr((float(cfg.rate_hz), float(cfg.u_max_v)))):
        h.update(part.encode())
        h.update(b"\0")
    here = Path(__file__).parent
    for src in sorted(here.glob("*.py")) + [here.parent / "models.py"]:
        h.update(src.read_bytes())
    return h.hexdigest()


def obtain_controller(cfg: ExperimentConfig) -> tuple[ControllerArtifact, str]:
    """The controller ``ieap-rt run`` uses, and where it came from (one line).

    Type ``file``: that file. Otherwise the artifact ``ieap-rt design`` wrote at
    :func:`default_artifact_path` when its design key matches this config and this code; else the
    controller is designed now and saved there (a failure to save is not an error: the run goes on).
    """
    if cfg.controller.type == "file":
        return build_controller(cfg), f"loaded from {cfg.controller.path}"
    if cfg.controller.type == "open_loop":
        return build_controller(cfg), "none: open loop, the voltage signal of controller.open_loop"
    _refuse_unrunnable(cfg)
    path = default_artifact_path(cfg)
    key = design_key(cfg)
    if path.is_file():
        try:
            art = load_artifact(path, dt_s=cfg.dt_s)
        except ArtifactError:
            art = None
        if art is not None and art.design_key == key:
            return art, f"loaded from {path} (written by ieap-rt design for this config)"
    res = design(cfg)
    from .artifact import save_artifact
    from .report import report_text

    art = res.artifact
    art = ControllerArtifact(**{**art.__dict__, "report": report_text(cfg, res, artifact_path=path)})
    try:
        save_artifact(art, path)
        where = f"designed now, saved to {path}"
    except ArtifactError:
        where = "designed now (not saved: the artifact directory is not writable)"
    return art, where


def default_artifact_path(cfg: ExperimentConfig) -> Path:
    """runs/controllers/<config name>.npz (relative to the working directory)."""
    return Path("runs") / "controllers" / f"{cfg.name or 'controller'}.npz"
