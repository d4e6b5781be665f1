"""``ieap-rt check CONFIG``: validate any config file ieap-rt reads (material, experiment, rig file,
campaign)
and say what it holds."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .checkcache import Recorder

__all__ = ["check", "describe"]


def describe(path: str | Path, rec: Recorder | None = None) -> str:
    """Load ``path`` as the kind of config it is and return a one- or two-line summary (``rec``:
    the result cache's recording, told what else decides an experiment's answer).

    Raises
    ------
    ConfigError
        One line naming the file, the key path and what was expected.
    """
    from .config import read_yaml

    data = read_yaml(path)
    if "matrix" in data:
        from .campaign.config import load_campaign

        camp, runs = load_campaign(path)
        _check_reachable([r.exp for r in runs], str(path))
        kinds = sorted({r.cfg.reference.kind for r in runs})
        return (f"{path}: campaign {camp.name!r}: {len(runs)} runs in {len(camp.matrix)} blocks "
                f"({', '.join(kinds)} references), {sum(r.duration_s for r in runs):g} s planned; "
                f"base {camp.base}\n  every run config validates")
    if "device" in data or "ai_laser" in data or "kepco_port" in data:
        from .rig import describe_lab, load_lab

        return describe_lab(load_lab(path), str(path))
    if "controller" in data or "feedback" in data or "reference" in data:
        from .experiment_config import load_experiment

        exp = load_experiment(path)
        cfg = exp.cfg
        _check_backend_sections(cfg)
        kind = cfg.controller.kind
        from .rt.setup import prepare

        # the run's own setup, up to the loop (nothing is started, no hardware asked): what `run`
        # refuses before its loop (reachability included), `check` refuses with the same line
        prep = prepare(exp, sim=True, pacing="free", seed=0, preflight=False, save_controller=False)
        if cfg.feedforward.learning or cfg.feedforward.initial_table:  # the learner's setup too: its table file
            from .runner.learner import prepare_learning

            prepare_learning(prep)
        if rec is not None:  # a passing experiment's check may be kept; the artifact a run would load decides too
            from .design.build import default_artifact_path

            rec.probe(default_artifact_path(cfg))
            rec.keep = not cfg.feedforward.initial_table  # a learned table is read by h5py: unseen by the recording
        ctl = cfg.controller.type + (f" from {cfg.controller.path}" if cfg.controller.path else "")
        ref_text = cfg.reference.of_kind.summary(cfg.reference)
        applied = kind.describe(cfg) if kind.describe is not None else None
        if applied is not None:  # a kind without feedback applies its own signal, not the reference
            ref_text = applied
            if cfg.sweep:
                from .identify.sweep import sweep_config

                sc = sweep_config(cfg)
                ref_text += f"; sweep: {sc.signal} {sc.amplitude_v:g} V, {sc.freqs()[0]:.3g}-{sc.freqs()[-1]:.3g} Hz"
        return (
            f"{path}: experiment {cfg.name!r}: material {Path(cfg.material).stem}, controller {ctl}, "
            f"{cfg.feedback} feedback, {ref_text}, {cfg.duration_s:g} s\n"
            f"  loop {cfg.rate_hz:g} Hz, |u| <= {cfg.u_max_v:g} V, backend {cfg.backend.driver} (or --sim), "
            f"rig {cfg.rig} ({cfg.lab.device})"
        )
    from .models import load_material as load

    m = load(Path(path))
    return (
        f"{path}: material {m.name!r} ({m.description or 'no description'}): 2h = {m.thickness_m * 1e6:g} um, "
        f"Y = {m.youngs_modulus_pa / 1e6:g} MPa, f0 = {m.natural_frequency_hz:g} Hz, xi = {m.damping_ratio:g}"
    )


def _check_reachable(exps, where: str) -> None:
    """A reference whose steady state needs more than u_max_v by the model is refused here, as
    ``run`` refuses it (unless its config accepts saturation): one line, exit 2."""
    from .design.feedforward import refuse_unreachable

    refuse_unreachable(exps, where)


def _check_backend_sections(cfg) -> None:
    """Validate the ``sim`` section (sim plugin) and the backend's options when its plugin is here."""
    from .config import parse
    from .errors import DriverNotFound
    from .rt.backend import load_backend

    for name, raw, where in (("sim", cfg.sim, "sim"), (cfg.backend.driver, cfg.backend.options, "backend.options")):
        try:
            cls = load_backend(name)
        except DriverNotFound:
            continue  # a rig driver not installed on this machine: its options are checked on the rig
        if cls.options_schema is not None:
            cls.check_options(parse(cls.options_schema, raw, source=cfg.source, path=where), cfg.source)


def check(path: str) -> int:
    """Print the summary and return 0; a ConfigError propagates to the CLI (exit 2, one line). A
    passing experiment's summary is kept and answered again while nothing it was decided by changed
    (:mod:`ieap_rt.checkcache`)."""
    from . import checkcache

    summary = checkcache.lookup(path)
    if summary is None:
        with checkcache.recording() as rec:
            summary = describe(path, rec)
        if rec.keep:
            checkcache.store(path, summary, rec)
    print(summary)
    return 0
