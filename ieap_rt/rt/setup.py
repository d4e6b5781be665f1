"""Setup: from an experiment config to everything the loop needs, built before it starts.

:func:`prepare` loads the material, obtains the controller (designed or loaded through
:mod:`ieap_rt.design`, the same artifact ``ieap-rt design`` writes), discretizes the position
estimator, samples the reference, resolves the backend plugin and fills a
:class:`~ieap_rt.rt.loop.LoopPlan`. The control-theory checks of the loop it builds (stability with
the full model and the estimator, the observer's bound, IEAP feedback's hold time) are
:mod:`ieap_rt.design.loopchecks`. Nothing here runs per sample.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import parse
from ..errors import ConfigError, DesignError
from ..experiment_config import Experiment, ExperimentConfig
from ..references import Reference, build_reference
from ..materials import Material
from ..design.estimators import DiscreteEstimator, build_estimator
from ..design.loopchecks import check_estimator, hold_note, loop_stability_notes, observer_bound
from ..design.cache import table
from ..design.feedforward import FFDesign, unreachable
from ..inputcurve import curve_of, linear_limit
from ..shm.fftable import FFTable
from ..models import actuation_polynomials
from .backend import Backend, BackendSetup, load_backend
from .loop import LoopPlan
from .realtime import loop_cpu

__all__ = ["Prepared", "prepare", "resolve_backend", "replace_plan"]


@dataclass
class Prepared:
    """The loop's plan and the objects it was made from (for the run file and the report)."""

    cfg: ExperimentConfig
    material: Material
    controller: Any  # ieap_rt.design.ControllerArtifact
    estimator: DiscreteEstimator
    reference: Reference
    backend_cls: type[Backend]
    backend_setup: BackendSetup
    backend_options: Any
    plan: LoopPlan
    controller_source: str = ""
    notes: list = dataclasses.field(default_factory=list)  # warnings for the user, one line each
    #: how the feedforward table was built (the run file's ``feedforward`` attribute), {} without one
    feedforward: dict = dataclasses.field(default_factory=dict)
    #: the learner's setup (:class:`ieap_rt.runner.learner.LearningSetup`), set by the runner; None: no learning
    learning: Any = None
    #: the CPU the loop is pinned to (``realtime.cpu`` resolved at setup, :func:`ieap_rt.rt.realtime.loop_cpu`)
    loop_cpu: int | None = None

    @property
    def experiment(self) -> Experiment:
        """The experiment this was prepared from, as resolved at setup (its config with what setup
        chose, such as an observer's model noise)."""
        return Experiment(self.cfg, self.material)


def resolve_backend(cfg: ExperimentConfig, material: Material, sim: bool, seed: int | None):
    """The backend class, its setup and its parsed options (setup; raises DriverError/ConfigError)."""
    name = "sim" if sim else cfg.backend.driver
    cls = load_backend(name)
    raw_opts, where = (cfg.sim, "sim") if name == "sim" else (cfg.backend.options, "backend.options")
    opts = parse(cls.options_schema, raw_opts, source=cfg.source or "<config>", path=where) if cls.options_schema else raw_opts
    cls.check_options(opts, cfg.source)  # before the controller's design: a bad file name is one line at once
    setup = BackendSetup(rate_hz=cfg.rate_hz, lab=cfg.lab, material=material, seed=seed, source=cfg.source)
    return cls, setup, opts


def _check_range(ref: Reference, cfg: ExperimentConfig) -> None:
    """Every sample of the built reference, whatever its kind, within the laser's range: beyond it
    the tip cannot be measured and the range watchdog would trip when the reference gets there."""
    peak_m = max(float(np.max(np.abs(np.asarray(t, float)))) for t in (ref.head, ref.cycle) if t)
    if peak_m >= cfg.lab.laser_range_m:
        raise ConfigError(f"{cfg.source or 'config'}: reference: the {ref.definition.get('kind', '')} reference reaches "
                          f"{peak_m * 1e3:.4g} mm, at or beyond the laser's range (+-{cfg.lab.laser_range_m * 1e3:g} mm): "
                          "it cannot be measured")


def prepare(exp: Experiment, *, sim: bool, pacing: str, seed: int | None = None,
            preflight: bool = True, save_controller: bool = True) -> Prepared:
    """Build everything the loop needs (setup); every refusal of a run before its loop starts is
    made here, so ``ieap-rt check`` (``preflight=False``: the hardware is not asked) refuses what
    ``ieap-rt run`` would.

    Parameters
    ----------
    exp
        The resolved experiment (:func:`ieap_rt.experiment_config.load_experiment`; overrides
        already applied): its config and its material, read and checked once.
    sim
        Use the ``sim`` backend instead of ``cfg.backend.driver``.
    pacing
        ``"free"``, ``"clock"`` or ``"hardware"``.
    seed
        Seed of the simulated noise and drift.
    preflight
        Ask the backend whether its hardware is there (False: check a config away from the rig).
    save_controller
        Save a controller designed now where ``ieap-rt design`` would (False: write nothing).
    """
    from ..design import obtain_controller  # the artifact `ieap-rt design` writes, or designed now

    cfg, material = exp.cfg, exp.material
    cls, bsetup, bopts = resolve_backend(cfg, material, sim, seed)
    if preflight:
        cls.preflight(bsetup, bopts)  # the hardware is there, or exit 2 now (not in the loop process)
    if pacing == "hardware" and not cls.hardware_clock:
        pacing = "clock"
    kind = get_kind(cfg.controller.type)
    open_loop = not kind.closed_loop
    n_samples = int(round(cfg.duration_s * cfg.rate_hz))
    ref = kind.reference(cfg) if kind.reference is not None else build_reference(cfg.reference, cfg.rate_hz, n_samples)
    if not open_loop:
        _check_range(ref, cfg)
    bad = unreachable(cfg, material, ref)  # before the controller's design: one line at once
    if bad:
        raise ConfigError(f"{cfg.source or 'config'}: {bad}")
    art, art_where = obtain_controller(exp, save=save_controller)
    if abs(float(art.dt_s) - cfg.dt_s) > 1e-12 * cfg.dt_s:
        raise ConfigError(
            f"{cfg.source}: controller: artifact is for dt = {art.dt_s:g} s, the loop runs at {cfg.dt_s:g} s"
        )
    ctrl = (np.asarray(art.A), np.asarray(art.B), np.asarray(art.C), np.asarray(art.D))
    bound = observer_bound(material, None if open_loop else ctrl, cfg)
    try:
        estimator = build_estimator(material, cfg.dt_s, cfg.estimator, limit_s=None if bound is None else bound.target_s)
    except DesignError as exc:  # one line naming the file and the section (or the key, where one is to blame)
        msg = str(exc)
        msg = msg if msg.startswith("estimator.") else "estimator: " + msg.removeprefix("estimator: ")
        raise DesignError(f"{cfg.source or 'config'}: {msg}") from None
    est = estimator.abcd
    # open loop: no feedback, nothing to stabilize (the plant is stable); the signal is checked below
    notes = [] if open_loop else loop_stability_notes(material, ctrl, estimator, cfg, art.kind)
    if not open_loop:  # after the stability check: an unstable loop is refused for that first
        notes = check_estimator(estimator, cfg, bound) + notes
    if estimator.model_noise_chosen:  # the run file's config is the resolved one: with the value chosen
        cfg = cfg.with_changes(estimator=cfg.estimator.with_values(
            model_noise_v_per_sqrt_hz=estimator.model_noise_v_per_sqrt_hz))
    hold = None if open_loop else hold_note(material, cfg)
    if hold:
        notes.append(hold)
    ffd = None if open_loop or not cfg.feedforward.enabled else _feedforward(cfg, material, art, ref)
    wd = cfg.watchdog
    period = ref.period_s
    sat_window_s = wd.saturation_window_s if wd.saturation_window_s is not None else (period or 1.0)
    lab = cfg.lab
    plan = LoopPlan(
        dt_s=cfg.dt_s,
        n_samples=n_samples,
        feedback=cfg.feedback,
        u_max_v=cfg.u_max_v,
        input_curve=None if open_loop else _input_curve(material),
        ctrl=ctrl,
        ctrl_L=np.asarray(art.L, float).reshape(-1, 1),
        est=est,
        est_inputs=estimator.inputs,
        est_error_max_m=None if wd.estimate_error_mm is None else wd.estimate_error_mm * 1e-3,
        ref_head=list(ref.head) if ffd is None else ffd.ref_head,
        ref_cycle=list(ref.cycle) if ffd is None else ffd.ref_cycle,
        ff=None if ffd is None else FFTable(ffd.ff_head, ffd.ff_cycle),
        shaped_head=None if ffd is None else ffd.shaped_head,
        shaped_cycle=None if ffd is None else ffd.shaped_cycle,
        laser_offset_v=lab.laser_offset_v,
        laser_v_per_m=lab.laser_v_per_m,
        sensor_v_per_a=lab.sensor_amp_gain_v_per_a,
        imon_v_per_a=lab.current_monitor_v_per_a,
        amp_v_per_v=lab.amplifier_gain_v_per_v,
        # (a window longer than the run never trips: held at one sample more than the run, a finite count)
        sat_window=max(1, int(math.ceil(min(sat_window_s * cfg.rate_hz, n_samples + 1.0)))),
        late_max=wd.late_max,
        ramp_n=max(1, int(round(wd.ramp_s * cfg.rate_hz))),
        end_ramp_n=max(1, int(round((wd.ramp_s if wd.end_ramp_s is None else wd.end_ramp_s) * cfg.rate_hz))),
        laser_range_m=lab.laser_range_m if wd.laser_range else None,
        pacing=pacing,
        spin_ns=int(cfg.realtime.spin_us * 1000),
        late_ns=int(0.5 * cfg.dt_s * 1e9),
        controller_stage=get_kind(art.kind).loop_stage,
        prefilter=None if art.prefilter is None else tuple(np.asarray(x, float) for x in art.prefilter),
    )
    if ffd is not None and not ffd.attrs["fits_peak_fraction"]:
        notes.append(f"feedforward: even the slowest shaping ({ffd.delay_s:g} s) asks {ffd.peak_v:.3g} V in a "
                     f"transition, beyond {cfg.feedforward.peak_fraction:g} x u_max_v; the limiter will clip it")
    return Prepared(cfg, material, art, estimator, ref, cls, bsetup, bopts, plan, art_where, notes,
                    {} if ffd is None else ffd.attrs, loop_cpu=loop_cpu(cfg.realtime.cpu, paced=pacing != "free"))


def _feedforward(cfg: ExperimentConfig, material: Material, art: Any, ref: Reference) -> FFDesign:
    """The feedforward tables of the run (setup): from the material's reduced actuation model."""
    if art.prefilter is not None:
        raise ConfigError(f"{cfg.source or 'config'}: feedforward.enabled: the {art.kind} controller has its own "
                          "reference prefilter; set feedforward: {enabled: false}, or design it without one")
    try:
        ffd = table(actuation_polynomials(material, reduced=True), ref, cfg.dt_s, cfg.feedforward,
                    linear_limit(material, cfg.u_max_v))  # design_table's, or its cached result
    except DesignError as exc:
        raise DesignError(f"{cfg.source or 'config'}: {exc}") from None
    c = curve_of(material)
    if c is not None:  # the tables are in the linear model's input domain: the loop writes N^-1 of u_ff + u_fb
        ffd.attrs["input_curve"] = {"knots_v": list(c.knots_v), "values_v": list(c.values_v),
                                    "linear_limit_v": c.linear_limit(cfg.u_max_v),
                                    "note": "u_ff, need_v and peak_v are N(V), the linear model's input"}
    return ffd


def _input_curve(material: Material) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The material's input curve as the loop plan takes it (knots, N there), None: linear."""
    c = curve_of(material)
    return None if c is None else (c.knots_v, c.values_v)


def get_kind(name: str) -> Any:
    """The controller kind of an artifact (its loop emitter), from the design package's registry."""
    from ..design.controllers import get_kind as _get

    return _get(name)


def replace_plan(prep: Prepared, **changes: Any) -> Prepared:
    """A copy of ``prep`` with some LoopPlan fields changed (tests, bench)."""
    return dataclasses.replace(prep, plan=dataclasses.replace(prep.plan, **changes))

