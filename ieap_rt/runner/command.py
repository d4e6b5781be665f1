"""``ieap-rt run``: load a config, set it up, run it (:mod:`.run`), print the summary."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..errors import ConfigError
from ..experiment import load_experiment
from .run import prepare_run, run_experiment

__all__ = ["run_command"]


def run_command(
    config: str,
    *,
    sim: bool,
    duration_s: float | None,
    realtime: bool | None,
    out_dir: str | None,
    seed: int | None,
    record: bool,
    debug: bool = False,
) -> int:
    """The ``run`` sub-command: load, set up, run, summarize; returns the exit code."""
    cfg = load_experiment(config)
    if duration_s is not None:
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"--duration: must be a finite number > 0 s, got {duration_s:g}")
        if duration_s * cfg.rate_hz < 1.0:
            raise ConfigError(f"--duration: must last at least one sample ({1 / cfg.rate_hz:g} s), got {duration_s:g}")
        cfg = cfg.with_changes(duration_s=float(duration_s))
    prep = prepare_run(cfg, sim=sim, seed=seed, realtime=realtime)
    seed = prep.backend_setup.seed
    if realtime is None:
        realtime = not sim
    out = None
    if record and cfg.record.enabled:
        out = Path(out_dir) if out_dir else Path(cfg.record.out_dir)
    print(
        f"ieap-rt run {cfg.name}: {prep.material.name}, {prep.controller.kind} controller, {cfg.feedback} feedback, "
        f"{cfg.duration_s:g} s at {cfg.rate_hz:g} Hz, {'paced' if realtime else 'free-running'}, backend "
        f"{'sim' if sim else cfg.backend.driver}" + (f" (seed {seed})" if sim else "")
        + f"\n  controller {prep.controller_source}"
    )
    for note in prep.notes:
        print(f"ieap-rt: warning: {note}", file=sys.stderr)
    if debug and out is None:
        print("ieap-rt: warning: --debug: no run file, so the loop's source is not written", file=sys.stderr)
    res = run_experiment(prep, out_dir=out, live=True, debug=debug)
    where = f"; run file {res.path}" if res.path else ""
    line = (
        f"{res.reason} after {res.samples / cfg.rate_hz:.3f} s ({res.samples} samples): rms error "
        f"{res.rms_err_m * 1e3:.4f} mm, peak |u| {res.peak_u_v:.3f} V, late samples {res.late_samples}{where}"
    )
    print(line if res.exit_code == 0 else f"ieap-rt: run stopped: {line}", file=sys.stdout if res.exit_code == 0 else sys.stderr)
    return res.exit_code

